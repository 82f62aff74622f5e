"""mobman-excitation on a simulated drive whose body IMU the simulator writes (sample means, gravity, noise)."""

import json
import subprocess
import sys

import pytest

from conftest import CONFIG, holds, mcap_check, read_with_rosbags
from mobman_ros.core.model.spec import load_model
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag

QC = CONFIG / "quarter_car_two_link.yaml"


@pytest.fixture(scope="module")
def imu_bag(tmp_path_factory):
    """Rest, accelerate to 2 m/s, cruise 150 s, brake, rest: the IMU at 100 Hz, 0.01 m/s^2 of noise a sample."""
    spec = load_model(QC)
    drive = simulate_drive(spec, [0.3, 0.5], rate=100.0, n_realisations=2, seed=3,
                           profile=SpeedProfile(accel=1.0, cruise_speed=2.0, cruise_time=150.0, rest_before=5.0,
                                                rest_after=5.0))
    path = tmp_path_factory.mktemp("imu") / "drive.mcap"
    write_drive_bag(path, spec, drive, imu_topic="/base_imu", imu_noise=0.01)
    return spec, drive, path


def run(*args):
    return subprocess.run([sys.executable, "-m", "mobman_ros.cli.excitation", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def test_the_road_variance_of_a_drive_and_its_windows(imu_bag, tmp_path):
    spec, drive, path = imu_bag
    assert "ok" in mcap_check(path)
    imu = read_with_rosbags(path)["/base_imu"]
    assert len(imu) == drive.times.size
    assert imu[100][1].linear_acceleration.z == pytest.approx(drive.imu_accel[100, 2], abs=0.06)
    out = tmp_path / "e.json"
    proc = run(path, "--model", QC, "--json", out, "--plot", tmp_path / "e.png", "--window", "50")
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out.read_text())
    road = got["road"]
    low, high = road["variance_ci95"]
    assert holds(low, road["variance"], high, spec.road.variance) and low < road["variance"] < high
    assert road["iso8608_class"] == "C" and road["alpha"] == spec.road.alpha and road["alpha_ci95"] is None
    assert road["track_correlation"] == 1.0 and road["track_correlation_ci95"] is None  # (one track)
    assert road["speed"] == pytest.approx(2.0, abs=1e-3) and road["segments"] >= 20
    windows = got["windows"]
    assert [w["t_start"] for w in windows] == pytest.approx([0.0, 50.0, 100.0, 150.0])
    estimated = [w for w in windows if "road" in w]
    assert len(estimated) >= 2 and all("error" in w for w in windows if "road" not in w)
    assert (tmp_path / "e.png").stat().st_size > 0 and "ISO 8608 class C" in proc.stdout


def test_what_the_bag_lacks_is_named(imu_bag, tmp_path):
    _, _, path = imu_bag
    proc = run(path, "--model", QC, "--imu-topic", "/nope")
    assert proc.returncode == 4 and "no (finite) messages on /nope" in proc.stderr
    proc = run(path, "--model", QC, "--segment", "400")
    assert proc.returncode == 2 and "no estimate" in proc.stderr and "shorter than a window" in proc.stderr
    proc = run(path, "--model", QC, "--band", "3")
    assert proc.returncode == 2 and "--band: expected LOW,HIGH" in proc.stderr
    proc = run(path, "--model", QC, "--fit-track-correlation")
    assert proc.returncode == 2 and "a quarter_car runs on one track" in proc.stderr


def test_mobman_process_estimates_the_road_as_the_node_does(imu_bag, tmp_path):
    """--estimate-excitation: the IMU read and accounted for, the covariances at cruise scaled by the estimated
    ratio, the band written; every estimate of the cruise near the road simulated (the model file's: ratio 1;
    a 40 s estimate's spread is ~4 %, the intervals' coverage is the core tests')."""
    import numpy as np

    from planar_reference.builder import build_linear_model
    from planar_reference.covariance import stationary_covariance
    from mobman_ros.messages import planar_covariance

    spec, drive, path = imu_bag
    out = tmp_path / "o.mcap"
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(path), "--model", str(QC), "-o",
                           str(out), "--mode", "stationary", "--estimate-excitation", "--excitation-window", "40",
                           "--excitation-segment", "5", "--jobs", "1"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    imu_line = [line for line in proc.stdout.splitlines() if line.startswith("/base_imu")][0].split()
    assert imu_line[1] == imu_line[2] == str(drive.times.size)  # read = used
    got = read_with_rosbags(out)
    bands = got["/tip_variance/principal_ci95"]
    assert len(bands) > 1000
    last_t, band = bands[-1 - 1200]  # 12 s before the end: at cruise (braking 2 s and rest 5 s follow it)
    ratio = band.vector.z
    model = stationary_covariance(build_linear_model(spec, [0.3, 0.5]), 2.0)
    major = float(model.principal.variances[0, 0])
    assert band.vector.x < ratio * major < band.vector.y
    cruise_ratios = {round(b.vector.z, 12) for _, b in bands[-1 - 12000:-1 - 1200]}
    assert len(cruise_ratios) >= 10 and all(0.8 < r < 1.25 for r in cruise_ratios), sorted(cruise_ratios)
    pose = dict(got["/tip_variance/pose"])[last_t]
    np.testing.assert_allclose(planar_covariance(pose.pose.covariance), ratio * model.tip_covariance_full[0],
                               rtol=1e-9, atol=1e-18)


@pytest.fixture(scope="module")
def shaken_bag(tmp_path_factory):
    """A non-wheeled arm held still on a base shaken 4x as hard as its model file says (white vertical
    acceleration, 100 Hz sample means, no rates: REP-145), 30 s, joint states at 10 Hz."""
    import math

    import numpy as np

    from mobman_ros.bag import BagWriter
    from mobman_ros.core.dynamics.excitation import GRAVITY
    from mobman_ros.messages import header_ns

    rng = np.random.default_rng(8)
    path = tmp_path_factory.mktemp("shaken") / "shaken.mcap"
    fs, n = 100.0, 3000
    with BagWriter(path) as bag:
        for k in range(n):
            stamp_ns = 1_000_000_000_000 + k * 10_000_000
            bag.write("/base_imu", "sensor_msgs/msg/Imu", {
                "header": header_ns(stamp_ns, "base_link"), "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity_covariance": [-1.0] + [0.0] * 8,
                "linear_acceleration": {"x": 0.0, "y": 0.0, "z": GRAVITY + math.sqrt(4.0 * fs) * rng.standard_normal()}},
                stamp_ns)
            if k % 10 == 0:
                bag.write("/joint_states", "sensor_msgs/msg/JointState", {
                    "header": header_ns(stamp_ns, ""), "name": ["shoulder", "elbow"], "position": [0.3, 0.5]},
                    stamp_ns)
    return path, n


def test_the_intensities_of_a_shaken_base_without_rates(shaken_bag, tmp_path):
    """mobman-excitation on a base IMU without rates: the linear axes estimated (z's interval holds 4), the
    angular ones not (the note says why)."""
    path, _ = shaken_bag
    out = tmp_path / "e.json"
    proc = run(path, "--model", CONFIG / "nonwheeled_two_link.yaml", "--json", out, "--window", "15",
               "--segment", "2")
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out.read_text())
    base = got["base_excitation"]
    assert set(base["intensity"]) == {"x", "y", "z"}
    low, high = base["intensity_ci95"]["z"]
    assert holds(low, base["intensity"]["z"], high, 4.0) and base["intensity"]["x"] == 0.0
    assert any("angular rates are missing" in note for note in got["notes"]), got["notes"]


