"""The tip_variance node as a real process over DDS, compared with the core."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG, holds
from planar_reference.builder import build_linear_model
from planar_reference.covariance import stationary_covariance
from mobman_ros.core.model.spec import load_model
from planar_reference.transient import TransientPropagator
from mobman_ros.messages import ROS_COVARIANCE_INDEX, ROS_COVARIANCE_SIGN

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import NAMES, THETA, answered, joint_state_counts, send  # noqa: E402

QC = str(CONFIG / "quarter_car_two_link.yaml")
HC = str(CONFIG / "half_car_two_link.yaml")


def planar(cov6):
    """The planar block, taken out with the signs of MODEL.md section 2 written out here (not the product's helper)."""
    C = np.array(cov6).reshape(6, 6)
    idx = ROS_COVARIANCE_INDEX
    return C[np.ix_(idx, idx)] * np.outer(ROS_COVARIANCE_SIGN, ROS_COVARIANCE_SIGN)


def by_stamp(peer):
    return {round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 6): m for m in peer.poses}


def drive(peer, times, speeds):
    for t, v in zip(times, speeds):
        answered(peer, t, v)


@pytest.mark.parametrize("model,speed,executor", [(QC, 4.0, "events"), (HC, 3.0, "events"), (QC, 0.0, "events"),
                                                   (QC, 4.0, "single")])
def test_stationary_mode_equals_the_core(ros, model, speed, executor):
    proc, peer = ros(model_file=model, mode="stationary", executor=executor)
    peer.wait_for_node()
    times = 100.0 + 0.01 * np.arange(20)
    drive(peer, times, [speed] * 20)
    assert peer.wait_for(lambda: len(peer.poses) >= 20), f"got {len(peer.poses)} poses"
    ref = stationary_covariance(build_linear_model(load_model(model), THETA), speed).tip_covariance_full[0]
    for msg in peer.poses:
        np.testing.assert_allclose(planar(msg.pose.covariance), ref, rtol=1e-9, atol=1e-15)
        assert msg.header.frame_id == "base_footprint"
    def regime():
        for d in reversed(peer.diagnostics):
            values = {v.key: v.value for v in d.status[0].values}
            if int(values["published"]) > 0:
                return values["regime"]
        return None

    assert peer.wait_for(lambda: regime() is not None, 5)
    assert regime() == ("at rest" if speed == 0 else "stationary")


def test_transient_accelerating_start_equals_the_propagator(ros):
    spec = load_model(QC)
    proc, peer = ros(model_file=QC, accel_time_constant=0.0)
    peer.wait_for_node()
    dt, accel = 0.01, 1.0
    times = 200.0 + dt * np.arange(150)
    speeds = accel * (times - times[0])
    # lockstep: each odometry sample lands before its joint state, each pose returns before the next step
    for k, (t, v) in enumerate(zip(times, speeds)):
        send(peer, t, v)
        assert peer.wait_for(lambda: len(peer.poses) >= k + 1, 5), f"no pose for step {k}"
    got = by_stamp(peer)
    # the core alone: start at rest; each step at the newest pose, the mean of the speeds at its ends
    # and the (differenced) acceleration
    prop = TransientPropagator(spec)
    prop.initialize(THETA, 0.0)
    for k, t in enumerate(times):
        if k:
            prop.step(dt, THETA, 0.5 * (speeds[k] + speeds[k - 1]), (speeds[k] - speeds[k - 1]) / dt)
        msg = got[round(t, 6)]
        np.testing.assert_allclose(planar(msg.pose.covariance), prop.result().tip_covariance_full[0],
                                   rtol=1e-7, atol=1e-14)
        nominal = build_linear_model(spec, THETA).tip_position[0]
        mean = prop.mean_tip()
        assert msg.pose.pose.position.x == pytest.approx(nominal[0] + mean[0], abs=1e-12)
        assert msg.pose.pose.position.z == pytest.approx(nominal[1] + mean[1], abs=1e-12)


