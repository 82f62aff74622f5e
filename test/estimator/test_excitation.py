"""The online road-variance estimate's buffer, acceptance and fallback (the estimate itself: core tests)."""

import math

import numpy as np
import pytest

from conftest import holds
from mobman_ros.core.analysis.excitation_estimate import Interval, RoadEstimate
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
    stretches, fs = online.snapshot()
    assert fs == online.rate()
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
    assert sum(len(s.accel_z) for s in online.snapshot()[0]) in (1000, 1001)  # (the edge of 10 s, in floats)


def test_a_shaken_base_is_run_with_the_intensities_of_its_imu():
    """White vertical base acceleration 4x the model file's, sampled as means over each period: the estimate in
    use is the model with those intensities (x and y from the IMU, pitch kept: no rates), its tip band holds
    4x the file's major variance, and it ages out back to the file's after max_age."""
    from conftest import CONFIG
    from mobman_ros.core.analysis.decisions import major_sigma
    from mobman_ros.core.model.robot import load_any_model
    from mobman_ros.estimator.excitation import OnlineBaseExcitation

    spec = load_any_model(CONFIG / "nonwheeled_two_link.yaml")
    online = OnlineBaseExcitation(spec, ExcitationSettings(window=30.0, max_age=10.0))
    assert online.on_imu(0.0, (0.0, math.nan, 9.8)) == "non-finite IMU sample"
    assert online.on_imu(0.0, (0.0, 0.0, 9.8), (0.0, math.inf, 0.0)) == "non-finite IMU sample"
    assert online.on_imu(0.0, (200.0, 0.0, 9.8)).startswith("IMU beyond")
    assert online.status(0.0).startswith("model file: base intensities x 0, y 0, z 1, roll 0, pitch 0, yaw 0")
    rng = np.random.default_rng(4)
    fs = 100.0
    for k in range(int(31 * fs)):
        assert online.on_imu(k / fs, (0.0, 0.0, 9.8 + math.sqrt(4.0 * fs) * rng.standard_normal())) == ""
    accel, gyro, rate = online.snapshot()
    assert gyro is None and rate == pytest.approx(fs) and accel.shape[1] == 3 and accel.shape[0] in (3000, 3001)
    theta = [0.3, 0.5]
    result = online.estimate((accel, gyro, rate), theta)
    z = result.estimate.intensity["z"]
    assert holds(z.low, z.value, z.high, 4.0) and "pitch" not in result.estimate.intensity
    assert result.spec.intensities == (0.0, 0.0, pytest.approx(z.value), 0.0, 0.0, 0.0)
    file_major = major_sigma(spec, theta, 0.0, "level") ** 2
    assert result.major_model_file == pytest.approx(file_major, rel=1e-12)
    low, value, high = result.major
    assert holds(low, value, high, 4.0 * file_major) and value == pytest.approx(z.value * file_major, rel=1e-9)
    assert online.accept(result, 31.0) and online.spec_in_use(35.0) is result.spec
    assert online.status(35.0).startswith("estimated: base intensities x 0 (95 % 0 to 0), y 0")
    assert online.spec_in_use(42.0) == spec  # 11 s old


def test_base_intensities_replace_a_models_own():
    from conftest import CONFIG
    from core.test_spatial import SPATIAL_ARM, spatial_model_file
    from mobman_ros.core.analysis.excitation_estimate import with_base_intensities
    from mobman_ros.core.model.robot import parse_spatial_model
    from mobman_ros.core.model.spec import load_model

    planar = load_model(CONFIG / "nonwheeled_two_link.yaml")  # read into its chain, x-z plane
    got = with_base_intensities(planar, {"x": 0.5, "z": -1.0, "roll": 3.0})
    assert got.intensities == (0.5, 0.0, 0.0, 3.0, 0.0, 0.0) and planar.base_excitation.intensities == (0.0, 1.0, 0.0)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        joints = {j: {"stiffness": 1e4, "damping": 5.0} for j in ("j1", "j2", "j3", "j4")}
        spatial = parse_spatial_model(spatial_model_file(Path(tmp), SPATIAL_ARM, joints, {"z": 1.0, "yaw": 0.2},
                                                         "base", "tool"), tmp)
    assert with_base_intensities(spatial, {"x": 0.5, "z": 2.0}).intensities == (0.5, 0.0, 2.0, 0.0, 0.0, 0.2)


def test_a_model_file_that_shakes_nothing_gives_an_infinite_ratio_not_an_error():
    """A shaken base whose model file says no shaking at all: the estimate from its IMU is used and banded, its
    ratio to the file's infinite (a division by zero would drop every joint state as an internal error)."""
    from conftest import CONFIG
    from mobman_ros.core.analysis.excitation_estimate import with_base_intensities
    from mobman_ros.core.model.spec import load_model
    from mobman_ros.estimator.excitation import OnlineBaseExcitation

    still = with_base_intensities(load_model(CONFIG / "nonwheeled_two_link.yaml"), {"z": 0.0})
    online = OnlineBaseExcitation(still, ExcitationSettings(window=30.0))
    rng = np.random.default_rng(5)
    for k in range(3100):
        online.on_imu(k / 100.0, (0.0, 0.0, 9.8 + 20.0 * rng.standard_normal()))
    result = online.estimate(online.snapshot(), [0.3, 0.5])
    assert result.major_model_file == 0.0 and online.accept(result, 31.0)

    class Estimate:  # (what band reads of an estimate)
        principal_variances = np.array([result.major[1], 0.0])

    low, high, ratio = online.band(Estimate, 31.0)
    assert low < result.major[1] < high and ratio == math.inf


def test_a_roadless_signal_is_refused_by_the_track_correlation_fit():
    from core.test_spatial import ARM_JOINTS, CORNERS, FULL_BODY, SPATIAL_ARM, SPATIAL_THETA, wheeled_model_file
    from mobman_ros.core.analysis.excitation_estimate import EstimateSettings, ExcitationError, Stretch, estimate_road
    from mobman_ros.core.dynamics.spatial import build_spatial_model
    from mobman_ros.core.model.robot import parse_spatial_model
    import tempfile
    from pathlib import Path

    road = {"type": "exponential", "variance": 4e-5, "alpha": 2.0, "track_correlation": 0.6}
    with tempfile.TemporaryDirectory() as tmp:
        spec = parse_spatial_model(wheeled_model_file(Path(tmp), SPATIAL_ARM, dict(ARM_JOINTS, j4={"rigid": True}),
                                                      "base", "tool", "full_car", FULL_BODY, CORNERS, road), tmp)
    model = build_spatial_model(spec, SPATIAL_THETA)
    flat = np.full(6000, 9.81)
    with pytest.raises(ExcitationError, match="show no road"):
        estimate_road(model, Stretch(flat, 1.5, np.zeros(6000)), 100.0, EstimateSettings(fit_track_correlation=True))
