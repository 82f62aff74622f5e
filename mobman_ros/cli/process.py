"""mobman-process: run the tip-variance estimator over a recorded bag."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Sequence

from ..bag.errors import BagError
from ..core.analysis.excitation_estimate import EstimateSettings
from ..estimator.excitation import ExcitationSettings
from ..estimator.online import EstimatorConfig, EstimatorError
from ..offline import process_bag
from ..outputs import OutputConfig, default_frame
from .common import (CliError, DefaultsHelpFormatter, Progress, SafeInterrupt, add_bag_input_arguments,
                     bag_input_topics, load_model_or_exit, run)

EXIT_BAG = 4


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-process", formatter_class=DefaultsHelpFormatter,
        description="Run the tip-variance estimator over a recorded bag (MCAP, or rosbag2 in MCAP or sqlite3 storage), "
                    "deterministically and faster than real time, and write the node's output topics to a "
                    "new MCAP. Prints how every input message was used.")
    parser.add_argument("input", help="input bag: a .mcap or .db3 file, or a rosbag2 directory with metadata.yaml")
    parser.add_argument("--model", required=True, help="model file (YAML), or the name of a bundled one")
    parser.add_argument("-o", "--output", required=True, help="output .mcap")
    parser.add_argument("--mode", choices=("transient", "stationary"), default="transient",
                        help="transient (default): propagate the covariance; stationary: steady state per pose")
    parser.add_argument("--speed-tolerance", type=float, default=0.0,
                        help="m/s: the speed in use changes only when the odometry's moved more than this from it "
                             "(default 0: every speed as it is; noisy wheel odometry at a steady speed otherwise "
                             "makes a new state, far costlier than a held one, every message)")
    add_bag_input_arguments(parser)
    parser.add_argument("--frame-id", default=None,
                        help="output frame (default base_footprint for wheeled models, base_link otherwise)")
    parser.add_argument("--sigma-scale", type=float, default=3.0, help="k of the k-sigma ellipse marker")
    parser.add_argument("--marker-rate", type=float, default=10.0, help="markers per second at most (0: all)")
    parser.add_argument("--estimate-excitation", action="store_true",
                        help="estimate the excitation from --imu-topic as the node does (a wheeled model's road "
                             "variance: the covariances scaled by it; a shaken base's intensities: the model run "
                             "with them), write /tip_variance/principal_ci95")
    parser.add_argument("--imu-topic", default="/base_imu",
                        help="sensor_msgs/msg/Imu on the body or base, where the model file's imu puts it "
                             "(default %(default)s)")
    parser.add_argument("--excitation-window", type=float, default=60.0, help="s of IMU an estimate uses")
    parser.add_argument("--excitation-segment", type=float, default=10.0, help="s, the Welch segment")
    parser.add_argument("--excitation-period", type=float, default=5.0, help="s of bag between estimates")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=None,
                        help="1: one process; 2: the estimator in this process, the bag read by a second and "
                             "the outputs built and written by a third (about twice as fast on two cores; the "
                             "same outputs). Default: 2 on Linux with two or more cores")
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    frame = args.frame_id or default_frame(spec.wheeled)
    outputs = OutputConfig(frame_id=frame, sigma_scale=args.sigma_scale, marker_rate=args.marker_rate,
                           hardware_id=spec.name or spec.model)
    topics = bag_input_topics(args, imu=args.imu_topic)
    excitation = None
    if args.estimate_excitation:
        for flag, value in (("--excitation-window", args.excitation_window),
                            ("--excitation-segment", args.excitation_segment),
                            ("--excitation-period", args.excitation_period)):
            if not (math.isfinite(value) and value > 0):
                raise CliError(f"{flag}: must be positive, got {value:g}")
        excitation = ExcitationSettings(window=args.excitation_window, period=args.excitation_period,
                                        estimate=EstimateSettings(window=args.excitation_segment))
    t0 = time.perf_counter()
    progress = Progress("messages")
    try:
        with SafeInterrupt() as interrupt:
            def on_progress(done: int) -> None:  # (every 1000 messages: where Ctrl-C stops the run cleanly)
                interrupt.check()
                progress(done)

            config = EstimatorConfig(mode=args.mode, speed_tolerance=args.speed_tolerance)
            report = process_bag(args.input, spec, args.output, estimator=config,
                                 outputs=outputs, topics=topics, progress=on_progress, jobs=args.jobs,
                                 excitation=excitation, stamp_source=args.stamps)
    except EstimatorError as err:
        raise CliError(str(err)) from err
    except BagError as err:
        raise CliError(str(err), EXIT_BAG) from err
    finally:
        progress.close()
    elapsed = time.perf_counter() - t0
    print("\n".join(report.lines()))
    speed = report.bag_seconds / elapsed if elapsed > 0 else float("inf")
    print(f"{report.bag_seconds:.2f} s of bag in {elapsed:.2f} s ({speed:.1f}x real time); wrote {args.output}")
    if not report.balanced():
        print("error: input accounting does not balance", file=sys.stderr)
        return EXIT_BAG
    if report.errors:
        print(f"error: the input bag is damaged; processed what was readable ({len(report.errors)} problem(s))",
              file=sys.stderr)
        return EXIT_BAG
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-process``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