def test_bad_messages_are_dropped_counted_and_survived(ros):
    proc, peer = ros(model_file=QC, diagnostics_period=0.2)
    peer.wait_for_node()
    t = 300.0
    send(peer, t, 2.0)
    bad = [(["shoulder", "elbow", "shoulder"], [0.1, 0.2, 0.3]), (NAMES, [0.1, float("nan")]), (NAMES, [0.1])]
    for k, (names, pos) in enumerate(bad):
        send(peer, t + 0.01 * (k + 1), 2.0, names, pos)
    peer.send_joints(t + 5.0, ["shoulder", "wrist"], THETA)  # the elbow not named within joint_timeout of it
    peer.send_joints(t - 5.0, NAMES, THETA)  # stamp going backwards
    from rclpy.serialization import serialize_message

    good = peer.JointState(name=NAMES, position=THETA)
    peer.js.publish(serialize_message(good)[:20])  # bytes that are not a JointState: cut short
    peer.odom.publish(b"\x00\x01\x00\x00" + b"\xff" * 7)  # nor an Odometry
    peer.spin(0.05)
    send(peer, t + 0.1, 2.0)  # still alive
    assert peer.wait_for(lambda: len(peer.poses) >= 2), f"got {len(peer.poses)} poses"
    assert proc.poll() is None, "the node died"

    def dropped():
        if not peer.diagnostics:
            return 0
        values = {v.key: v.value for v in peer.diagnostics[-1].status[0].values}
        return sum(int(v) for k, v in values.items() if k.startswith("dropped_joint_states"))

    assert peer.wait_for(lambda: dropped() == 6, 5), f"dropped {dropped()}"
    keys = {v.key for v in peer.diagnostics[-1].status[0].values}
    assert any("missing joint 'elbow'" in k for k in keys)
    assert any("stamp not after the previous one" in k for k in keys)
    assert {"dropped_joint_states: not a decodable CDR message",
            "dropped_odometry: not a decodable CDR message"} <= keys, sorted(keys)


def test_silence_is_reported_stale(ros):
    proc, peer = ros(model_file=QC, diagnostics_period=0.2, joint_timeout=0.3)
    peer.wait_for_node()
    send(peer, 400.0, 1.0)
    assert peer.wait_for(lambda: len(peer.poses) >= 1)
    n = len(peer.poses)
    peer.spin(1.0)
    assert len(peer.poses) == n  # nothing new, nothing stale published
    last = peer.diagnostics[-1].status[0]
    assert "stale" in last.message and last.level == b"\x01"
    assert peer.markers, "the latched markers reach a late subscriber"


def run_to_exit(tmp_path, **params):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ros_peer import DOMAINS, start_node

    proc = start_node(tmp_path, next(DOMAINS), **params)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the node kept running with a bad configuration")
    return proc.returncode, err


