#!/usr/bin/env python3
"""A do-nothing stand-in for tip_variance: the latency floor of the benchmark set-up.

Subscribes to /joint_states with the node's QoS and publishes an empty
PoseWithCovarianceStamped with the same stamp on /tip_variance/pose: what is
left of bench_node's latency is DDS, rclpy and the load generator.
"""

from __future__ import annotations

import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from sensor_msgs.msg import JointState

from mobman_ros.nodes.tip_variance import RELIABLE, SENSOR_IN


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("echo")
    pub = node.create_publisher(PoseWithCovarianceStamped, "/tip_variance/pose", RELIABLE)
    out = PoseWithCovarianceStamped()

    def on_joint_state(msg: JointState) -> None:
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    node.create_subscription(JointState, "/joint_states", on_joint_state, SENSOR_IN)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


if __name__ == "__main__":
    main()
