"""mobman-process and the live node give the same results on the same bag."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import DOMAINS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "half_car_drive.mcap"
MODEL = ROOT / "config" / "half_car_two_link.yaml"


def poses(path):
    from mobman_ros.bag import BagReader, decode_messages
    from mobman_ros.messages import stamp_seconds

    out = {}
    with BagReader(path) as reader:
        for raw, msg in decode_messages(reader):
            if raw.topic == "/tip_variance/pose":
                out[round(stamp_seconds(msg.header.stamp), 6)] = np.array(msg.pose.covariance)
    return out


def live(tmp_path, mode):
    domain = next(DOMAINS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    rec = tmp_path / f"live_{mode}.mcap"
    node = subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-p",
                             f"model_file:={MODEL}", "-p", f"mode:={mode}"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    recorder = subprocess.Popen([sys.executable, "-m", "mobman_ros.cli.record", str(rec), "/tip_variance/pose"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(3.0)
        subprocess.run([sys.executable, "-m", "mobman_ros.cli.replay", str(BAG), "--rate", "1", "--quiet",
                        "--delay", "2", "--topics", "/joint_states", "/odom"], env=env, check=True, timeout=120)
        time.sleep(1.5)
    finally:
        for proc in (recorder, node):
            proc.send_signal(2)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    return poses(rec)


@pytest.mark.parametrize("mode,rtol", [("stationary", 1e-12), ("transient", 1e-3)])
def test_live_node_equals_mobman_process(tmp_path, mode, rtol):
    offline_path = tmp_path / f"offline_{mode}.mcap"
    subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(BAG), "--model", str(MODEL), "-o",
                    str(offline_path), "--mode", mode], check=True, capture_output=True, timeout=300)
    offline = poses(offline_path)
    online = live(tmp_path, mode)
    common = set(offline) & set(online)
    assert len(common) >= 0.98 * len(offline), f"live node answered {len(common)} of {len(offline)} stamps"
    worst = max(np.max(np.abs(online[t] - offline[t])) / np.max(np.abs(offline[t])) for t in common)
    # stationary: stateless, so identical; transient: a live run may take a cross-topic pair out of order,
    # which shifts later states a little
    assert worst <= rtol, f"max relative difference {worst:.2e}"
