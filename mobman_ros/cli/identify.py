"""mobman-identify: fit dynamic parameter deviations from a shaker campaign bag."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

import numpy as np

from ..bag.errors import BagError
from ..core.identification.identify import KINDS, parameter_names, plan_on_grid
from ..core.model.spec import write_model_file
from ..identification import DEFAULT_KINDS, CampaignConfig, parse_known, report
from ..identification import run as run_campaign
from .common import CliError, DefaultsHelpFormatter, load_model_or_exit, run

EXIT_NOT_CONVERGED = 5
#: a test's bound on the bias left by the free response above which the report says so
TRANSIENT_WARNING = 0.01


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-identify", formatter_class=DefaultsHelpFormatter,
        description="Find the shaker tests in a campaign bag, extract the complex amplitudes of the base "
                    "acceleration and the tip motion, and fit the deviations of the dynamic parameters from their "
                    "nominal values. Writes the corrected model (only when the fit converged) and a report.")
    parser.add_argument("campaign", nargs="?", help="campaign bag (.mcap or rosbag2 directory); not needed with --plan")
    parser.add_argument("--model", required=True, help="nominal model file (non-wheeled), or a bundled one's name")
    parser.add_argument("-o", "--output", help="corrected model file to write (YAML, same schema)")
    parser.add_argument("--params", default=None,
                        help="comma-separated parameters to fit, <link>.<kind> with kind in "
                             f"{', '.join(KINDS)} (default: every link's {', '.join(DEFAULT_KINDS)})")
    parser.add_argument("--known", default="",
                        help="parameters known absolutely, left out of the fit, as name or name=value (SI); "
                             "base-excited amplitudes fix only ratios of stiffness to inertia, so give at least one, "
                             "e.g. j1.stiffness=4656 from a static test")
    parser.add_argument("--json", default=None, help="write the report as JSON")
    parser.add_argument("--plot", default=None, help="write a PNG of estimates and singular values")
    parser.add_argument("--plan", type=int, default=None, help="propose N tests (poses and frequencies) maximising Id")
    parser.add_argument("--truth", default=None,
                        help="the actual model (simulated campaigns): report the thesis's relative error (9.43) of "
                             "the identified parameters")
    parser.add_argument("--max-iterations", type=int, default=30, help="Gauss-Newton iterations at most")
    cfg = CampaignConfig()
    parser.add_argument("--joint-states-topic", default=cfg.joint_states_topic, help="sensor_msgs/msg/JointState")
    parser.add_argument("--imu-topic", default=cfg.imu_topic, help="sensor_msgs/msg/Imu of the base, gravity included")
    parser.add_argument("--tip-topic", default=cfg.tip_topic, help="geometry_msgs/msg/PoseStamped of the tip")
    parser.add_argument("--tip-frame", default=cfg.tip_frame, help="frame the tip poses must be in")
    parser.add_argument("--settle", type=float, default=cfg.settle,
                        help="s skipped at the start of each test (the report bounds the bias the free response "
                             "still leaves, from the nominal model)")
    parser.add_argument("--min-duration", type=float, default=cfg.min_duration,
                        help="s of a test after settling; default: --min-cycles of the test's frequency")
    parser.add_argument("--min-cycles", type=float, default=cfg.min_cycles,
                        help="cycles of the excitation a test needs after settling (without --min-duration)")
    parser.add_argument("--max-joint-speed", type=float, default=cfg.max_joint_speed, help="rad/s: 'still'")
    parser.add_argument("--min-accel", type=float, default=cfg.min_accel, help="m/s^2: 'excited'")
    parser.add_argument("--min-r2", type=float, default=cfg.min_r2, help="steady-sinusoid threshold")
    parser.add_argument("--resonance-margin", type=float, default=cfg.resonance_margin,
                        help="relative distance to a nominal natural frequency below which a test is refused")
    return parser


def _plan(spec, names, n: int) -> int:
    plan = plan_on_grid(spec, names, n)
    print(f"plan of {n} tests over {len(plan.candidates)} candidates (joint grid {plan.grid_step_deg:g} deg, "
          f"3 frequencies per pose), Id over {len(names)} parameters:")
    for test in plan.chosen:
        pose = ", ".join(f"{name}={math.degrees(a):.0f} deg" for name, a in zip(spec.joint_names, test.theta))
        print(f"  {pose}   {test.omega / (2 * math.pi):.3f} Hz")
    print(f"Id of the plan {plan.index:.4g}; random plans of the same size: median {np.median(plan.random_indices):.4g}, "
          f"best {max(plan.random_indices):.4g} ({len(plan.random_indices)} draws)")
    return 0


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    if spec.wheeled:
        raise CliError("identification takes a non-wheeled model (a shaken base)")
    try:
        known, known_values = parse_known(args.known)
    except ValueError as err:
        raise CliError(str(err)) from err
    params = [p for p in args.params.split(",") if p] if args.params else None
    names = params or parameter_names(spec, DEFAULT_KINDS)
    names = [n for n in names if n not in known]
    for name in names + known:
        link, _, kind = name.rpartition(".")
        if link not in spec.joint_names or kind not in KINDS:
            raise CliError(f"unknown parameter {name!r} (expected <link>.<kind>, links {', '.join(spec.joint_names)}, "
                           f"kinds {', '.join(KINDS)})")
    if args.plan is not None:
        if args.plan < 1:
            raise CliError("--plan needs a positive number of tests")
        if known_values:
            from ..core.identification.identify import with_parameters

            spec = with_parameters(spec, list(known_values), list(known_values.values()))
        return _plan(spec, names, args.plan)
    if not args.campaign:
        raise CliError("a campaign bag is needed (or --plan N)")
    if args.settle < 0 or (args.min_duration is not None and args.min_duration <= 0) or args.min_cycles <= 0:
        raise CliError("--settle must be >= 0, --min-duration and --min-cycles > 0")
    cfg = CampaignConfig(joint_states_topic=args.joint_states_topic, imu_topic=args.imu_topic,
                         tip_topic=args.tip_topic, tip_frame=args.tip_frame, settle=args.settle,
                         min_duration=args.min_duration, min_cycles=args.min_cycles,
                         max_joint_speed=args.max_joint_speed, min_accel=args.min_accel, min_r2=args.min_r2,
                         resonance_margin=args.resonance_margin)
    try:
        outcome = run_campaign(args.campaign, spec, params=params, known=args.known, cfg=cfg,
                               max_iterations=args.max_iterations)
    except BagError as err:
        raise CliError(str(err), 4) from err
    spec, records, notes, result = outcome.spec, outcome.records, outcome.notes, outcome.result
    accepted = sum(r.accepted for r in records)
    print(f"{len(records)} candidate test(s), {accepted} accepted")
    for r in records:
        pose = ", ".join(f"{math.degrees(a):.1f}" for a in r.theta)
        what = (f"{r.omega / (2 * math.pi):.3f} Hz along {r.axis}, |a0| {abs(r.base_amplitude):.3g} m/s^2"
                if r.accepted else f"rejected: {r.reason}")
        if r.accepted and r.transient_bias > TRANSIENT_WARNING:
            what += (f"; the free response may still bias its amplitudes by up to {100 * r.transient_bias:.1f} % "
                     "(nominal model; a longer --settle and longer tests lower it)")
        print(f"  test {r.index}: t {r.t_start:.1f}-{r.t_end:.1f} s, pose [{pose}] deg: {what}")
    for note in notes:
        print(f"  note: {note}")
    if result is None:
        if args.json:
            _write_json(args.json, report(spec, None, records, notes + [outcome.error]))
        raise CliError(outcome.error, EXIT_NOT_CONVERGED)
    rep = report(spec, result, records, notes)
    ident = result.identifiability
    left_out = [n for n in names if n not in result.names]
    print(f"\nrank {ident.rank} of the {len(result.names)} parameters fitted"
          + (f" ({', '.join(left_out)} not fitted: see the notes)" if left_out else "") + f", Id {ident.Id:.4g}, kappa "
          + ", ".join("inf" if not math.isfinite(k) else f"{k:.3g}" for k in ident.kappa))
    print(f"residual rms (noise units): before {result.residual_rms_before:.3g}, after {result.residual_rms_after:.3g}"
          f" after {result.iterations} iteration(s)")
    print(f"{'parameter':<28} {'nominal':>12} {'estimate':>12} {'std error':>10}")
    for i, name in enumerate(result.names):
        err = "kept" if not result.identified[i] else f"{result.std_error[i]:.3g}"
        print(f"{name:<28} {result.nominal[i]:12.6g} {result.estimate[i]:12.6g} {err:>10}")
    if not all(result.identified):
        print("not identifiable with these tests (kept at nominal): "
              + ", ".join(n for i, n in enumerate(result.names) if not result.identified[i]))
    if args.truth:
        from ..core.identification.identify import parameter_values, relative_error

        actual = parameter_values(load_model_or_exit(args.truth), list(result.names))
        picked = np.array(result.identified)
        rep["relative_error"] = relative_error(result.estimate[picked], actual[picked])
        print(f"relative error (9.43) of the identified parameters against {args.truth}: "
              f"{100 * rep['relative_error']:.3f} %")
    if args.json:
        _write_json(args.json, rep)
    if args.plot:
        from ..report.identification_plot import plot_identification

        plot_identification(args.plot, result)
    if not result.converged:
        print("error: the fit did not converge; no corrected model written", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    if args.output:
        write_model_file(args.output, result.corrected(spec), f"corrected by mobman-identify from {args.campaign}")
        print(f"wrote {args.output}")
    return 0


def _write_json(path: str, data: dict) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-identify``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
