"""mobman-fleet: the same rows as mobman-process bag by bag, sequential or on Ray, resumable after a kill."""

import math
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CONFIG, read_with_rosbags, unstamped_copy
from mobman_ros.core.model.spec import load_model
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag

QC = CONFIG / "quarter_car_two_link.yaml"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Six bags: five short quarter-car drives (poses and roads of their own) and one damaged beyond reading."""
    spec = load_model(QC)
    root = tmp_path_factory.mktemp("fleet") / "bags"
    root.mkdir()
    for k in range(5):
        drive = simulate_drive(spec, [0.2 * k, 0.5], rate=50.0, n_realisations=2, seed=k,
                               profile=SpeedProfile(accel=2.0, cruise_speed=2.0 + k, cruise_time=3.0,
                                                    rest_before=0.5, rest_after=0.5))
        write_drive_bag(root / f"robot{k}.mcap", spec, drive)
    (root / "robot5.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 40)
    return root


def fleet_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "mobman_ros.cli.fleet", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def same_rows(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for key in x:
            if isinstance(x[key], float) and math.isnan(x[key]):
                assert isinstance(y[key], float) and math.isnan(y[key]), key
            else:
                assert x[key] == y[key], (key, x[key], y[key])


def test_ray_and_sequential_give_mobman_process_rows(fleet, tmp_path):
    from mobman_ros.fleet.report import read_table

    proc = fleet_cli(fleet, "--model", QC, "-o", tmp_path / "seq", "--sequential", "--quiet")
    assert proc.returncode == 0, proc.stderr
    sequential = read_table(tmp_path / "seq" / "fleet.parquet")
    proc = fleet_cli(fleet, "--model", QC, "-o", tmp_path / "ray", "--jobs", "2", "--quiet", "--outputs",
                     tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    on_ray = read_table(tmp_path / "ray" / "fleet.parquet")
    same_rows(sequential, on_ray)
    assert "6 bag(s): 5 processed, 1 failed" in proc.stdout and (tmp_path / "ray" / "summary.png").stat().st_size
    whole = [r for r in on_ray if r["regime"] == "all"]
    assert [r["bag"].rsplit("/", 1)[-1] for r in whole] == [f"robot{k}.mcap" for k in range(6)]
    assert whole[5]["error"] and whole[5]["estimates"] == 0
    assert {r["regime"] for r in on_ray} == {"all", "at rest", "accelerating", "stationary"}
    # the same numbers as mobman-process's own output for that bag (its principal topic: the major variance)
    first = [r for r in on_ray if r["bag"].endswith("robot1.mcap")]
    principal = read_with_rosbags(tmp_path / "out" / "robot1_tip_variance.mcap")["/tip_variance/principal"]
    major = np.sqrt([m.vector.x for _, m in principal])
    assert first[0]["sigma_major_max"] == pytest.approx(major.max(), rel=1e-12)
    assert first[0]["sigma_major_p50"] == pytest.approx(np.percentile(major, 50), rel=1e-12)
    assert first[0]["estimates"] == major.size and first[0]["messages_rejected"] == 0
    regimes = {r["regime"]: r for r in first}
    assert sum(r["duration"] for k, r in regimes.items() if k != "all") == pytest.approx(first[0]["duration"])
    # 3 s at 3 m/s and the ramps to and from it at 2 m/s^2: 9 + 4.5 m (each estimate stands for the step before it)
    assert first[0]["distance"] == pytest.approx(13.5, rel=0.01)


def test_the_speed_tolerance_reaches_each_bags_estimator(fleet, tmp_path):
    """--speed-tolerance gives each bag mobman-process's outputs with the same setting (not those without it);
    a negative one is refused before any bag is read."""
    from mobman_ros.fleet.run import BagSettings, process_one

    bag = fleet / "robot2.mcap"
    majors = {}
    for tol in (0.0, 0.5):
        out = tmp_path / f"fleet_{tol}"
        out.mkdir()
        settings = BagSettings.of({"speed_tolerance": tol})
        assert not process_one(str(bag), str(QC), str(out), settings)["rows"][0]["error"]
        fleet_major = [m.vector.x for _, m in read_with_rosbags(out / "robot2_tip_variance.mcap")[
            "/tip_variance/principal"]]
        done = subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(bag), "--model", str(QC), "-o",
                               str(tmp_path / f"process_{tol}.mcap"), "--speed-tolerance", str(tol), "--jobs", "1"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert fleet_major == [m.vector.x for _, m in read_with_rosbags(tmp_path / f"process_{tol}.mcap")[
            "/tip_variance/principal"]]
        majors[tol] = fleet_major
    assert majors[0.0] != majors[0.5]
    proc = fleet_cli(fleet, "--model", QC, "-o", tmp_path / "bad", "--speed-tolerance", "-1", "--quiet")
    assert proc.returncode != 0 and "--speed-tolerance" in proc.stderr and "Traceback" not in proc.stderr


def test_the_stamp_source_reaches_each_bags_run(fleet, tmp_path):
    """A robot whose drivers leave their stamps zero: with the header stamps its joint states are rejected as out
    of order, with stamp_source receive (mobman-fleet --stamps receive) every one is estimated."""
    from mobman_ros.fleet.run import BagSettings, process_one

    bag = unstamped_copy(fleet / "robot2.mcap", tmp_path / "unstamped.mcap")
    header, receive = (process_one(str(bag), str(QC), None, BagSettings.of({"stamp_source": s}))["rows"][0]
                       for s in ("header", "receive"))
    assert header["estimates"] == 1 and header["messages_rejected"] > 100 and not header["error"]
    stamped = process_one(str(fleet / "robot2.mcap"), str(QC), None)["rows"][0]  # (its log times are its stamps)
    assert receive["messages_rejected"] == 0 and receive["estimates"] == stamped["estimates"] > 100
    assert receive["sigma_major_p95"] == stamped["sigma_major_p95"]


def test_a_namespaced_robots_topics_reach_each_bags_run(fleet, tmp_path):
    """A robot recorded in a namespace (/robot1/joint_states, /robot1/odom): with the default topics its bag has
    no inputs (an error row that says so); with mobman-fleet --joint-states-topic and --odom-topic, or
    --namespace, its rows are the root-namespace bag's; with the robot's params file, those of its settings."""
    from mobman_ros.bag import BagReader, BagWriter
    from mobman_ros.fleet.report import read_table
    from mobman_ros.fleet.run import BagSettings, process_one

    bag = tmp_path / "namespaced.mcap"
    with BagReader(fleet / "robot2.mcap") as reader, BagWriter(bag) as out:
        for raw in reader.messages():
            out.add_topic("/robot1" + raw.topic, raw.msgtype)
            out.write_raw("/robot1" + raw.topic, raw.data, raw.log_time_ns)
    default = process_one(str(bag), str(QC), None)["rows"][0]
    assert "no /joint_states topic; is it /robot1/joint_states (another namespace)?" in default["error"]
    want = process_one(str(fleet / "robot2.mcap"), str(QC), None)["rows"]
    topics = {"joint_states_topic": "/robot1/joint_states", "odom_topic": "/robot1/odom"}
    for settings in (BagSettings.of(topics), BagSettings.of({}, namespace="/robot1")):  # (relative topics resolve)
        got = process_one(str(bag), str(QC), None, settings)["rows"]
        assert [{k: v for k, v in row.items() if k != "bag"} for row in got] == \
               [{k: v for k, v in row.items() if k != "bag"} for row in want] and want[0]["estimates"] > 100
    proc = fleet_cli(bag, "--model", QC, "-o", tmp_path / "report", "--sequential", "--quiet",
                     "--joint-states-topic", "/robot1/joint_states", "--odom-topic", "/robot1/odom")
    assert proc.returncode == 0, proc.stderr
    assert "1 bag(s): 1 processed, 0 failed" in proc.stdout, proc.stdout
    # the robot's node params file (its model and a pose tolerance) and namespace: the rows of the same settings
    params = tmp_path / "params.yaml"
    params.write_text(f"/**/tip_variance:\n  ros__parameters:\n    model_file: {QC}\n    speed_tolerance: 0.5\n"
                      "    tolerance: 0.01\n")
    proc = fleet_cli(bag, "--params-file", params, "--namespace", "/robot1", "-o", tmp_path / "by_file",
                     "--sequential", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "not used offline (what the live node alone does): tolerance" in proc.stderr
    by_file = read_table(tmp_path / "by_file" / "fleet.parquet")
    same = process_one(str(bag), str(QC), None,
                       BagSettings.of({"speed_tolerance": 0.5}, namespace="/robot1"))["rows"]
    figures = ("estimates", "sigma_major_p50", "sigma_major_p95")
    assert [[row[k] for k in figures] for row in by_file] == [[row[k] for k in figures] for row in same]
    assert [row["sigma_major_p95"] for row in same] != [row["sigma_major_p95"] for row in want]


def test_a_killed_run_resumes_without_computing_twice(fleet, tmp_path):
    from mobman_ros.fleet.report import read_table

    report = tmp_path / "r"
    # killed in its sequential loop (a Ray driver killed leaves Ray's own processes to wind down); resumed on Ray
    cmd = [sys.executable, "-m", "mobman_ros.cli.fleet", str(fleet), "--model", str(QC), "-o", str(report),
           "--sequential", "--quiet"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list((report / "bags").glob("*.json"))) < 2:
        time.sleep(0.05)
    first.kill()
    first.wait()
    done = len(list((report / "bags").glob("*.json")))
    assert 2 <= done < 6 and not (report / "fleet.parquet").exists()
    import hashlib

    def digests():  # each done bag's output (its row file, written whole once the bag is done), by content
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in (report / "bags").glob("*.json")}

    before = digests()
    proc = fleet_cli(fleet, "--model", QC, "-o", report, "--jobs", "2", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert f"computed {6 - done} bag(s), {done} already done" in proc.stdout
    # the outcome: the done bags' outputs untouched (not recomputed, not rewritten), the others added
    after = digests()
    assert {k: after.get(k) for k in before} == before and len(after) > len(before)
    proc = fleet_cli(fleet, "--model", QC, "-o", tmp_path / "fresh", "--sequential", "--quiet")
    same_rows(read_table(report / "fleet.parquet"), read_table(tmp_path / "fresh" / "fleet.parquet"))


def test_models_are_chosen_by_glob_or_robot_name(tmp_path):
    from pathlib import Path

    from mobman_ros.fleet.run import ModelChoice

    choice = ModelChoice("default.yaml", (("*/ships/*.mcap", "ship.yaml"), ("r7", "r7.yaml"), ("husky", "h.yaml")))
    assert choice.for_bag(Path("/data/ships/deck1.mcap")) == "ship.yaml"
    assert choice.for_bag(Path("/data/robots/r7/run3.mcap")) == "r7.yaml"
    assert choice.for_bag(Path("/data/husky_2026-12-01.mcap")) == "h.yaml"
    assert choice.for_bag(Path("/data/huskyx.mcap")) == "default.yaml"
    assert ModelChoice(None, (("r7", "r7.yaml"),)).for_bag(Path("/data/r8/a.mcap")) is None


def test_bags_are_found_as_files_rosbag2_directories_and_globs(tmp_path):
    """A folder is searched for .mcap and .db3 files and rosbag2 directories (each one bag, its files not
    counted again); globs and repeats give each bag once."""
    from mobman_ros.fleet.run import expand_bags

    (tmp_path / "robots" / "r7" / "run1").mkdir(parents=True)
    for name in ("robots/a.mcap", "robots/b.db3", "robots/notes.txt", "robots/r7/c.mcap", "robots/r7/run1/run1_0.db3",
                 "robots/r7/run1/metadata.yaml"):
        (tmp_path / name).write_text("")
    found = expand_bags([str(tmp_path / "robots"), str(tmp_path / "robots" / "*.mcap")])
    assert found == sorted((tmp_path / name).resolve() for name in ("robots/a.mcap", "robots/b.db3",
                                                                     "robots/r7/c.mcap", "robots/r7/run1"))


def test_the_bags_sigmas_are_each_estimates_deflection(tmp_path):
    """Samples keeps what an estimate's major sigmas need and takes them for the whole bag at once: the same
    numbers, bit for bit, as each estimate's own deflection("level") and deflection("body")."""
    from mobman_ros.core.model.robot import load_any_model
    from mobman_ros.fleet.rows import Samples
    from mobman_ros.offline import process_bag

    samples, level, body = Samples.empty(), [], []

    def observe(estimate):
        samples.add(estimate)
        level.append(estimate.deflection("level")[0])
        body.append(estimate.deflection("body")[0])

    process_bag(CONFIG.parent / "bags" / "half_car_drive.mcap", load_any_model(CONFIG / "half_car_two_link.yaml"),
                tmp_path / "out.mcap", jobs=1, observer=observe)
    assert len(level) > 100 and samples.level_sigmas().tolist() == level and samples.body_sigmas().tolist() == body
    assert Samples.empty().body_sigmas().size == 0


