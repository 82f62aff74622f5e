"""mobman-identify: fit dynamic parameter deviations from a shaker campaign bag."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from ..bag.errors import BagError
from ..core.errors import ModelSpecError
from ..core.identification.harmonic import required_dwell
from ..core.identification.identify import plan_on_grid
from ..core.identification.parameters import (PAYLOAD, IdentificationError, expand_names, parameter_names, split_name,
                                              with_parameters)
from ..core.model.robot import BASE_AXES, corrected_model_data, parse_any_model, write_model_data
from ..core.model.spec import read_model_file
from ..identification import DEFAULT_KINDS, CampaignConfig, parse_known, report
from ..identification import run as run_campaign
from ..resources import model_file
from .common import EXIT_MODEL, CliError, DefaultsHelpFormatter, run

EXIT_NOT_CONVERGED = 5
#: a test's bound on the bias left by the free response above which the report says so
TRANSIENT_WARNING = 0.01


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-identify", formatter_class=DefaultsHelpFormatter,
        description="Find the shaker tests in a campaign bag, extract the complex amplitudes of the base "
                    "acceleration and the tip motion, and fit the deviations of the dynamic parameters from their "
                    "nominal values. Writes the corrected model (only when the fit converged) and a report.")
    parser.add_argument("campaign", nargs="?", help="campaign bag (.mcap, .db3 or rosbag2 directory); not needed with --plan")
    parser.add_argument("--model", required=True,
                        help="nominal model file of a shaken base (non-wheeled; planar links or a URDF chain), or a "
                             "bundled one's name")
    parser.add_argument("-o", "--output", help="corrected model file to write (YAML, same schema)")
    parser.add_argument("--params", default=None,
                        help="comma-separated parameters to fit, <joint>.<kind>: stiffness and damping of every "
                             "flexible joint, and for a planar model also mass, first_moment and joint_inertia of "
                             "its links (default: every joint's stiffness and damping, and a planar model's "
                             "first_moment and joint_inertia)")
    parser.add_argument("--payload", action="store_true",
                        help="also fit the payload (a point mass at the tip the URDF lacks): payload.mass and "
                             "payload.com (x, y, z in the tip frame), from the model file's payload: or from 0")
    parser.add_argument("--known", default="",
                        help="parameters known absolutely, left out of the fit, as name or name=value (SI); a planar "
                             "model's link inertias are unknown too, and base-excited amplitudes fix only ratios of "
                             "stiffness to inertia, so give at least one there, e.g. j1.stiffness=4656 from a static "
                             "test (a URDF's inertias are known: its stiffness is absolute)")
    parser.add_argument("--json", default=None, help="write the report as JSON")
    parser.add_argument("--plot", default=None, help="write a PNG of estimates and singular values")
    parser.add_argument("--plan", type=int, default=None,
                        help="propose N tests (poses, frequencies, axes) maximising Id, each with the dwell the "
                             "nominal model needs")
    parser.add_argument("--plan-axes", default=None,
                        help="base axes the planned tests may shake, comma-separated, of x, y, z, roll, pitch, yaw "
                             "(default: z for a planar model, x,y,z for a URDF chain)")
    parser.add_argument("--plan-output", default=None,
                        help="write the plan as YAML (tests: theta rad, frequency_hz, axis, dwell s), which "
                             "mobman-simulate campaign --tests takes")
    parser.add_argument("--plan-resonance-margin", type=float, default=0.1,
                        help="relative distance from every nominal natural frequency the planned tests keep: the "
                             "actual robot's modes differ from the nominal ones, and a test at a resonance is "
                             "ill-conditioned")
    parser.add_argument("--plan-max-frequency", type=float, default=40.0,
                        help="Hz, the highest test frequency planned (what the shaker and the tip's tracking reach)")
    parser.add_argument("--truth", default=None,
                        help="the actual model (simulated campaigns): report the thesis's relative error (9.43) of "
                             "the identified parameters")
    parser.add_argument("--max-iterations", type=int, default=30, help="Gauss-Newton iterations at most")
    parser.add_argument("--max-relative-error", type=float, default=CampaignConfig.max_relative_error,
                        help="a parameter the tests would determine worse than this relative standard error (at the "
                             "nominal model) is kept at nominal and reported not identified")
    cfg = CampaignConfig()
    parser.add_argument("--joint-states-topic", default=cfg.joint_states_topic, help="sensor_msgs/msg/JointState")
    parser.add_argument("--imu-topic", default=cfg.imu_topic, help="sensor_msgs/msg/Imu of the base, gravity included")
    parser.add_argument("--tip-topic", default=cfg.tip_topic, help="geometry_msgs/msg/PoseStamped of the tip")
    parser.add_argument("--tip-frame", default=cfg.tip_frame,
                        help="frame the tip poses must be in (default: the IMU's, the chain root)")
    parser.add_argument("--settle", type=float, default=cfg.settle,
                        help="s skipped at the start of each test (the report bounds the bias the free response "
                             "still leaves, from the nominal model)")
    parser.add_argument("--min-duration", type=float, default=cfg.min_duration,
                        help="s of a test after settling; default: --min-cycles of the test's frequency")
    parser.add_argument("--min-cycles", type=float, default=cfg.min_cycles,
                        help="cycles of the excitation a test needs after settling (without --min-duration)")
    parser.add_argument("--max-joint-speed", type=float, default=cfg.max_joint_speed, help="rad/s: 'still'")
    parser.add_argument("--min-accel", type=float, default=cfg.min_accel, help="m/s^2: 'excited'")
    parser.add_argument("--min-rate", type=float, default=cfg.min_rate,
                        help="rad/s: an angular rate of the base above which a test shakes a rotation")
    parser.add_argument("--min-r2", type=float, default=cfg.min_r2, help="steady-sinusoid threshold")
    parser.add_argument("--resonance-margin", type=float, default=cfg.resonance_margin,
                        help="relative distance to a nominal natural frequency below which a test is refused")
    return parser


def _plan(spec, names, n: int, axes: tuple[str, ...], settle: float, max_hz: float, output: str | None,
          margin: float) -> int:
    try:
        plan = plan_on_grid(spec, names, n, axes=axes, max_frequency=2 * math.pi * max_hz, resonance_margin=margin)
    except IdentificationError as err:
        raise CliError(str(err)) from err
    where = (f"joint grid {plan.grid_step_deg:g} deg" if math.isfinite(plan.grid_step_deg)
             else "random poses: the joint grid is too large")
    print(f"plan of {n} tests over {len(plan.candidates)} candidates ({where}; below, between and above the "
          f"modes up to {max_hz:g} Hz; axes "
          f"{', '.join(axes)}), Id over {len(names)} parameters; dwell: the shortest test whose amplitudes the "
          f"free response biases by at most 1 % after --settle {settle:g} s (nominal model)")
    print(f"  {'pose (deg)':<{8 * spec.n_links}} {'Hz':>8} {'axis':>5} {'dwell s':>8}")
    rows = []
    for test in plan.chosen:
        pose = ",".join(f"{math.degrees(a):.0f}" for a in test.theta)
        dwell = required_dwell(spec, test.theta, test.omega, test.axis, settle)
        print(f"  {pose:<{8 * spec.n_links}} {test.omega / (2 * math.pi):8.3f} {test.axis:>5} {dwell:8.1f}")
        rows.append({"theta": [float(a) for a in test.theta], "frequency_hz": float(test.omega / (2 * math.pi)),
                     "axis": test.axis, "dwell": float(dwell)})
    if output:
        import yaml

        Path(output).write_text(yaml.safe_dump({"model": spec.name or spec.model, "settle": settle, "tests": rows},
                                               sort_keys=False), encoding="utf-8")
        print(f"wrote {output} (mobman-simulate campaign --tests takes it)")
    print(f"Id of the plan {plan.index:.4g}; random plans of the same size: median {np.median(plan.random_indices):.4g}, "
          f"best {max(plan.random_indices):.4g} ({len(plan.random_indices)} draws)")
    return 0


def _load(name: str):
    """(the model, its decoded file, the file's directory)."""
    path = model_file(name)
    try:
        data = read_model_file(path)
        return parse_any_model(data, path.resolve().parent), data, path.resolve().parent
    except ModelSpecError as err:
        raise CliError(f"invalid model {name}: {err}", EXIT_MODEL) from err


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec, data, base_dir = _load(args.model)
    if spec.wheeled:
        raise CliError("identification takes a model of a shaken base (model: nonwheeled)")
    try:
        known, known_values = parse_known(args.known)
    except ValueError as err:
        raise CliError(str(err)) from err
    params = [p for p in args.params.split(",") if p] if args.params else None
    names = expand_names(list(params or parameter_names(spec, DEFAULT_KINDS)) + (list(PAYLOAD) if args.payload else []))
    known = expand_names(known)
    names = [n for n in dict.fromkeys(names) if n not in known]
    try:
        for name in names + known:
            split_name(spec, name)
    except IdentificationError as err:
        raise CliError(str(err)) from err
    if args.plan is not None:
        if args.plan < 1:
            raise CliError("--plan needs a positive number of tests")
        axes = tuple(a.strip() for a in (args.plan_axes or ("z" if spec.plane else "x,y,z")).split(",") if a.strip())
        if not axes or any(a not in BASE_AXES for a in axes):
            raise CliError(f"--plan-axes: comma-separated of {', '.join(BASE_AXES)}, got {args.plan_axes!r}")
        if known_values:
            spec = with_parameters(spec, list(known_values), list(known_values.values()))
        if not args.plan_max_frequency > 0:
            raise CliError("--plan-max-frequency must be positive")
        if not 0.0 <= args.plan_resonance_margin < 1.0:
            raise CliError("--plan-resonance-margin must be in [0, 1)")
        return _plan(spec, names, args.plan, axes, args.settle, args.plan_max_frequency, args.plan_output,
                     max(args.plan_resonance_margin, args.resonance_margin))
    if not args.campaign:
        raise CliError("a campaign bag is needed (or --plan N)")
    if args.settle < 0 or (args.min_duration is not None and args.min_duration <= 0) or args.min_cycles <= 0:
        raise CliError("--settle must be >= 0, --min-duration and --min-cycles > 0")
    if not args.max_relative_error > 0:
        raise CliError("--max-relative-error must be positive")
    cfg = CampaignConfig(joint_states_topic=args.joint_states_topic, imu_topic=args.imu_topic,
                         tip_topic=args.tip_topic, tip_frame=args.tip_frame, settle=args.settle,
                         min_duration=args.min_duration, min_cycles=args.min_cycles,
                         max_joint_speed=args.max_joint_speed, min_accel=args.min_accel, min_rate=args.min_rate,
                         min_r2=args.min_r2, resonance_margin=args.resonance_margin,
                         max_relative_error=args.max_relative_error)
    try:
        outcome = run_campaign(args.campaign, spec, params=params, known=args.known, cfg=cfg,
                               max_iterations=args.max_iterations, payload=args.payload)
    except BagError as err:
        raise CliError(str(err), 4) from err
    except ValueError as err:
        raise CliError(str(err)) from err
    spec, records, notes, result = outcome.spec, outcome.records, outcome.notes, outcome.result
    accepted = sum(r.accepted for r in records)
    print(f"{len(records)} candidate test(s), {accepted} accepted")
    for r in records:
        pose = ", ".join(f"{math.degrees(a):.1f}" for a in r.theta)
        what = (f"{r.omega / (2 * math.pi):.3f} Hz along {r.axis}, |a0| {abs(r.base_amplitude):.3g}"
                if r.accepted else f"rejected: {r.reason}")
        if r.accepted and r.transient_bias > TRANSIENT_WARNING:
            what += (f"; the free response may still bias its amplitudes by up to {100 * r.transient_bias:.1f} % "
                     f"(nominal model; a longer --settle and longer tests lower it: {r.required_dwell:.0f} s of "
                     "shaking keep it under 1 % with the default --settle)")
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
    for i, name in enumerate(result.names):
        if not result.identified[i]:
            print(f"{name} kept at nominal: {result.reasons.get(name, 'not determined')}")
    if args.truth:
        from ..core.identification.identify import parameter_values, relative_error

        actual = parameter_values(_load(args.truth)[0], list(result.names))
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
        out = Path(args.output)
        write_model_data(out, corrected_model_data(data, result.corrected(spec), base_dir, out.parent),
                         f"corrected by mobman-identify from {args.campaign}")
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
