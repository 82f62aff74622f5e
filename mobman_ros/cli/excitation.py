"""mobman-excitation: the road roughness (or the base's acceleration intensities) a bag's IMU says, with its
confidence, over the whole bag and per window."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Sequence

from ..bag import BagError
from ..core.analysis.excitation_estimate import EstimateSettings, ExcitationError, RoadEstimate
from ..imu_excitation import BagTopics, bag_json, estimate_bag
from .common import CliError, DefaultsHelpFormatter, load_model_or_exit, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-excitation", formatter_class=DefaultsHelpFormatter,
        description="Estimate the excitation from a base IMU recorded in a bag: for a wheeled model the road "
                    "variance (and alpha with --fit-alpha) through the model's own response from the road to the "
                    "body at each steady speed driven, with its ISO 8608 class; for a non-wheeled model the white "
                    "base acceleration intensities. Each with its 95 %% confidence interval, over the whole bag "
                    "and per window. The IMU is where the model file's imu puts it (default: the body's CG, "
                    "wheeled, or the chain root, non-wheeled, with their axes), gravity included.")
    parser.add_argument("bag", help="MCAP file, .db3 file or rosbag2 directory (MCAP or sqlite3)")
    parser.add_argument("--model", required=True, help="model file (YAML) or a bundled one's name: the model whose excitation is estimated")
    parser.add_argument("--imu-topic", default="/base_imu", help="sensor_msgs/msg/Imu topic")
    parser.add_argument("--odom-topic", default="/odom", help="nav_msgs/msg/Odometry topic (wheeled models)")
    parser.add_argument("--joint-states-topic", default="/joint_states", help="sensor_msgs/msg/JointState topic")
    parser.add_argument("--window", type=float, default=60.0, help="s, each reported window")
    parser.add_argument("--segment", type=float, default=10.0, help="s, the Welch segment length")
    parser.add_argument("--overlap", type=float, default=0.5, help="fraction of a segment shared with the next")
    parser.add_argument("--band", default=None, metavar="LOW,HIGH",
                        help="Hz of the fit (default: 2 / segment to 0.4 x the IMU's sample rate)")
    parser.add_argument("--accel-noise-density", type=float, default=0.0,
                        help="(m/s^2)/sqrt(Hz), the accelerometer's white noise (one-sided), subtracted")
    parser.add_argument("--gyro-noise-density", type=float, default=0.0,
                        help="(rad/s)/sqrt(Hz), the gyro's white noise (one-sided), subtracted")
    parser.add_argument("--fit-alpha", action="store_true", help="also fit the road's alpha (wheeled)")
    parser.add_argument("--fit-track-correlation", action="store_true",
                        help="also fit the full car's track correlation, from the IMU's roll rate (its x gyro) with "
                             "its vertical acceleration")
    parser.add_argument("--json", default=None, metavar="OUT.json", help="write the estimates as JSON")
    parser.add_argument("--plot", default=None, metavar="OUT.png", help="plot the windows' estimates")
    return parser


def _settings(args) -> EstimateSettings:
    band = None
    if args.band:
        try:
            low, high = (float(v) for v in args.band.split(","))
        except ValueError as err:
            raise CliError(f"--band: expected LOW,HIGH in Hz, got {args.band!r}") from err
        band = (low, high)
    for flag, value, positive in (("--window", args.window, True), ("--segment", args.segment, True),
                                  ("--accel-noise-density", args.accel_noise_density, False),
                                  ("--gyro-noise-density", args.gyro_noise_density, False)):
        if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
            raise CliError(f"{flag}: must be {'positive' if positive else '>= 0'}, got {value:g}")
    if not 0.0 <= args.overlap < 1.0:
        raise CliError(f"--overlap: must be in [0, 1), got {args.overlap:g}")
    return EstimateSettings(window=args.segment, overlap=args.overlap, band=band,
                            accel_noise_density=args.accel_noise_density, gyro_noise_density=args.gyro_noise_density,
                            fit_alpha=args.fit_alpha, fit_track_correlation=args.fit_track_correlation)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    settings = _settings(args)
    topics = BagTopics(imu=args.imu_topic, odometry=args.odom_topic, joint_states=args.joint_states_topic)
    try:
        result = estimate_bag(args.bag, spec, topics=topics, settings=settings, window=args.window)
    except BagError as err:
        raise CliError(str(err), 4) from err
    except ExcitationError as err:
        raise CliError(f"{args.bag}: no estimate: {err}") from err
    est = result.estimate
    print(f"{result.imu_samples} IMU samples at {result.sample_rate:.4g} Hz, {est.segments} segment(s) of "
          f"{args.segment:g} s, band {est.band[0]:.3g}-{est.band[1]:.3g} Hz")
    if isinstance(est, RoadEstimate):
        road = spec.road
        v = est.variance
        print(f"road variance {v.value:.4g} m^2 (95 % {v.low:.4g} to {v.high:.4g}; sigma {math.sqrt(max(v.value, 0)) * 1e3:.3g} mm), "
              f"ISO 8608 class {est.iso8608_class}, at {est.speed:.3g} m/s mean; the model file says {road.variance:.4g}")
        if est.alpha_ci95 is not None:
            print(f"alpha {est.alpha:.4g} 1/m (95 % {est.alpha_ci95[0]:.4g} to {est.alpha_ci95[1]:.4g}); "
                  f"the model file says {road.alpha:.4g}")
    else:
        for axis, q in est.intensity.items():
            print(f"  {axis:<5} intensity {q.value:.4g} (95 % {q.low:.4g} to {q.high:.4g})")
    for w in result.windows:
        if w.estimate is None:
            print(f"  window {w.t_start:.0f}-{w.t_end:.0f} s: none ({w.reason})")
    for note in result.notes:
        print(f"note: {note}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(bag_json(result), f, indent=2)
        print(f"wrote {args.json}")
    if args.plot:
        from ..report.excitation_plot import plot_excitation

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_excitation(args.plot, result, spec)
        print(f"wrote {args.plot}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-excitation``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
