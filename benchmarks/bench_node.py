#!/usr/bin/env python3
"""End-to-end latency of the tip_variance node; prints numbers, asserts nothing.

Three processes over DDS (loopback only): a sender that publishes Odometry +
JointState pairs at --rate Hz (paced by sleeping, so it does not take a core
from the node), the node under test, and a receiver that only subscribes to
/tip_variance/pose and notes when each arrives. Send and arrival times are
both CLOCK_MONOTONIC (time.perf_counter), so they compare across processes.
A warm-up at 50 Hz runs until an answer reaches the receiver, so the
measured run starts with every endpoint matched. Reports median, p99 and max
latency, and the updates that never came back (a node further behind than
its joint_backlog skips the oldest waiting joint states and counts them:
"not answered" is then that count),
and the node's own work per update measured in-process (its callbacks
called directly, real publishers), apart from what DDS and the machine add.

The same loop against benchmarks/echo_node.py (a node that only echoes the
stamp) first gives the floor of this set-up: Python rclpy and DDS on this
machine, with nothing computed.

Run: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python benchmarks/bench_node.py [--rate 500,1000,2000,4000] [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mobman_ros.cli.common import ScriptHelpFormatter

HERE = Path(__file__).resolve().parent


def stamp_key(sec: int, nanosec: int) -> int:
    return sec * 1_000_000_000 + nanosec


def receive(out: str, seconds: float) -> None:
    """Receiver process: note (stamp ns, arrival perf_counter) of every pose until ``seconds`` pass."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    import signal

    from rclpy.signals import SignalHandlerOptions

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_receiver")
    arrivals: list[tuple[int, float]] = []

    def arrived(m) -> None:
        if not arrivals:
            Path(out + ".ready").touch()  # the sender's warm-up has got through: the measured run may start
        arrivals.append((stamp_key(m.header.stamp.sec, m.header.stamp.nanosec), time.perf_counter()))

    node.create_subscription(PoseWithCovarianceStamped, "/tip_variance/pose", arrived,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    end = time.monotonic() + seconds
    while time.monotonic() < end and not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    np.save(out, np.array(arrivals, dtype=float).reshape(-1, 2))


def measure(command: list[str], env: dict, args, label: str) -> None:
    """Start the node and the receiver, publish at the rate, print the latency numbers."""
    import rclpy
    from builtin_interfaces.msg import Time
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    with tempfile.TemporaryDirectory() as tmp:
        arrivals_file = str(Path(tmp) / "arrivals.npy")
        node = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        listen = args.seconds + 90.0  # start-up, the run and the tail
        receiver = subprocess.Popen([sys.executable, __file__, "--receive", arrivals_file, "--listen", str(listen)],
                                    env=env)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=args.domain)
        sender = rclpy.create_node("bench_sender", context=ctx)
        js_pub = sender.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        odom_pub = sender.create_publisher(Odometry, "/odom", qos_profile_sensor_data)
        sent: dict[int, float] = {}
        try:
            end = time.monotonic() + 60
            while time.monotonic() < end and not (sender.count_subscribers("/joint_states") > 0
                                                  and sender.count_subscribers("/tip_variance/pose") > 0):
                time.sleep(0.05)
            period = 1.0 / args.rate
            rng = np.random.default_rng(0)

            def stamp(t: float) -> Time:
                return Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 1_000_000_000)

            # warm-up at 50 Hz until an answer reaches the receiver: every pair of endpoints has matched (the
            # sender seeing the subscriptions says nothing of the node's publisher and the receiver), so the
            # measured run's losses are the node's, not discovery's
            for k in range(3000):
                if os.path.exists(arrivals_file + ".ready"):
                    break
                odom, js = Odometry(), JointState()
                odom.header.stamp = js.header.stamp = stamp(900.0 + 0.02 * k)
                odom.twist.twist.linear.x = args.speed
                js.name, js.position = args.joint_names, list(args.pose)
                odom_pub.publish(odom)
                js_pub.publish(js)
                time.sleep(0.02)
            else:
                print("  warning: no answer reached the receiver in 60 s of warm-up; losses at the start may be "
                      "discovery's")
            time.sleep(0.5)

            odom = Odometry()
            odom.header.stamp = stamp(1000.0 - period)
            odom.twist.twist.linear.x = args.speed
            odom_pub.publish(odom)  # odometry first: a joint state ahead of any odometry is (rightly) dropped
            time.sleep(0.2)
            n = int(args.seconds * args.rate)
            start = time.perf_counter()
            for k in range(n):
                due = start + k * period
                while (remaining := due - time.perf_counter()) > 0.0:
                    time.sleep(remaining if remaining > 3e-4 else 0.0)
                t = 1000.0 + k * period
                odom = Odometry()
                odom.header.stamp = stamp(t)
                odom.twist.twist.linear.x = args.speed * (1.0 + 0.25 * np.sin(0.5 * k * period))
                odom_pub.publish(odom)
                js = JointState()
                js.header.stamp = stamp(t)
                js.name = args.joint_names
                js.position = moved_pose(args, rng)  # a moving arm
                sent[stamp_key(js.header.stamp.sec, js.header.stamp.nanosec)] = time.perf_counter()
                js_pub.publish(js)
            time.sleep(2.0)
        finally:
            node.terminate()
            node.wait(timeout=10)
            receiver.terminate()  # it saves what it received and exits
            receiver.wait(timeout=30)
            sender.destroy_node()
            rclpy.shutdown(context=ctx)
        arrivals = np.load(arrivals_file) if os.path.exists(arrivals_file) else np.zeros((0, 2))
    got = {int(s): t for s, t in arrivals}
    lat = np.array([got[s] - t for s, t in sent.items() if s in got]) * 1e3
    missing = sorted(k for k, s in enumerate(sorted(sent)) if s not in got)
    print(f"{label}, {args.rate:g} Hz JointState (+ Odometry) for {args.seconds:g} s")
    print(f"  sent {len(sent)}, answered {lat.size}, not answered {len(missing)} "
          f"({100.0 * len(missing) / max(len(sent), 1):.2f} %)")
    if missing:
        print(f"  unanswered updates (index): {missing[:10]}{' ...' if len(missing) > 10 else ''}")
    if lat.size:
        print(f"  latency publish -> pose: median {np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, "
              f"max {lat.max():.3f} ms")


