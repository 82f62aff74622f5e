"""The online estimator: bad inputs are dropped and counted; results against Monte Carlo."""

import math

import numpy as np
import pytest

from planar_reference.builder import build_linear_model
from planar_reference.covariance import stationary_covariance
from mobman_ros.estimator import EstimatorConfig, EstimatorError, Rejection, TipVarianceEstimator
from mobman_ros.estimator.online import MERGED_BEHIND
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from planar_reference import in_ros_order

NAMES = ["shoulder", "elbow"]


def fed(spec, **cfg):
    est = TipVarianceEstimator(spec, EstimatorConfig(**cfg))
    est.on_odometry(0.0, 2.0)
    assert not isinstance(est.on_joint_state(0.0, NAMES, [0.1, 0.2]), Rejection)
    return est


@pytest.mark.parametrize("names,positions,reason", [
    (["shoulder", "elbow", "shoulder"], [0.1, 0.2, 0.3], "duplicated joint name"),
    (["shoulder", "elbow"], [0.1, float("nan")], "non-finite position"),
    (["shoulder", "elbow"], [0.1], "2 names but 1 positions"),
])
def test_bad_joint_states_are_dropped_and_counted(quarter_car, names, positions, reason):
    est = fed(quarter_car)
    est.on_odometry(0.01, 2.0)
    out = est.on_joint_state(0.01, names, positions)
    assert isinstance(out, Rejection) and reason in out.reason
    assert sum(est.counters.rejected.values()) == 1
    # and it keeps going
    assert not isinstance(est.on_joint_state(0.01, NAMES, [0.1, 0.2]), Rejection)


def test_a_chain_split_across_drivers_is_merged(quarter_car):
    """Two drivers, one joint each, their stamps interleaved: each joint state is answered with the pose of its
    own joint and the other's last position, as complete joint states of that pose are; one stamped before the
    last estimate gives none, is ignored (no fault), and its position counts in the next."""
    merged, whole = TipVarianceEstimator(quarter_car), TipVarianceEstimator(quarter_car)
    pose = {"shoulder": 0.1, "elbow": 0.2}
    sends = [(0.000, "shoulder", 0.10), (0.001, "elbow", 0.20), (0.010, "shoulder", 0.11), (0.012, "elbow", 0.21),
             (0.020, "shoulder", 0.12), (0.019, "elbow", 0.22), (0.030, "shoulder", 0.13)]
    answers = 0
    for stamp, joint, value in sends:
        for est in (merged, whole):
            est.on_odometry(stamp, 2.0)
        out = merged.on_joint_state(stamp, [joint], [value])
        pose[joint] = value
        if stamp == 0.000:  # the elbow not named yet
            assert isinstance(out, Rejection) and out.reason == "missing joint 'elbow'" and not out.ignored
        elif stamp == 0.019:  # behind the shoulder's at 0.020
            assert isinstance(out, Rejection) and out.ignored and out.reason == MERGED_BEHIND
        else:
            expected = whole.on_joint_state(stamp, NAMES, [pose["shoulder"], pose["elbow"]])
            np.testing.assert_array_equal(out.theta, expected.theta)
            np.testing.assert_array_equal(out.moments, expected.moments)
            answers += 1
    assert answers == 5 and out.theta.tolist() == [0.13, 0.22]  # (the elbow's from the one behind)
    assert merged.counters.used["joint_states"] == 5
    assert merged.counters.ignored == {("joint_states", MERGED_BEHIND): 1}


def test_a_joint_not_named_within_the_joint_timeout_is_missing(quarter_car):
    """A joint state of part of the chain needs the rest named within joint_timeout of it, and a joint state of
    the node's missed (skipped, the node behind) still counts for that."""
    est = fed(quarter_car, joint_timeout=0.5)  # (both joints at 0 s)
    est.on_odometry(0.6, 2.0)
    out = est.on_joint_state(0.6, ["shoulder"], [0.1])
    assert isinstance(out, Rejection) and out.reason == "missing joint 'elbow'" and not out.ignored
    est.on_skipped_joint_state(["elbow"], "superseded", 0.65, [0.3])
    est.on_odometry(0.7, 2.0)
    out = est.on_joint_state(0.7, ["shoulder", "gripper"], [0.1, 9.0])
    assert not isinstance(out, Rejection) and out.theta.tolist() == [0.1, 0.3]
    # a joint state stamped where no estimate can be (NaN, beyond builtin_interfaces/Time) is dropped for that and
    # leaves the merge as it was: the elbow's last position still counts, stamped 0.65 s
    for stamp, reason in ((math.nan, "non-finite stamp"), (1e12, "stamp beyond builtin_interfaces/Time")):
        for names in (["elbow"], NAMES):
            out = est.on_joint_state(stamp, names, [9.0] * len(names))
            assert isinstance(out, Rejection) and out.reason == reason and not out.ignored
    est.on_odometry(0.8, 2.0)
    out = est.on_joint_state(0.8, ["shoulder"], [0.2])
    assert not isinstance(out, Rejection) and out.theta.tolist() == [0.2, 0.3]


