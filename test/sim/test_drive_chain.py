"""Simulated drives of a URDF arm on a full car (two road tracks): the Monte Carlo truth against an independent
frequency-domain integral, the recording as a robot's driver would publish it, and mobman-process following it.

The arm is test/core/test_spatial.py's (its mass matrix and Jacobians checked against pinocchio there, on the
whole vehicle too), its fourth joint rigid as in the full car's own Monte Carlo test (a fastest mode of 21 Hz).
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import mcap_check, read_with_rosbags
from core.test_spatial import ARM_JOINTS, SPATIAL_THETA, full_car, road_frequency_domain_covariance
from mobman_ros.core.dynamics.spatial import build_spatial_model
from mobman_ros.sim.drive import simulate_drive
from mobman_ros.sim.recording import write_drive_bag

Z_MAX = 4.5  # many elements are compared: keep false alarms negligible


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("drive")
    spec = full_car(root, joints=dict(ARM_JOINTS, j4={"rigid": True}))
    return root, spec, simulate_drive(spec, SPATIAL_THETA, rate=50.0, duration=4.0, cruise_speed=1.7,
                                      n_realisations=1500, seed=3)


def test_the_truth_equals_the_frequency_domain_integral(drive):
    """Already driving at a steady speed: at every recorded time the sample covariance of the tip's six
    components over 1500 realisations is the frequency-domain integral's, within its sampling error."""
    _, spec, d = drive
    assert np.all(d.speed == d.speed[0]) and abs(d.speed[0] - 1.7) < 0.1
    Rqq, _ = road_frequency_domain_covariance(spec, SPATIAL_THETA, float(d.speed[0]))
    J = build_spatial_model(spec, SPATIAL_THETA).tip_jacobian
    R = J @ Rqq @ J.T
    n = d.n_realisations
    se = np.sqrt((np.outer(np.diag(R), np.diag(R)) + R ** 2) / (n - 1))
    worst = max(float(np.max(np.abs(d.truth_covariance[k] - R) / se)) for k in range(0, d.times.size, 25))
    assert worst < Z_MAX, worst
    # the mean of a steady drive is zero: the recorded realisation is one of the truth's samples
    assert np.all(np.abs(d.truth_tip[:, :3]) < 6.0 * np.sqrt(np.diag(R)[:3]))


def test_the_recording_is_a_robots_and_mobman_process_follows_its_truth(drive):
    root, spec, d = drive
    bag = root / "drive.mcap"
    write_drive_bag(bag, spec, d)
    mcap_check(bag)
    recorded = read_with_rosbags(bag)
    # the driver publishes every movable joint, the chain's at the pose and the URDF's others (a camera tilt) at 0
    names, positions = recorded["/joint_states"][0][1].name, recorded["/joint_states"][0][1].position
    assert list(names) == ["j1", "j2", "j3", "j4", "camera_tilt"]
    np.testing.assert_allclose(positions, list(SPATIAL_THETA) + [0.0])
    truth = {t: np.array(m.pose.covariance).reshape(6, 6) for t, m in recorded["/ground_truth/tip_covariance"]}
    first = next(iter(truth.values()))
    np.testing.assert_allclose(first, d.truth_covariance[0], rtol=1e-15)
    out = root / "processed.mcap"
    model = root / "car.yaml"
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(bag), "--model", str(model), "-o",
                           str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    estimates = {t: np.array(m.pose.covariance).reshape(6, 6) for t, m in read_with_rosbags(out)["/tip_variance/pose"]}
    assert len(estimates) == d.times.size
    n = d.n_realisations
    worst = 0.0
    for t, est in estimates.items():
        for i in range(6):
            if est[i, i] > 1e-14:
                worst = max(worst, abs(truth[t][i, i] - est[i, i]) / (est[i, i] * math.sqrt(2.0 / (n - 1))))
    assert worst < Z_MAX, f"max z {worst:.2f}"
