"""The node's parameters without ROS: a params file read as the node reads it, and mobman-process run with it."""

from typing import NamedTuple

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT
from mobman_ros.bag import BagReader, BagWriter, decode_messages
from mobman_ros.estimator import TipVarianceEstimator
from mobman_ros.estimator.online import EstimatorConfig
from mobman_ros.core.model.robot import load_any_model
from mobman_ros.parameters import PARAMETERS, ParameterError, defaults, origin, read_params_file

BAG = ROOT / "bags" / "half_car_drive.mcap"


def write(tmp_path, text: str, name: str = "params.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_shipped_params_file_is_the_defaults_with_a_model():
    """config/tip_variance.params.yaml names every parameter, at the default the node declares (so the file and
    the table cannot drift apart), with a bundled model."""
    values = read_params_file(CONFIG / "tip_variance.params.yaml", namespace="/robot1")
    assert set(values) == set(PARAMETERS)
    assert values == {**defaults(), "model_file": "quarter_car_two_link.yaml"}


def test_blocks_apply_by_name_and_in_the_files_order(tmp_path):
    path = write(tmp_path, """
/**:
  ros__parameters: {sigma_scale: 4.0, marker_rate: 5.0}
/**/tip_variance:
  ros__parameters: {sigma_scale: 5.0}
robot1:
  tip_variance:
    ros__parameters: {marker_exaggeration: 20.0}
/*/tip_variance:
  ros__parameters: {joint_timeout: 0.7}
tip_variance:
  ros__parameters: {odom_timeout: 0.9, use_sim_time: true}
/**/other:
  ros__parameters: {accel_time_constant: 0.3}
/robot1/*:
  ros__parameters:
    pose_tolerance: 2.0e-4
    diagnostics_period: 1e-1
/**:
  ros__parameters: {marker_rate: 6.0}
""")
    assert read_params_file(path, namespace="/robot1") == {
        "sigma_scale": 5.0, "marker_rate": 6.0, "marker_exaggeration": 20.0, "joint_timeout": 0.7,
        "pose_tolerance": 2e-4, "diagnostics_period": 0.1}
    # a key without a leading slash is the root's; /*/ needs one namespace
    assert read_params_file(path) == {"sigma_scale": 5.0, "marker_rate": 6.0, "odom_timeout": 0.9}
    assert read_params_file(path, node="other", namespace="/a/b") == {"sigma_scale": 4.0, "marker_rate": 6.0,
                                                                       "accel_time_constant": 0.3}


def test_other_nodes_parameters_are_left_out_but_a_typo_in_the_nodes_own_block_is_not(tmp_path):
    """A block for every node may set what other nodes have (the node ignores it too); rclcpp's QoS overrides and
    the parameters every node has are no setting of this node's; a name the node lacks in its own block is refused."""
    path = write(tmp_path, """
/**:
  ros__parameters:
    use_sim_time: true
    lidar_range: 30.0
    qos_overrides:
      /tf: {subscription: {depth: 100}}
/**/tip_variance:
  ros__parameters: {sigma_scale: 2.0, qos_overrides: {/tf: {subscription: {depth: 10}}}}
""")
    assert read_params_file(path) == {"sigma_scale": 2.0}
    typo = write(tmp_path, "/**/tip_variance:\n  ros__parameters: {sigma_scales: 2.0}\n", "typo.yaml")
    with pytest.raises(ParameterError, match="sigma_scales .*: the node has no such parameter"):
        read_params_file(typo)


@pytest.mark.parametrize("text, message", [
    ("tip_variance:\n  ros__parameters: {joint_timout: 0.7}\n", "joint_timout (in "),
    ("/**:\n  ros__parameters: {joint_timeout: 1}\n", "joint_timeout: must be a number, as its default 0.5 (got 1)"),
    ("/**:\n  ros__parameters: {origin: [0, 0, 1]}\n", "origin: must be a list of numbers with a decimal point"),
    ("/**:\n  ros__parameters: {input_depth: 0}\n", "input_depth: must be within [1, 1000], got 0"),
    ("/**:\n  ros__parameters: {mode: steady}\n", "mode: must be one of transient, stationary, got 'steady'"),
    ("/**:\n  ros__parameters: {estimate_excitation: 1.0}\n", "estimate_excitation: must be true or false"),
    ("/**:\n  ros__parameters: [1, 2]\n", "ros__parameters (in "),
    ("- a\n- b\n", "a params file maps node names"),
    ("/**: {ros__parameters: {a: 1}\n", "cannot be read as YAML"),
])
def test_a_bad_params_file_is_refused_naming_the_key(tmp_path, text, message):
    with pytest.raises(ParameterError) as err:
        read_params_file(write(tmp_path, text))
    assert message in str(err.value)


def test_the_origin_is_three_dimensional():
    """[x, y, z], or a planar file's [x, z]; the estimates move by exactly it."""
    assert origin([1.0, 2.0]) == (1.0, 0.0, 2.0) and origin([1.0, 2.0, 3.0]) == (1.0, 2.0, 3.0)
    with pytest.raises(ParameterError, match=r"origin: must be \[x, y, z\]"):
        origin([1.0])
    spec = load_any_model("ur5e_husky")
    theta = [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
    shift = (0.25, -0.5, 0.75)
    answers = []
    for where in ((0.0, 0.0, 0.0), shift):
        est = TipVarianceEstimator(spec, EstimatorConfig(mode="stationary", origin=where))
        est.on_odometry(0.0, 0.5)
        answers.append(est.on_joint_state(0.0, spec.joint_names, theta))
    plain, moved = answers
    np.testing.assert_array_equal(moved.tip_position - plain.tip_position, np.array(shift))
    np.testing.assert_array_equal(moved.moments, plain.moments)


class Run(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def run_process(capsys):
    """mobman-process in this process (its command-line entry, one process: --jobs 1), with what it printed."""
    from mobman_ros.cli.process import main

    def run(*args) -> Run:
        capsys.readouterr()
        code = main([*map(str, args), "--jobs", "1"])
        out, err = capsys.readouterr()
        return Run(code, out, err)

    return run


def messages(path):
    """topic -> [(log time, CDR bytes)] of a bag, but /diagnostics (its update cost is a wall time)."""
    out = {}
    with BagReader(path) as reader:
        for raw, _ in decode_messages(reader):
            if raw.topic != "/diagnostics":
                out.setdefault(raw.topic, []).append((raw.log_time_ns, bytes(raw.data)))
    return out


def test_mobman_process_takes_the_nodes_params_file(tmp_path, run_process):
    """The file's settings are the options' (the same bytes); an option given wins over the file; what the live
    node alone does is said; the file's values are checked."""
    path = write(tmp_path, yaml.safe_dump({"/**/tip_variance": {"ros__parameters": {
        "model_file": "half_car_two_link", "mode": "stationary", "sigma_scale": 2.0, "frame_id": "odom_test",
        "publish_rate": 20.0}}}))
    by_file = run_process(BAG, "--params-file", path, "-o", tmp_path / "file.mcap", "--sigma-scale", "2.5")
    assert by_file.returncode == 0, by_file.stderr
    assert "not used offline (what the live node alone does): publish_rate" in by_file.stderr
    by_options = run_process(BAG, "--model", "half_car_two_link", "--mode", "stationary", "--sigma-scale", "2.5",
                             "--frame-id", "odom_test", "-o", tmp_path / "options.mcap")
    assert by_options.returncode == 0, by_options.stderr
    file_run, option_run = messages(tmp_path / "file.mcap"), messages(tmp_path / "options.mcap")
    assert set(file_run) >= {"/tip_variance/pose", "/tip_variance/markers"} and file_run == option_run
    assert run_process(BAG, "--model", "half_car_two_link", "-o", tmp_path / "d.mcap").returncode == 0
    assert messages(tmp_path / "d.mcap")["/tip_variance/pose"] != file_run["/tip_variance/pose"]
    bad = write(tmp_path, "/**:\n  ros__parameters: {odom_timeout: 0.0}\n", "bad.yaml")
    refused = run_process(BAG, "--params-file", bad, "--model", "half_car_two_link", "-o", tmp_path / "x.mcap")
    assert refused.returncode == 2 and f"--params-file {bad}: odom_timeout: must be within" in refused.stderr
    none = run_process(BAG, "-o", tmp_path / "x.mcap")
    assert none.returncode == 2 and "--model: required (or model_file in --params-file)" in none.stderr


def test_mobman_process_in_the_nodes_namespace(tmp_path, run_process):
    """--namespace and --node-name: the relative input topics resolve there and the outputs are the node's
    (/robot1/arm_tip/...); the estimates are the root run's."""
    moved = tmp_path / "robot1.mcap"
    with BagReader(BAG) as reader, BagWriter(moved) as out:
        for raw in reader.messages():
            topic = f"/robot1{raw.topic}" if raw.topic in ("/joint_states", "/odom") else raw.topic
            out.add_topic(topic, raw.msgtype)
            out.write_raw(topic, raw.data, raw.log_time_ns)
    root = run_process(BAG, "--model", "half_car_two_link", "-o", tmp_path / "root.mcap")
    spaced = run_process(moved, "--model", "half_car_two_link", "--namespace", "/robot1", "--node-name", "arm_tip",
                         "-o", tmp_path / "spaced.mcap")
    assert root.returncode == 0 and spaced.returncode == 0, spaced.stderr
    ours = messages(tmp_path / "spaced.mcap")
    assert ours["/robot1/arm_tip/pose"] == messages(tmp_path / "root.mcap")["/tip_variance/pose"]
    wrong = run_process(moved, "--model", "half_car_two_link", "-o", tmp_path / "x.mcap")
    assert wrong.returncode == 4 and "is it /robot1/joint_states (another namespace)?" in wrong.stderr
    for option, value, message in (("--namespace", "robot1", "--namespace: 'robot1' is no ROS 2 namespace"),
                                   ("--node-name", "arm-tip", "--node-name: 'arm-tip' is no ROS 2 node name")):
        refused = run_process(BAG, "--model", "half_car_two_link", option, value, "-o", tmp_path / "x.mcap")
        assert refused.returncode == 2 and message in refused.stderr


def test_mobman_process_takes_a_drivers_joint_prefix(tmp_path, run_process):
    """--joint-prefix (the node's joint_prefix): a bag whose driver prefixes the joint names gives the plain bag's
    estimates; without it, its joint states are another publisher's and nothing is estimated."""
    prefixed = tmp_path / "left.mcap"
    with BagReader(BAG) as reader, BagWriter(prefixed) as out:
        for raw, msg in decode_messages(reader):
            if raw.topic != "/joint_states":
                out.add_topic(raw.topic, raw.msgtype)
                out.write_raw(raw.topic, bytes(raw.data), raw.log_time_ns)
                continue
            stamp = {"sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec}
            out.write(raw.topic, raw.msgtype, {
                "header": {"stamp": stamp, "frame_id": msg.header.frame_id},
                "name": [f"left_{name}" for name in msg.name], "position": list(msg.position),
                "velocity": list(msg.velocity), "effort": list(msg.effort)}, raw.log_time_ns)
    plain = run_process(BAG, "--model", "half_car_two_link", "-o", tmp_path / "plain.mcap")
    taken = run_process(prefixed, "--model", "half_car_two_link", "--joint-prefix", "left_", "-o",
                        tmp_path / "taken.mcap")
    assert plain.returncode == 0 and taken.returncode == 0, taken.stderr
    assert messages(tmp_path / "taken.mcap")["/tip_variance/pose"] == messages(tmp_path / "plain.mcap")[
        "/tip_variance/pose"]
    ignored = run_process(prefixed, "--model", "half_car_two_link", "-o", tmp_path / "ignored.mcap")
    assert "/tip_variance/pose" not in messages(tmp_path / "ignored.mcap")
    assert "none of the model's joints" in ignored.stdout
