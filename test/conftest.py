"""Shared fixtures: bundled models and small hand-made ones."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mobman_ros.core.model.spec import load_model, parse_model  # noqa: E402

CONFIG = ROOT / "config"


def console_scripts() -> dict[str, str]:
    """setup.py's commands: name -> "module:function"."""
    import ast

    for node in ast.walk(ast.parse((ROOT / "setup.py").read_text())):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "COMMANDS":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no COMMANDS")


try:
    from hypothesis import settings

    # CI replays the same examples every run (a failure is reproducible, a pass is not luck); a developer's run
    # explores (HYPOTHESIS_PROFILE=explore)
    settings.register_profile("ci", derandomize=True, print_blob=True)
    settings.register_profile("explore", derandomize=False)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
except ImportError:  # hypothesis is in the test extra; without it those tests fail at import, by name
    pass


def pytest_sessionstart(session):
    """Compile (first run on a machine) or load the numerical kernels once, before any test.

    Otherwise the first node started by a test would spend its start-up
    compiling while the test's timeouts run. A first compile is long, and
    numba compiles on one core. After the linearisation, which every model needs,
    a forked process compiles the half car's modal kernels (the longest
    chain, each needing the one before) into numba's cache, while this
    process compiles the other models'. Then every model is warmed up here,
    from the cache. (pytest-xdist's workers, whose threads make a fork
    unsafe, find the cache filled by the controller: this hook runs before
    it starts them.)
    """
    from mobman_ros.core.dynamics.spatial import build_spatial_model
    from mobman_ros.core.model.robot import as_chain, is_spatial
    from mobman_ros.core.model.spec import read_model_file
    from mobman_ros.estimator import TipVarianceEstimator

    models = [model for model in sorted(CONFIG.glob("*.yaml"))
              if not model.name.endswith(".params.yaml") and not is_spatial(read_model_file(model))]
    half_car = CONFIG / "half_car_two_link.yaml"
    build_spatial_model(as_chain(load_model(half_car)), [0.1, 0.1])
    child = os.fork() if hasattr(os, "fork") and "PYTEST_XDIST_WORKER" not in os.environ else None
    if child == 0:
        try:
            TipVarianceEstimator(load_model(half_car)).warm_up()
        finally:
            os._exit(0)  # (nothing of pytest's runs in the child)
    for model in models:
        if model != half_car:
            TipVarianceEstimator(load_model(model)).warm_up()
    if child:
        os.waitpid(child, 0)
    TipVarianceEstimator(load_model(half_car)).warm_up()


@pytest.fixture(scope="session")
def nonwheeled():
    return load_model(CONFIG / "nonwheeled_two_link.yaml")


@pytest.fixture(scope="session")
def quarter_car():
    return load_model(CONFIG / "quarter_car_two_link.yaml")


@pytest.fixture(scope="session")
def half_car():
    return load_model(CONFIG / "half_car_two_link.yaml")


def rod(name, length=1.0, mass=5.0, stiffness=4000.0, damping=8.0, **kw):
    """A uniform rod link as a model-file mapping."""
    d = dict(name=name, length=length, mass=mass, com=length / 2, inertia=mass * length ** 2 / 12,
             stiffness=stiffness, damping=damping)
    d.update(kw)
    return d


def single_link(q=1.0, **kw):
    return parse_model(dict(model="nonwheeled", links=[rod("j1", **kw)],
                            base_excitation=dict(intensity=dict(z=q))))


# the shared ROS 2 profile checker lies beside the clone (../shared/tools), as in CI
MCAP_CHECK = Path(os.environ.get("MOBMAN_MCAP_CHECK", ROOT.parent / "shared" / "tools" / "mcap_check.py"))


def mcap_check(path):
    """Run the shared ROS 2 profile checker (two independent decoders) on a bag."""
    import subprocess

    # it is always beside the clone (CI lays shared/ there): a missing checker is a broken set-up, not a skip,
    # which would silently drop the checks that follow it in the calling test
    assert MCAP_CHECK.is_file(), f"the shared MCAP profile checker is not at {MCAP_CHECK} (set MOBMAN_MCAP_CHECK)"
    proc = subprocess.run([sys.executable, str(MCAP_CHECK), str(path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def unstamped_copy(source, target, topics=("/joint_states", "/odom")):
    """A copy of a bag with the header stamps of ``topics`` zero (as a driver that does not stamp sends them); the
    log times kept."""
    import struct

    from mobman_ros.bag import BagReader, BagWriter

    with BagReader(source) as reader, BagWriter(target) as out:
        for raw in reader.messages():
            data = raw.data
            if raw.topic in topics:  # the stamp follows the 4-byte CDR encapsulation header
                data = data[:4] + struct.pack("<iI", 0, 0) + data[12:]
            out.add_topic(raw.topic, raw.msgtype)
            out.write_raw(raw.topic, data, raw.log_time_ns)
    return target


def read_with_rosbags(path):
    """topic -> list of (log time ns, message) decoded by rosbags, an independent implementation."""
    from pathlib import Path as _P

    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([_P(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


@pytest.fixture
def ros(tmp_path):
    """Start a tip_variance node process with given parameters and a peer on a fresh domain."""
    import os
    import subprocess

    sys.path.insert(0, str(Path(__file__).resolve().parent / "nodes"))
    from ros_peer import DOMAINS, Peer, start_node

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    started = []

    def launch(namespace: str = "", params_file=None, **params):
        domain = next(DOMAINS)
        proc = start_node(tmp_path, domain, ("-r", f"__ns:={namespace}") if namespace else (), params_file,
                          **params)
        peer = Peer(domain, namespace)
        started.append((proc, peer))
        return proc, peer

    yield launch
    for proc, peer in started:
        peer.close()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


#: the ratio of 99.9 % to 95 % normal quantiles: one 95 % interval, widened by it, misses an honest truth once in
#: a thousand seeds, not once in twenty (a check of one interval must hold for any seed, not only its own)
WIDEN_TO_999 = 3.2905 / 1.95996


def holds(low: float, value: float, high: float, truth: float, widen: float = WIDEN_TO_999) -> bool:
    """Whether the interval [low, high] about ``value``, widened about it by ``widen``, holds ``truth``."""
    return value - widen * (value - low) <= truth <= value + widen * (high - value)