def test_extra_joints_are_ignored(quarter_car):
    est = fed(quarter_car)
    est.on_odometry(0.01, 2.0)
    out = est.on_joint_state(0.01, ["gripper", "elbow", "shoulder"], [9.0, 0.2, 0.1])
    assert not isinstance(out, Rejection)
    np.testing.assert_allclose(out.theta, [0.1, 0.2])


def test_another_publishers_joint_states_are_ignored_not_dropped(quarter_car):
    """A shared /joint_states (the base's wheels, a gripper): a message with none of the model's joints is
    ignored and counted so, whatever its stamp; the arm's, between them, are answered as if alone."""
    est = fed(quarter_car)
    for k in range(1, 6):
        t = 0.01 * k
        est.on_odometry(t, 2.0)
        other = est.on_joint_state(t + 0.5, ["left_wheel", "right_wheel"], [float("nan"), 1e9])  # ahead, absurd
        assert isinstance(other, Rejection) and other.ignored and other.reason == "none of the model's joints"
        assert not isinstance(est.on_joint_state(t, NAMES, [0.1, 0.2]), Rejection)
    assert est.counters.ignored == {("joint_states", "none of the model's joints"): 5}
    assert not est.counters.rejected and est.counters.used["joint_states"] == 6
    # a wheel driver's of velocities only, or one of no names, is ignored too
    for names in (["left_wheel", "right_wheel"], []):
        assert est.on_joint_state(0.06, names, []).ignored
    # a message of some model joints but not all, or of the model's without positions, is a fault
    for names, positions, reason in ((["shoulder", "left_wheel"], [0.1, 0.2], "missing joint 'elbow'"),
                                     (NAMES, [], "2 names but 0 positions")):
        out = est.on_joint_state(1.0, names, positions)
        assert not out.ignored and out.reason == reason


def test_a_drivers_joint_prefix(quarter_car):
    """joint_prefix: a driver's tf_prefix before the model's joint names (one arm of several). Its joint states
    give the unprefixed run's estimates; without the setting they are another publisher's, and the prefix that
    would make them the model's is found for the node's WARN."""
    left = [f"left_{name}" for name in NAMES]
    plain, prefixed = fed(quarter_car), TipVarianceEstimator(quarter_car, EstimatorConfig(joint_prefix="left_"))
    prefixed.on_odometry(0.0, 2.0)
    assert not isinstance(prefixed.on_joint_state(0.0, ["gripper", *left], [9.0, 0.1, 0.2]), Rejection)
    for t in (0.01, 0.02):
        for est in (plain, prefixed):
            est.on_odometry(t, 2.0)
        a, b = plain.on_joint_state(t, NAMES, [0.1, 0.3]), prefixed.on_joint_state(t, left[::-1], [0.3, 0.1])
        np.testing.assert_array_equal(a.moments, b.moments)
    assert prefixed.on_joint_state(0.03, NAMES, [0.1, 0.3]).ignored  # the unprefixed names are no longer its
    assert plain.on_joint_state(0.03, left, [0.1, 0.3]).ignored
    assert plain.prefix_in(["left_wheel", *left]) == "left_" and prefixed.prefix_in(["x", *NAMES]) == ""
    assert plain.prefix_in(["left_shoulder", "right_elbow"]) is None and plain.prefix_in(NAMES) is None


