"""Packaging: the launch file (checked without `launch`), and a colcon build that runs."""

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from conftest import ROOT, console_scripts

LAUNCH = ROOT / "launch" / "tip_variance.launch.py"


def _calls(tree, name):
    return [c for c in ast.walk(tree) if isinstance(c, ast.Call) and
            (c.func.id if isinstance(c.func, ast.Name) else getattr(c.func, "attr", "")) == name]


def test_launch_file_names_what_exists():
    tree = ast.parse(LAUNCH.read_text())  # it parses
    nodes = {ast.literal_eval({k.arg: k.value for k in c.keywords}["package"]): {k.arg: k.value for k in c.keywords}
             for c in _calls(tree, "Node")}
    kwargs = nodes["mobman_ros"]
    assert ast.literal_eval(kwargs["executable"]) in console_scripts()
    # RViz only when asked (rviz:=true), with the shipped view and the fixed frame the argument gives
    rviz = nodes["rviz2"]
    condition = ast.unparse(rviz["condition"])
    assert condition == "IfCondition(LaunchConfiguration('rviz'))", condition
    arguments = ast.unparse(rviz["arguments"])
    assert "'tip_variance.rviz'" in arguments and "'-f', LaunchConfiguration('rviz_fixed_frame')" in arguments
    # in the node's namespace, its view's topics remapped there (resolved by rcl in test_node_on_a_robot)
    assert ast.unparse(rviz["namespace"]) == "LaunchConfiguration('namespace')" and "remappings" in rviz
    declared = {ast.literal_eval(c.args[0]): {k.arg: k.value for k in c.keywords}
                for c in _calls(tree, "DeclareLaunchArgument")}
    assert ast.literal_eval(declared["rviz"]["default_value"]) == "false"
    # namespace:=robot1 puts the node (its relative inputs and private outputs) under /robot1; default the root
    assert ast.literal_eval(declared["namespace"]["default_value"]) == ""
    assert ast.unparse(kwargs["namespace"]) == "LaunchConfiguration('namespace')"
    from mobman_ros.outputs import default_frame

    assert ast.literal_eval(declared["rviz_fixed_frame"]["default_value"]) == default_frame(True)
    strings = [c.value for c in ast.walk(tree) if isinstance(c, ast.Constant) and isinstance(c.value, str)]
    assert "tip_variance.params.yaml" in strings and (ROOT / "config" / "tip_variance.params.yaml").is_file()
    default_model = next(s for s in strings if s.endswith(".yaml") and s != "tip_variance.params.yaml")
    assert (ROOT / "config" / default_model).is_file()
    assert "launch/*.launch.py" in (ROOT / "setup.py").read_text()


def test_params_file_matches_the_declared_parameters():
    from mobman_ros.nodes.tip_variance import PARAMETERS

    shipped = yaml.safe_load((ROOT / "config" / "tip_variance.params.yaml").read_text())
    params = shipped["/**/tip_variance"]["ros__parameters"]  # (the node in any namespace)
    assert set(params) == set(PARAMETERS)
    for name, value in params.items():
        default = PARAMETERS[name][0]
        assert type(value) is type(default) or (isinstance(default, float) and isinstance(value, float)), name


