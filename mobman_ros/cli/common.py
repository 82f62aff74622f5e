"""Shared argument handling of the commands."""

from __future__ import annotations

import argparse
import atexit
import gc
import math
import re
import sys
from typing import Callable, Sequence

from ..core.errors import CoreError, ModelSpecError
from ..core.model.robot import SpatialModelSpec, load_any_model
from ..blas import one_blas_thread

EXIT_USAGE = 2
EXIT_MODEL = 3
EXIT_INTERRUPTED = 130  # (128 + SIGINT, as shells report it)


class Progress:
    """Progress on stderr: one line rewritten in place on a terminal, a line every few seconds otherwise.

    (``\r`` updates written to a log file or a CI console pile up into one endless line.)
    """

    def __init__(self, unit: str, *, quiet: bool = False, every: float = 5.0) -> None:
        import time

        self.unit = unit
        self.quiet = quiet
        self.every = every
        self.tty = sys.stderr.isatty()
        self._clock = time.monotonic
        self._start = self._last = self._clock()
        self._shown = False

    def __call__(self, done: int, total: int | None = None) -> None:
        if self.quiet:
            return
        now = self._clock()
        if not self.tty and now - self._last < self.every:
            return
        self._last = now
        rate = done / max(now - self._start, 1e-9)
        text = f"{done}/{total} {self.unit}" if total else f"{done} {self.unit}"
        text += f" ({rate:,.0f}/s)"
        print(f"\r{text}" if self.tty else text, end="" if self.tty else "\n", file=sys.stderr, flush=True)
        self._shown = True

    def close(self) -> None:
        """End the in-place line (terminal only)."""
        if self.tty and self._shown and not self.quiet:
            print(file=sys.stderr)


class SafeInterrupt:
    """Ctrl-C noted, then raised as KeyboardInterrupt where the command calls :meth:`check`; a second one at once.

    (An interrupt raised inside a compiled kernel comes out as a SystemError
    with a long traceback; checked between messages it is a clean stop.)
    A context manager; the previous SIGINT handler is restored on exit.
    """

    def __enter__(self) -> "SafeInterrupt":
        import signal

        self.requested = False
        self._previous = signal.signal(signal.SIGINT, self._on_interrupt)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        signal.signal(signal.SIGINT, self._previous)

    def _on_interrupt(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C came since the start."""
        if self.requested:
            raise KeyboardInterrupt


class CliError(Exception):
    """A command-line problem reported to the user as one line, exit code attached."""

    def __init__(self, message: str, code: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.code = code


def parse_angles(text: str, degrees: bool, key: str = "--theta") -> list[float]:
    """Parse a comma-separated list of angles into radians."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise CliError(f"{key}: expected comma-separated numbers, got {text!r}") from err
    if not all(math.isfinite(v) for v in values):
        raise CliError(f"{key}: angles must be finite")
    return [math.radians(v) for v in values] if degrees else values


def parse_pose(spec, text: str, degrees: bool) -> list[float]:
    """``--theta`` of a model: one angle per joint (rad), or a :class:`CliError` naming the joints."""
    theta = parse_angles(text, degrees)
    if len(theta) != spec.n_links:
        raise CliError(f"--theta: the model has {spec.n_links} joints ({', '.join(spec.joint_names)}), "
                       f"got {len(theta)} angle(s)")
    return theta


def load_model_or_exit(path: str) -> SpatialModelSpec:
    """The chain model of a model file (planar or URDF; a path or a bundled config's name); a bad file is a
    :class:`CliError` naming key and reason."""
    try:
        return load_any_model(path)
    except ModelSpecError as err:
        raise CliError(f"invalid model {path}: {err}", EXIT_MODEL) from err


_NEGATIVE_LIST = re.compile(r"^-[\d.][\d.eE+-]*[,;:]")  # "-0.3,0.5", "-10,45;0,90", "theta=-1:1:5" values


def attach_negative_lists(argv: Sequence[str]) -> list[str]:
    """``--theta -0.3,0.5`` as ``--theta=-0.3,0.5``.

    argparse takes a value that starts with a minus for an option unless it
    is a single number, so a list of numbers that starts negative (the
    common case for angles) would be refused; no option looks like that.
    """
    out: list[str] = []
    for token in argv:
        if out and _NEGATIVE_LIST.match(token) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run a command body, turning expected errors into a message and an exit code."""
    one_blas_thread()
    if argv is None:  # the process is this command's (a test's calls pass their arguments)
        # what the imports made (numba's objects above all) lives to the exit: frozen, the collections during the
        # run and the interpreter's last ones at exit do not walk it (docs/fast-paths.md)
        gc.freeze()
        atexit.register(gc.freeze)
    try:
        return main(attach_negative_lists(sys.argv[1:] if argv is None else argv))
    except CliError as err:
        print(f"error: {err}", file=sys.stderr)
        return err.code
    except CoreError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_MODEL
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    """The positional model-file argument."""
    parser.add_argument("model", help="model file (YAML, SI units), or the name of a bundled one "
                                       "(ur5e_husky, quarter_car_two_link, ...)")


def add_bag_input_arguments(parser: argparse.ArgumentParser) -> None:
    """How a bag's inputs are read, the same for mobman-process and mobman-fleet: their topics and their times."""
    from ..messages import STAMP_SOURCES  # (here: the commands without a bag need none of the bag modules)

    parser.add_argument("--stamps", choices=STAMP_SOURCES, default="header",
                        help="header: the inputs' header stamps; receive: each message's log (receive) time, for "
                             "drivers that leave their stamps zero (the node's stamp_source)")
    parser.add_argument("--joint-states-topic", default="/joint_states",
                        help="sensor_msgs/msg/JointState input (a namespaced robot's: /robot1/joint_states)")
    parser.add_argument("--joint-prefix", default="",
                        help="before the model's joint names in the joint states (a driver's tf_prefix: left_; the "
                             "node's joint_prefix)")
    parser.add_argument("--odom-topic", default="/odom", help="nav_msgs/msg/Odometry input (wheeled models)")
    parser.add_argument("--accel-topic", default="",
                        help="optional geometry_msgs/msg/AccelWithCovarianceStamped (e.g. /accel/filtered)")


def add_node_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """--params-file, --node-name and --namespace: a bag run with the tip_variance node's own settings (see
    :func:`node_parameters`)."""
    parser.add_argument("--params-file", metavar="FILE",
                        help="the tip_variance node's ROS 2 params file: the run takes every setting it gives the "
                             "node (read as rcl reads it); an option given here wins")
    parser.add_argument("--node-name", default="tip_variance",
                        help="the node's name (-r __node:=): which blocks of --params-file apply, and the output "
                             "topics' prefix")
    parser.add_argument("--namespace", default="/",
                        help="the node's namespace (-r __ns:=): which blocks of --params-file apply, where the node's "
                             "relative input topics (joint_states, odom, base_imu) resolve, and the output topics' "
                             "prefix (/NAMESPACE/NODE/pose)")


def node_parameters(build_parser: Callable[[], argparse.ArgumentParser], argv: Sequence[str] | None,
                    args: argparse.Namespace, options: dict[str, str]) -> tuple[dict, str]:
    """(the node's parameters for this run, the node's fully qualified name): the defaults, over them what
    --params-file gives the node, over those the ``options`` (argparse name -> parameter) the command line gave.

    An option's value is checked as the node checks the parameter; a CliError names the option or the file.
    """
    from ..parameters import ParameterError, checked_value, defaults, node_fqn, read_params_file

    def reason(err: ParameterError) -> str:
        return str(err).removeprefix(f"{err.name}: ")

    try:
        node = node_fqn(args.node_name, args.namespace)
    except ParameterError as err:
        raise CliError(f"--{err.name.replace('_', '-')}: {reason(err)}") from err  # (--node-name, --namespace)
    p = defaults()
    if args.params_file:
        try:
            p.update(read_params_file(args.params_file, args.node_name, args.namespace))
        except ParameterError as err:
            raise CliError(f"--params-file {args.params_file}: {err}") from err
    probe = build_parser()  # the same options, every default suppressed: what it parses is what argv gave
    for action in probe._actions:  # (argparse's own list; set_defaults would convert SUPPRESS with each type)
        action.default = argparse.SUPPRESS
    given = set(vars(probe.parse_args(argv)))
    for option, name in options.items():
        if option in given and getattr(args, option) is not None:
            try:
                p[name] = checked_value(name, getattr(args, option))
            except ParameterError as err:
                raise CliError(f"--{option.replace('_', '-')}: {reason(err)}") from err
    return p, node


def say_live_only(p: dict) -> None:
    """Say on stderr what the parameters ``p`` set that only the live node does (a bag run has no use for it)."""
    from ..parameters import live_only_changes

    changed = live_only_changes(p)
    if changed:
        print(f"not used offline (what the live node alone does): {', '.join(changed)}", file=sys.stderr)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help with every default that means something shown (not None, empty or a plain flag's False)."""

    def _get_help_string(self, action):
        if action.default in (None, "", False, argparse.SUPPRESS) or "(default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class ScriptHelpFormatter(argparse.RawDescriptionHelpFormatter, DefaultsHelpFormatter):
    """A script's --help (the benchmarks'): its module docstring as written, and every option's default."""
