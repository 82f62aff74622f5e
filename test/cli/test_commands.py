"""The commands as a user runs them: real processes, files, exit codes."""

import argparse
import importlib
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIG, console_scripts

PY = sys.executable


def run(*args, check=True):
    proc = subprocess.run([PY, "-m", *args], capture_output=True, text=True, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.parametrize("module", ["mobman_ros.cli.covariance", "mobman_ros.cli.sweep", "mobman_ros.cli.speed_limit",
                                    "mobman_ros.cli.excitation"])
def test_help(module):
    assert "usage" in run(module, "--help").stdout


def _parsers(parser):
    """The parser and its subcommands' parsers."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


@pytest.mark.parametrize("module", sorted({target.split(":")[0] for target in console_scripts().values()
                                           if ".cli." in target}))
def test_every_option_with_a_default_says_it_in_its_help(module):
    parser = importlib.import_module(module).build_parser()
    for each in _parsers(parser):
        text = each.format_help()
        for action in each._actions:
            if not action.option_strings or action.default in (None, "", False, argparse.SUPPRESS):
                continue
            shown = each._get_formatter()._expand_help(action) if action.help else ""
            assert "default" in shown, f"{each.prog} {action.option_strings[0]}: no default in its help"
            assert shown.count("(default") == 1, f"{each.prog} {action.option_strings[0]}: {shown!r}"
        assert "usage" in text


def test_covariance_json_single_link_closed_form(tmp_path):
    model = tmp_path / "one.yaml"
    model.write_text("model: nonwheeled\nlinks:\n  - {name: j, length: 1.0, mass: 2.0, com: 0.5, inertia: 0.1,"
                     " stiffness: 900.0, damping: 3.0}\nbase_excitation: {intensity: {z: 0.5}}\n")
    out = json.loads(run("mobman_ros.cli.covariance", str(model), "--theta", "20", "--degrees", "--json").stdout)
    for key in ("model", "coordinates", "theta", "speed", "joint_covariance", "joint_velocity_covariance",
                "tip_covariance", "tip_velocity_covariance", "tip_pose_covariance", "principal", "plane"):
        assert key in out
    a1 = 0.1 + 2.0 * 0.25
    wn, xi = np.sqrt(900.0 / a1), 3.0 / (2 * np.sqrt(900.0 * a1))
    b = 2.0 * 0.5 * np.cos(np.radians(20)) / a1
    var_q = 0.5 * b ** 2 / (4 * xi * wn ** 3)
    assert out["joint_covariance"][0][0] == pytest.approx(var_q, rel=1e-10)
    assert out["principal"]["variances"][0] == pytest.approx(var_q, rel=1e-9)  # l = 1: |J| = 1
    # the chain lies in the x-z plane: nothing along y
    assert out["principal"]["variances"][2] < 1e-14 * var_q and out["principal"]["axes"][1][0] == 0.0
    assert not np.any(np.array(out["tip_pose_covariance"])[[1, 3, 5]])
    # major axis perpendicular to the link
    assert np.degrees(out["plane"]["major_axis_angle"]) == pytest.approx(110.0 - 180.0, abs=1e-6)
    np.testing.assert_allclose(out["plane"]["variances"], out["principal"]["variances"][:2], rtol=1e-12,
                               atol=1e-14 * var_q)
    assert out["plane"]["rotation_variance"] == pytest.approx(var_q, rel=1e-10)  # the tip turns with the joint


def test_covariance_table_and_speed_zero():
    out = run("mobman_ros.cli.covariance", str(CONFIG / "half_car_two_link.yaml"), "--theta", "0.1,0.2",
              "--speed", "0").stdout
    assert "principal std major" in out and "nan" not in out.lower()


@pytest.mark.parametrize("args,message", [
    (["--theta", "0.1"], "2 joints"),
    (["--theta", "a,b"], "comma-separated"),
])
def test_covariance_bad_arguments(args, message):
    proc = run("mobman_ros.cli.covariance", str(CONFIG / "quarter_car_two_link.yaml"), *args, check=False)
    assert proc.returncode != 0 and message in proc.stderr and "Traceback" not in proc.stderr


def test_bad_model_file_names_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((CONFIG / "quarter_car_two_link.yaml").read_text().replace("mass: 40.0", "mass: -40.0"))
    proc = run("mobman_ros.cli.covariance", str(bad), "--theta", "0,0", check=False)
    assert proc.returncode == 3 and "body.mass" in proc.stderr and "Traceback" not in proc.stderr


def test_undamped_model_is_a_clear_error(tmp_path):
    model = tmp_path / "undamped.yaml"
    model.write_text("model: nonwheeled\nlinks:\n  - {name: j, length: 1.0, mass: 2.0, com: 0.5, inertia: 0.1,"
                     " stiffness: 900.0, damping: 0.0}\nbase_excitation: {intensity: {z: 0.5}}\n")
    proc = run("mobman_ros.cli.covariance", str(model), "--theta", "0", check=False)
    assert proc.returncode == 3 and "undamped" in proc.stderr and "Traceback" not in proc.stderr


def test_the_sweep_plot_of_a_seven_joint_arm_reads(tmp_path):
    """Eight maps (the tip's major sigma and seven joints): the tip's first and full width, the joints three to a
    row, the figure a screen's height (not one panel under another), colour bars in plain units."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    png = tmp_path / "s.png"
    run("mobman_ros.cli.sweep", "arm7_shaker", "--grid", "arm7_joint2=-90:90:25,arm7_joint4=-170:-10:25",
        "--degrees", "-o", str(tmp_path / "s.npz"), "--plot", str(png), "--quiet")
    height, width = matplotlib.image.imread(png).shape[:2]
    assert height < 2000 and width > height / 2, (height, width)
    # a nearly constant map (a joint that barely moves over the grid) keeps its ticks in plain units
    from matplotlib.figure import Figure

    from mobman_ros.report.sweep_plot import plain_formatter

    fig = Figure()
    ax = fig.add_subplot()
    mesh = ax.pcolormesh(np.arange(4), np.arange(3), 11.17 + 1e-5 * np.random.default_rng(0).random((3, 4)))
    bar = fig.colorbar(mesh, ax=ax, format=plain_formatter())
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    assert bar.ax.yaxis.get_major_formatter().get_offset() == ""
    labels = [t.get_text() for t in bar.ax.get_yticklabels() if t.get_text()]
    assert labels and all(label.startswith("11.17") for label in labels), labels


def test_sweep_writes_npz_and_plot(tmp_path):
    out, png = tmp_path / "s.npz", tmp_path / "s.png"
    run("mobman_ros.cli.sweep", str(CONFIG / "nonwheeled_two_link.yaml"), "--grid",
        "elbow=-180:180:37,shoulder=0:90:3", "--degrees", "-o", str(out), "--plot", str(png), "--quiet")
    data = np.load(out)
    assert data["principal_variances"].shape == (37, 3, 3) and data["principal_axes"].shape == (37, 3, 3, 3)
    assert data["tip_covariance"].shape == (37, 3, 3, 3) and data["plane_major_axis_angle"].shape == (37, 3)
    assert png.stat().st_size > 10000
    # the in-plane major axis against the planar builder's (an independent formulation of the same arm)
    from mobman_ros.core.model.spec import load_model
    from planar_reference.builder import build_linear_model
    from planar_reference.covariance import stationary_covariance

    planar = load_model(CONFIG / "nonwheeled_two_link.yaml")
    for i, j in ((5, 0), (20, 1), (30, 2)):
        ref = stationary_covariance(build_linear_model(planar, data["theta"][i, j])).principal
        assert data["plane_major_axis_angle"][i, j] == pytest.approx(float(ref.major_axis_angle[0]), abs=1e-9)
    # the thesis: at shoulder 90 deg, elbow 0, the arm moves as a rigid body: no vibration
    i = int(np.argmin(np.abs(data["axis_elbow"])))
    assert data["principal_variances"][i, 2, 0] < 1e-6 * data["principal_variances"][:, 0, 0].max()


def test_sweep_rejects_unknown_joint(tmp_path):
    proc = run("mobman_ros.cli.sweep", str(CONFIG / "nonwheeled_two_link.yaml"), "--grid", "wrist=0:1:3",
               "-o", str(tmp_path / "x.npz"), check=False)
    assert proc.returncode == 2 and "unknown joint 'wrist'" in proc.stderr


def test_progress_writes_lines_when_not_a_terminal(capsys):
    from mobman_ros.cli.common import Progress

    progress = Progress("poses", every=0.0)
    progress(10, 100)
    progress(20, 100)
    progress.close()
    err = capsys.readouterr().err
    assert [line.split(" (")[0] for line in err.splitlines()] == ["10/100 poses", "20/100 poses"]
    assert "\r" not in err
    quiet = Progress("poses", quiet=True, every=0.0)
    quiet(1)
    assert capsys.readouterr().err == ""


def test_negative_angle_lists_are_values_not_options(tmp_path):
    """``--theta -0.3,0.5`` works as ``--theta=-0.3,0.5`` does (argparse alone takes it for an option)."""
    model = str(CONFIG / "quarter_car_two_link.yaml")
    spaced = json.loads(run("mobman_ros.cli.covariance", model, "--theta", "-0.3,0.5", "--speed", "-2", "--json").stdout)
    joined = json.loads(run("mobman_ros.cli.covariance", model, "--theta=-0.3,0.5", "--speed=-2", "--json").stdout)
    assert spaced["theta"] == [-0.3, 0.5] and spaced == joined
    from mobman_ros.cli.common import attach_negative_lists

    assert attach_negative_lists(["--poses", "-10,45.5;45,135", "--degrees", "--frequencies", "1.6,5.5"]) == \
        ["--poses=-10,45.5;45,135", "--degrees", "--frequencies", "1.6,5.5"]
    assert attach_negative_lists(["--theta", "-1e-3,2", "-o", "x"]) == ["--theta=-1e-3,2", "-o", "x"]


def test_covariance_of_a_urdf_chain_model(tmp_path):
    """mobman-covariance on a URDF chain: the keys of a planar model file (one schema), and, the planar arm as a
    URDF, its numbers."""
    from core.test_spatial import planar_arm_urdf, spatial_model_file
    from mobman_ros.core.model.spec import load_model

    planar = load_model(CONFIG / "nonwheeled_two_link.yaml")
    joints = {l.name: {"stiffness": l.stiffness, "damping": l.damping} for l in planar.links}
    spatial_model_file(tmp_path, planar_arm_urdf(planar), joints, {"z": 1.0}, "mount", "tip")
    got = json.loads(run("mobman_ros.cli.covariance", str(tmp_path / "arm.yaml"), "--theta", "-0.3,0.5",
                         "--json").stdout)
    ref = json.loads(run("mobman_ros.cli.covariance", str(CONFIG / "nonwheeled_two_link.yaml"), "--theta",
                         "-0.3,0.5", "--json").stdout)
    assert got["joints"] == ["shoulder", "elbow"] and got["urdf"] and not ref["urdf"]
    assert set(ref) - set(got) == {"plane"} and set(got) <= set(ref)  # one schema, the planar view beside it
    for key, shape in (("tip_covariance", (3, 3)), ("tip_orientation_covariance", (3, 3)),
                       ("tip_velocity_covariance", (3, 3)), ("tip_pose_covariance", (6, 6))):
        assert np.shape(got[key]) == shape == np.shape(ref[key]), key
    assert np.shape(got["principal"]["variances"]) == (3,) and np.shape(got["principal"]["axes"]) == (3, 3)
    for key in ("tip_pose_covariance", "joint_covariance", "joint_velocity_covariance"):
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-9, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(got["principal"]["variances"], ref["principal"]["variances"], rtol=1e-9, atol=1e-15)
    # the planar view against the planar builder (an independent formulation of the same arm)
    from planar_reference.builder import build_linear_model
    from planar_reference.covariance import stationary_covariance

    planar_cov = stationary_covariance(build_linear_model(planar, [-0.3, 0.5]))
    np.testing.assert_allclose(ref["plane"]["tip_covariance"], planar_cov.tip_covariance[0], rtol=1e-9)
    assert ref["plane"]["major_axis_angle"] == pytest.approx(float(planar_cov.principal.major_axis_angle[0]),
                                                             abs=1e-9)
    assert "principal std major" in run("mobman_ros.cli.covariance", str(tmp_path / "arm.yaml"),
                                        "--theta", "0,0").stdout
    proc = run("mobman_ros.cli.covariance", str(tmp_path / "arm.yaml"), "--theta", "0,0", "--speed", "1",
               check=False)
    assert proc.returncode == 2 and "--speed: a nonwheeled model has a shaken base" in proc.stderr
    # identification takes the chain model: the model is accepted, the missing bag is what it says
    proc = run("mobman_ros.cli.identify", str(tmp_path / "x.mcap"), "--model", str(tmp_path / "arm.yaml"),
               check=False)
    assert proc.returncode == 4 and "no such bag" in proc.stderr


def test_simulated_drive_of_a_urdf_full_car(tmp_path):
    """mobman-simulate drive on the UR5e full car (wrists rigid, for speed) with an IMU placed: a constant speed from
    a standing start, the six joints, the IMU, the 6x6 truth."""
    import yaml

    from conftest import read_with_rosbags

    data = yaml.safe_load((CONFIG / "ur5e_husky.yaml").read_text())
    data["urdf"] = str(CONFIG / "ur5e" / "ur5e.urdf")
    data["joints"].update({j: {"rigid": True} for j in ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")})
    data["imu"] = {"xyz": [0.1, 0.0, 0.05], "rpy": [0.0, 0.0, 0.0]}
    (tmp_path / "car.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "d.mcap"
    run("mobman_ros.cli.simulate", "drive", str(tmp_path / "car.yaml"), "-o", str(out), "--theta",
        "0,-1.2,1.6,-1.9,-1.57,0", "--speed", "0.6", "--duration", "1", "--rate", "50", "--realisations", "20")
    topics = read_with_rosbags(out)
    assert {len(topics[t]) for t in ("/joint_states", "/odom", "/base_imu", "/ground_truth/tip_covariance")} == {51}
    assert len(topics["/joint_states"][0][1].name) == 6
    assert {m.twist.twist.linear.x for _, m in topics["/odom"]} == {0.6}
    imu = topics["/base_imu"][10][1].linear_acceleration
    assert abs(imu.z - 9.80665) < 1.0  # gravity, with the body's motion and the noise on it
    cov = np.array(topics["/ground_truth/tip_covariance"][-1][1].pose.covariance).reshape(6, 6)
    assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)
    proc = run("mobman_ros.cli.simulate", "drive", str(tmp_path / "car.yaml"), "-o", str(out), "--theta",
               "0,-1.2,1.6,-1.9,-1.57,0", "--speed", "-1", check=False)
    assert proc.returncode == 2 and "--speed" in proc.stderr


def test_sweep_of_a_urdf_chain_model(tmp_path):
    """mobman-sweep on the bundled UR5e full car: three principal variances, their axes, the core's numbers."""
    from mobman_ros.core.dynamics.spatial import spatial_stationary_covariance
    from mobman_ros.core.model.robot import load_any_model

    out = tmp_path / "s.npz"
    run("mobman_ros.cli.sweep", str(CONFIG / "ur5e_husky.yaml"), "--grid",
        "shoulder_pan_joint=-1.5:1.5:4,elbow_joint=1.0:2.0:3", "--theta", "0,-1.2,1.6,-1.9,-1.57,0",
        "--speed", "0.8", "-o", str(out), "--quiet")
    data = np.load(out)
    assert data["principal_variances"].shape == (4, 3, 3) and data["principal_axes"].shape == (4, 3, 3, 3)
    assert data["tip_covariance"].shape == (4, 3, 3, 3)
    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    for i, j in ((0, 0), (2, 1), (3, 2)):
        ref = spatial_stationary_covariance(spec, data["theta"][i, j], 0.8)
        np.testing.assert_allclose(data["principal_variances"][i, j], ref.principal.variances, rtol=1e-10)
        np.testing.assert_allclose(data["tip_covariance"][i, j], ref.tip_covariance, rtol=1e-10)


def test_covariance_of_the_bundled_ur5e_on_a_full_car():
    """The bundled UR5e on a four-wheeled base: the vehicle-frame keys, both measures, the command's numbers
    those of the core."""
    from mobman_ros.core.dynamics.spatial import spatial_stationary_covariance
    from mobman_ros.core.model.robot import load_any_model

    theta = "0,-1.2,1.6,-1.9,-1.57,0"
    got = json.loads(run("mobman_ros.cli.covariance", str(CONFIG / "ur5e_husky.yaml"), "--theta", theta,
                         "--speed", "0.8", "--json").stdout)
    assert got["model"] == "full_car" and got["speed"] == 0.8 and got["frame"].startswith("vehicle frame")
    assert got["coordinates"][:3] == ["heave", "roll", "pitch"] and len(got["joints"]) == 6
    ref = spatial_stationary_covariance(load_any_model(CONFIG / "ur5e_husky.yaml"),
                                        [float(t) for t in theta.split(",")], 0.8)
    np.testing.assert_allclose(got["tip_pose_covariance"], ref.tip_pose_covariance, rtol=1e-12)
    np.testing.assert_allclose(got["tip_covariance_body"], ref.tip_covariance_body, rtol=1e-12)
    assert got["principal_body"]["variances"][0] < got["principal"]["variances"][0]


def test_speed_limit_command():
    """mobman-speed-limit: the core's numbers, the issue's JSON keys, a bad tolerance refused naming the flag."""
    from mobman_ros.core.analysis.decisions import acceleration_limit, speed_limit
    from mobman_ros.core.model.robot import load_any_model

    got = json.loads(run("mobman_ros.cli.speed_limit", str(CONFIG / "half_car_two_link.yaml"), "--theta",
                         "1.2,-0.5", "--tolerance", "0.0154", "--json").stdout)
    for key in ("speed_limit", "limited", "sigma_major_at_limit", "acceleration_limit", "tolerance", "sigma_level",
                "measure"):
        assert key in got
    spec = load_any_model(CONFIG / "half_car_two_link.yaml")
    assert got["speed_limit"] == speed_limit(spec, [1.2, -0.5], 0.0154).speed_limit
    assert got["acceleration_limit"] == acceleration_limit(spec, [1.2, -0.5], 0.0154).acceleration_limit
    assert got["measure"] == "body" and got["sigma_level"] == 2.0 and got["limited"] is True
    text = run("mobman_ros.cli.speed_limit", str(CONFIG / "ur5e_husky.yaml"), "--theta", "0,-1.2,1.6,-1.9,-1.57,0",
               "--tolerance", "0.05").stdout
    assert "not limited by the tolerance up to 1 m/s" in text
    proc = run("mobman_ros.cli.speed_limit", str(CONFIG / "quarter_car_two_link.yaml"), "--theta", "0,0.6",
               "--tolerance", "-1", check=False)
    assert proc.returncode == 2 and "--tolerance: must be a positive number" in proc.stderr


def test_sweep_with_the_speed_limit(tmp_path):
    """mobman-sweep --speed-limit: the limit at every pose is the core's, saved and plotted."""
    from mobman_ros.core.analysis.decisions import speed_limit
    from mobman_ros.core.model.spec import load_model

    out = tmp_path / "s.npz"
    run("mobman_ros.cli.sweep", str(CONFIG / "half_car_two_link.yaml"), "--grid", "shoulder=-3:3:4,elbow=-2:2:2",
        "--speed-limit", "0.01", "-o", str(out), "--plot", str(tmp_path / "s.png"), "--quiet")
    data = np.load(out)
    spec = load_model(CONFIG / "half_car_two_link.yaml")
    assert data["speed_limit"].shape == (4, 2) and (tmp_path / "s.png").stat().st_size > 0
    for i, j in ((0, 0), (3, 1)):
        assert data["speed_limit"][i, j] == speed_limit(spec, data["theta"][i, j], 0.01).speed_limit
    run("mobman_ros.cli.sweep", str(CONFIG / "half_car_two_link.yaml"), "--grid", "shoulder=-3:3:4,elbow=-2:2:2",
        "--speed-limit", "0.05", "--sigma-level", "3", "--measure", "velocity", "-o", str(out), "--quiet")
    data = np.load(out)
    assert data["speed_limit"][3, 1] == speed_limit(spec, data["theta"][3, 1], 0.05, sigma_level=3.0,
                                                    measure="velocity").speed_limit
    proc = run("mobman_ros.cli.sweep", str(CONFIG / "nonwheeled_two_link.yaml"), "--grid", "shoulder=0:1:2",
               "--speed-limit", "0.01", "-o", str(out), check=False)
    assert proc.returncode == 2 and "no forward speed to limit" in proc.stderr
    proc = run("mobman_ros.cli.sweep", str(CONFIG / "half_car_two_link.yaml"), "--grid", "shoulder=0:1:2",
               "--speed-limit", "0.01", "--sigma-level", "0", "-o", str(out), check=False)
    assert proc.returncode == 2 and "--sigma-level: must be positive" in proc.stderr


@pytest.mark.parametrize("item", ["/joint_states", "/joint_states:=", ":=/robot1/joint_states"])
def test_replay_refuses_a_remap_that_is_not_old_to_new(item):
    proc = run("mobman_ros.cli.replay", str(CONFIG.parent / "bags" / "quarter_car_drive.mcap"), "--remap", item,
               check=False)
    assert proc.returncode == 2 and f"--remap: {item!r} is not OLD:=NEW" in proc.stderr, proc.stderr


@pytest.mark.parametrize("module", sorted({target.split(":")[0] for target in console_scripts().values()
                                           if ".nodes." in target}))
def test_every_node_executable_has_a_help_with_every_parameter_and_its_default(module):
    """tip_variance --help (and identification's) prints the parameters with their defaults and starts nothing;
    after --ros-args, -h is ROS's, not ours."""
    from mobman_ros.nodes import asks_for_help

    node = importlib.import_module(module)
    proc = run(module, "--help")
    assert proc.stdout.startswith("usage: ") and "--ros-args" in proc.stdout
    text = " ".join(proc.stdout.split())  # (wrapped lines joined)
    for name, (default, *_) in node.PARAMETERS.items():
        assert f"{name} ({default!r}): " in text, name
    assert asks_for_help([module, "-h"]) and not asks_for_help([module, "--ros-args", "-h"])


def test_replay_refuses_a_remap_to_what_is_no_topic_name():
    proc = run("mobman_ros.cli.replay", str(CONFIG.parent / "bags" / "quarter_car_drive.mcap"), "--remap",
               "/joint_states:=bad name!", check=False)
    assert proc.returncode == 2 and "--remap: 'bad name!' is no topic name" in proc.stderr, proc.stderr
