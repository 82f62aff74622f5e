"""OutputStage: which messages an estimate or a tick of time produces, and the input rates it reports."""

import math

import numpy as np
import pytest

from mobman_ros import messages
from mobman_ros.estimator import TipVarianceEstimator
from mobman_ros.outputs import OutputConfig, OutputStage


def test_rates_over_the_last_second():
    stage = OutputStage(OutputConfig())
    for k in range(300):  # 3 s at 100 Hz, and odometry at 20 Hz
        stage.note_input("joint_states", 10.0 + 0.01 * k)
        if k % 5 == 0:
            stage.note_input("odometry", 10.0 + 0.01 * k)
    rates = stage.rates()
    assert rates["joint_states"] == pytest.approx(100.0, rel=1e-9)
    assert rates["odometry"] == pytest.approx(20.0, rel=1e-9)
    # only about a second of stamps is kept once read
    assert len(stage._stamps["joint_states"]) == 101


def test_rates_survive_bad_stamps_and_stay_bounded():
    stage = OutputStage(OutputConfig())
    stage.note_input("joint_states", math.nan)
    assert stage.rates()["joint_states"] == 0.0
    assert stage.rates()["joint_states"] == 0.0  # an emptied window is read again without error
    for k in range(20000):  # never read for 40 s at 500 Hz: the window is trimmed as it grows
        stage.note_input("joint_states", 0.002 * k)
    assert len(stage._stamps["joint_states"]) <= 4097
    assert stage.rates()["joint_states"] == pytest.approx(500.0, rel=1e-6)


@pytest.mark.parametrize("rate,expected", [(10.0, 10), (0.0, 100), (2.0, 2)])
def test_markers_at_most_at_their_rate(quarter_car, rate, expected):
    # one second of estimates at 100 Hz: markers with the first estimate, then at the rate
    est = TipVarianceEstimator(quarter_car)
    estimates = []
    for k in range(100):
        est.on_odometry(5.0 + 0.01 * k, 1.0)
        estimates.append(est.on_joint_state(5.0 + 0.01 * k, ["shoulder", "elbow"], [0.2, 0.4]))
    single = OutputStage(OutputConfig(marker_rate=rate))
    out_single = [single.on_estimate(e) for e in estimates]
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)  # each estimate's pose, read by a decoder of another library
    for e, items in zip(estimates, out_single):
        topic, msgtype, data = items[0]
        pose = store.deserialize_cdr(data, msgtype)
        assert topic == "/tip_variance/pose" and pose.header.frame_id == "base_footprint"
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == messages.stamp_parts(e.stamp)
        assert pose.pose.covariance.tobytes() == e.pose_covariance.ravel().tobytes()
    marker_stamps = [e.stamp for e, items in zip(estimates, out_single) if len(items) == 4]
    assert len(marker_stamps) == expected and marker_stamps[0] == estimates[0].stamp
    assert all(len(items) in (3, 4) for items in out_single)
    assert np.all(np.diff(marker_stamps) >= 1.0 / max(rate, 100.0) - 1e-9)


def test_diagnostics_say_how_things_stand_now_and_count_the_whole_run(quarter_car):
    """The level follows the inputs since the last report (a drop before the odometry came is no WARN for ever);
    the values count every input of the run: received = used + dropped + ignored."""
    est = TipVarianceEstimator(quarter_car)
    stage = OutputStage(OutputConfig(diagnostics_period=1.0))

    def report(now):
        (topic, msgtype, msg), = stage.on_time(now, est.counters)
        status = msg["status"][0]
        return status["level"], status["message"], {v["key"]: v["value"] for v in status["values"]}

    est.on_joint_state(0.0, ["shoulder", "elbow"], [0.2, 0.4])  # no odometry yet: dropped
    level, message, values = report(0.0)
    assert (level, message) == (1, "1 input(s) dropped since the last report (1 in all); regime waiting for input")
    for k in range(1, 100):
        est.on_odometry(0.01 * k, 1.0)
        est.on_joint_state(0.01 * k, ["shoulder", "elbow"], [0.2, 0.4])
        est.on_joint_state(0.01 * k + 0.005, ["left_wheel", "right_wheel"], [1.0, 2.0])  # another publisher's
    stage.note_estimate(est.last_estimate)
    level, message, values = report(1.0)
    assert (level, message) == (0, "publishing, regime stationary (1 input(s) dropped before)")
    assert values["received_joint_states"] == "199" and values["used_joint_states"] == "99"
    assert values["dropped_joint_states: no odometry yet"] == "1"
    assert values["ignored_joint_states: none of the model's joints"] == "99"
    for k in range(100, 150):  # only the other publisher's: nothing this model can answer
        est.on_joint_state(0.01 * k, ["left_wheel", "right_wheel"], [1.0, 2.0])
    level, message, values = report(2.0)
    assert (level, message) == (1, "no estimate: the joint states carry none of the model's joints")
    assert values["ignored_joint_states: none of the model's joints"] == "149"
    assert stage.on_time(2.5, est.counters) == []  # not due yet
