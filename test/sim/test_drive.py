"""Simulated drives: the speed profile is consistent, and bags record what was simulated."""

import numpy as np

from conftest import CONFIG, read_with_rosbags
from mobman_ros.core.model.spec import load_model
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag


def test_speed_is_the_integral_of_acceleration():
    p = SpeedProfile(accel=0.8, cruise_speed=3.2, cruise_time=2.0)
    t = np.linspace(0.0, p.duration, 40001)
    dt = t[1] - t[0]
    a = p.acceleration(t)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    np.testing.assert_allclose(p.speed(t), integral, atol=p.accel * dt)
    assert p.speed(np.array([p.duration]))[0] == 0.0 and p.speed(t).max() == 3.2


def test_bag_records_the_drive(tmp_path):
    spec = load_model(CONFIG / "quarter_car_two_link.yaml")
    drive = simulate_drive(spec, [0.1, 0.2], rate=20.0, n_realisations=10, seed=0,
                           profile=SpeedProfile(cruise_time=0.5, cruise_speed=1.0))
    path = tmp_path / "d.mcap"
    write_drive_bag(path, spec, drive)
    topics = read_with_rosbags(path)
    js = topics["/joint_states"]
    assert len(js) == drive.times.size
    np.testing.assert_allclose(js[0][1].position, [0.1, 0.2])  # sign 1, offset 0
    np.testing.assert_allclose([m.twist.twist.linear.x for _, m in topics["/odom"]], drive.speed)
    np.testing.assert_allclose([m.point.z for _, m in topics["/ground_truth/tip_deflection"]], drive.truth_tip[:, 2])
