"""Write a simulated drive as a bag a robot stack would have recorded, with ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bag.writer import BagWriter
from ..core.spec import ModelSpec
from ..estimator.online import ros_covariance
from ..messages import header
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


def write_drive_bag(path: str | Path, spec: ModelSpec, drive: Drive, *, frame_id: str | None = None,
                    start_ns: int = EPOCH_NS) -> dict[str, int]:
    """Write /joint_states, /odom (wheeled) and the ground-truth topics; return counts per topic."""
    frame = frame_id or ("base_footprint" if spec.wheeled else "base_link")
    names = list(spec.joint_names)
    positions = ((drive.theta - np.array([l.offset for l in spec.links]))
                 / np.array([l.sign for l in spec.links])).tolist()
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (drive.speed[1:] + drive.speed[:-1]) * np.diff(drive.times))])
    with BagWriter(path) as bag:
        bag.add_metadata(TRUTH_METADATA, {"realisations": drive.n_realisations, "model": spec.name or spec.model,
                                          "theta": ",".join(f"{v:.17g}" for v in drive.theta)})
        for k, t in enumerate(drive.times):
            stamp_ns = start_ns + int(round(t * 1e9))
            seconds = stamp_ns * 1e-9
            if spec.wheeled:
                bag.write(ODOM, "nav_msgs/msg/Odometry", {
                    "header": header(seconds, "odom"), "child_frame_id": frame,
                    "pose": {"pose": {"position": {"x": float(distance[k]), "y": 0.0, "z": 0.0},
                                      "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                             "covariance": [0.0] * 36},
                    "twist": {"twist": {"linear": {"x": float(drive.speed[k]), "y": 0.0, "z": 0.0},
                                        "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                              "covariance": [0.0] * 36}}, stamp_ns)
            bag.write(JOINT_STATES, "sensor_msgs/msg/JointState", {
                "header": header(seconds, ""), "name": names, "position": positions,
                "velocity": [0.0] * len(names), "effort": []}, stamp_ns, qos="sensor")
            tip = drive.truth_tip[k]
            bag.write(TRUTH_TIP, "geometry_msgs/msg/PointStamped", {
                "header": header(seconds, frame), "point": {"x": float(tip[0]), "y": 0.0, "z": float(tip[1])}},
                stamp_ns)
            cov = ros_covariance(drive.truth_covariance[k])
            bag.write(TRUTH_COV, "geometry_msgs/msg/PoseWithCovarianceStamped", {
                "header": header(seconds, frame),
                "pose": {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                         "covariance": cov}}, stamp_ns)
        return dict(bag.counts)
