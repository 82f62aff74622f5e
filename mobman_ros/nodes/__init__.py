"""ROS 2 nodes (rclpy): thin translators between topics and the estimator."""

from __future__ import annotations

import sys
from typing import Callable

from ..blas import one_blas_thread


class ParameterError(ValueError):
    """A parameter is invalid: names it and says why."""


def run_node(factory: Callable[[], object], name: str, args: list[str] | None = None, *, threads: int = 1) -> int:
    """Start a node; a bad configuration is one line on stderr and exit code 2, never a traceback."""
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
