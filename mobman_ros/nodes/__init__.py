"""ROS 2 nodes (rclpy): thin translators between topics and the estimator."""

from __future__ import annotations

import sys
import textwrap
from typing import Callable, Mapping, Sequence

from ..blas import one_blas_thread
from ..parameters import ParameterError  # noqa: F401 - the nodes' (raised by their start-up)


def asks_for_help(argv: Sequence[str]) -> bool:
    """Whether ``-h`` or ``--help`` comes before any ``--ros-args`` (after it, the arguments are ROS's)."""
    head = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return "-h" in head or "--help" in head


def node_help(name: str, summary: str, parameters: Mapping[str, tuple]) -> str:
    """A node executable's --help: how to run it and every parameter with its default and meaning."""
    lines = [f"usage: {name} [-h] [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r __ns:=/NAMESPACE] ...]", "",
             *textwrap.wrap(summary, 100), "", "parameters (default: meaning):"]
    for key, (default, description, *_) in parameters.items():
        lines.extend(textwrap.wrap(f"{key} ({default!r}): {description}", 100, initial_indent="  ",
                                   subsequent_indent="      ", break_on_hyphens=False))
    return "\n".join(lines)


def run_node(factory: Callable[[], object], name: str, args: list[str] | None = None, *, threads: int = 1,
             summary: str = "", parameters: Mapping[str, tuple] | None = None) -> int:
    """Start a node; a bad configuration is one line on stderr and exit code 2, never a traceback. ``-h`` or
    ``--help`` (before ``--ros-args``) prints :func:`node_help` instead."""
    if asks_for_help(sys.argv if args is None else args):
        print(node_help(name, summary, parameters or {}))
        return 0
    import rclpy

    one_blas_thread()
    rclpy.init(args=args)
    try:
        node = factory()
    except ParameterError as err:
        print(f"[{name}] error: parameter {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        kind = node.get_parameter("executor").value if node.has_parameter("executor") else "single"
        if threads > 1:
            executor = rclpy.executors.MultiThreadedExecutor(num_threads=threads)
        elif kind == "events" and _events_executor() is not None:
            executor = _events_executor()()
        else:
            if kind == "events":
                node.get_logger().warning("this rclpy has no events executor; using the single-threaded one")
                kind = "single"
            executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        if kind == "events":
            while rclpy.ok():
                # a bounded wait, not spin(): the events executor's spin() does not return on SIGINT or
                # SIGTERM here; the loop notices the shutdown
                executor.spin_once(timeout_sec=0.25)
        else:
            executor.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _events_executor():
    """rclpy's EventsExecutor class, or None where this rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor
