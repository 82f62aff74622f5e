"""The tip_variance node on a robot, as a real process over DDS: what a robot team trips over (a shared
/joint_states, a driver's prefix or zero stamps, namespaces, params files, drops the log must name)."""

import subprocess
import sys
import time

import numpy as np
import pytest
from pathlib import Path

from conftest import CONFIG

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import NAMES, THETA, answered, send  # noqa: E402

QC = str(CONFIG / "quarter_car_two_link.yaml")


def test_silent_drops_are_said_in_the_log(ros):
    """Odometry above max_speed drops every input: after a second without an answer the node logs a WARN that
    names the dropped input, why, and the parameter or model key that changes it."""
    proc, peer = ros(model_file=QC, max_speed=1.0)
    peer.wait_for_node()
    for k in range(60):
        t = 800.0 + 0.05 * k
        peer.send_odom(t, 2.0)
        peer.send_joints(t, NAMES, [0.3, 0.5])
        peer.spin(0.05)
    assert not peer.poses
    proc.terminate()
    _, err = proc.communicate(timeout=20)
    warning = next((line for line in err.splitlines() if "no estimate for" in line), "")
    assert "WARN" in warning, err[-2000:]
    assert "odometry dropped: speed beyond max_speed (1 m/s)" in warning
    assert "the max_speed parameter, or the model file's limits.max_speed" in warning
    assert "joint_states dropped: odometry stale" in warning or "joint_states dropped: no odometry yet" in warning


def test_a_drivers_joint_prefix_is_found_and_taken(ros):
    """A driver with a tf_prefix (left_shoulder, left_elbow: one arm of two): a node without joint_prefix answers
    nothing and its WARN names the prefix that fits; a node with joint_prefix left_ answers every one."""
    left = [f"left_{name}" for name in NAMES]
    (proc, peer), (_, prefixed) = ros(model_file=QC), ros(model_file=QC, joint_prefix="left_")
    for node in (peer, prefixed):
        node.wait_for_node()
    for k in range(5):
        answered(prefixed, 700.0 + 0.02 * k, 2.0, names=left)
    for k in range(60):
        send(peer, 700.0 + 0.05 * k, 2.0, left, THETA)
        peer.spin(0.045)
    assert not peer.poses and len(prefixed.poses) == 5
    proc.terminate()
    _, err = proc.communicate(timeout=20)
    warning = next((line for line in err.splitlines() if "no estimate for" in line), "")
    assert "they are the model's joints with the prefix 'left_': joint_prefix:=left_" in warning, err[-2000:]


def test_a_chain_split_across_two_drivers_is_answered(ros):
    """The shoulder from one driver, the elbow from another, on /joint_states: after the first (the elbow not yet
    named), each is answered with the pose merged from the other's last position, the estimator's answers to
    those merged joint states, and the diagnostics say OK."""
    from mobman_ros.core.model.spec import load_model
    from mobman_ros.estimator import TipVarianceEstimator

    proc, peer = ros(model_file=QC, diagnostics_period=0.2)
    peer.wait_for_node()
    reference, pose, expected = TipVarianceEstimator(load_model(QC)), dict(zip(NAMES, THETA)), []
    for k in range(40):
        joint = NAMES[k % 2]
        t, pose[joint] = 700.0 + 0.01 * k, THETA[k % 2] + 0.01 * k
        if k:  # (at the first, the elbow is not named yet)
            reference.on_odometry(t, 2.0)
            expected.append(reference.on_joint_state(t, NAMES, [pose[name] for name in NAMES]))
            answered(peer, t, 2.0, [joint], [pose[joint]])
        else:
            send(peer, t, 2.0, [joint], [pose[joint]])
    assert len(peer.poses) == 39
    for msg, estimate in zip(peer.poses, expected):
        assert msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 == pytest.approx(estimate.stamp, abs=1e-9)
        np.testing.assert_allclose(msg.pose.covariance, estimate.pose_covariance.ravel(), rtol=1e-12, atol=0)
    assert peer.wait_for(lambda: peer.diagnostics and peer.diagnostics[-1].status[0].level == b"\x00", 5)
    values = {v.key: v.value for v in peer.diagnostics[-1].status[0].values}
    assert values["dropped_joint_states: missing joint 'elbow'"] == "1", values
    assert proc.poll() is None


