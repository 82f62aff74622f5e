"""Packaging: the launch file (checked without `launch`), and a colcon build that runs."""

import ast
import json
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from conftest import ROOT

LAUNCH = ROOT / "launch" / "tip_variance.launch.py"


def console_scripts():
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "COMMANDS":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no COMMANDS")


def test_launch_file_names_what_exists():
    tree = ast.parse(LAUNCH.read_text())  # it parses
    calls = {c.func.id if isinstance(c.func, ast.Name) else c.func.attr: c for c in ast.walk(tree)
             if isinstance(c, ast.Call) and isinstance(c.func, (ast.Name, ast.Attribute))}
    node = calls["Node"]
    kwargs = {k.arg: k.value for k in node.keywords}
    assert ast.literal_eval(kwargs["package"]) == "mobman_ros"
    assert ast.literal_eval(kwargs["executable"]) in console_scripts()
    strings = [c.value for c in ast.walk(tree) if isinstance(c, ast.Constant) and isinstance(c.value, str)]
    assert "tip_variance.params.yaml" in strings and (ROOT / "config" / "tip_variance.params.yaml").is_file()
    default_model = next(s for s in strings if s.endswith(".yaml") and s != "tip_variance.params.yaml")
    assert (ROOT / "config" / default_model).is_file()
    assert "launch/*.launch.py" in (ROOT / "setup.py").read_text()


def test_params_file_matches_the_declared_parameters():
    pytest.importorskip("rclpy")
    from mobman_ros.nodes.tip_variance import PARAMETERS

    params = yaml.safe_load((ROOT / "config" / "tip_variance.params.yaml").read_text())["tip_variance"]["ros__parameters"]
    assert set(params) == set(PARAMETERS)
    for name, value in params.items():
        default = PARAMETERS[name][0]
        assert type(value) is type(default) or (isinstance(default, float) and isinstance(value, float)), name


@pytest.mark.skipif(shutil.which("colcon", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
                    is None, reason="colcon not installed")
def test_colcon_build_and_run(tmp_path):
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
    out = subprocess.run([sys.executable, str(install / "lib" / "mobman_ros" / "mobman-covariance"),
                          str(install / "share" / "mobman_ros" / "config" / "quarter_car_two_link.yaml"),
                          "--theta", "0,0", "--speed", "3", "--json"], env=run_env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)  # compiles the kernels at the new location
    assert out.returncode == 0, out.stderr
    # the bundled URDF chain model finds its URDF where it is installed
    out = subprocess.run([sys.executable, str(install / "lib" / "mobman_ros" / "mobman-covariance"),
                          str(install / "share" / "mobman_ros" / "config" / "ur5e_husky.yaml"),
                          "--theta", "0,-1.2,1.6,-1.9,-1.57,0", "--speed", "0.5", "--json"], env=run_env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and str(install / "share") in json.loads(out.stdout)["urdf"], out.stderr
    # the installed package finds its bundled files without AMENT_PREFIX_PATH and outside the source tree
    probe = subprocess.run([sys.executable, "-c", "from mobman_ros.resources import resource; "
                            "print(resource('bags', 'quarter_car_drive.mcap'))"],
                           env={k: v for k, v in run_env.items() if k != "AMENT_PREFIX_PATH"}, cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    assert str(install) in probe.stdout