def test_name_lists_remapped_when_they_change(quarter_car):
    # the same tuple object skips the mapping; a new order, a list, or a bad tuple after a good one is mapped afresh
    est = fed(quarter_car)
    ordered, swapped = ("shoulder", "elbow"), ("elbow", "shoulder")
    for k, (names, positions, theta) in enumerate([
            (ordered, (0.1, 0.2), [0.1, 0.2]), (ordered, (0.3, 0.4), [0.3, 0.4]), (swapped, (0.4, 0.3), [0.3, 0.4]),
            (ordered, (0.5, 0.6), [0.5, 0.6]), (["elbow", "shoulder"], [0.6, 0.5], [0.5, 0.6]),
            (swapped, (0.2, 0.1), [0.1, 0.2])]):
        stamp = 0.01 * (k + 1)
        est.on_odometry(stamp, 2.0)
        np.testing.assert_allclose(est.on_joint_state(stamp, names, positions).theta, theta)
    bad = ("shoulder", "shoulder")
    assert "duplicated" in est.on_joint_state(1.0, bad, (0.1, 0.2)).reason
    assert "duplicated" in est.on_joint_state(1.0, bad, (0.1, 0.2)).reason


def test_stamps_and_staleness(quarter_car):
    est = fed(quarter_car, odom_timeout=0.2)
    assert est.on_joint_state(0.0, NAMES, [0.1, 0.2]).reason == "stamp not after the previous one"
    assert est.on_joint_state(0.5, NAMES, [0.1, 0.2]).reason == "odometry stale"
    assert est.on_odometry(-1.0, 2.0).reason == "stamp not after the previous one"
    assert est.on_odometry(0.6, float("nan")).reason == "non-finite stamp or speed"
    assert est.on_joint_state(float("inf"), NAMES, [0.1, 0.2]).reason == "non-finite stamp"
    est.on_odometry(0.6, 2.0)
    assert not isinstance(est.on_joint_state(0.6, NAMES, [0.1, 0.2]), Rejection)
    assert sum(est.counters.rejected.values()) == 5


def test_no_odometry_yet_and_time_jump(quarter_car):
    est = TipVarianceEstimator(quarter_car)
    assert est.on_joint_state(0.0, NAMES, [0.1, 0.2]).reason == "no odometry yet"
    est.on_odometry(0.0, 3.0)
    est.on_joint_state(0.0, NAMES, [0.1, 0.2])
    est.on_odometry(10.0, 3.0)
    out = est.on_joint_state(10.0, NAMES, [0.1, 0.2])  # a 10 s jump: re-initialised, steady at 3 m/s
    assert est.counters.reinitialisations == 1
    ref = stationary_covariance(build_linear_model(quarter_car, [0.1, 0.2]), 3.0)
    np.testing.assert_allclose(out.pose_covariance, in_ros_order(ref.tip_covariance_full[0]), rtol=1e-9,
                               atol=1e-9 * ref.tip_covariance_full[0].max())


def test_invalid_config_names_the_setting(quarter_car):
    with pytest.raises(EstimatorError, match="mode"):
        TipVarianceEstimator(quarter_car, EstimatorConfig(mode="fast"))
    with pytest.raises(EstimatorError, match="odom_timeout"):
        TipVarianceEstimator(quarter_car, EstimatorConfig(odom_timeout=-1.0))
    with pytest.raises(EstimatorError, match="speed_tolerance"):
        TipVarianceEstimator(quarter_car, EstimatorConfig(speed_tolerance=float("nan")))


@pytest.mark.parametrize("mode", ["transient", "stationary"])
def test_a_speed_within_the_tolerance_keeps_the_speed_in_use(half_car, mode):
    """Noisy odometry about 2 m/s, speeding up at 0.5 m/s^2 to 2.25 and on at that: with speed_tolerance the
    covariances are those of an estimator (no tolerance) fed the speeds in use the rule gives, written out here;
    without it they differ."""
    tol, rng = 0.01, np.random.default_rng(4)
    odometry = np.concatenate([np.full(40, 2.0), np.linspace(2.0, 2.25, 50), np.full(30, 2.25)])
    odometry += 0.004 * rng.standard_normal(odometry.size)
    in_use, expected = math.nan, []
    for v in odometry:
        if not abs(v - in_use) <= tol:
            in_use = v
        expected.append(in_use)
    assert 10 < len(set(expected)) < 60  # the noise now and then crosses it, the speeding up steadily
    tolerant = TipVarianceEstimator(half_car, EstimatorConfig(mode=mode, speed_tolerance=tol))
    reference = TipVarianceEstimator(half_car, EstimatorConfig(mode=mode))
    exact = TipVarianceEstimator(half_car, EstimatorConfig(mode=mode))
    differs = 0
    for k, (v, used) in enumerate(zip(odometry, expected)):
        t = 0.01 * k
        outs = []
        for est, speed in ((tolerant, v), (reference, used), (exact, v)):
            est.on_odometry(t, float(speed))
            outs.append(est.on_joint_state(t, NAMES, [0.4, 0.3]))
        got, ref, raw = outs
        assert got.speed == used
        np.testing.assert_array_equal(got.pose_covariance, ref.pose_covariance, err_msg=f"step {k}")
        np.testing.assert_array_equal(got.twist_covariance, ref.twist_covariance)
        differs += not np.array_equal(raw.pose_covariance, got.pose_covariance)
    assert differs > 60