def test_a_shared_joint_states_topic_is_no_fault(ros):
    """Two publishers on /joint_states (the arm's driver and the base's wheels, as on many robots): the arm's
    are all answered, the wheels' ignored and counted so, and the diagnostics say OK. When only the wheels'
    come, the diagnostics WARN and the log names their joints and the parameter to look at. (The inputs keep
    coming until the diagnostics tell: a pause longer than joint_timeout would be reported stale instead.)"""
    proc, peer = ros(model_file=QC, diagnostics_period=0.2)
    peer.wait_for_node()
    wheels = ["front_left_wheel", "front_right_wheel"]
    sent = {"arm": 0, "wheels": 0}

    def status():
        last = peer.diagnostics[-1].status[0] if peer.diagnostics else None
        return last, ({v.key: v.value for v in last.values} if last is not None else {})

    def until(level, arm, timeout=10.0):
        """Steps of both publishers (or of the wheels alone) until a report at ``level`` counts them all."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            t = 900.0 + 0.02 * (sent["arm"] + sent["wheels"])
            if arm:
                answered(peer, t, 2.0)
                sent["arm"] += 1
            else:
                peer.send_odom(t, 2.0)
            peer.send_joints(t + 0.01, wheels, [0.0, 0.0])
            sent["wheels"] += 1
            peer.spin(0.02)
            last, values = status()
            if (sent["wheels"] >= 20 and last is not None and last.level == level
                    and int(values.get("ignored_joint_states: none of the model's joints", 0)) >= 20):
                return True
        return False

    assert until(b"\x00", arm=True), status()
    last, values = status()
    assert last.message.startswith("publishing") and not any(k.startswith("dropped_") for k in values), values
    assert len(peer.poses) == sent["arm"], "every arm's joint state answered"
    assert until(b"\x01", arm=False), status()  # the arm's driver stops; the wheels' and the odometry go on
    assert status()[0].message == "no estimate: the joint states carry none of the model's joints"
    for k in range(30):  # past the second without an answer that the log's WARN waits for
        t = 950.0 + 0.05 * k
        peer.send_odom(t, 2.0)
        peer.send_joints(t, wheels, [0.0, 0.0])
        peer.spin(0.05)
    proc.terminate()
    _, err = proc.communicate(timeout=20)
    warning = next((line for line in err.splitlines() if "no estimate for" in line), "")
    assert ("joint_states ignored: none of the model's joints (its joints: front_left_wheel, front_right_wheel) "
            "(see joint_states_topic") in warning, err[-2000:]


def test_a_namespaced_node_reads_and_publishes_under_its_namespace(ros):
    """One robot among several (__ns:=/robot1): the default inputs are relative names, so the node reads
    /robot1/joint_states and /robot1/odom and publishes /robot1/tip_variance/...; /diagnostics stays global."""
    proc, peer = ros(namespace="/robot1", model_file=QC, diagnostics_period=0.2)
    peer.wait_for_node()
    for k in range(5):
        answered(peer, 950.0 + 0.02 * k, 2.0)
    assert len(peer.poses) == 5
    assert peer.wait_for(lambda: peer.diagnostics and {v.key: v.value for v in peer.diagnostics[-1].status[0].values}
                         .get("used_joint_states") == "5", 5)
    topics = dict(peer.node.get_topic_names_and_types())
    assert "/joint_states" not in topics and "/tip_variance/pose" not in topics, sorted(topics)


def test_a_bag_replayed_into_a_namespace_reaches_the_namespaced_node(ros):
    """mobman-replay --remap (as ros2 bag play's) puts a bag's /joint_states and /odom under /robot1, where a
    namespaced node reads them."""
    import os

    proc, peer = ros(namespace="/robot1", model_file=QC, input_depth=1000)
    peer.wait_for_node()
    env = dict(os.environ, ROS_DOMAIN_ID=str(peer.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, "-m", "mobman_ros.cli.replay", str(CONFIG.parent / "bags" /
                                                                              "quarter_car_drive.mcap"),
                           "--rate", "8", "--quiet", "--wait-for-subscribers", "30", "--delay", "0.5",
                           "--topics", "/joint_states", "/odom",
                           "--remap", "/joint_states:=/robot1/joint_states", "/odom:=/robot1/odom"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert peer.wait_for(lambda: len(peer.poses) >= 100, 10), len(peer.poses)  # (it reads /robot1/... only)


def test_the_shipped_params_file_serves_a_namespaced_node(ros):
    """config/tip_variance.params.yaml applies to the node in any namespace (its key is /**/tip_variance; a plain
    tip_variance key would leave a namespaced node without its model_file): started with it alone, it answers.
    RViz, started there as the launch file starts it, shows its topics."""
    proc, peer = ros(namespace="/robot1", params_file=CONFIG / "tip_variance.params.yaml")
    peer.wait_for_node()
    answered(peer, 960.0, 2.0)
    assert len(peer.poses) == 1 and proc.poll() is None
    # RViz as the launch file starts it there (namespace and remappings, resolved by rcl) shows this node's topics
    from mobman_ros.parameters import defaults, resolve_topic

    shown = rviz_topics_resolved("/robot1")
    published = {name for name, _ in peer.node.get_publisher_names_and_types_by_node("tip_variance", "/robot1")}
    assert shown["/tip_variance/markers"] == "/robot1/tip_variance/markers" and shown["/tip_variance/pose"] in published
    assert shown["/tip_variance/markers"] in published
    assert shown["/robot_description"] == resolve_topic(defaults()["robot_description_topic"], "/robot1")
    assert rviz_topics_resolved("") == {topic: topic for topic in shown}  # (at the root, the view's own)


def rviz_topics_resolved(namespace: str) -> dict[str, str]:
    """The topics config/tip_variance.rviz shows, as rcl resolves them for RViz started as the launch file starts
    it (in ``namespace``, with its remappings; the launch file read without `launch`, which is not installed)."""
    import ast

    import yaml
    from rclpy.context import Context
    from rclpy.node import Node
    from ros_peer import DOMAINS

    tree = ast.parse((CONFIG.parent / "launch" / "tip_variance.launch.py").read_text())
    relative = next(ast.literal_eval(n.value) for n in ast.walk(tree)
                    if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "RVIZ_TOPICS")
    displays = yaml.safe_load((CONFIG / "tip_variance.rviz").read_text())["Visualization Manager"]["Displays"]
    shown = [d["Topic"]["Value"] for d in displays if "Topic" in d]
    shown += [d["Description Topic"]["Value"] for d in displays if "Description Topic" in d]
    remaps = [arg for topic in relative for arg in ("-r", f"/{topic}:={topic}")]
    context = Context()
    context.init(["--ros-args", *remaps], domain_id=next(DOMAINS))
    try:
        node = Node("rviz2", namespace=namespace or "/", context=context)
        resolved = {topic: node.resolve_topic_name(topic) for topic in shown}
        node.destroy_node()
        return resolved
    finally:
        context.shutdown()


#: a params file that takes rcl's rules to read: wildcards, nesting, a key given twice, the file's order
TRICKY_PARAMS = """
/**:
  ros__parameters: {{model_file: {model}, sigma_scale: 4.0, marker_rate: 5.0}}
/**/tip_variance:
  ros__parameters: {{sigma_scale: 5.0, origin: [0.1, -0.2, 0.3]}}
robot1:
  tip_variance:
    ros__parameters: {{marker_exaggeration: 20.0, input_depth: 7}}
/*/tip_variance:
  ros__parameters: {{joint_timeout: 0.7}}
tip_variance:
  ros__parameters: {{odom_timeout: 0.9, frame_id: odom_test}}
/**/other_node:
  ros__parameters: {{accel_time_constant: 0.3}}
/robot1/*:
  ros__parameters: {{pose_tolerance: 2.0e-4, diagnostics_period: 1e-1, mode: stationary}}
/**:
  ros__parameters: {{marker_rate: 6.0, estimate_excitation: false}}
"**":
  ros__parameters: {{settled_dwell: 0.4}}
"*":
  ros__parameters: {{settled_dwell: 0.6}}
/robot1/**:
  ros__parameters: {{accel_time_constant: 0.3}}
/*/*:
  ros__parameters: {{sigma_scale: 6.0}}
/robot1/:
  tip_variance:
    ros__parameters: {{diagnostics_period: 0.2}}
"""

#: node keys (as written, as joined) rcl's parser refuses (checked against it below), as read_params_file must
RCL_REFUSED_KEYS = [("/robot*/tip_variance", "/robot*/tip_variance"), ("/robot1/tip_var*", "/robot1/tip_var*"),
                    ("//robot1/tip_variance", "//robot1"), ("/robot1/tip_variance/", "/robot1/tip_variance/"),
                    ("/1robot/tip_variance", "/1robot"), ("/robot-1/tip_variance", "/robot-1"),
                    ("robot1:\n  /tip_variance", "robot1//tip_variance")]


def node_parameters(peer, node: str, names=None) -> dict:
    """Parameters of a running node (``names``; None: every one it has, from its list_parameters service), from its
    get_parameters service, as Python values."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters, ListParameters
    from mobman_ros.parameters import PARAMETERS

    def call(service, kind, request):
        client = peer.node.create_client(kind, f"{node}/{service}")
        assert peer.wait_for(client.service_is_ready, 15.0), f"no {node}/{service}"
        future = client.call_async(request)
        assert peer.wait_for(future.done, 15.0)
        return future.result()

    if names is None:
        names = list(call("list_parameters", ListParameters, ListParameters.Request()).result.names)
    names = list(PARAMETERS) if names == "ours" else names
    fields = {ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_INTEGER: "integer_value",
              ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_STRING: "string_value",
              ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
              ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
              ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
              ParameterType.PARAMETER_STRING_ARRAY: "string_array_value"}
    values = {}
    for name, value in zip(names, call("get_parameters", GetParameters, GetParameters.Request(names=names)).values):
        got = getattr(value, fields[value.type])
        values[name] = got if isinstance(got, (bool, int, float, str)) else list(got)
    return values


def test_a_params_file_is_read_as_the_node_reads_it(ros, tmp_path):
    """mobman-process --params-file reads a params file as rcl does: the parameters of real nodes started with it,
    at the root and in a namespace, are read_params_file's."""
    from mobman_ros.parameters import defaults, read_params_file

    path = tmp_path / "tricky.yaml"
    path.write_text(TRICKY_PARAMS.format(model=QC))
    started = [(namespace, *ros(namespace=namespace, params_file=path)) for namespace in ("", "/robot1")]
    for namespace, proc, peer in started:
        peer.wait_for_node()
        expected = {**defaults(), **read_params_file(path, namespace=namespace or "/")}
        assert node_parameters(peer, f"{namespace}/tip_variance", "ours") == expected, namespace
    # (the namespaced node's: "*" is one name, "**" any; a namespace key's trailing slash joins without another)
    assert expected["mode"] == "stationary" and expected["joint_timeout"] == 0.7 and expected["sigma_scale"] == 6.0
    assert expected["settled_dwell"] == 0.4 and expected["accel_time_constant"] == 0.3
    assert expected["diagnostics_period"] == 0.2


@pytest.mark.parametrize("key, joined", RCL_REFUSED_KEYS)
def test_a_node_key_rcl_refuses_is_refused_naming_it(tmp_path, key, joined):
    """rcl's own parser (an rclpy context parses --params-file before any node exists) and read_params_file refuse
    the same keys: a wildcard is a whole name between slashes, and no name is empty."""
    from rclpy.context import Context
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from ros_peer import DOMAINS
    from mobman_ros.parameters import ParameterError, read_params_file

    path = tmp_path / "bad.yaml"
    path.write_text(f"{key}:\n" + ("  " if "\n" in key else "") + "  ros__parameters: {sigma_scale: 4.0}\n")
    with pytest.raises(rclpy_implementation.RCLError, match="Couldn't parse params file"):
        Context().init(["--ros-args", "--params-file", str(path)], domain_id=next(DOMAINS))
    with pytest.raises(ParameterError, match="rcl refuses the file") as err:
        read_params_file(path, namespace="/robot1")
    assert str(err.value).startswith(joined)


def test_a_dump_of_a_running_node_reads_back_as_its_settings(ros, tmp_path):
    """What ros2 param dump writes of a running node (every parameter it has, rclpy's own among them, nested at
    each '.', keys sorted, as ros2param writes it) gives mobman-process --params-file the node's own
    settings."""
    import yaml
    from mobman_ros.parameters import PARAMETERS, defaults, read_params_file

    proc, peer = ros(model_file=QC, origin=[0.1, 0.2, 0.3], joint_timeout=0.7, mode="stationary", input_depth=9)
    peer.wait_for_node()
    every = node_parameters(peer, "/tip_variance")
    assert set(every) > set(PARAMETERS) and "use_sim_time" in every  # (rclpy's own too)
    nested: dict = {}
    for name, value in every.items():
        *groups, leaf = name.split(".")
        place = nested
        for group in groups:
            place = place.setdefault(group, {})
        place[leaf] = value
    dump = tmp_path / "dump.yaml"
    dump.write_text(yaml.dump({"/tip_variance": {"ros__parameters": nested}}, default_flow_style=False))
    read = {**defaults(), **read_params_file(dump)}
    assert read == {name: every[name] for name in PARAMETERS}
    assert read["origin"] == [0.1, 0.2, 0.3] and read["input_depth"] == 9 and read["mode"] == "stationary"


def test_a_driver_that_leaves_its_stamps_zero_is_timed_on_arrival(ros):
    """stamp_source receive: joint states and odometry stamped zero are answered, each estimate stamped with its
    joint state's arrival on the node's clock (after the send, before the answer came back)."""
    proc, peer = ros(model_file=QC, stamp_source="receive")
    peer.wait_for_node()
    sent, back = [], []
    for _ in range(15):
        sent.append(time.time())
        answered(peer, 0.0, 2.0)
        back.append(time.time())
        peer.spin(0.02)
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in peer.poses]
    assert len(stamps) == 15 and all(a < b for a, b in zip(stamps, stamps[1:]))
    assert all(s - 0.05 <= t <= b + 0.05 for s, t, b in zip(sent, stamps, back)), (sent, stamps, back)
    assert proc.poll() is None
