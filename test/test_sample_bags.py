"""The bundled sample bags: ros2 profile, readable by rosbags, and the estimator tracks their truth."""

import math

import numpy as np
import pytest

from conftest import CONFIG, ROOT, mcap_check, read_with_rosbags
from mobman_ros.core.model.spec import load_model
from mobman_ros.messages import ROS_COVARIANCE_INDEX
from mobman_ros.offline import process_bag

BAGS = [("quarter_car_drive", "quarter_car_two_link"), ("half_car_drive", "half_car_two_link"),
        ("ship_deck", "nonwheeled_two_link")]


@pytest.mark.parametrize("bag,model", BAGS)
def test_sample_bag(bag, model, tmp_path):
    path = ROOT / "bags" / f"{bag}.mcap"
    assert path.stat().st_size < 5_000_000
    mcap_check(path)
    recorded = read_with_rosbags(path)
    spec = load_model(CONFIG / f"{model}.yaml")
    out = tmp_path / "out.mcap"
    report = process_bag(path, spec, out)
    assert report.balanced() and not report.errors
    assert sum(report.rejected.get("/joint_states", {}).values()) == 0
    estimates = {t: np.array(m.pose.covariance).reshape(6, 6) for t, m in read_with_rosbags(out)["/tip_variance/pose"]}
    truth = {t: np.array(m.pose.covariance).reshape(6, 6) for t, m in recorded["/ground_truth/tip_covariance"]}
    from mobman_ros.bag import BagReader
    from mobman_ros.sim.recording import TRUTH_METADATA

    with BagReader(path) as reader:
        n = int(reader.metadata(TRUTH_METADATA)["realisations"])
    assert n >= 400
    worst = 0.0
    for t, est in estimates.items():
        for i in ROS_COVARIANCE_INDEX[:2]:
            if est[i, i] > 1e-14:
                worst = max(worst, abs(truth[t][i, i] - est[i, i]) / (est[i, i] * math.sqrt(2.0 / (n - 1))))
    assert worst < 4.5, f"max z {worst:.2f}"


def test_bundled_campaign_identifies(tmp_path):
    import subprocess
    import sys

    path = ROOT / "bags" / "thesis_campaign.mcap"
    assert path.stat().st_size < 5_000_000
    mcap_check(path)
    actual_k1 = load_model(CONFIG / "thesis_arm_actual.yaml").links[0].stiffness
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.cli.identify", str(path), "--model",
                           str(CONFIG / "thesis_arm_nominal.yaml"), "--known", f"j1.stiffness={actual_k1}",
                           "-o", str(tmp_path / "c.yaml")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "15 candidate test(s), 15 accepted" in proc.stdout
    load_model(tmp_path / "c.yaml")