def test_a_planar_model_sits_at_x_z_and_rot_y(half_car):
    # the planar chain's pose covariance against the planar formulation's (x, z, angle), placed in the ROS order
    est = TipVarianceEstimator(half_car, EstimatorConfig(mode="stationary"))
    est.on_odometry(0.0, 3.0)
    out = est.on_joint_state(0.0, NAMES, [0.4, 0.3])
    R = stationary_covariance(build_linear_model(half_car, [0.4, 0.3]), 3.0).tip_covariance_full[0]
    C = out.pose_covariance
    np.testing.assert_allclose(C, in_ros_order(R), rtol=1e-9, atol=1e-10 * R.max())
    assert np.abs(C[[1, 3, 5], :]).max() < 1e-12 * R.max() and np.abs(C[:, [1, 3, 5]]).max() < 1e-12 * R.max()
    assert np.all(np.linalg.eigvalsh(C) > -1e-15)


def test_stationary_mean_deflection_under_acceleration(quarter_car):
    # the stationary mode keeps the mean deflection per m/s^2; against K q = f_ax a solved here at each acceleration
    est = TipVarianceEstimator(quarter_car, EstimatorConfig(mode="stationary"))
    model = build_linear_model(quarter_car, [0.4, 0.3])
    for k, accel in enumerate((0.8, -1.7, 0.0, 2.5)):
        t = 1.0 + 0.01 * k
        est.on_odometry(t, 3.0)
        est.on_accel(t, accel)
        e = est.on_joint_state(t, NAMES, [0.4, 0.3])
        q = np.linalg.solve(model.stiffness, model.forward_accel_input[0] * accel)  # (one pose: K is (f, f))
        mean = in_ros_order(model.tip_jacobian[0] @ q)
        np.testing.assert_allclose(e.mean, mean, rtol=1e-9, atol=1e-12 * np.abs(mean).max())
        np.testing.assert_allclose(e.tip_position, e.nominal_tip[:3, 3] + mean[:3], rtol=1e-12)
        assert e.accel == accel


def test_sign_and_offset_map_joint_positions(quarter_car):
    from dataclasses import replace

    links = (replace(quarter_car.links[0], sign=-1.0, offset=0.5), quarter_car.links[1])
    spec = replace(quarter_car, links=links)
    est = TipVarianceEstimator(spec, EstimatorConfig(mode="stationary"))
    est.on_odometry(0.0, 1.0)
    out = est.on_joint_state(0.0, NAMES, [0.2, 0.3])
    np.testing.assert_allclose(out.theta, [0.2, 0.3])  # the JointState's positions; the chain turns them
    model = build_linear_model(spec, [-0.2 + 0.5, 0.3])  # the planar formulation at the model angles
    np.testing.assert_allclose(out.nominal_tip[[0, 2], 3], model.tip_position[0], rtol=1e-12)
    R = stationary_covariance(model, 1.0).tip_covariance_full[0]
    np.testing.assert_allclose(out.pose_covariance, in_ros_order(R), rtol=1e-9, atol=1e-10 * R.max())


def test_drive_against_monte_carlo(quarter_car):
    """Accelerate, cruise, brake: the estimate tracks the sample covariance of 2000 realisations."""
    rate = 50.0
    drive = simulate_drive(quarter_car, [0.0, 0.6], rate=rate, n_realisations=2000, seed=4,
                           profile=SpeedProfile(accel=1.0, cruise_speed=3.0, cruise_time=3.0))
    est = TipVarianceEstimator(quarter_car)
    worst = 0.0
    for k, t in enumerate(drive.times):
        est.on_odometry(t, drive.speed[k])  # the estimator steps at the mean of consecutive speeds
        out = est.on_joint_state(t, NAMES, [0.0, 0.6])
        assert not isinstance(out, Rejection)
        for i in (0, 2):  # x, z
            var = out.tip_covariance[i, i]
            if var > 1e-12:
                z = abs(drive.truth_covariance[k, i, i] - var) / (var * math.sqrt(2.0 / (drive.n_realisations - 1)))
                worst = max(worst, z)
    assert worst < 4.5


