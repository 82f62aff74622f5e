"""ROS 2 nodes (rclpy): thin translators between topics and the estimator."""

from __future__ import annotations

import sys
from typing import Callable


class ParameterError(ValueError):
    """A parameter is invalid: names it and says why."""


def run_node(factory: Callable[[], object], name: str, args: list[str] | None = None, *, threads: int = 1) -> int:
    """Start a node; a bad configuration is one line on stderr and exit code 2, never a traceback."""
    import rclpy

    rclpy.init(args=args)
    try:
        node = factory()
    except ParameterError as err:
        print(f"[{name}] error: parameter {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        executor = (rclpy.executors.MultiThreadedExecutor(num_threads=threads) if threads > 1
                    else rclpy.executors.SingleThreadedExecutor())
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
