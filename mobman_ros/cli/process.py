"""mobman-process: run the tip-variance estimator over a recorded bag."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from ..bag.errors import BagError
from ..core.errors import ModelSpecError
from ..offline import process_bag
from ..offline.model import model_for_bag
from ..parameters import (ParameterError, estimator_config, excitation_settings, input_topics, output_config,
                          resolve_topic)
from .common import (EXIT_MODEL, CliError, DefaultsHelpFormatter, Progress, SafeInterrupt, add_bag_input_arguments,
                     add_node_parameter_arguments, node_parameters, run, say_live_only)

EXIT_BAG = 4


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-process", formatter_class=DefaultsHelpFormatter,
        description="Run the tip-variance estimator over a recorded bag (MCAP, or rosbag2 in MCAP or sqlite3 storage), "
                    "deterministically and faster than real time, and write the node's output topics to a "
                    "new MCAP. Prints how every input message was used.")
    parser.add_argument("input", help="input bag: a .mcap or .db3 file, or a rosbag2 directory with metadata.yaml")
    parser.add_argument("--model", help="model file (YAML), or the name of a bundled one (required unless "
                                         "--params-file gives model_file)")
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
                             "with them), write the node's principal_ci95 (/tip_variance/principal_ci95)")
    parser.add_argument("--imu-topic", default="/base_imu",
                        help="sensor_msgs/msg/Imu on the body or base, where the model file's imu puts it "
                             "(default %(default)s)")
    parser.add_argument("--excitation-window", type=float, default=60.0, help="s of IMU an estimate uses")
    parser.add_argument("--excitation-segment", type=float, default=10.0, help="s, the Welch segment")
    parser.add_argument("--excitation-period", type=float, default=5.0, help="s of bag between estimates")
    add_node_parameter_arguments(parser)
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=None,
                        help="1: one process; 2: the estimator in this process, the bag read by a second and "
                             "the outputs built and written by a third (about twice as fast on two cores; the "
                             "same outputs). Default: 2 on Linux with two or more cores")
    return parser


#: option (its argparse name) -> the node's parameter it sets
_PARAMETER_OPTIONS = {"model": "model_file", "stamps": "stamp_source", **{name: name for name in (
    "mode", "speed_tolerance", "joint_states_topic", "joint_prefix", "odom_topic", "accel_topic", "imu_topic",
    "frame_id", "sigma_scale", "marker_rate", "estimate_excitation", "excitation_window", "excitation_segment",
    "excitation_period")}}


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    p, node = node_parameters(build_parser, argv, args, _PARAMETER_OPTIONS)
    if not p["model_file"]:
        raise CliError("--model: required (or model_file in --params-file)")
    try:
        spec = model_for_bag(p["model_file"], args.input,
                             resolve_topic(p["robot_description_topic"], args.namespace))
    except ModelSpecError as err:
        raise CliError(f"invalid model {p['model_file']}: {err}", EXIT_MODEL) from err
    except BagError as err:
        raise CliError(str(err), EXIT_BAG) from err
    try:
        config = estimator_config(p)
        outputs = output_config(p, spec.wheeled, prefix=node, name=node, hardware_id=spec.name or spec.model)
        excitation = excitation_settings(p)
    except ParameterError as err:
        raise CliError(str(err)) from err
    topics = input_topics(p, args.namespace)
    say_live_only(p)
    t0 = time.perf_counter()
    progress = Progress("messages")
    try:
        with SafeInterrupt() as interrupt:
            def on_progress(done: int) -> None:  # (every 1000 messages: where Ctrl-C stops the run cleanly)
                interrupt.check()
                progress(done)

            report = process_bag(args.input, spec, args.output, estimator=config,
                                 outputs=outputs, topics=topics, progress=on_progress, jobs=args.jobs,
                                 excitation=excitation, stamp_source=p["stamp_source"])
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