def test_mobman_process_runs_a_shaken_base_with_the_intensities_of_its_imu(shaken_bag, tmp_path):
    """--estimate-excitation on the shaken base: every IMU message accounted for, and once estimated the poses
    carry the stationary covariance of the estimated intensities, whose ratio to the file's sits in the written
    band, and the band holds 4 (jobs 1 and 2 alike)."""
    import numpy as np

    from planar_reference.builder import build_linear_model
    from planar_reference.covariance import stationary_covariance
    from mobman_ros.messages import planar_covariance

    nw = CONFIG / "nonwheeled_two_link.yaml"
    path, n = shaken_bag
    file_major = float(stationary_covariance(build_linear_model(load_model(nw), [0.3, 0.5])).principal.variances[0, 0])
    for jobs in ("1", "2"):
        out = tmp_path / f"o{jobs}.mcap"
        proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(path), "--model", str(nw), "-o",
                               str(out), "--mode", "stationary", "--estimate-excitation", "--excitation-window", "20",
                               "--excitation-segment", "2", "--excitation-period", "1", "--jobs", jobs],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        imu_line = [line for line in proc.stdout.splitlines() if line.startswith("/base_imu")][0].split()
        assert imu_line[1] == imu_line[2] == str(n)  # read = used
        got = read_with_rosbags(out)
        bands = got["/tip_variance/principal_ci95"]
        assert len(bands) >= 50
        t, band = bands[-1]
        pose = dict(got["/tip_variance/pose"])[t]
        published = np.linalg.eigvalsh(planar_covariance(pose.pose.covariance)[:2, :2])[-1]
        assert published / file_major == pytest.approx(band.vector.z, rel=1e-6)
        assert band.vector.x / file_major <= 4.0 <= band.vector.y / file_major