@pytest.mark.parametrize("model", ["half_car_two_link.yaml", "ur5e_husky.yaml"])
@pytest.mark.parametrize("mode", ["stationary", "transient"])
def test_the_deflection_of_each_measure_at_a_steady_speed_is_the_stationary_one(model, mode):
    """What the settled gate reads: sqrt of the major variance in each measure, and the mean deflection, against
    the stationary solution (the transient estimate starts from it and stays at a steady speed)."""
    from pathlib import Path

    from mobman_ros.core.analysis.decisions import major_sigma
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(Path(__file__).resolve().parents[2] / "config" / model)
    theta = [0.3, 0.5] if spec.n_links == 2 else [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
    est = TipVarianceEstimator(spec, EstimatorConfig(mode=mode))
    out = None
    for k in range(5):
        est.on_odometry(10.0 + 0.01 * k, 0.8)
        out = est.on_joint_state(10.0 + 0.01 * k, list(spec.joint_names), theta)
    assert not isinstance(out, Rejection)
    for measure in ("body", "level", "velocity"):
        sigma, mean = out.deflection(measure)
        assert sigma == pytest.approx(major_sigma(spec, theta, 0.8, measure), rel=1e-9), measure
        assert mean == pytest.approx(0.0, abs=1e-12)


def test_a_stamp_no_output_message_can_carry_is_dropped(quarter_car):
    """A joint state stamped at builtin_interfaces/Time's top (sec 2^31 - 1, nanosec 999999999: float seconds round
    it to 2^31) is a counted rejection, not an estimate whose messages cannot be written; the last stamp below it
    still gives messages that decode to it."""
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from mobman_ros import messages

    est = TipVarianceEstimator(quarter_car)
    below = 2 ** 31 - 2.5
    est.on_odometry(below, 2.0)
    ok = est.on_joint_state(below, NAMES, [0.1, 0.2])
    assert not isinstance(ok, Rejection)
    pose = deserialize_message(messages.estimate_payloads(ok, "base_footprint")[0], PoseWithCovarianceStamped)
    assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (2 ** 31 - 3, 500_000_000)
    top = 2 ** 31 - 1 + 999_999_999e-9
    est.on_odometry(top - 0.01, 2.0)
    out = est.on_joint_state(top, NAMES, [0.1, 0.2])
    assert isinstance(out, Rejection) and out.reason == "stamp beyond builtin_interfaces/Time"
    assert est.counters.rejected[("joint_states", "stamp beyond builtin_interfaces/Time")] == 1


def test_moments_are_reused_only_while_the_covariance_and_mean_stay(half_car):
    """Transient, the arm held at a steady speed (the propagator holds its stationary start): every estimate's
    moments are those of the propagator's covariance and mean of that moment, computed afresh here, through the
    held stretch (the moments reused), an acceleration that changes at that speed (the mean moves, the covariance
    stays), a new speed and a new pose."""
    from mobman_ros.core import kernels
    from mobman_ros.core.kernels import moments as M

    est = TipVarianceEstimator(half_car, EstimatorConfig(mode="transient"))
    accels = [None] * 50 + [0.3 * math.sin(0.1 * k) for k in range(1, 51)] + [None] * 100
    speeds = [2.0] * 100 + [2.2] * 50 + [2.2] * 50
    poses = [[0.1, 0.2]] * 150 + [[0.4, 0.2]] * 50
    held = []
    for k, (a, v, theta) in enumerate(zip(accels, speeds, poses)):
        t = 0.01 * k
        est.on_odometry(t, v)
        if a is not None:
            assert est.on_accel(t, a) is None
        out = est.on_joint_state(t, NAMES, theta)
        assert not isinstance(out, Rejection), out
        prop, model = est._core._prop, est._core._pose.model
        fresh = np.empty(M.TIP_MOMENTS_SIZE)
        kernels.tip_moments(prop.P, prop.mean, model.tip_jacobian, model.tip_jacobian_body, fresh)
        np.testing.assert_array_equal(out.moments, fresh, err_msg=f"joint state {k}")
        held.append((prop.P, prop.mean))
    assert all(P is held[0][0] for P, _ in held[:100]) and held[100][0] is not held[0][0]
    assert all(mean is held[0][1] for _, mean in held[:50]) and held[50][1] is not held[0][1]
    assert np.abs(held[99][1]).max() > 0.0  # the acceleration deflected it
