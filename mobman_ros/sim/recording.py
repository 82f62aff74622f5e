"""Write a simulated drive as a bag a robot stack would have recorded, with ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bag.cdr import imu_values, joint_state, stamped_doubles
from ..bag.writer import BagWriter
from ..messages import header_ns
from ..outputs import default_frame
from .drive import Drive

#: Topics of a simulated recording.
JOINT_STATES = "/joint_states"
ODOM = "/odom"
TRUTH_TIP = "/ground_truth/tip_deflection"
TRUTH_COV = "/ground_truth/tip_covariance"
#: a pose at the origin, unrotated: position (3) and orientation (4)
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])

#: MCAP metadata record describing the ground truth.
TRUTH_METADATA = "mobman_ground_truth"

#: Bag time of the first sample (2026-01-01T00:00:00Z), ns: stamps look like real ones.
EPOCH_NS = 1_767_225_600_000_000_000


def write_drive_bag(path: str | Path, spec, drive: Drive, *, frame_id: str | None = None,
                    start_ns: int = EPOCH_NS, imu_topic: str = "", imu_noise: float = 0.0,
                    seed: int = 0) -> dict[str, int]:
    """Write /joint_states, /odom (wheeled) and the ground-truth topics; return counts per topic.

    /joint_states names the chain's joints and, as a robot's driver does, the URDF's other movable joints (at
    position 0, where the model holds them). /ground_truth/tip_deflection (geometry_msgs/PointStamped) is the
    recorded realisation's tip deflection, /ground_truth/tip_covariance (PoseWithCovarianceStamped) the Monte
    Carlo sample covariance, 6x6 x y z rx ry rz, in the frame the node publishes in. ``spec`` names the drive's
    model (kept for the callers; the drive carries its chain model). ``imu_topic``: also the base IMU there
    (sensor_msgs/msg/Imu, frame ``base_link``, placed as the model file's ``imu`` says): the drive's sample-mean
    specific force (gravity included) with white noise of ``imu_noise`` m/s^2 per sample and axis, and its mean
    angular rate (:func:`~mobman_ros.sim.drive.imu_samples`).
    """
    spec = drive.spec
    frame = frame_id or default_frame(spec.wheeled)
    names = list(spec.joint_names) + list(spec.chain.other_joints)
    positions = drive.theta.tolist() + [0.0] * len(spec.chain.other_joints)
    distance = _distance(drive.times, drive.speed)
    accel = drive.imu_accel + imu_noise * np.random.default_rng(seed).standard_normal(drive.imu_accel.shape)
    with BagWriter(path) as bag:
        bag.add_metadata(TRUTH_METADATA, {"realisations": drive.n_realisations, "model": spec.name or spec.model,
                                          "theta": ",".join(f"{v:.17g}" for v in drive.theta)})
        for k, t in enumerate(drive.times):
            stamp_ns = start_ns + int(round(t * 1e9))
            if spec.wheeled:
                _write_odometry(bag, stamp_ns, frame, distance[k], drive.speed[k])
            _write_joint_state(bag, stamp_ns, names, positions)
            sec, nanosec = divmod(stamp_ns, 1_000_000_000)
            if imu_topic:  # (no orientation estimate: REP-145)
                bag.write(imu_topic, "sensor_msgs/msg/Imu", stamped_doubles(
                    sec, nanosec, "base_link", imu_values(accel[k], drive.imu_gyro[k], imu_noise ** 2)), stamp_ns)
            bag.write(TRUTH_TIP, "geometry_msgs/msg/PointStamped",
                      stamped_doubles(sec, nanosec, frame, drive.truth_tip[k, :3]), stamp_ns)
            bag.write(TRUTH_COV, "geometry_msgs/msg/PoseWithCovarianceStamped", stamped_doubles(
                sec, nanosec, frame, np.concatenate([IDENTITY_POSE, drive.truth_covariance[k].ravel()])), stamp_ns)
        return dict(bag.counts)


def write_input_bag(path: str | Path, joint_names, times: np.ndarray, positions: np.ndarray,
                    speeds: np.ndarray | None = None, *, start_ns: int = EPOCH_NS) -> dict[str, int]:
    """A bag of the node's inputs only: /joint_states (``positions`` (K, n) at ``times`` s) and, given
    ``speeds``, /odom with that forward speed at the same stamps; counts per topic."""
    times = np.asarray(times, dtype=float)
    with BagWriter(path) as bag:
        if speeds is not None:
            distance = _distance(times, np.asarray(speeds, dtype=float))
        for k, t in enumerate(times.tolist()):
            stamp_ns = start_ns + int(round(t * 1e9))
            if speeds is not None:
                _write_odometry(bag, stamp_ns, default_frame(True), distance[k], speeds[k])
            _write_joint_state(bag, stamp_ns, list(joint_names), [float(v) for v in positions[k]])
        return dict(bag.counts)


def _distance(times: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Distance travelled at each stamp (trapezoid rule), m."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * np.diff(times))])


def _write_odometry(bag: BagWriter, stamp_ns: int, child_frame: str, distance: float, speed: float) -> None:
    bag.write(ODOM, "nav_msgs/msg/Odometry", {
        "header": header_ns(stamp_ns, "odom"), "child_frame_id": child_frame,
        "pose": {"pose": {"position": {"x": float(distance), "y": 0.0, "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, "covariance": [0.0] * 36},
        "twist": {"twist": {"linear": {"x": float(speed), "y": 0.0, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}, "covariance": [0.0] * 36}}, stamp_ns)


def _write_joint_state(bag: BagWriter, stamp_ns: int, names: list[str], positions: list[float]) -> None:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    bag.write(JOINT_STATES, "sensor_msgs/msg/JointState",
              joint_state(sec, nanosec, "", names, positions, np.zeros(len(names))), stamp_ns, qos="sensor")
