"""The online road-variance estimate's buffer, acceptance and fallback (the estimate itself: core tests)."""

import math

import numpy as np

from mobman_ros.core.excitation_estimate import Interval, RoadEstimate
from mobman_ros.estimator.excitation import ExcitationSettings, OnlineRoadExcitation


def road(value, low, high):
    return RoadEstimate(Interval(value, low, high), 0.45, None, "C", 2.0, 10, (0.2, 40.0))


def test_bad_samples_are_refused_with_their_reason():
    online = OnlineRoadExcitation(1e-4, ExcitationSettings(window=10.0))
    assert online.on_imu(0.0, 9.8) == "no odometry yet (the IMU's speed is unknown)"
    online.note_speed(2.0)
    assert online.on_imu(0.0, float("nan")) == "non-finite IMU sample"
    assert online.on_imu(0.0, 1e3).startswith("IMU beyond 157 m/s^2")
    assert online.on_imu(0.0, 9.8) == ""
    assert online.on_imu(0.0, 9.8) == "IMU stamp not after the previous one"


def test_the_buffer_holds_a_window_in_stretches_of_steady_speed():
    online = OnlineRoadExcitation(1e-4, ExcitationSettings(window=10.0))
    for k in range(1100):
        online.note_speed(1.0 if k < 500 else 2.0)
        assert online.on_imu(0.01 * k, 9.8) == ""
        if k == 500:
            assert online.snapshot() is None  # 5 s: less than a window
    stretches = online.snapshot()
    assert [round(s.speed, 6) for s in stretches] == [1.0, 2.0]
    assert sum(len(s.accel_z) for s in stretches) == 1000  # the newest 10 s (the oldest at the edge dropped)
    assert math.isclose(online.rate(), 100.0, rel_tol=1e-9)


def test_an_estimate_is_used_while_fresh_and_certain_enough():
    online = OnlineRoadExcitation(1e-4, ExcitationSettings(max_age=30.0, max_relative_ci=0.5))
    assert online.scale(0.0) == (1.0, 1.0, 1.0) and online.status(0.0).startswith("model file")
    assert not online.accept(road(2e-4, 0.5e-4, 3.5e-4), 10.0)  # +-75 %: too uncertain
    assert "too uncertain" in online.status(10.0)
    assert online.accept(road(2e-4, 1.8e-4, 2.2e-4), 10.0)
    assert np.allclose(online.scale(20.0), (2.0, 1.8, 2.2)) and online.status(20.0).startswith("estimated")
    assert online.scale(41.0) == (1.0, 1.0, 1.0)  # 31 s old
    assert "31 s old" in online.status(41.0) and online.status(41.0).startswith("model file")
    assert online.status(41.0).endswith("; no IMU sample yet)")


def test_an_imu_gone_silent_is_said_and_its_estimate_kept_until_max_age():
    online = OnlineRoadExcitation(1e-4, ExcitationSettings(max_age=30.0))
    online.note_speed(2.0)
    for k in range(200):
        online.on_imu(10.0 + 0.01 * k, 9.8)
    assert online.accept(road(2e-4, 1.8e-4, 2.2e-4), 11.99)
    assert "silent" not in online.status(12.5)  # half a second: not yet silence
    assert online.status(20.0).startswith("estimated") and online.status(20.0).endswith("; the IMU silent for 8.0 s")
    assert online.scale(20.0)[0] == 2.0  # the last good estimate, in use
    assert online.status(45.0).startswith("model file") and "the IMU silent for 33.0 s" in online.status(45.0)


def test_a_stray_stamp_far_ahead_does_not_lock_the_buffer_out():
    online = OnlineRoadExcitation(1e-4, ExcitationSettings(window=10.0))
    online.note_speed(2.0)
    for k in range(500):
        assert online.on_imu(0.01 * k, 9.8) == ""
    assert online.on_imu(1.0e9, 9.8) == ""  # a broken stamp: everything before it falls out of the window
    assert online.on_imu(5.0, 9.8) == ""  # far behind it: a new timeline, not a refusal
    assert online.on_imu(4.99, 9.8) == "IMU stamp not after the previous one"
    for k in range(1, 1100):
        assert online.on_imu(5.0 + 0.01 * k, 9.8) == ""
    assert sum(len(s.accel_z) for s in online.snapshot()) in (1000, 1001)  # (the edge of 10 s, in floats)
