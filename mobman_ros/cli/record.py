"""mobman-record: record live topics to an MCAP bag (ros2 profile)."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from typing import Sequence

from ..bag.errors import BagError
from ..bag.writer import BagWriter
from .common import DefaultsHelpFormatter, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-record", formatter_class=DefaultsHelpFormatter,
        description="Record live ROS 2 topics to an MCAP bag in the ROS 2 profile (as `ros2 bag record`). "
                    "Stops on Ctrl-C, SIGTERM or after --duration.")
    parser.add_argument("output", help="output .mcap")
    parser.add_argument("topics", nargs="+", help="topics to record")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--discovery-timeout", type=float, default=10.0,
                        help="seconds to wait for each topic's type to be known (default 10)")
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    import rclpy

    from .rosio import message_class, subscription_qos

    rclpy.init()
    node = rclpy.create_node("mobman_record")
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    subscribed: dict[str, str] = {}
    try:
        with BagWriter(args.output) as bag:
            def subscribe_known() -> None:
                for topic, types in node.get_topic_names_and_types():
                    if topic in args.topics and topic not in subscribed and types:
                        msgtype = types[0]
                        try:
                            cls = message_class(msgtype)
                        except (ImportError, AttributeError, ValueError):
                            print(f"warning: {topic}: type {msgtype} not installed; not recorded", file=sys.stderr)
                            subscribed[topic] = ""
                            continue
                        qos, offered = subscription_qos(node.get_publishers_info_by_topic(topic))
                        try:
                            bag.add_topic(topic, msgtype, offered or "reliable")
                        except BagError as err:
                            print(f"warning: {topic}: {err}; not recorded", file=sys.stderr)
                            subscribed[topic] = ""
                            continue

                        def callback(data: bytes, topic: str = topic) -> None:
                            bag.write_raw(topic, data, time.time_ns())

                        node.create_subscription(cls, topic, callback, qos, raw=True)
                        subscribed[topic] = msgtype
                        print(f"recording {topic} [{msgtype}]", file=sys.stderr)

            start = time.monotonic()
            while not stop["flag"]:
                if len(subscribed) < len(args.topics):
                    subscribe_known()
                rclpy.spin_once(node, timeout_sec=0.05)
                if args.duration is not None and time.monotonic() - start > args.duration:
                    break
            missing = [t for t in args.topics if t not in subscribed]
            counts = dict(bag.counts)
    except KeyboardInterrupt:
        missing, counts = [t for t in args.topics if t not in subscribed], {}
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    for topic in sorted(counts):
        print(f"  {topic:<34} {counts[topic]:7d} messages", file=sys.stderr)
    for topic in missing:
        print(f"warning: {topic} never appeared", file=sys.stderr)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-record``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