def test_a_second_run_recomputes_what_other_settings_or_an_edited_model_would_change(fleet, tmp_path):
    """The saved results are keyed by bag, model and settings: the same run skips every bag; another tolerance,
    or the model file edited, computes every bag again (and the tolerance shows in the rows)."""
    import shutil

    from mobman_ros.fleet.run import BagSettings, ModelChoice, run_fleet

    bags = [fleet / "robot1.mcap", fleet / "robot2.mcap"]
    model = tmp_path / "qc.yaml"
    shutil.copy(QC, model)
    report = tmp_path / "report"

    def run(tolerance):
        return run_fleet(bags, ModelChoice(str(model)), report, settings=BagSettings(tolerance=tolerance),
                         use_ray=False)

    first = run(0.005)
    assert (first.computed, first.skipped) == (2, 0)
    again = run(0.005)
    assert (again.computed, again.skipped) == (0, 2) and again.results == first.results
    looser = run(0.1)  # (the tips shake by 10-20 mm: above 5 mm all the time, never above 100 mm)
    assert (looser.computed, looser.skipped) == (2, 0)
    for bag in bags:
        rows = first.results[str(bag)]["rows"][0], looser.results[str(bag)]["rows"][0]
        assert rows[0]["time_above_tolerance"] == rows[0]["duration"] > 0 and rows[1]["time_above_tolerance"] == 0
    model.write_text(model.read_text() + "\n# edited\n")
    assert run(0.005).computed == 2
