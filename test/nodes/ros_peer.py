"""Helpers: a real tip_variance process and a real rclpy participant, over DDS on loopback."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from typing import NamedTuple

import yaml


def _domains():
    """ROS domain IDs for the tests, within 1-101 (the range the ROS 2 guidance keeps clear of Linux's ephemeral
    ports): each pytest-xdist worker its own share, reused in turn once every one has served (its processes are
    gone by then); MOBMAN_TEST_DOMAIN_BASE moves the range's start."""
    base = int(os.environ.get("MOBMAN_TEST_DOMAIN_BASE", "1"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    share = (102 - base) // workers
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    return itertools.cycle(range(base + index * share, base + (index + 1) * share))


DOMAINS = _domains()


#: the planar two-link arms' joints, and a pose of them
NAMES = ["shoulder", "elbow"]
THETA = [0.3, 0.5]


class Peer:
    """The test's side: publishers of the inputs, subscribers of the outputs (under ``namespace``, as the node's;
    /diagnostics is global)."""

    def __init__(self, domain: int, namespace: str = "") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import qos_profile_sensor_data

        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, JointState
        from visualization_msgs.msg import MarkerArray

        self.rclpy = rclpy
        self.domain, self.namespace = domain, namespace
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("test_peer", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.js = self.node.create_publisher(JointState, f"{namespace}/joint_states", qos_profile_sensor_data)
        self.odom = self.node.create_publisher(Odometry, f"{namespace}/odom", qos_profile_sensor_data)
        self.imu = self.node.create_publisher(Imu, f"{namespace}/base_imu", qos_profile_sensor_data)
        self.imu_frame = "base_link"
        self.JointState, self.Odometry, self.Imu = JointState, Odometry, Imu
        self.poses, self.diagnostics, self.principal, self.markers, self.bands = [], [], [], [], []
        self.node.create_subscription(Vector3Stamped, f"{namespace}/tip_variance/principal_ci95", self.bands.append, 100)
        # deep enough for every answer to a burst of joint states sent without spinning (the burst tests send 200)
        self.node.create_subscription(PoseWithCovarianceStamped, f"{namespace}/tip_variance/pose", self.poses.append, 1000)
        self.node.create_subscription(Vector3Stamped, f"{namespace}/tip_variance/principal", self.principal.append, 100)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 100)
        from rclpy.qos import DurabilityPolicy, QoSProfile
        self.node.create_subscription(MarkerArray, f"{namespace}/tip_variance/markers", self.markers.append,
                                      QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def spin(self, seconds: float) -> None:
        """Handle callbacks for ``seconds`` (each wait no longer than what is left: a short spin paces a stream)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0.0:
            self.executor.spin_once(timeout_sec=min(0.01, left))

    def wait_for(self, predicate, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def wait_for_node(self, timeout: float = 15.0) -> None:
        ns = self.namespace
        assert self.wait_for(lambda: self.node.count_subscribers(f"{ns}/joint_states") > 0
                             and self.node.count_publishers(f"{ns}/tip_variance/pose") > 0, timeout), \
            "the tip_variance node did not appear on DDS"
        self.spin(0.5)  # let the matching settle both ways

    @staticmethod
    def stamp(seconds: float):
        from builtin_interfaces.msg import Time

        return Time(sec=int(seconds // 1), nanosec=int(round((seconds % 1) * 1e9)) % 1_000_000_000)

    def send_odom(self, t: float, speed: float) -> None:
        msg = self.Odometry()
        msg.header.stamp = self.stamp(t)
        msg.twist.twist.linear.x = float(speed)
        self.odom.publish(msg)

    def send_imu(self, t: float, accel_z: float, accel_xy=(0.0, 0.0), rates=None) -> None:
        """An Imu message; ``rates`` None: no angular rates (angular_velocity_covariance[0] = -1, REP-145)."""
        msg = self.Imu()
        msg.header.stamp = self.stamp(t)
        msg.header.frame_id = self.imu_frame
        msg.linear_acceleration.x, msg.linear_acceleration.y = (float(a) for a in accel_xy)
        msg.linear_acceleration.z = float(accel_z)
        if rates is None:
            msg.angular_velocity_covariance[0] = -1.0
        else:
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(w) for w in rates)
        self.imu.publish(msg)

    def send_joints(self, t: float, names, positions) -> None:
        msg = self.JointState()
        msg.header.stamp = self.stamp(t)
        msg.name = list(names)
        msg.position = [float(p) for p in positions]
        self.js.publish(msg)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def start_node(tmp_path, domain: int, ros_args: tuple[str, ...] = (), params_file=None, **params):
    """The node in a process of its own, with ``params`` (or a ``params_file``) and more ``ros_args`` (a
    remapping, say)."""
    path = params_file
    if path is None:
        config = {"/**": {"ros__parameters": params}}  # (any name and namespace: a remapping may move the node)
        path = tmp_path / f"params_{domain}.yaml"
        path.write_text(yaml.safe_dump(config))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args",
                             "--params-file", str(path), *ros_args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def send(peer, t, speed, names=NAMES, positions=THETA):
    """Odometry, then the joint state of the same stamp: two topics share no order, so let the first land."""
    peer.send_odom(t, speed)
    peer.spin(0.01)
    peer.send_joints(t, names, positions)
    peer.spin(0.005)


def answered(peer, t, speed, names=NAMES, positions=THETA):
    """Lockstep: send one step and await its pose (input_depth keeps only the newest few joint states, so a
    burst sent faster than a just-started node answers would lose some by design)."""
    before = len(peer.poses)
    send(peer, t, speed, names, positions)
    assert peer.wait_for(lambda: len(peer.poses) > before, 5), f"no pose for the step at {t} s"


class JointStateCounts(NamedTuple):
    """The joint states' accounting in the last /diagnostics report (0 where it has no such entry)."""

    received: int
    used: int
    superseded: int  # dropped: a newer one had arrived, the node behind
    ignored: int  # another publisher's (none of the model's joints)


def joint_state_counts(peer) -> JointStateCounts:
    values = {v.key: v.value for v in peer.diagnostics[-1].status[0].values} if peer.diagnostics else {}
    return JointStateCounts(*(int(values.get(key, 0)) for key in (
        "received_joint_states", "used_joint_states",
        "dropped_joint_states: superseded by a newer joint state (node behind)",
        "ignored_joint_states: none of the model's joints")))
