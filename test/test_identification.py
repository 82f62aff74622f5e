"""Identification from campaign bags: the command end to end, and its bad inputs."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG, mcap_check
from mobman_ros.core.dynamics.modes import natural_frequencies
from mobman_ros.core.dynamics.spatial import build_spatial_model
from mobman_ros.core.identification.identify import (PLANE_COMPONENTS, HarmonicTest, identify, parameter_values,
                                                     tip_amplitudes, with_parameters)
from mobman_ros.core.model.robot import load_any_model
from mobman_ros.sim.campaign import CampaignTest, simulate_campaign, write_campaign_bag

NOMINAL = CONFIG / "thesis_arm_nominal.yaml"
ACTUAL = load_any_model(CONFIG / "thesis_arm_actual.yaml")
K1 = float(parameter_values(ACTUAL, ["j1.stiffness"])[0])
POSES = np.radians([[0, 0], [10, 45.5], [45, 135], [115, 180]])
FREQS_HZ = (1.6, 5.5, 12.7)


def campaign(path, poses=POSES, freqs=FREQS_HZ, amplitude=1.0, tip_frame=None, drop=None, dwell=6.0):
    tests = [CampaignTest(tuple(p), 2 * math.pi * f, "z", amplitude) for p in poses for f in freqs]
    c = simulate_campaign(ACTUAL, tests, dwell=dwell, seed=7)
    if drop is not None:
        keep = np.ones(c.times.size, bool)
        keep[drop] = False
        c = c.select(keep)
    write_campaign_bag(path, ACTUAL, c, frame_id="base_link", tip_frame_id=tip_frame)
    return path


def identify_cli(*args):
    return subprocess.run([sys.executable, "-m", "mobman_ros.cli.identify", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def campaign_bag(tmp_path_factory):
    return campaign(tmp_path_factory.mktemp("campaign") / "c.mcap")


def test_end_to_end(campaign_bag, tmp_path):
    mcap_check(campaign_bag)
    out, rep = tmp_path / "corrected.yaml", tmp_path / "report.json"
    proc = identify_cli(campaign_bag, "--model", NOMINAL, "--known", f"j1.stiffness={K1}", "-o", out,
                        "--json", rep, "--plot", tmp_path / "r.png")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(rep.read_text())
    for key in ("parameters", "singular_values", "kappa", "rank", "Id", "tests", "residual_rms_before",
                "residual_rms_after"):
        assert key in report
    assert len(report["tests"]) == len(POSES) * len(FREQS_HZ) and all(t["accepted"] for t in report["tests"])
    corrected = load_any_model(out)  # loadable by every other tool
    assert yaml.safe_load(out.read_text())["model"] == "nonwheeled"
    # the truth of the fitted parameters: what a fit of exact model amplitudes gives (masses stay nominal)
    params = report["parameters"]
    names = list(params)
    spec = with_parameters(load_any_model(NOMINAL), ["j1.stiffness"], [K1])
    exact = [HarmonicTest(np.array(t["theta"]), t["omega"], "z", 1.0, np.zeros(6, complex), np.full(6, 1e-9))
             for t in report["tests"]]
    x = np.where(np.isin(np.arange(6), PLANE_COMPONENTS), tip_amplitudes(ACTUAL, exact), np.nan)
    exact = [HarmonicTest(e.theta, e.omega, e.axis, e.base_amplitude, x[i], e.noise) for i, e in enumerate(exact)]
    truth = identify(spec, exact, names).estimate
    z = [(params[n]["estimate"] - truth[i]) / params[n]["std_error"] for i, n in enumerate(names)]
    assert max(abs(v) for v in z) < 4.0, z
    assert report["residual_rms_after"] < report["residual_rms_before"]
    np.testing.assert_allclose(corrected.joints[0].stiffness, K1)


def test_plan(tmp_path):
    proc = identify_cli("--model", NOMINAL, "--known", "j1.stiffness", "--plan", "5")
    assert proc.returncode == 0, proc.stderr
    line = [l for l in proc.stdout.splitlines() if l.startswith("Id of the plan")][0]
    planned, best_random = float(line.split()[4].rstrip(";")), float(line.split()[-3])
    assert planned > best_random


def test_no_excitation_names_how_many_more(tmp_path):
    bag = campaign(tmp_path / "quiet.mcap", poses=POSES[:2], freqs=(5.5,), amplitude=0.0)
    proc = identify_cli(bag, "--model", NOMINAL, "--known", "j1.stiffness", "-o", tmp_path / "x.yaml")
    assert proc.returncode == 5 and "more test(s) needed" in proc.stderr
    assert "rejected: no excitation" in proc.stdout and not (tmp_path / "x.yaml").exists()


def test_wrong_tip_frame_is_rejected(tmp_path):
    bag = campaign(tmp_path / "frame.mcap", poses=POSES[:1], freqs=(5.5,), tip_frame="world")
    proc = identify_cli(bag, "--model", NOMINAL, "--known", "j1.stiffness")
    assert "tip data in frame ['world'], expected ['base_link'] (the IMU frame; --tip-frame)" in proc.stdout
    assert proc.returncode != 0
    proc = identify_cli(bag, "--model", NOMINAL, "--known", "j1.stiffness", "--tip-frame", "world")
    assert "expected" not in proc.stdout


def test_near_resonance_is_rejected(tmp_path):
    model = build_spatial_model(load_any_model(NOMINAL), POSES[0])
    wn = natural_frequencies(model.mass, model.stiffness)
    bag = campaign(tmp_path / "res.mcap", poses=POSES[:1], freqs=(wn[0] / (2 * math.pi), 5.5))
    proc = identify_cli(bag, "--model", NOMINAL, "--known", "j1.stiffness")
    assert "ill-conditioned" in proc.stdout and "nominal resonance" in proc.stdout


def test_tests_too_short_are_named(tmp_path):
    bag = campaign(tmp_path / "short.mcap", poses=POSES[:2], freqs=(5.5,), dwell=1.0)  # never still for long
    proc = identify_cli(bag, "--model", NOMINAL)
    assert proc.returncode != 0 and "1 candidate test(s), 0 accepted" in proc.stdout
    # the first test's pose is held through its move too: still long enough, but excited for 1 s only
    assert "steady excitation lasts 1.0 s; needs 2.5 s: --settle 2 s + 0.5 s (--min-cycles 3 at 5.50 Hz" \
        in proc.stdout


def test_dropped_samples_are_reported(tmp_path):
    bag = campaign(tmp_path / "gap.mcap", poses=POSES[:1], freqs=(5.5,), drop=np.arange(1000, 1100))
    proc = identify_cli(bag, "--model", NOMINAL, "--known", "j1.stiffness")
    assert "dropped samples" in proc.stdout


def test_unconverged_fit_writes_no_model(campaign_bag, tmp_path):
    out = tmp_path / "never.yaml"
    proc = identify_cli(campaign_bag, "--model", NOMINAL, "--known", f"j1.stiffness={K1}", "-o", out,
                        "--max-iterations", "1")
    assert proc.returncode == 5 and "did not converge" in proc.stderr and not out.exists()


def test_truth_gives_the_relative_error(campaign_bag, tmp_path):
    rep = tmp_path / "r.json"
    proc = identify_cli(campaign_bag, "--model", NOMINAL, "--known", f"j1.stiffness={K1}", "--json", rep,
                        "--truth", CONFIG / "thesis_arm_actual.yaml")
    assert proc.returncode == 0, proc.stderr
    # stiffness and the second link's terms are identified directly; the first link's absorb the masses
    # (reached: 0.063, the first link's terms absorbing its mass; the campaign is simulated with a fixed seed)
    assert 0.0 <= json.loads(rep.read_text())["relative_error"] < 0.19


def test_short_tests_are_refused_with_what_they_need(tmp_path):
    """4 s tests at 1.3 and 2.4 Hz: the default (2 s settle, then 3 cycles) refuses the 1.3 Hz ones saying what was
    needed, what was there and which flags change it; the flags accept them, and each test's bound on the bias its
    free response leaves is reported (the thesis arm is damped at 0.4 %: several per cent after 1.5 s)."""
    bag = campaign(tmp_path / "short.mcap", poses=POSES[:2], freqs=(1.3, 2.4), dwell=4.0)
    proc = identify_cli(bag, "--model", NOMINAL, "--known", f"j1.stiffness={K1}")
    lines = [line for line in proc.stdout.splitlines() if "rejected" in line]
    assert len(lines) == 2 and all("needs" in line and "--settle 2 s" in line and "--min-cycles 3 at 1.30 Hz" in line
                                   for line in lines), proc.stdout
    rep = tmp_path / "r.json"
    proc = identify_cli(bag, "--model", NOMINAL, "--known", f"j1.stiffness={K1}", "--settle", "1.5",
                        "--min-duration", "2", "--json", rep)
    tests = json.loads(rep.read_text())["tests"]
    assert len(tests) == 4 and all(t["accepted"] for t in tests)
    assert all(t["transient_bias"] > 0.01 for t in tests) and "may still bias its amplitudes" in proc.stdout


def test_planar_stepped_sine_with_the_defaults(tmp_path):
    """A planar stepped-sine campaign on the thesis arm with abrupt starts and 24-s dwells, identified with the
    defaults (j1's stiffness known): j2's stiffness within 1 % of the actual arm, and the corrected model predicts
    held-out tests (other poses and frequencies) within 0.5 % RMS."""
    from mobman_ros.identification import run

    bag = campaign(tmp_path / "stepped.mcap", dwell=24.0)
    outcome = run(bag, load_any_model(NOMINAL), known=f"j1.stiffness={K1}")
    result = outcome.result
    assert result.converged and all(r.accepted for r in outcome.records)
    k2 = result.estimate[result.names.index("j2.stiffness")]
    assert abs(k2 / parameter_values(ACTUAL, ["j2.stiffness"])[0] - 1.0) < 0.01
    corrected = result.corrected(outcome.spec)
    held = [HarmonicTest(np.array(theta), 2 * math.pi * hz, "z", 1.0, np.zeros(6, complex), np.ones(6))
            for theta in np.radians([[30, 60], [80, -40], [150, 100]]) for hz in (1.0, 4.0, 9.0)]
    truth, predicted = tip_amplitudes(ACTUAL, held), tip_amplitudes(corrected, held)
    rms = np.sqrt(np.mean(np.abs(predicted - truth) ** 2) / np.mean(np.abs(truth) ** 2))
    assert rms < 0.005, rms
