#!/usr/bin/env python3
"""End-to-end latency of the tip_variance node; prints numbers, asserts nothing.

Starts the node as its own process, publishes Odometry + JointState pairs at
--rate Hz over DDS (loopback only), and times each JointState publish to the
matching /tip_variance/pose arrival. Reports median, p99, and how many
updates never came back.

The same loop against benchmarks/echo_node.py (a node that only echoes
the stamp) first gives the floor of this set-up.

Run: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python benchmarks/bench_node.py [--rate 500] [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test" / "nodes"))


def measure(command: list[str], env: dict, args, label: str) -> None:
    """Start ``command``, publish at the rate, time each JointState to its pose, print the numbers."""
    from ros_peer import Peer

    node = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peer = Peer(args.domain)
    sent: dict[float, float] = {}
    latency: list[float] = []
    answered: set[float] = set()

    def on_pose(msg) -> None:
        stamp = round(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, 6)
        if stamp in sent:
            latency.append(time.perf_counter() - sent[stamp])
            answered.add(stamp)

    from geometry_msgs.msg import PoseWithCovarianceStamped

    peer.node.create_subscription(PoseWithCovarianceStamped, "/tip_variance/pose", on_pose, 1000)
    try:
        peer.wait_for_node(60)
        period = 1.0 / args.rate
        # odometry first: a joint state that overtakes the very first odometry is (rightly) dropped
        peer.send_odom(1000.0 - period, 2.0)
        peer.spin(0.5)
        n = int(args.seconds * args.rate)
        start = time.perf_counter()
        rng = np.random.default_rng(0)
        for k in range(n):
            due = start + k * period
            # wait in rcl (not a busy loop: the load generator must not take a core from the node),
            # handling arriving poses meanwhile
            while (remaining := due - time.perf_counter()) > 0.0:
                peer.executor.spin_once(timeout_sec=remaining)
            t = 1000.0 + k * period
            peer.send_odom(t, 2.0 + 0.5 * np.sin(0.5 * k * period))
            theta = [0.3 + 1e-3 * rng.standard_normal(), 0.5]  # a moving arm: the model is rebuilt each time
            sent[round(t, 6)] = time.perf_counter()
            peer.send_joints(t, ["shoulder", "elbow"], theta)
        peer.spin(2.0)
    finally:
        peer.close()
        node.terminate()
        node.wait(timeout=10)
    lat = np.array(latency) * 1e3
    print(f"{label}, {args.rate:g} Hz JointState (+ Odometry) for {args.seconds:g} s")
    print(f"  sent {len(sent)}, answered {lat.size}, not answered {len(sent) - lat.size} "
          f"({100.0 * (len(sent) - lat.size) / max(len(sent), 1):.2f} %)")
    missing = sorted(k for k, stamp in enumerate(sorted(sent)) if stamp not in answered)
    if missing:
        print(f"  unanswered updates (index): {missing[:10]}{' ...' if len(missing) > 10 else ''}")
    if lat.size:
        print(f"  latency publish -> pose: median {np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, "
              f"max {lat.max():.3f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=500.0, help="JointState rate, Hz")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--mode", default="transient")
    parser.add_argument("--domain", type=int, default=211)
    parser.add_argument("--no-baseline", action="store_true", help="skip the echo-node baseline")
    args = parser.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain))
    here = Path(__file__).resolve().parent
    if not args.no_baseline:
        measure([sys.executable, str(here / "echo_node.py")], env, args,
                "baseline: echo node (DDS + rclpy + load generator only)")
    model = here.parent / "config" / "quarter_car_two_link.yaml"
    measure([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-p", f"model_file:={model}",
             "-p", f"mode:={args.mode}", "-p", "pose_tolerance:=0.0"], env, args,
            f"tip_variance node, {args.mode} mode")


if __name__ == "__main__":
    main()
