"""mobman-process: run the tip-variance estimator over a recorded bag."""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from typing import Sequence

from ..bag.errors import BagError
from ..estimator.online import EstimatorError
from ..offline import InputTopics, process_bag
from ..parameters import (LIVE_ONLY, ParameterError, checked_value, defaults, estimator_config, excitation_settings,
                          node_fqn, output_config, read_params_file, resolve_topic)
from .common import (CliError, DefaultsHelpFormatter, Progress, SafeInterrupt, add_bag_input_arguments,
                     load_model_or_exit, run)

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
    parser.add_argument("--params-file", metavar="FILE",
                        help="the tip_variance node's ROS 2 params file: the run takes every setting it gives the "
                             "node (topics, mode, timeouts, limits, origin, frame, markers, excitation); an option "
                             "given here wins")
    parser.add_argument("--node-name", default="tip_variance",
                        help="the node's name (-r __node:=): which blocks of --params-file apply, and the output "
                             "topics' prefix")
    parser.add_argument("--namespace", default="/",
                        help="the node's namespace (-r __ns:=): which blocks of --params-file apply, where the node's "
                             "relative input topics (joint_states, odom, base_imu) resolve, and the output topics' "
                             "prefix (/NAMESPACE/NODE/pose)")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=None,
                        help="1: one process; 2: the estimator in this process, the bag read by a second and "
                             "the outputs built and written by a third (about twice as fast on two cores; the "
                             "same outputs). Default: 2 on Linux with two or more cores")
    return parser


#: option (its argparse name) -> the node's parameter it sets
_PARAMETER_OPTIONS = {"model": "model_file", "stamps": "stamp_source", **{name: name for name in (
    "mode", "speed_tolerance", "joint_states_topic", "odom_topic", "accel_topic", "imu_topic", "frame_id",
    "sigma_scale", "marker_rate", "estimate_excitation", "excitation_window", "excitation_segment",
    "excitation_period")}}
#: the node's name and namespace, as ParameterError names them -> the option that gives them
_OPTION_OF = {"node name": "--node-name", "namespace": "--namespace"}


def _reason(err: ParameterError) -> str:
    """What a ParameterError says of its value, without the name it starts with."""
    return str(err).removeprefix(f"{err.name}: ")


def _given(argv: Sequence[str] | None, args: argparse.Namespace) -> set[str]:
    """The options the command line gave (not defaulted): the same parser with every default suppressed."""
    probe = build_parser()
    for action in probe._actions:  # (argparse's own list; set_defaults would convert SUPPRESS with each type)
        action.default = argparse.SUPPRESS
    return set(vars(probe.parse_args(argv))) & set(vars(args))


def _parameters(argv: Sequence[str] | None, args: argparse.Namespace) -> dict:
    """The node's parameters for this run: the defaults, what --params-file gives the node, the options given."""
    p = defaults()
    if args.params_file:
        try:
            p.update(read_params_file(args.params_file, args.node_name, args.namespace))
        except ParameterError as err:
            raise CliError(f"--params-file {args.params_file}: {err}") from err
    given = _given(argv, args)
    for option, name in _PARAMETER_OPTIONS.items():
        if option in given:
            try:
                p[name] = checked_value(name, getattr(args, option))
            except ParameterError as err:
                raise CliError(f"--{option.replace('_', '-')}: {_reason(err)}") from err
    if not p["model_file"]:
        raise CliError("--model: required (or model_file in --params-file)")
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    try:
        node = node_fqn(args.node_name, args.namespace)
    except ParameterError as err:
        raise CliError(f"{_OPTION_OF[err.name]}: {_reason(err)}") from err
    p = _parameters(argv, args)
    spec = load_model_or_exit(p["model_file"])
    try:
        config = estimator_config(p)
        outputs = output_config(p, spec.wheeled, prefix=node, name=node, hardware_id=spec.name or spec.model)
        excitation = excitation_settings(p)
    except ParameterError as err:
        raise CliError(str(err)) from err
    resolve = functools.partial(resolve_topic, namespace=args.namespace)
    topics = InputTopics(resolve(p["joint_states_topic"]), resolve(p["odom_topic"]),
                         resolve(p["accel_topic"]) if p["accel_topic"] else "", imu=resolve(p["imu_topic"]))
    unused = [name for name in LIVE_ONLY if p[name] != defaults()[name]]
    if unused:
        print(f"not used offline (what the live node alone does): {', '.join(unused)}", file=sys.stderr)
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
