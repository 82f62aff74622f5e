"""Property-based: no input, however absurd, makes the estimator raise or publish an invalid covariance."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobman_ros.estimator import EstimatorConfig, Rejection, TipVarianceEstimator
from mobman_ros.estimator.online import CLOCK_JUMP_CONFIRM

NAMES = ["shoulder", "elbow"]

# every kind of float: ordinary, huge, tiny, subnormal, signed zeros, NaN and infinities
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e6, -1e6, 1e300, -1e300, 29.9, -29.9]))
PLAUSIBLE_SPEED = st.floats(min_value=-30.0, max_value=30.0)
ANGLE = st.one_of(st.floats(min_value=-7.0, max_value=7.0), ANY_FLOAT)
NAME = st.one_of(st.sampled_from(NAMES + ["gripper", ""]), st.text(max_size=8))


@st.composite
def events(draw):
    """A sequence of inputs: stamps mostly moving forward, with jumps, repeats and garbage."""
    t = draw(st.floats(min_value=0.0, max_value=1e9))
    out = []
    for _ in range(draw(st.integers(1, 40))):
        step = draw(st.one_of(st.sampled_from([0.01, 0.002, 0.0, -1.0]), st.floats(0.0, 5.0)))
        t = draw(st.one_of(st.just(t + step), ANY_FLOAT)) if math.isfinite(t) else draw(st.floats(0.0, 1e9))
        kind = draw(st.sampled_from(["odom", "odom", "joints", "joints", "joints", "accel"]))
        if kind == "odom":
            out.append(("odom", t, draw(st.one_of(PLAUSIBLE_SPEED, ANY_FLOAT))))
        elif kind == "accel":
            out.append(("accel", t, draw(st.one_of(st.floats(-20.0, 20.0), ANY_FLOAT))))
        elif draw(st.booleans()):
            out.append(("joints", t, NAMES, [draw(ANGLE), draw(ANGLE)]))
        else:
            names = draw(st.lists(NAME, max_size=5))
            out.append(("joints", t, names, draw(st.lists(ANGLE, min_size=0, max_size=6))))
    return out


def assert_valid(estimate):
    """Finite and positive semi-definite, checked with numpy's eigenvalues (not the estimator's own minors)."""
    covs = [estimate.tip_covariance, estimate.tip_velocity_covariance]
    scale = max(float(np.abs(c).max()) for c in covs)
    for cov in covs:
        assert np.isfinite(cov).all()
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() >= -1e-9 * scale
    assert np.isfinite(estimate.tip_position).all()
    assert np.isfinite(estimate.principal_variances).all() and estimate.principal_variances[1] >= -1e-9 * scale


def feed(est, seq):
    for event in seq:
        if event[0] == "odom":
            out = est.on_odometry(event[1], event[2])
            assert out is None or isinstance(out, Rejection)
        elif event[0] == "accel":
            out = est.on_accel(event[1], event[2])
            assert out is None or isinstance(out, Rejection)
        else:
            out = est.on_joint_state(event[1], event[2], event[3])
            if not isinstance(out, Rejection):
                assert_valid(out)
    c = est.counters
    for source in ("odometry", "accel", "joint_states"):  # every input is used, rejected or ignored, once
        rejected = sum(n for (s, _), n in c.rejected.items() if s == source)
        ignored = sum(n for (s, _), n in c.ignored.items() if s == source)
        assert c.received[source] == c.used[source] + rejected + ignored


@pytest.fixture(scope="module")
def spatial_full_car(tmp_path_factory, half_car):
    """The planar two-link arm as a URDF chain on a four-wheeled body (joints shoulder, elbow)."""
    from core.test_spatial import planar_arm_urdf, wheeled_model_file
    from mobman_ros.core.model.robot import parse_spatial_model

    path = tmp_path_factory.mktemp("spatial")
    corners = [{"x": x, "y": y, "stiffness": 4000.0, "damping": 150.0} for x in (0.6, -0.7) for y in (0.4, -0.4)]
    joints = {l.name: {"stiffness": l.stiffness, "damping": l.damping} for l in half_car.links}
    road = {"type": "exponential", "variance": 1e-4, "alpha": 0.45, "track_correlation": 0.5}
    body = {"mass": 40.0, "inertia": {"roll": 4.0, "pitch": 10.0}, "mount": {"xyz": [0.2, 0.1, 0.3]}}
    return parse_spatial_model(wheeled_model_file(path, planar_arm_urdf(half_car), joints, "mount", "tip", "full_car",
                                                  body, corners, road), path)


@pytest.fixture(scope="module")
def quarter_car_chain(quarter_car):
    """The planar quarter car as the chain model the node loads it into (a kept constant step, a direct solve)."""
    from mobman_ros.core.model.robot import planar_as_chain

    return planar_as_chain(quarter_car)


@pytest.fixture(scope="module")
def nonwheeled_chain(nonwheeled):
    from mobman_ros.core.model.robot import planar_as_chain

    return planar_as_chain(nonwheeled)


@pytest.mark.parametrize("mode", ["transient", "stationary"])
@pytest.mark.parametrize("model", ["quarter_car", "half_car", "nonwheeled", "spatial_full_car", "quarter_car_chain",
                                   "nonwheeled_chain"])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seq=events())
def test_any_input_sequence_is_survived(request, model, mode, seq):
    feed(TipVarianceEstimator(request.getfixturevalue(model), EstimatorConfig(mode=mode)), seq)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(speeds=st.lists(PLAUSIBLE_SPEED, min_size=2, max_size=30), theta=st.lists(st.floats(-7.0, 7.0),
                                                                                 min_size=2, max_size=2))
def test_every_speed_in_range_is_answered(half_car, speeds, theta):
    """Within the physical range (and a 0.5 s odometry step, so no speed change is refused) every input counts."""
    est = TipVarianceEstimator(half_car, EstimatorConfig(max_accel=1e9))
    for k, v in enumerate(speeds):
        assert est.on_odometry(0.5 * k, v) is None
        out = est.on_joint_state(0.5 * k, NAMES, theta)
        assert not isinstance(out, Rejection), out
        assert_valid(out)


@pytest.mark.parametrize("speed,reason", [(1e6, "speed beyond max_speed (30 m/s)"),
                                          (-31.0, "speed beyond max_speed (30 m/s)"),
                                          (1e300, "speed beyond max_speed (30 m/s)")])
def test_speed_out_of_range_is_rejected(quarter_car, speed, reason):
    est = TipVarianceEstimator(quarter_car)
    assert est.on_odometry(0.0, 2.0) is None
    assert est.on_odometry(0.01, speed).reason == reason
    assert not isinstance(est.on_joint_state(0.01, NAMES, [0.1, 0.2]), Rejection)  # on the last good speed


def test_limits_come_from_the_settings_the_model_or_the_default(quarter_car):
    from mobman_ros.core.model.spec import model_to_dict, parse_model

    data = model_to_dict(quarter_car)
    data["limits"] = {"max_speed": 5.0, "max_accel": 2.0}
    limited = parse_model(data)
    assert model_to_dict(limited)["limits"] == {"max_speed": 5.0, "max_accel": 2.0}
    est = TipVarianceEstimator(limited)
    assert est.on_odometry(0.0, 5.5).reason == "speed beyond max_speed (5 m/s)"
    assert est.on_odometry(0.0, 4.0) is None
    assert est.on_odometry(0.1, 4.5).reason == "speed change beyond max_accel (2 m/s^2)"
    assert est.on_odometry(0.3, 4.5) is None  # 1.67 m/s^2 from the last accepted sample
    assert est.on_accel(0.3, -2.5).reason == "acceleration beyond max_accel (2 m/s^2)"
    est = TipVarianceEstimator(limited, EstimatorConfig(max_speed=10.0))
    assert est.on_odometry(0.0, 5.5) is None
    est = TipVarianceEstimator(quarter_car)
    assert est.on_odometry(0.0, 30.0) is None and est.on_odometry(1.0, 30.5) is not None
    data["limits"] = {"max_accel": 2.0}  # the other limit keeps its default
    est = TipVarianceEstimator(parse_model(data))
    assert est.on_odometry(0.0, 29.0) is None and est.on_odometry(1.0, 30.5) is not None


def test_position_out_of_range_is_rejected(quarter_car):
    est = TipVarianceEstimator(quarter_car)
    est.on_odometry(0.0, 2.0)
    assert est.on_joint_state(0.0, NAMES, [0.1, 1e300]).reason == "position of 'elbow' beyond +-10000 rad"


def test_a_stray_stamp_far_ahead_does_not_lock_the_inputs_out(quarter_car):
    """A pair of stamps far ahead is taken; the real timeline is refused until confirmed, then answered again."""
    est = TipVarianceEstimator(quarter_car)
    for k in range(3):
        est.on_odometry(0.01 * k, 2.0)
        assert not isinstance(est.on_joint_state(0.01 * k, NAMES, [0.1, 0.2]), Rejection)
    est.on_odometry(1e9, 2.0)
    assert not isinstance(est.on_joint_state(1e9, NAMES, [0.1, 0.2]), Rejection)
    answered = []
    for k in range(3, 3 + 2 * CLOCK_JUMP_CONFIRM):
        est.on_odometry(0.01 * k, 2.0)
        answered.append(not isinstance(est.on_joint_state(0.01 * k, NAMES, [0.1, 0.2]), Rejection))
    assert answered == [False] * (CLOCK_JUMP_CONFIRM - 1) + [True] * (CLOCK_JUMP_CONFIRM + 1)
    for source in ("odometry", "joint_states"):
        assert est.counters.rejected[(source, "stamp not after the previous one")] == CLOCK_JUMP_CONFIRM - 1
    # one stray stamp behind is refused, and the timeline goes on
    assert est.on_joint_state(0.05, NAMES, [0.1, 0.2]).reason == "stamp not after the previous one"
    est.on_odometry(0.14, 2.0)
    assert not isinstance(est.on_joint_state(0.14, NAMES, [0.1, 0.2]), Rejection)


def test_an_impossible_model_is_a_counted_rejection(nonwheeled):
    """An undamped arm has no stationary covariance: each joint state is refused with the reason, none raises."""
    from mobman_ros.core.model.spec import model_to_dict, parse_model

    data = model_to_dict(nonwheeled)
    for link in data["links"]:
        link["damping"] = 0.0
    est = TipVarianceEstimator(parse_model(data), EstimatorConfig(mode="stationary"))
    for k in range(3):
        out = est.on_joint_state(0.01 * k, NAMES, [0.1, 0.2])
        assert isinstance(out, Rejection) and out.reason.startswith("model: ") and "undamped" in out.reason
    assert est.counters.rejected[("joint_states", out.reason)] == 3


def test_skipped_inputs_are_counted_once(quarter_car):
    """An input never given to the estimator is received and rejected; one it had counted is rejected only."""
    est = TipVarianceEstimator(quarter_car)
    est.on_skipped("joint_states", "superseded")
    est.counters.received["accel"] += 1  # what on_accel counts on entry, before a failure part-way through
    est.on_skipped("accel", "internal error: KeyError", counted=True)
    c = est.counters
    assert (c.received["joint_states"], c.rejected[("joint_states", "superseded")]) == (1, 1)
    assert (c.received["accel"], c.used["accel"], c.rejected[("accel", "internal error: KeyError")]) == (1, 0, 1)