def moved_pose(args, rng) -> list[float]:
    """The pose of the next joint state: the held one with the first joint (``--move first``) or every joint
    (``--move all``) jittered by 1e-3 rad, a new pose every time (the node runs at pose_tolerance 0)."""
    if args.move == "all":
        return [p + 1e-3 * rng.standard_normal() for p in args.pose]
    return [args.pose[0] + 1e-3 * rng.standard_normal()] + args.pose[1:]


def node_work(args) -> None:
    """The node's own work per update, in this process: its callbacks called directly, real publishers.

    Separates what the node costs from what DDS, rclpy's executor and the
    machine add (the end-to-end numbers above).
    """
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    rclpy.init(args=["--ros-args", "-p", f"model_file:={args.model}", "-p", f"mode:={args.mode}",
                     "-p", "pose_tolerance:=0.0"], domain_id=args.domain + 1)
    from mobman_ros.nodes.tip_variance import TipVarianceNode

    node = TipVarianceNode()
    rng = np.random.default_rng(0)
    period = 1.0 / args.rate
    cost = []
    for k in range(int(args.seconds * args.rate)):
        t = 1000.0 + k * period
        odom = Odometry()
        odom.header.stamp.sec, odom.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9)) % 1_000_000_000
        odom.twist.twist.linear.x = args.speed * (1.0 + 0.25 * np.sin(0.5 * k * period))
        js = JointState()
        js.header.stamp = odom.header.stamp
        js.name = args.joint_names
        js.position = moved_pose(args, rng)
        odom_bytes, js_bytes = serialize_message(odom), serialize_message(js)  # as the node's subscriptions get them
        t0 = time.perf_counter()
        node._on_odometry(odom_bytes)
        node._on_joint_state(js_bytes)
        node._answer_joint_state()  # what the node's answer timer runs
        cost.append(time.perf_counter() - t0)
    node.destroy_node()
    rclpy.shutdown()
    c = np.array(cost) * 1e3
    print(f"node work per update ({args.mode}, in-process, markers at 10 Hz): median {np.median(c):.3f} ms, "
          f"p99 {np.percentile(c, 99):.3f} ms, max {c.max():.3f} ms ({100 * c.sum() / (c.size * period * 1e3):.0f} "
          f"% of one core at {args.rate:g} Hz)")


#: the pose held (the first joint jitters by 1e-3 rad) per number of joints: the planar two-link's, the UR5e's
POSES = {2: [0.3, 0.5], 6: [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=ScriptHelpFormatter)
    parser.add_argument("--rate", default="500,1000,2000,4000",
                        help="JointState rate(s), Hz, comma-separated (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=10.0, help="s of joint states at each rate")
    parser.add_argument("--mode", default="transient", choices=("transient", "stationary"),
                        help="the node's mode")
    parser.add_argument("--speed", type=float, default=2.0,
                        help="mean forward speed, m/s (default 2; it varies by +-25 %%: keep it under the model's "
                             "limits.max_speed / 1.25, or the node drops the odometry)")
    parser.add_argument("--move", choices=("first", "all"), default="first",
                        help="which joints move (jitter) from one joint state to the next (default first)")
    parser.add_argument("--model", default=str(HERE.parent / "config" / "quarter_car_two_link.yaml"),
                        help="model file (default: the bundled quarter car; config/ur5e_husky.yaml for the UR5e)")
    parser.add_argument("--domain", type=int, default=97, help="ROS domain (0-101, the Linux guidance)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the echo-node baseline")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="an extra tip_variance parameter (repeatable), e.g. -p marker_rate:=2.0")
    parser.add_argument("--receive", help=argparse.SUPPRESS)  # internal: run as the receiver process
    parser.add_argument("--listen", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.receive:
        receive(args.receive, args.listen)
        return
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain))
    rates = [float(r) for r in str(args.rate).split(",")]
    args.rate = rates[0]
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(args.model)
    args.joint_names = list(spec.joint_names)
    args.pose = POSES.get(len(args.joint_names), [0.3] * len(args.joint_names))
    node_work(args)
    model = args.model
    for rate in rates:
        args.rate = rate
        if not args.no_baseline:
            measure([sys.executable, str(HERE / "echo_node.py")], env, args,
                    "baseline: echo node (DDS + rclpy only)")
        measure([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-p", f"model_file:={model}",
                 "-p", f"mode:={args.mode}", "-p", "pose_tolerance:=0.0",
                 *[arg for param in args.param for arg in ("-p", param)]], env, args,
                f"tip_variance node, {args.mode} mode")


if __name__ == "__main__":
    main()