def test_colcon_build_and_run(tmp_path):
    # colcon comes with the test extras: without it the set-up is broken, which is a failure here, not a skip
    assert shutil.which("colcon", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")), \
        "colcon not found: install the test extras (pip install -e '.[ros,test,fleet]')"
    src = tmp_path / "ws" / "src" / "mobman_ros"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    for rel in filter(None, files):
        target = src / rel.decode()
        target.parent.mkdir(parents=True, exist_ok=True)
        if (ROOT / rel.decode()).is_file():
            shutil.copy2(ROOT / rel.decode(), target)
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    build = subprocess.run(["colcon", "build", "--packages-select", "mobman_ros"], cwd=tmp_path / "ws", env=env,
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    install = tmp_path / "ws" / "install" / "mobman_ros"
    site = next(install.glob("lib/python*/site-packages"))
    run_env = dict(env, PYTHONPATH=str(site))
    for script in console_scripts():
        assert (install / "lib" / "mobman_ros" / script).is_file(), script
    # the kernels compiled in the source tree serve the installed copy, as a user's second run finds them (numba
    # keys its cache by the source file's stamp, which copy2 and the install keep; where a stamp differs it
    # compiles): the test runs the installed package, not numba's compiler a second time
    for cached in (ROOT / "mobman_ros").rglob("__pycache__/*.nb[ic]"):
        target = site / "mobman_ros" / cached.relative_to(ROOT / "mobman_ros")
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(cached, target)
    out = subprocess.run([sys.executable, str(install / "lib" / "mobman_ros" / "mobman-covariance"),
                          str(install / "share" / "mobman_ros" / "config" / "quarter_car_two_link.yaml"),
                          "--theta", "0,0", "--speed", "3", "--json"], env=run_env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["speed"] == 3.0
    # the bundled URDF chain model finds its URDF where it is installed
    out = subprocess.run([sys.executable, "-c", "import sys; from mobman_ros.core.model.robot import load_any_model; "
                          "spec = load_any_model(sys.argv[1]); print(spec.urdf, spec.n_links)",
                          str(install / "share" / "mobman_ros" / "config" / "ur5e_husky.yaml")], env=run_env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    urdf, n_links = out.stdout.split()
    assert urdf.startswith(str(install / "share")) and Path(urdf).is_file() and n_links == "6", out.stdout
    # the installed package finds its bundled files without AMENT_PREFIX_PATH and outside the source tree
    probe = subprocess.run([sys.executable, "-c", "from mobman_ros.resources import resource; "
                            "print(resource('bags', 'quarter_car_drive.mcap'))"],
                           env={k: v for k, v in run_env.items() if k != "AMENT_PREFIX_PATH"}, cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    assert str(install) in probe.stdout


def test_package_data_carries_the_bundled_models_and_bags(tmp_path):
    """A wheel (what `pip install .` builds) carries config/ and bags/ inside the package, so a bundled model or
    bag is found by name with no source tree and no ament prefix."""
    build = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(tmp_path / "lib")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    shutil.rmtree(ROOT / "build", ignore_errors=True)
    package = tmp_path / "lib" / "mobman_ros"
    for name in ("ur5e_husky.yaml", "quarter_car_two_link.yaml", "ur5e/ur5e.urdf", "tip_variance.params.yaml",
                 "arm7/arm7.urdf", "arm7_shaker.yaml", "ur5e_shaker_nominal.yaml", "tip_variance.rviz"):
        assert (package / "config" / name).is_file(), name
    # every bundled file: what the source tree has, the package has
    for source in (ROOT / "config").rglob("*"):
        if source.is_file():
            assert (package / "config" / source.relative_to(ROOT / "config")).is_file(), source
    for name in ("quarter_car_drive.mcap", "thesis_campaign.mcap", "ur5e_campaign.mcap"):
        assert (package / "bags" / name).is_file(), name
    probe = subprocess.run([sys.executable, "-c", "from mobman_ros.resources import model_file, resource; "
                            "print(model_file('ur5e_husky')); print(resource('bags', 'ship_deck.mcap'))"],
                           env={k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"} | {
                               "PYTHONPATH": str(tmp_path / "lib")}, cwd=tmp_path, capture_output=True, text=True,
                           timeout=60)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split() == [str(package / "config" / "ur5e_husky.yaml"), str(package / "bags" / "ship_deck.mcap")]


def test_offline_tools_need_only_the_base_requirements():
    """`pip install .` without extras (ROS 2 from the system, or none): the bag and model commands import without
    rclpy, and every third-party module their code imports is a base requirement."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    requires = ast.literal_eval(next(k.value for k in call.keywords if k.arg == "install_requires"))
    names = {r.split(">")[0].split("=")[0].strip().lower().replace("_", "-") for r in requires}
    assert {"mcap", "mcap-ros2-support", "rosbags"} <= names
    commands = ["covariance", "sweep", "simulate", "process", "identify", "speed_limit", "excitation"]
    code = ("import sys; sys.modules['rclpy'] = None\n"  # import rclpy raises ImportError
            + "".join(f"import mobman_ros.cli.{c}\n" for c in commands)
            + "import mobman_ros.bag\n"
            + "print([m.__file__ for n, m in sys.modules.items() if n.startswith('mobman_ros') and m is not None "
              "and getattr(m, '__file__', None)])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    imported = set()
    for path in ast.literal_eval(out.stdout.strip().splitlines()[-1]):
        for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    from importlib.metadata import packages_distributions

    providers = packages_distributions()
    third_party = {m for m in imported if m not in sys.stdlib_module_names and m != "mobman_ros"}
    # imports guarded for the node's optional parts (rclpy, ray, pyarrow) are the extras', and ament's index (a
    # package:// URDF: the system's ROS 2, or the [ros] extra) is ROS's own; the rest is required
    optional = {"rclpy", "ray", "pyarrow", "rosidl_runtime_py", "std_msgs", "builtin_interfaces", "ament_index_python"}
    dists = {d.lower().replace("_", "-") for m in third_party - optional for d in providers.get(m, [m])}
    missing = dists - names
    assert not missing, f"imported by the offline tools' code but not a base requirement: {sorted(missing)}"


def test_every_command_takes_a_bundled_model_by_name(tmp_path):
    """From a directory with no config/ in it, a bundled model's name works as a path does."""
    scripts = os.path.dirname(sys.executable)
    out = subprocess.run([os.path.join(scripts, "mobman-covariance"), "ur5e_husky.yaml", "--theta",
                          "0,-1.2,1.6,-1.9,-1.57,0", "--speed", "0.5", "--json"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    out = subprocess.run([os.path.join(scripts, "mobman-speed-limit"), "quarter_car_two_link", "--theta", "0,0",
                          "--tolerance", "0.01", "--json"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    from mobman_ros.resources import resource

    bag = resource("bags", "quarter_car_drive.mcap")
    out = subprocess.run([os.path.join(scripts, "mobman-process"), str(bag), "--model", "quarter_car_two_link.yaml",
                          "-o", str(tmp_path / "out.mcap"), "--jobs", "1"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    out = subprocess.run([os.path.join(scripts, "mobman-covariance"), "no_such_robot", "--theta", "0"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 3 and "no_such_robot" in out.stderr, out.stderr


def test_the_rviz_view_shows_what_the_node_publishes():
    """config/tip_variance.rviz parses (YAML, as rviz2 writes it) and names the node's topics with QoS a subscriber
    gets them with, the robot description, and the frame the node publishes in."""
    from mobman_ros.outputs import OutputConfig, OutputStage, default_frame

    view = yaml.safe_load((ROOT / "config" / "tip_variance.rviz").read_text())
    manager = view["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == default_frame(True)
    displays = {d["Class"]: d for d in manager["Displays"]}
    stage = OutputStage(OutputConfig(frame_id=default_frame(True), prefix="~", name="/tip_variance"))

    def resolved(topic):  # the node's private topics under its name (tip_variance, as the launch file names it)
        return topic.replace("~", "/tip_variance", 1)

    robot = displays["rviz_default_plugins/RobotModel"]
    assert robot["Description Source"] == "Topic" and robot["Description Topic"]["Value"] == "/robot_description"
    assert robot["Description Topic"]["Durability Policy"] == "Transient Local"
    markers = displays["rviz_default_plugins/MarkerArray"]["Topic"]
    assert markers["Value"] == resolved(stage.topic("markers")) == "/tip_variance/markers"
    assert markers["Durability Policy"] == "Transient Local" and markers["Reliability Policy"] == "Reliable"
    pose = displays["rviz_default_plugins/PoseWithCovariance"]["Topic"]
    assert pose["Value"] == resolved(stage.topic("pose")) == "/tip_variance/pose"
    assert pose["Reliability Policy"] == "Reliable" and pose["Durability Policy"] == "Volatile"
    assert displays["rviz_default_plugins/PoseWithCovariance"]["Covariance"]["Value"] is True


def test_the_performance_document_script_names_a_wrong_benchmark():
    """scripts/make_performance_doc.py (what writes docs/performance.md) refuses an unknown benchmark by name,
    before running anything, and lists the ones it knows."""
    script = ROOT / "scripts" / "make_performance_doc.py"
    done = subprocess.run([sys.executable, str(script), "--only", "core,warp"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "unknown benchmark(s) warp" in done.stderr and "node_arm7" in done.stderr
    assert "--only" in subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True,
                                      timeout=60, check=True).stdout
