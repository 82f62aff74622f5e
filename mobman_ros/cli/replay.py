"""mobman-replay: publish a bag's messages on live topics with their recorded timing."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from typing import Sequence

from ..bag.errors import BagError
from ..bag.reader import BagReader
from .common import CliError, DefaultsHelpFormatter, Progress, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-replay", formatter_class=DefaultsHelpFormatter,
        description="Publish a bag's messages (MCAP file, .db3 file or rosbag2 directory, MCAP or sqlite3) onto live ROS 2 topics with their "
                    "recorded timing, as `ros2 bag play` would. Messages are published as recorded (CDR bytes), "
                    "with the QoS recorded in the bag.")
    parser.add_argument("input", help="bag to play")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    parser.add_argument("--loop", action="store_true", help="play again from the start until interrupted")
    parser.add_argument("--clock", action="store_true",
                        help="also publish /clock (rosgraph_msgs/msg/Clock) with the bag time, at 100 Hz")
    parser.add_argument("--topics", nargs="*", default=None, help="only these topics (default all)")
    parser.add_argument("-m", "--remap", nargs="+", action="extend", default=[], metavar="OLD:=NEW",
                        help="publish topic OLD of the bag on NEW, as ros2 bag play --remap (e.g. "
                             "/joint_states:=/robot1/joint_states, for a node in a namespace)")
    parser.add_argument("--delay", type=float, default=1.0,
                        help="seconds to wait after creating the publishers, for discovery (default 1)")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="before --delay, wait up to this long until every played topic has --subscribers "
                             "subscribers (default 0: do not wait)")
    parser.add_argument("--subscribers", type=int, default=1, metavar="N",
                        help="how many subscribers --wait-for-subscribers waits for on each topic (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if not args.rate > 0:
        raise CliError("--rate must be positive")
    remap = remappings(args.remap)
    import rclpy

    from .rosio import message_class, qos_from_offered

    try:
        reader = BagReader(args.input)
        topics = reader.topics()
    except BagError as err:
        raise CliError(str(err), 4) from err
    wanted = set(args.topics) if args.topics else None
    rclpy.init()
    node = rclpy.create_node("mobman_replay")
    publishers = {}
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    clock_pub = None
    if args.clock:
        from rosgraph_msgs.msg import Clock

        clock_pub = node.create_publisher(Clock, "/clock", 10)
    published = 0
    progress = Progress("messages", quiet=args.quiet)
    try:
        # create every publisher first, so discovery happens before the first message
        with BagReader(args.input) as first_pass:
            for raw in first_pass:
                if raw.topic in publishers or (wanted and raw.topic not in wanted):
                    continue
                try:
                    cls = message_class(raw.msgtype)
                except (ImportError, AttributeError, ValueError):
                    print(f"warning: {raw.topic}: type {raw.msgtype} is not installed; not played", file=sys.stderr)
                    publishers[raw.topic] = None
                    continue
                qos = qos_from_offered(raw.channel.metadata.get("offered_qos_profiles", ""))
                publishers[raw.topic] = node.create_publisher(cls, remap.get(raw.topic, raw.topic), qos)
                if len(publishers) == len(topics):
                    break
        _wait_for_subscribers([pub for pub in publishers.values() if pub is not None], args.wait_for_subscribers,
                              args.subscribers)
        time.sleep(max(args.delay, 0.0))
        while not stop["flag"]:
            with BagReader(args.input) as bag:
                start_wall = time.monotonic()
                first = None
                next_clock = 0.0
                for raw in bag:
                    if stop["flag"]:
                        break
                    pub = publishers.get(raw.topic)
                    if pub is None:
                        continue
                    first = raw.log_time_ns if first is None else first
                    due = start_wall + (raw.log_time_ns - first) * 1e-9 / args.rate
                    while True:
                        now = time.monotonic()
                        if clock_pub is not None and now >= next_clock:
                            _publish_clock(clock_pub, first + int((now - start_wall) * args.rate * 1e9))
                            next_clock = now + 0.01
                        if now >= due:
                            break
                        time.sleep(min(due - now, 0.005))
                    pub.publish(raw.data)
                    published += 1
                    if published % 500 == 0:
                        progress(published)
                for err in bag.errors:
                    print(f"warning: {err}", file=sys.stderr)
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    progress.close()
    if not args.quiet:
        print(f"published {published} messages", file=sys.stderr)
    return 0


def remappings(items: Sequence[str]) -> dict[str, str]:
    """``OLD:=NEW`` items as {OLD: NEW}; raises CliError naming ``--remap`` and the item that is not one, or whose
    NEW is no ROS topic name (rclpy's own check)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name

    out = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not (sep and old.strip() and new.strip()):
            raise CliError(f"--remap: {item!r} is not OLD:=NEW (e.g. /joint_states:=/robot1/joint_states)")
        try:
            validate_topic_name(new.strip())
        except InvalidTopicNameException as err:
            raise CliError(f"--remap: {new.strip()!r} is no topic name ({str(err).splitlines()[0]})") from None
        out[old.strip()] = new.strip()
    return out


def _wait_for_subscribers(publishers: list, seconds: float, count: int) -> None:
    """Until every publisher has ``count`` matched subscriptions, or ``seconds`` pass (said on stderr)."""
    end = time.monotonic() + seconds
    while (waiting := [pub.topic_name for pub in publishers if pub.get_subscription_count() < count]):
        if time.monotonic() >= end:
            if seconds > 0:
                print(f"warning: fewer than {count} subscriber(s) after {seconds:g} s on {', '.join(waiting)}; "
                      "playing anyway", file=sys.stderr)
            return
        time.sleep(0.05)


def _publish_clock(pub, ns: int) -> None:
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    pub.publish(Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-replay``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
