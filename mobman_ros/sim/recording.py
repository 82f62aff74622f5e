"""Write a simulated drive as a bag a robot stack would have recorded, with ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bag.writer import BagWriter
from ..messages import header_ns
from ..outputs import default_frame
from .drive import Drive

#: Topics of a simulated recording.
JOINT_STATES = "/joint_states"
ODOM = "/odom"
TRUTH_TIP = "/ground_truth/tip_deflection"
TRUTH_COV = "/ground_truth/tip_covariance"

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
            if imu_topic:
                bag.write(imu_topic, "sensor_msgs/msg/Imu", {
                    "header": header_ns(stamp_ns, "base_link"),
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "orientation_covariance": [-1.0] + [0.0] * 8,  # (no orientation estimate: REP-145)
                    "angular_velocity": dict(zip("xyz", drive.imu_gyro[k].tolist())),
                    "angular_velocity_covariance": [0.0] * 9,
                    "linear_acceleration": dict(zip("xyz", accel[k].tolist())),
                    "linear_acceleration_covariance": [imu_noise ** 2, 0.0, 0.0, 0.0, imu_noise ** 2, 0.0,
                                                       0.0, 0.0, imu_noise ** 2]}, stamp_ns)
            x, y, z = drive.truth_tip[k, :3].tolist()
            bag.write(TRUTH_TIP, "geometry_msgs/msg/PointStamped", {
                "header": header_ns(stamp_ns, frame), "point": {"x": x, "y": y, "z": z}}, stamp_ns)
            cov = drive.truth_covariance[k].ravel().tolist()
            bag.write(TRUTH_COV, "geometry_msgs/msg/PoseWithCovarianceStamped", {
                "header": header_ns(stamp_ns, frame),
                "pose": {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                         "covariance": cov}}, stamp_ns)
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
    bag.write(JOINT_STATES, "sensor_msgs/msg/JointState", {
        "header": header_ns(stamp_ns, ""), "name": names, "position": positions,
        "velocity": [0.0] * len(names), "effort": []}, stamp_ns, qos="sensor")
