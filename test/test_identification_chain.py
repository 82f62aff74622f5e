"""Identification of URDF arms from shaker campaigns, end to end through real bags.

* A 7-joint arm (config/arm7_shaker.yaml) on a three-axis shaker: 8 poses x 2 frequencies x 3 axes, 8-s tests at
  200 Hz switched on abruptly, motion capture 30 um and 50 urad. The actual robot differs from the nominal by a
  few per cent in every joint's stiffness and damping.
* The bundled UR5e campaign (bags/ur5e_campaign.mcap, simulated on config/ur5e_shaker_actual.yaml).

The truth is the simulated robot's; held-out predictions are exact frequency responses of the actual robot at
poses, frequencies and axes no test used.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT, mcap_check, read_with_rosbags
from mobman_ros.core.dynamics.modes import natural_frequencies
from mobman_ros.core.dynamics.spatial import build_spatial_model
from mobman_ros.core.identification.identify import HarmonicTest, parameter_names, parameter_values, tip_amplitudes
from mobman_ros.core.identification.parameters import with_parameters
from mobman_ros.core.model.robot import load_any_model
from mobman_ros.identification import run
from mobman_ros.sim.campaign import CampaignTest, SensorNoise, simulate_campaign, write_campaign_bag

#: stiffness and damping deviations of the actual 7-joint arm from its nominal model
STIFFNESS_CHANGE = np.array([0.06, -0.04, 0.08, -0.05, 0.03, -0.07, 0.05])
DAMPING_CHANGE = np.array([0.1, -0.1, 0.05, 0.0, -0.05, 0.1, -0.1])
#: joint ranges the poses are drawn in (rad)
LOW = np.array([-2.8, -1.7, -2.8, -3.0, -2.8, 0.0, -2.8])
HIGH = np.array([2.8, 1.7, 2.8, -0.1, 2.8, 3.7, 2.8])


def arm7_actual(nominal):
    names = parameter_names(nominal)
    stiffness = [n for n in names if n.endswith(".stiffness")]
    damping = [n for n in names if n.endswith(".damping")]
    return with_parameters(nominal, stiffness + damping,
                           [*parameter_values(nominal, stiffness) * (1 + STIFFNESS_CHANGE),
                            *parameter_values(nominal, damping) * (1 + DAMPING_CHANGE)])


def planned(nominal, poses, axes="xyz"):
    """Two frequencies a pose: below its first nominal mode, and between its third and fourth (away from the
    closely spaced first modes, whose damping would otherwise dominate what the corrected model is unsure of)."""
    out = []
    for theta in poses:
        model = build_spatial_model(nominal, theta)
        wn = natural_frequencies(model.mass, model.stiffness)
        for omega in (0.6 * wn[0], math.sqrt(wn[2] * wn[3])):
            out += [CampaignTest(tuple(theta), float(omega), axis, 1.0) for axis in axes]
    return out


def held_out_error(corrected, actual, poses, frequencies_of):
    """RMS over held-out tests of |x_corrected - x_actual| / RMS |x_actual|: positions and rotations separately."""
    tests = [HarmonicTest(theta, w, axis, 1.0, np.zeros(6, complex), np.ones(6))
             for theta in poses for w in frequencies_of(theta) for axis in "xyz"]
    truth, predicted = tip_amplitudes(actual, tests), tip_amplitudes(corrected, tests)
    return [float(np.sqrt(np.mean(np.abs(predicted[:, rows] - truth[:, rows]) ** 2) /
                          np.mean(np.abs(truth[:, rows]) ** 2))) for rows in (slice(0, 3), slice(3, 6))]


@pytest.fixture(scope="module")
def arm7(tmp_path_factory):
    nominal = load_any_model(CONFIG / "arm7_shaker.yaml")
    actual = arm7_actual(nominal)
    poses = np.random.default_rng(1).uniform(LOW, HIGH, (8, 7))
    campaign = simulate_campaign(actual, planned(nominal, poses), rate=200.0, dwell=8.0,
                                 noise=SensorNoise(0.01, 1e-3, 30e-6, 50e-6), seed=3)
    bag = tmp_path_factory.mktemp("arm7") / "campaign.mcap"
    write_campaign_bag(bag, actual, campaign)
    return nominal, actual, run(bag, nominal)


def test_seven_joint_arm_stiffness_from_a_three_axis_shaker(arm7):
    nominal, actual, outcome = arm7
    result = outcome.result
    assert result is not None and result.converged, outcome.error
    assert len(outcome.records) == 48 and all(r.accepted and r.free_response_fitted for r in outcome.records)
    truth = parameter_values(actual, result.names)
    relative_se = result.std_error / result.estimate
    determined = result.identified & (relative_se < 0.004)
    stiffness = np.array([n.endswith(".stiffness") for n in result.names])
    # the campaign determines the stiffness of six joints to better than 0.4 % (reached: 0.04-0.11 %; the flange's,
    # turning a hand's small inertia about its own axis, to 1.9 %): each within 1 % of the actual robot
    assert determined[stiffness].sum() >= 6
    error = np.abs(result.estimate / truth - 1.0)
    assert np.all(error[determined & stiffness] < 0.01), dict(zip(result.names, error))
    # the rest: kept at nominal (reported not identified) or within their standard errors: 3.5 of them, which
    # all of eight honest errors meet with probability 0.996 (3 of them: 0.98)
    z = np.abs(result.estimate - truth) / result.std_error
    others = result.identified & ~determined
    assert np.all(z[others] < 3.5), dict(zip(np.array(result.names)[others], z[others]))
    assert not result.identified.all()  # the last joint's damping is out of reach of these tests
    # z of the identified: honest standard errors (the calibration over many campaigns is in test/core)
    assert np.mean(z[result.identified] ** 2) < 2.5


def test_seven_joint_corrected_model_predicts_held_out_tests(arm7):
    nominal, actual, outcome = arm7
    corrected = outcome.result.corrected(outcome.spec)
    poses = np.random.default_rng(2).uniform(LOW, HIGH, (12, 7))

    def frequencies(theta):  # other frequencies than the campaign's: 0.4 and 0.8 of the first mode, and above
        model = build_spatial_model(nominal, theta)
        wn = natural_frequencies(model.mass, model.stiffness)
        return (0.4 * wn[0], 0.8 * wn[0], math.sqrt(wn[2] * wn[3]))

    position, rotation = held_out_error(corrected, actual, poses, frequencies)
    assert position < 0.005 and rotation < 0.005, (position, rotation)
    # the nominal model was far off: the campaign is what made the prediction good
    assert min(held_out_error(nominal, actual, poses, frequencies)) > 0.02


@pytest.fixture(scope="module")
def ur5e_identified(tmp_path_factory):
    out = tmp_path_factory.mktemp("ur5e")
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.identify", str(ROOT / "bags" / "ur5e_campaign.mcap"),
                           "--model", "ur5e_shaker_nominal", "-o", str(out / "c.yaml"), "--json", str(out / "r.json"),
                           "--truth", "ur5e_shaker_actual"], capture_output=True, text=True, timeout=600, cwd=out)
    return proc, out


def test_bundled_ur5e_campaign(ur5e_identified):
    path = ROOT / "bags" / "ur5e_campaign.mcap"
    assert path.stat().st_size < 10_000_000
    mcap_check(path)
    recorded = read_with_rosbags(path)
    assert {len(recorded[t]) for t in ("/joint_states", "/base_imu", "/tip_pose")} == {24_000}
    proc, out = ur5e_identified
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "24 candidate test(s), 24 accepted" in proc.stdout
    report = json.loads((out / "r.json").read_text())
    actual = load_any_model("ur5e_shaker_actual")
    for name, p in report["parameters"].items():
        if p["identified"]:
            truth = float(parameter_values(actual, [name])[0])
            assert abs(p["estimate"] - truth) < 3.5 * p["std_error"], (name, p, truth)
        else:
            assert p["estimate"] == p["nominal"] and name in report["not_identified"]
    identified = [n for n, p in report["parameters"].items() if p["identified"]]
    assert {f"{j}.stiffness" for j in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                       "wrist_1_joint")} <= set(identified)
    # the corrected file: the same schema, its URDF found from where it was written, loadable by every tool
    corrected = yaml.safe_load((out / "c.yaml").read_text())
    assert set(corrected) == set(yaml.safe_load((CONFIG / "ur5e_shaker_nominal.yaml").read_text()))
    spec = load_any_model(out / "c.yaml")
    assert spec.joints[0].stiffness == pytest.approx(report["parameters"]["shoulder_pan_joint.stiffness"]["estimate"])
    assert all(t["required_dwell"] > 2.0 for t in report["tests"])


def test_plan_record_identify(tmp_path):
    """The workflow: plan a UR5e campaign (each test's dwell printed and written), simulate the plan as the
    recording, identify from it: every planned test found and accepted, the shoulder and elbow stiffness within
    their standard errors of the actual robot."""
    plan = tmp_path / "plan.yaml"
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.identify", "--model", "ur5e_shaker_nominal",
                           "--plan", "8", "--plan-max-frequency", "30", "--plan-output", str(plan)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines() if line.startswith("  ") and "," in line]
    assert len(rows) == 8
    assert all(float(r[1]) <= 30.0 and r[2] in ("x", "y", "z") and float(r[3]) >= 2.0 for r in rows)
    line = [l for l in proc.stdout.splitlines() if l.startswith("Id of the plan")][0]
    assert float(line.split()[4].rstrip(";")) > float(line.split()[-3])
    planned = yaml.safe_load(plan.read_text())["tests"]
    assert [round(t["frequency_hz"], 3) for t in planned] == [float(r[1]) for r in rows]
    bag = tmp_path / "planned.mcap"
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.simulate", "campaign", "ur5e_shaker_actual", "-o",
                           str(bag), "--tests", str(plan), "--rate", "100", "--tip-noise", "3e-5",
                           "--tip-angle-noise", "5e-5"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    outcome = run(bag, load_any_model("ur5e_shaker_nominal"))
    assert len(outcome.records) == 8 and all(r.accepted for r in outcome.records), [r.reason for r in outcome.records]
    assert [r.axis for r in outcome.records] == [t["axis"] for t in planned]
    result = outcome.result
    actual = load_any_model("ur5e_shaker_actual")
    for joint in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"):
        i = result.names.index(f"{joint}.stiffness")
        assert result.identified[i]
        truth = parameter_values(actual, [result.names[i]])[0]
        assert abs(result.estimate[i] - truth) < 3.5 * result.std_error[i], (joint, result.estimate[i], truth)


def test_a_rotating_shaker_is_read_from_the_gyro(tmp_path):
    """A table that rocks about roll, pitch and yaw: each test's axis and angular acceleration come from the IMU's
    rates (the tilt's gravity on the accelerometer does not mislead it), and the stiffness it determines lies
    within its standard errors of the actual robot."""
    nominal = load_any_model(CONFIG / "arm7_shaker.yaml")
    actual = arm7_actual(nominal)
    poses = np.random.default_rng(5).uniform(LOW, HIGH, (3, 7))
    tests = [CampaignTest(t.theta, t.omega, axis, 2.0) for t in planned(nominal, poses, axes="x")
             for axis in ("roll", "pitch", "yaw")]
    campaign = simulate_campaign(actual, tests, rate=200.0, dwell=8.0, noise=SensorNoise(0.01, 1e-3, 30e-6, 50e-6),
                                 seed=9)
    bag = tmp_path / "rocking.mcap"
    write_campaign_bag(bag, actual, campaign)
    outcome = run(bag, nominal)
    assert [r.axis for r in outcome.records] == [t.axis for t in tests]
    assert all(r.accepted for r in outcome.records)
    for r, t in zip(outcome.records, tests):
        assert abs(r.omega / t.omega - 1.0) < 1e-4
        assert abs(abs(r.base_amplitude) / t.amplitude - 1.0) < 0.01  # the rate's derivative: the acceleration
    result = outcome.result
    assert result.converged
    truth = parameter_values(actual, result.names)
    z = np.abs(result.estimate - truth) / result.std_error
    assert np.all(z[result.identified] < 3.5), dict(zip(result.names, z))
    stiffness = [i for i, n in enumerate(result.names) if n.endswith(".stiffness") and result.identified[i]]
    assert len(stiffness) >= 5


def test_a_payload_the_urdf_lacks_is_identified(tmp_path):
    """The 7-joint arm carries a 0.8 kg tool at (0.01, 0, 0.06) m in the tip frame; the nominal model guesses
    0.5 kg at (0, 0, 0.05). With --payload the campaign fits the tool's mass and centroid beside the joints: every
    identified parameter within its standard errors of the actual robot, the mass within 2 %; the corrected file
    carries the payload and loads as the actual robot does."""
    data = yaml.safe_load((CONFIG / "arm7_shaker.yaml").read_text())
    data["urdf"] = str(CONFIG / "arm7" / "arm7.urdf")
    data["payload"] = {"mass": 0.5, "com": [0.0, 0.0, 0.05]}
    (tmp_path / "nominal.yaml").write_text(yaml.safe_dump(data))
    nominal = load_any_model(tmp_path / "nominal.yaml")
    actual = with_parameters(arm7_actual(nominal), ["payload.mass", "payload.com_x", "payload.com_z"],
                             [0.8, 0.01, 0.06])
    poses = np.random.default_rng(1).uniform(LOW, HIGH, (8, 7))
    campaign = simulate_campaign(actual, planned(nominal, poses), rate=200.0, dwell=8.0,
                                 noise=SensorNoise(0.01, 1e-3, 30e-6, 50e-6), seed=4)
    bag = tmp_path / "tool.mcap"
    write_campaign_bag(bag, actual, campaign)
    out = tmp_path / "corrected.yaml"
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.identify", str(bag), "--model",
                           str(tmp_path / "nominal.yaml"), "--payload", "-o", str(out), "--json",
                           str(tmp_path / "r.json")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    params = report["parameters"]
    assert {"payload.mass", "payload.com_x", "payload.com_y", "payload.com_z"} <= set(params)
    for name, p in params.items():
        if p["identified"]:
            truth = float(parameter_values(actual, [name])[0])
            assert abs(p["estimate"] - truth) < 3.5 * p["std_error"], (name, p, truth)
    assert params["payload.mass"]["identified"] and abs(params["payload.mass"]["estimate"] / 0.8 - 1) < 0.02
    corrected = yaml.safe_load(out.read_text())
    assert corrected["payload"]["mass"] == pytest.approx(params["payload.mass"]["estimate"])
    assert load_any_model(out).payload.mass == pytest.approx(params["payload.mass"]["estimate"])


def test_a_campaign_in_big_endian_cdr_reads_as_the_same_recording(tmp_path):
    """A campaign's JointState, Imu and PoseStamped go through the hand-written decoders; the same messages in
    big-endian CDR (which those leave to the generic decoder) read as the same recording, and as rosbags reads
    the written bag, an independent reader."""
    from rosbags.typesys import Stores, get_typestore

    from mobman_ros.bag import BagReader, BagWriter
    from mobman_ros.identification import CampaignConfig, _read

    spec = load_any_model(CONFIG / "ur5e_shaker_actual.yaml")
    campaign = simulate_campaign(spec, [CampaignTest((0.0, -1.2, 1.5, -1.8, -1.5, 0.0), 40.0, "z", 1.0)],
                                 rate=100.0, dwell=1.0, move_time=0.5, seed=1)
    little, big = tmp_path / "little.mcap", tmp_path / "big.mcap"
    counts = write_campaign_bag(little, spec, campaign)
    store = get_typestore(Stores.ROS2_JAZZY)
    recorded = read_with_rosbags(little)
    with BagReader(little) as reader, BagWriter(big) as out:
        for raw in reader:
            message = store.deserialize_cdr(raw.data, raw.msgtype)
            out.add_topic(raw.topic, raw.msgtype)
            out.write_raw(raw.topic, bytes(store.serialize_cdr(message, raw.msgtype, little_endian=False)),
                          raw.log_time_ns)
    assert all(len(recorded[topic]) == n for topic, n in counts.items())
    fast, generic = (_read(path, spec, CampaignConfig())[0] for path in (little, big))
    for name in ("joint_t", "joints", "imu_t", "imu", "tip_t", "tip"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(generic, name), err_msg=name)
    assert fast.imu_frames == generic.imu_frames == {spec.chain.root} == fast.tip_frames
    _, tip = recorded["/tip_pose"][-1]
    assert fast.tip[-1].tolist() == [tip.pose.position.x, tip.pose.position.y, tip.pose.position.z,
                                     tip.pose.orientation.x, tip.pose.orientation.y, tip.pose.orientation.z,
                                     tip.pose.orientation.w]
    _, imu = recorded["/base_imu"][0]
    assert fast.imu[0].tolist() == [imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z,
                                    imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z]


def test_a_damaged_message_is_left_out_and_named(tmp_path):
    """A campaign bag with one message of each topic cut short: the recording is the rest, and the notes name what
    was left out, per topic, and why (no traceback out of mobman-identify)."""
    from mobman_ros.bag import BagReader, BagWriter
    from mobman_ros.identification import CampaignConfig, _read

    spec = load_any_model(CONFIG / "ur5e_shaker_actual.yaml")
    campaign = simulate_campaign(spec, [CampaignTest((0.0, -1.2, 1.5, -1.8, -1.5, 0.0), 40.0, "z", 1.0)],
                                 rate=100.0, dwell=1.0, move_time=0.5, seed=1)
    whole, damaged = tmp_path / "whole.mcap", tmp_path / "damaged.mcap"
    write_campaign_bag(whole, spec, campaign)
    with BagReader(whole) as reader, BagWriter(damaged) as out:
        for k, raw in enumerate(reader):  # (messages 30-32: one of each topic, written in turn)
            out.add_topic(raw.topic, raw.msgtype)
            out.write_raw(raw.topic, raw.data[:20] if k in (30, 31, 32) else raw.data, raw.log_time_ns)
    intact, _ = _read(whole, spec, CampaignConfig())
    rest, notes = _read(damaged, spec, CampaignConfig())
    for name in ("joint_t", "joints", "imu_t", "imu", "tip_t", "tip"):
        np.testing.assert_array_equal(getattr(rest, name), np.delete(getattr(intact, name), 10, axis=0),
                                      err_msg=name)
    assert sorted(note.split(":")[0] for note in notes) == ["/base_imu", "/joint_states", "/tip_pose"]
    assert all("1 undecodable message(s) left out" in note for note in notes), notes