def test_bad_model_refuses_to_start(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(open(QC).read().replace("stiffness: 8000.0", "stiffness: -1.0"))
    code, err = run_to_exit(tmp_path, model_file=str(bad))
    assert code != 0 and "suspensions[0].stiffness" in err and "> 0" in err and "Traceback" not in err


UR5E_THETA = [0.4, -1.2, 1.6, -1.9, -1.57, 0.0]


def test_a_chain_model_takes_its_urdf_from_robot_description(ros, tmp_path):
    """The bundled UR5e base model without its urdf key: the node starts, warns and publishes nothing until the
    URDF arrives on /robot_description (published after the node started, transient local as
    robot_state_publisher does; a broken one first, which it reports and waits on), then answers JointState with extra joints with the core's 6 x 6 covariance,
    an ellipsoid marker and the 3 principal variances; a joint state without a chain joint is a counted rejection."""
    import yaml
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from mobman_ros.core.dynamics.spatial import spatial_stationary_covariance
    from mobman_ros.core.model.robot import load_any_model, parse_spatial_model
    from mobman_ros.core.model.spec import read_model_file

    data = read_model_file(CONFIG / "ur5e_husky.yaml")
    del data["urdf"]
    (tmp_path / "ur5e_no_urdf.yaml").write_text(yaml.safe_dump(data))
    ref_spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    assert parse_spatial_model(data, tmp_path, (CONFIG / "ur5e" / "ur5e.urdf").read_text()).joint_names \
        == ref_spec.joint_names
    proc, peer = ros(model_file=str(tmp_path / "ur5e_no_urdf.yaml"), mode="stationary")
    peer.wait_for_node()
    names = ["gripper_finger"] + list(ref_spec.joint_names) + ["camera_pan"]  # extra joints, other order
    positions = [0.01] + UR5E_THETA + [0.3]
    send(peer, 50.0, 0.6, names, positions)

    def warned():
        return any(s.level == b"\x01" and "waiting for robot_description" in s.message
                   for d in peer.diagnostics for s in d.status)
    assert peer.wait_for(warned, 10), f"no WARN while the URDF is missing: {peer.diagnostics[-1:]}"
    assert not peer.poses
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    description = peer.node.create_publisher(String, "/robot_description", qos)
    description.publish(String(data="<robot name='broken'>"))  # a description the model cannot use

    def rejected():
        return any(s.level == b"\x01" and "robot_description rejected" in s.message and "does not parse" in s.message
                   for d in peer.diagnostics for s in d.status)
    assert peer.wait_for(rejected, 10), f"a bad URDF was not reported: {peer.diagnostics[-1:]}"
    assert not peer.poses and proc.poll() is None
    description.publish(String(data=(CONFIG / "ur5e" / "ur5e.urdf").read_text()))
    times = 51.0 + 0.01 * np.arange(1, 11)

    def first_answer():
        send(peer, float(times[0]), 0.6, names, positions)
        return len(peer.poses) > 0
    assert peer.wait_for(first_answer, 30), "no pose after the URDF arrived"
    peer.poses.clear()
    for t in times[1:]:
        answered(peer, float(t), 0.6, names, positions)
    send(peer, 52.0, 0.6, names[2:], positions[2:])  # the shoulder pan joint is missing
    assert peer.wait_for(lambda: len(peer.poses) >= 9)
    ref = spatial_stationary_covariance(ref_spec, UR5E_THETA, 0.6)
    for msg in peer.poses:
        np.testing.assert_allclose(np.reshape(msg.pose.covariance, (6, 6)), ref.tip_pose_covariance, rtol=1e-9,
                                   atol=1e-12 * np.abs(ref.tip_pose_covariance).max())
    np.testing.assert_allclose([peer.principal[-1].vector.x, peer.principal[-1].vector.y,
                                peer.principal[-1].vector.z], ref.principal.variances, rtol=1e-9)
    assert peer.wait_for(lambda: peer.markers and any(m.type == 2 for m in peer.markers[-1].markers))
    sphere = next(m for m in peer.markers[-1].markers if m.type == 2)
    semi = np.sort([sphere.scale.x, sphere.scale.y, sphere.scale.z])[::-1] / 2  # k sigma times the exaggeration
    np.testing.assert_allclose(semi, 3.0 * 10.0 * np.sqrt(ref.principal.variances), rtol=1e-6)

    def dropped_missing():
        for d in reversed(peer.diagnostics):
            values = {v.key: v.value for v in d.status[0].values}
            if values.get("dropped_joint_states: missing joint 'shoulder_pan_joint'") == "1":
                return values
        return None
    assert peer.wait_for(lambda: dropped_missing() is not None, 10)
    values = dropped_missing()
    assert int(values["dropped_joint_states: waiting for robot_description"]) >= 1
    assert proc.poll() is None


@pytest.mark.parametrize("params,message", [
    ({}, "model_file: required"),
    ({"model_file": "nonexistent.yaml"}, "neither a file nor a bundled config"),
    ({"model_file": QC, "mode": "fast"}, "mode: must be"),
    ({"model_file": QC, "executor": "multi"}, "executor: must be one of events, single"),
    ({"model_file": QC, "stamp_source": "arrival"}, "stamp_source: must be one of header, receive"),
    ({"model_file": QC, "sigma_scale": -1.0}, "sigma_scale: must be within [0.1, 100.0]"),
    ({"model_file": QC, "joint_backlog": 0}, "joint_backlog: must be within [1, 1000]"),
    ({"model_file": QC, "joint_backlog": 2.5}, "joint_backlog: must be an integer, as its default 4"),
])
def test_bad_parameters_refuse_to_start(tmp_path, params, message):
    code, err = run_to_exit(tmp_path, **params)
    assert code != 0 and message in err and "Traceback" not in err


def test_bundled_model_name_resolves(ros):
    proc, peer = ros(model_file="half_car_two_link.yaml", mode="stationary")
    peer.wait_for_node()
    send(peer, 500.0, 2.0)
    assert peer.wait_for(lambda: len(peer.poses) >= 1)


def test_runtime_parameter_changes(ros, tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    proc, peer = ros(model_file=QC)
    peer.wait_for_node()
    client = peer.node.create_client(SetParameters, "/tip_variance/set_parameters")
    assert client.wait_for_service(timeout_sec=10)

    def set_param(name, value):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
        assert peer.wait_for(future.done, 10)
        return future.result().results[0]

    refused = set_param("mode", "stationary")
    assert not refused.successful and "restart" in refused.reason
    other = set_param("model_file", str(CONFIG / "nonwheeled_two_link.yaml"))
    assert not other.successful and "quarter_car" in other.reason
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: quarter_car\n")
    broken = set_param("model_file", str(bad))
    assert not broken.successful and "links" in broken.reason
    assert set_param("model_file", QC).successful  # the same kind and joints: accepted
    send(peer, 700.0, 2.0)
    assert peer.wait_for(lambda: len(peer.poses) >= 1), "still publishing after the swap"


def test_the_speed_limit_follows_the_pose_and_the_tolerance(ros):
    """~/speed_limit (Float64, transient local): the core's limit for the pose the joint states report, recomputed
    when the arm moves and at once when the tolerance is changed at run time; in /diagnostics too."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Float64

    from mobman_ros.core.analysis.decisions import speed_limit

    proc, peer = ros(model_file=QC, mode="stationary", tolerance=0.02, speed_limit_period=0.2)
    limits = []
    peer.node.create_subscription(Float64, "/tip_variance/speed_limit", lambda m: limits.append(m.data),
                                  QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    peer.wait_for_node()
    spec = load_model(QC)

    def hold(theta, t0):
        for k in range(10):
            send(peer, t0 + 0.01 * k, 2.0, positions=theta)
        peer.spin(0.3)

    hold(THETA, 300.0)
    expected = speed_limit(spec, THETA, 0.02).speed_limit
    assert peer.wait_for(lambda: limits and limits[-1] == pytest.approx(expected, rel=1e-12), 15), (limits, expected)
    moved = [THETA[0] + 0.4, THETA[1]]
    hold(moved, 310.0)
    expected = speed_limit(spec, moved, 0.02).speed_limit
    assert peer.wait_for(lambda: limits[-1] == pytest.approx(expected, rel=1e-12), 15), (limits, expected)
    client = peer.node.create_client(SetParameters, "/tip_variance/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.01)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name="tolerance", value=value)]))
    assert peer.wait_for(future.done, 10) and future.result().results[0].successful
    expected = speed_limit(spec, moved, 0.01).speed_limit
    assert peer.wait_for(lambda: limits[-1] == pytest.approx(expected, rel=1e-12), 15), (limits, expected)

    def reported():
        for d in reversed(peer.diagnostics):
            values = {v.key: v.value for v in d.status[0].values}
            if values.get("speed_limit", "").endswith("m/s"):
                return values["speed_limit"]
        return None
    assert peer.wait_for(lambda: reported() == f"{expected:.4g} m/s", 10), reported()
    for name, bad in (("tolerance", -0.01), ("sigma_level", 0.0)):  # outside the parameters' ranges: refused
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=bad)
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
        assert peer.wait_for(future.done, 10) and not future.result().results[0].successful, name
    hold(moved, 320.0)
    assert limits[-1] == pytest.approx(expected, rel=1e-12)
    assert proc.poll() is None


def test_settled_flips_as_the_vibration_decays_after_stopping(ros):
    """~/settled (Bool, transient local): false while driving at 2 m/s, true once the body-measure 2-sigma
    deflection and the mean have stayed below 90 % of the tolerance for the dwell time after the stop; when that
    happens is worked out here from the core propagator, stepped as the estimator steps it."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Bool, Float64

    spec = load_model(QC)
    dt, k_sigma, dwell, band = 0.02, 2.0, 0.2, 0.9
    speeds = np.concatenate([np.full(40, 2.0), 2.0 - 4.0 * dt * np.arange(1, 26), np.zeros(60)])
    times = 400.0 + dt * np.arange(speeds.size)
    # the core alone: the body measure's k sigma and mean at each joint state
    model = build_linear_model(spec, THETA)
    Jb = model.tip_jacobian_body[0][:2]
    f = Jb.shape[1]
    prop = TransientPropagator(spec)
    prop.initialize(THETA, speeds[0])
    worst = []
    for k in range(speeds.size):
        if k:
            prop.step(dt, THETA, 0.5 * (speeds[k] + speeds[k - 1]), (speeds[k] - speeds[k - 1]) / dt)
        sigma = np.sqrt(np.linalg.eigvalsh(Jb @ prop.P[:f, :f] @ Jb.T)[-1])
        worst.append(max(k_sigma * sigma, np.linalg.norm(Jb @ prop.mean[:f])))
    tolerance = 0.3 * worst[30]  # exceeded while driving, met long after the stop
    below = [w <= band * tolerance for w in worst]
    start = next(k for k in range(len(below)) if all(below[k:]))
    flip = next(k for k in range(start, len(below)) if times[k] - times[start] >= dwell - 1e-9)

    proc, peer = ros(model_file=QC, accel_time_constant=0.0, tolerance=float(tolerance), sigma_level=k_sigma,
                     settled_dwell=dwell, settled_hysteresis=1.0 - band, measure="body")
    states = []  # (settled, poses received when it arrived)
    peer.node.create_subscription(Bool, "/tip_variance/settled", lambda m: states.append((m.data, len(peer.poses))),
                                  QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    peer.wait_for_node()
    for k, (t, v) in enumerate(zip(times, speeds)):
        send(peer, t, v)
        assert peer.wait_for(lambda: len(peer.poses) >= k + 1, 5), f"no pose for step {k}"
    peer.spin(0.3)
    assert states and states[0][0] is False, states
    flips = [count for (value, count) in states if value]
    assert len(flips) == 1, states
    # published with the pose of joint state `flip` (index flip, so flip + 1 poses), give or take one in transit
    assert flip <= flips[0] <= flip + 2, (flips, flip)
    assert states[-1][0] is True

    def reported():
        return {v.key: v.value for v in peer.diagnostics[-1].status[0].values}["settled"] if peer.diagnostics else ""

    assert peer.wait_for(lambda: reported().startswith("yes"), 5), reported()
    labels = [m.text for arr in peer.markers for m in arr.markers if m.text]
    assert any(text.endswith(", not settled") for text in labels), labels[:3]
    # the label's second line names the speed limit once one is computed (on the node's worker, every
    # speed_limit_period), "not computed yet" before: a fresh marker after the first limit names it
    limits = []
    peer.node.create_subscription(Float64, "/tip_variance/speed_limit", lambda m: limits.append(m.data),
                                  QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert peer.wait_for(lambda: limits, 10), "no speed limit published"
    assert all("\nspeed limit " in text for text in labels) and all(
        text.split("\nspeed limit ")[1].startswith(("not computed yet", "not limited", *"0123456789"))
        for text in labels), labels
    count = len(peer.markers)
    for k in range(1, 8):  # at rest, still settled: the markers' rate lets one through within these
        answered(peer, times[-1] + dt * k, 0.0)
    assert peer.wait_for(lambda: len(peer.markers) > count, 5)
    label = [m.text for m in peer.markers[-1].markers if m.text][-1]
    assert label.endswith(" m/s, settled") and "\nspeed limit " in label, label
    assert proc.poll() is None


def test_the_road_estimated_from_the_imu_scales_what_is_published(ros):
    """A drive on a road 4x as rough as the model file says, its body IMU fed with the other inputs: once the
    node has estimated the road (on its worker, from 40 s of IMU), the published covariance is the model's
    stationary one times the estimated ratio, whose 95 % interval holds 4; /diagnostics says which excitation is
    in use, and that the IMU went silent (the last estimate kept); a non-finite IMU sample, or one in another
    frame, is a counted rejection."""
    from dataclasses import replace

    from mobman_ros.core.dynamics.excitation import GRAVITY
    from mobman_ros.sim.drive import SpeedProfile, simulate_drive

    spec = load_model(QC)
    rough = replace(spec, road=replace(spec.road, variance=4.0 * spec.road.variance))
    rate = 50.0
    drive = simulate_drive(rough, THETA, rate=rate, n_realisations=2, seed=5,
                           profile=SpeedProfile(accel=2.0, cruise_speed=2.0, cruise_time=50.0, rest_before=0.2,
                                                rest_after=0.0))
    proc, peer = ros(model_file=QC, mode="stationary", estimate_excitation=True, excitation_window=40.0,
                     excitation_segment=5.0, excitation_period=0.2, diagnostics_period=0.2, imu_frame_id="base_link")
    peer.wait_for_node()
    t0 = 500.0
    for k, t in enumerate(drive.times[:-1].tolist()):  # (the last sample: the braking starts)
        peer.send_odom(t0 + t, drive.speed[k])
        peer.spin(0.001)
        peer.send_imu(t0 + t, drive.imu_accel[k, 2] if k else float("nan"))
        peer.send_joints(t0 + t, NAMES, THETA)
        peer.spin(0.002)

    def status():
        for d in reversed(peer.diagnostics):
            values = {v.key: v.value for v in d.status[0].values}
            if "excitation" in values:
                return values
        return {}

    assert peer.wait_for(lambda: status().get("excitation", "").startswith("estimated"), 30), status()
    assert any(k.startswith("dropped_imu") and "non-finite" in k for k in status()), status()
    peer.imu_frame = "odom"
    peer.send_imu(t0 + drive.times[-1] + 0.01, GRAVITY)
    assert peer.wait_for(lambda: any("IMU in frame 'odom'" in k for k in status()), 5), status()
    end = t0 + drive.times[-1]
    n = len(peer.poses)
    for k in range(5):  # at cruise, with the estimate in use, the IMU silent for 2.5 s by the last
        t = end + 0.5 * (k + 1)
        peer.send_odom(t, 2.0)
        peer.spin(0.005)
        peer.send_joints(t, NAMES, THETA)
        peer.spin(0.01)
    assert peer.wait_for(lambda: len(peer.poses) >= n + 5 and len(peer.bands) >= 5, 10)
    model = stationary_covariance(build_linear_model(spec, THETA), 2.0)
    band = peer.bands[-1]
    ratio = band.vector.z
    np.testing.assert_allclose(planar(peer.poses[-1].pose.covariance), ratio * model.tip_covariance_full[0],
                               rtol=1e-9, atol=1e-18)
    major = float(model.principal.variances[0, 0])
    low, high = band.vector.x / major, band.vector.y / major
    assert holds(low, ratio, high, 4.0) and 2.0 < ratio < 8.0, (low, ratio, high)
    # the IMU's silence is said, and its last estimate kept (until excitation_max_age)
    assert peer.wait_for(lambda: "the IMU silent for 2.5 s" in status().get("excitation", ""), 5), status()
    assert status()["excitation"].startswith("estimated")
    assert proc.poll() is None


def test_a_shaken_base_runs_with_the_intensities_its_imu_says(ros):
    """The non-wheeled two-link on a base shaken 4x as hard as its model file says (white vertical acceleration,
    each IMU sample the mean over its period): once the node has estimated the intensities (20 s of IMU, no
    rates: the pitch intensity stays the file's), it publishes the stationary covariance of the estimated
    intensities, whose ratio to the file's sits inside its 95 % band, and that band holds 4; /diagnostics names
    the intensities in use."""
    from mobman_ros.core.dynamics.excitation import GRAVITY

    nw = str(CONFIG / "nonwheeled_two_link.yaml")
    proc, peer = ros(model_file=nw, mode="stationary", estimate_excitation=True, excitation_window=20.0,
                     excitation_segment=2.0, excitation_period=0.2, diagnostics_period=0.2)
    peer.wait_for_node()
    fs, q = 100.0, 4.0  # Hz; (m/s^2)^2 s, the file says 1.0
    rng = np.random.default_rng(3)
    t0 = 300.0
    for k in range(int(24 * fs)):
        t = t0 + k / fs
        peer.send_imu(t, GRAVITY + math.sqrt(q * fs) * rng.standard_normal())
        if k % 10 == 0:
            peer.send_joints(t, NAMES, THETA)
        peer.spin(0.0015)

    def status():
        for d in reversed(peer.diagnostics):
            values = {v.key: v.value for v in d.status[0].values}
            if "excitation" in values:
                return values["excitation"]
        return ""

    assert peer.wait_for(lambda: status().startswith("estimated: base intensities"), 30), status()
    n_poses, n_bands = len(peer.poses), len(peer.bands)
    for k in range(3):
        peer.send_joints(t0 + 24.0 + 0.1 * k, NAMES, THETA)
        peer.spin(0.05)
    assert peer.wait_for(lambda: len(peer.poses) >= n_poses + 3 and len(peer.bands) >= n_bands + 3, 10)
    file_major = stationary_covariance(build_linear_model(load_model(nw), THETA)).principal.variances[0, 0]
    published = planar(peer.poses[-1].pose.covariance)[:2, :2]
    band = peer.bands[-1].vector
    assert np.linalg.eigvalsh(published)[-1] / file_major == pytest.approx(band.z, rel=1e-6)
    assert band.x / file_major <= 4.0 <= band.y / file_major and band.x <= band.z * file_major <= band.y, band
    assert " z 4" in status() or " z 3" in status(), status()  # (x, y, z estimated; no rates, no angular axes)
    assert proc.poll() is None

def _absurd_float(rng):
    pick = rng.integers(6)
    if pick == 0:
        return float(rng.choice([np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324]))
    if pick == 1:
        return float(rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-320, 308))
    return float(rng.normal(0.0, [1.0, 10.0, 100.0, 1e6][pick - 2]))


def test_a_flood_of_absurd_messages_is_survived(ros):
    """Thousands of random, huge, tiny, NaN and infinite values, names, lengths and stamps, as fast as they go.

    The node stays up, every pose it publishes has a finite, positive semi-definite 6x6 covariance, every
    input it received is accounted for as used, dropped or ignored, and good input afterwards is answered again. (The
    subscriptions keep 1000 messages here, so that most of the flood reaches the node's accounting; by default,
    input_depth 5, an overloaded node sheds what it cannot answer before it arrives.)
    """
    from builtin_interfaces.msg import Time

    proc, peer = ros(model_file=HC, diagnostics_period=0.2, input_depth=1000)
    peer.wait_for_node()
    rng = np.random.default_rng(11)
    names_pool = NAMES + ["gripper", "", "shoulder ", "é"]
    n_sent = {"joint_states": 0, "odometry": 0}
    for k in range(3000):
        stamp = Time(sec=int(rng.integers(-2 ** 31, 2 ** 31)), nanosec=int(rng.integers(0, 2 ** 32)))
        if rng.random() < 0.5:
            msg = peer.Odometry()
            msg.header.stamp = stamp
            msg.twist.twist.linear.x = _absurd_float(rng)
            peer.odom.publish(msg)
            n_sent["odometry"] += 1
        else:
            msg = peer.JointState()
            msg.header.stamp = stamp
            if rng.random() < 0.5:
                msg.name = list(NAMES)
                msg.position = [_absurd_float(rng), _absurd_float(rng)]
            else:
                msg.name = [str(rng.choice(names_pool)) for _ in range(rng.integers(0, 5))]
                msg.position = [_absurd_float(rng) for _ in range(rng.integers(0, 5))]
            peer.js.publish(msg)
            n_sent["joint_states"] += 1
        if k % 200 == 0:
            peer.spin(0.001)
    peer.spin(0.5)
    n_flood = len(peer.poses)
    for k in range(40):  # good input again: answered once its timeline is confirmed
        send(peer, 6000.0 + 0.01 * k, 1.5)
    assert peer.wait_for(lambda: any(abs(p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 - 6000.39) < 1e-6
                                     for p in peer.poses), 10), "good input after the flood is not answered"
    assert proc.poll() is None, "the node died"
    assert len(peer.poses) > n_flood
    for msg in peer.poses:
        C = np.array(msg.pose.covariance).reshape(6, 6)
        assert np.isfinite(C).all()
        np.testing.assert_array_equal(C, C.T)
        assert np.linalg.eigvalsh(C).min() >= -1e-9 * max(np.abs(C).max(), 1e-300)
        p = msg.pose.pose.position
        assert np.isfinite([p.x, p.y, p.z]).all()

    def accounts():
        if not peer.diagnostics:
            return None
        values = {v.key: v.value for v in peer.diagnostics[-1].status[0].values}
        out = {}
        for source in ("joint_states", "odometry"):
            dropped = sum(int(v) for key, v in values.items()
                          if key.startswith((f"dropped_{source}: ", f"ignored_{source}: ")))
            out[source] = (int(values.get(f"received_{source}", 0)), int(values.get(f"used_{source}", 0)), dropped)
        return out

    # best-effort QoS may lose some of the flood on the way; what arrived is all accounted for
    expected = {"joint_states": n_sent["joint_states"] + 40, "odometry": n_sent["odometry"] + 40}
    assert peer.wait_for(lambda: (a := accounts()) is not None and all(
        a[s][0] == a[s][1] + a[s][2] and a[s][0] >= 0.5 * expected[s] for s in a), 5), accounts()
    got = accounts()
    assert got["joint_states"][2] > 0 and got["odometry"][2] > 0
    assert not any("internal error" in v.key for v in peer.diagnostics[-1].status[0].values)


def test_behind_on_a_shared_topic_another_publishers_joint_states_stay_ignored(ros):
    """Coalescing a burst on a shared /joint_states: a skipped wheel message is counted ignored, not as a joint
    state the node had no time for; every one that arrived is accounted for once."""
    proc, peer = ros(model_file=QC, diagnostics_period=0.2, marker_rate=0.0, input_depth=1000)
    peer.wait_for_node()
    peer.send_odom(700.0, 2.0)
    peer.spin(0.05)
    n = 200
    for k in range(n):  # no spinning: the burst queues at the node faster than it answers
        peer.send_joints(700.0 + 1e-4 * k, NAMES, [0.3, 0.5])
        peer.send_joints(700.0 + 1e-4 * k, ["left_wheel", "right_wheel"], [0.0, 0.0])

    # (best effort: not all of the burst need arrive; what arrives is accounted for)
    assert peer.wait_for(lambda: (c := joint_state_counts(peer)).received >= 1.5 * n
                         and c.received == c.used + c.superseded + c.ignored, 10), joint_state_counts(peer)
    received, used, superseded, ignored = joint_state_counts(peer)
    assert superseded > 0 and used + superseded <= n  # only the arm's are superseded
    assert ignored >= received - n  # every wheel message that arrived
    assert proc.poll() is None


def test_another_publishers_joint_states_take_no_place_in_the_backlog(ros):
    """Behind on a shared /joint_states, ten wheel messages to each of the arm's: the wheels' are ignored as they
    arrive, so a burst of the arm's within joint_backlog (4, the default) is answered one by one, none
    superseded."""
    proc, peer = ros(model_file=QC, diagnostics_period=0.2, marker_rate=0.0, input_depth=1000)
    peer.wait_for_node()
    peer.send_odom(700.0, 2.0)
    peer.spin(0.05)
    for k in range(4):  # no spinning: the burst queues at the node faster than it answers
        peer.send_joints(700.0 + 1e-3 * k, NAMES, THETA)
        for _ in range(10):
            peer.send_joints(700.0 + 1e-3 * k, ["left_wheel", "right_wheel"], [0.0, 0.0])

    # (best effort: not all of the burst need arrive; what arrives is accounted for)
    assert peer.wait_for(lambda: (c := joint_state_counts(peer)).received >= 30
                         and c.received == c.used + c.superseded + c.ignored, 10), joint_state_counts(peer)
    counts = joint_state_counts(peer)
    assert counts.superseded == 0 and counts.used == len(peer.poses) >= 2, counts
    assert proc.poll() is None


def test_a_burst_within_the_backlog_is_answered_one_by_one(ros):
    """A burst of joint states queued at the node at once, within joint_backlog (a stall it can catch up on):
    every one that arrived is answered once, none superseded, and the last answer is the exact steps from one
    stamp to the next."""
    proc, peer = ros(model_file=QC, diagnostics_period=0.2, marker_rate=0.0, joint_backlog=1000, input_depth=1000)
    peer.wait_for_node()
    peer.send_odom(700.0, 2.0)
    peer.spin(0.05)
    n = 200
    for k in range(n):  # no spinning: the burst queues at the node faster than it answers
        peer.send_joints(700.0 + 1e-4 * k, NAMES, [0.3 + 1e-3 * (k % 7), 0.5])

    # best effort: not all of the burst need arrive; what arrives is answered
    assert peer.wait_for(lambda: (c := joint_state_counts(peer)).received >= 50
                         and c.received == c.used == len(by_stamp(peer)), 10), (joint_state_counts(peer),
                                                                                len(by_stamp(peer)))
    assert joint_state_counts(peer).superseded == 0
    stamps = sorted(by_stamp(peer))
    theta_of = {round(700.0 + 1e-4 * k, 6): [0.3 + 1e-3 * (k % 7), 0.5] for k in range(n)}
    ref_prop = TransientPropagator(load_model(QC))
    ref_prop.initialize(theta_of[stamps[0]], 2.0)
    for prev, t in zip(stamps, stamps[1:]):
        ref_prop.step(t - prev, theta_of[t], 2.0, 0.0)
    np.testing.assert_allclose(planar(by_stamp(peer)[stamps[-1]].pose.covariance),
                               ref_prop.result().tip_covariance_full[0], rtol=1e-6, atol=1e-14)
    assert proc.poll() is None


def test_joint_states_faster_than_the_node_are_coalesced(ros):
    """A burst the node cannot answer one by one (beyond joint_backlog, by default 4): the newest is answered, each
    skipped one is counted (the subscription keeps 100 of the burst here: input_depth's default keeps 5)."""
    proc, peer = ros(model_file=QC, diagnostics_period=0.2, marker_rate=0.0, input_depth=100)
    peer.wait_for_node()
    peer.send_odom(700.0, 2.0)
    peer.spin(0.05)
    n = 400
    for k in range(n):  # no spinning: the whole burst is queued at the node before it answers
        peer.send_joints(700.0 + 1e-4 * k, NAMES, [0.3 + 1e-3 * (k % 7), 0.5])
    last = round(700.0 + 1e-4 * (n - 1), 6)
    assert peer.wait_for(lambda: last in by_stamp(peer), 10), "the newest joint state was not answered"
    assert proc.poll() is None

    # (best effort with a 100-deep queue: not all of the burst need arrive; all that arrives is accounted for;
    # a diagnostics message may predate the last answers: wait for one that has them all)
    assert peer.wait_for(lambda: (c := joint_state_counts(peer)).received >= 100
                         and c.received == c.used + c.superseded and c.used == len(by_stamp(peer)), 5), (
        joint_state_counts(peer), len(by_stamp(peer)))
    received, used, skipped, _ = joint_state_counts(peer)
    assert skipped > 0, "nothing was coalesced: the burst was answered one by one"
    # the input rate is of what arrived (stamps 0.1 ms apart, some lost on the way: about 1e4 * received / n Hz),
    # not of what was answered (a few over the burst's 40 ms: about 100 Hz)
    rate = float({v.key: v.value for v in peer.diagnostics[-1].status[0].values}["rate_joint_states_hz"])
    assert 0.5e4 * received / n < rate < 1.01e4, (rate, received)
    assert used == len(by_stamp(peer)), "every joint state used is answered once"
    # each answer is the exact step from the previous answered stamp to its own, at the pose it carries
    stamps = sorted(by_stamp(peer))
    ref_prop = TransientPropagator(load_model(QC))
    got = by_stamp(peer)
    theta_of = {round(700.0 + 1e-4 * k, 6): [0.3 + 1e-3 * (k % 7), 0.5] for k in range(n)}
    ref_prop.initialize(theta_of[stamps[0]], 2.0)
    for prev, t in zip(stamps, stamps[1:]):
        ref_prop.step(t - prev, theta_of[t], 2.0, 0.0)
    np.testing.assert_allclose(planar(got[stamps[-1]].pose.covariance), ref_prop.result().tip_covariance_full[0],
                               rtol=1e-6, atol=1e-14)
