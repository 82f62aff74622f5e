"""mobman-process and the live node give the same results on the same bag."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import DOMAINS, Peer  # noqa: E402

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


def live(tmp_path, mode, expected):
    """The node's poses of the bag replayed in real time, as the recorder wrote them; ``expected``: how many the
    offline run wrote (awaited on the test's own subscription, then a little more for the recorder)."""
    domain = next(DOMAINS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    rec = tmp_path / f"live_{mode}.mcap"
    node = subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-p",
                             f"model_file:={MODEL}", "-p", f"mode:={mode}"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    recorder = subprocess.Popen([sys.executable, "-m", "mobman_ros.cli.record", str(rec), "/tip_variance/pose"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peer = Peer(domain)
    try:
        peer.wait_for_node(timeout=60.0)  # (the node subscribes once its kernels are loaded)
        assert peer.wait_for(lambda: peer.node.count_subscribers("/tip_variance/pose") >= 2, 30.0), \
            "the recorder did not appear on DDS"  # (the test's own subscription is the other)
        subprocess.run([sys.executable, "-m", "mobman_ros.cli.replay", str(BAG), "--rate", "1", "--quiet",
                        "--wait-for-subscribers", "30", "--delay", "0.5", "--topics", "/joint_states", "/odom"], env=env, check=True, timeout=120)
        peer.wait_for(lambda: len(peer.poses) >= expected, 10.0)
        peer.spin(1.0)
    finally:
        peer.close()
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
    online = live(tmp_path, mode, len(offline))
    common = set(offline) & set(online)
    assert len(common) >= 0.98 * len(offline), f"live node answered {len(common)} of {len(offline)} stamps"
    worst = max(np.max(np.abs(online[t] - offline[t])) / np.max(np.abs(offline[t])) for t in common)
    # stationary: stateless, so identical; transient: a live run may take a cross-topic pair out of order,
    # which shifts later states a little
    assert worst <= rtol, f"max relative difference {worst:.2e}"
