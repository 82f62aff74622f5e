"""mobman-process and the live node give the same results on the same bag and the same params file."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import DOMAINS, Peer  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "half_car_drive.mcap"
MODEL = ROOT / "config" / "half_car_two_link.yaml"


def poses(path, topic):
    """stamp -> (frame, tip position, covariance) of a bag's poses."""
    from mobman_ros.bag import BagReader, decode_messages
    from mobman_ros.messages import stamp_seconds

    out = {}
    with BagReader(path) as reader:
        for raw, msg in decode_messages(reader):
            if raw.topic == topic:
                p = msg.pose.pose.position
                out[round(stamp_seconds(msg.header.stamp), 6)] = (msg.header.frame_id, np.array([p.x, p.y, p.z]),
                                                                  np.array(msg.pose.covariance))
    return out


#: the nodes' settings, beside the defaults: a model origin off the frame's, a frame, tolerances; a mode each
PARAMS = f"""
/**:
  ros__parameters:
    model_file: {MODEL}
    origin: [0.1, -0.2, 0.3]
    frame_id: odom_test
    pose_tolerance: 2.0e-4
    joint_timeout: 0.6
/**/tip_variance_stationary:
  ros__parameters: {{mode: stationary}}
/**/tip_variance_transient:
  ros__parameters: {{mode: transient}}
"""


#: mode -> (the node's name, so its topics are /NAME/pose; the relative difference allowed)
MODES = {"stationary": ("tip_variance_stationary", 1e-12), "transient": ("tip_variance_transient", 1e-3)}


def live(tmp_path, params, expected):
    """The poses of a node per mode (both fed by one real-time replay of the bag), as the recorder wrote them;
    ``expected``: how many each offline run wrote (awaited on the test's own subscriptions, then a little more
    for the recorder)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    domain = next(DOMAINS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    rec = tmp_path / "live.mcap"
    topics = [f"/{name}/pose" for name, _ in MODES.values()]
    # input_depth and joint_backlog: every joint state kept, and answered in order, through a stall of the loaded
    # machine (the defaults shed and skip the oldest under overload, by design: this test compares numbers, not
    # overload)
    nodes = [subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-r",
                               f"__node:={name}", "--params-file", str(params), "-p", "input_depth:=1000", "-p",
                               "joint_backlog:=1000"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for name, _ in MODES.values()]
    recorder = subprocess.Popen([sys.executable, "-m", "mobman_ros.cli.record", str(rec), *topics],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peer = Peer(domain)
    seen = {topic: [] for topic in topics}
    for topic in topics:
        peer.node.create_subscription(PoseWithCovarianceStamped, topic, seen[topic].append, 1000)
    try:
        # each node subscribes once its kernels are loaded; the recorder's subscriptions beside the test's own
        assert peer.wait_for(lambda: peer.node.count_subscribers("/joint_states") >= 2
                             and all(peer.node.count_subscribers(t) >= 2 for t in topics), 60.0), \
            "the nodes or the recorder did not appear on DDS"
        subprocess.run([sys.executable, "-m", "mobman_ros.cli.replay", str(BAG), "--rate", "1", "--quiet",
                        "--wait-for-subscribers", "30", "--subscribers", str(len(MODES)), "--delay", "0.5", "--topics", "/joint_states", "/odom"],
                       env=env, check=True, timeout=120)
        peer.wait_for(lambda: all(len(seen[t]) >= expected for t in topics), 10.0)
        peer.spin(1.0)
    finally:
        peer.close()
        for proc in (recorder, *nodes):
            proc.send_signal(2)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    return {mode: poses(rec, f"/{name}/pose") for mode, (name, _) in MODES.items()}


def test_live_nodes_equal_mobman_process(tmp_path):
    """A stationary and a transient node fed the bag in real time give mobman-process's poses on the same bag,
    both run with one params file (mobman-process --params-file, as each node is named)."""
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS)
    offline = {}
    for mode, (name, _) in MODES.items():
        path = tmp_path / f"offline_{mode}.mcap"
        subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(BAG), "--params-file", str(params),
                        "--node-name", name, "-o", str(path)], check=True, capture_output=True, timeout=300)
        offline[mode] = poses(path, f"/{name}/pose")
    assert len(offline["stationary"]) == len(offline["transient"]) > 0
    online = live(tmp_path, params, len(offline["stationary"]))
    for mode, (_, rtol) in MODES.items():
        common = set(offline[mode]) & set(online[mode])
        assert len(common) >= 0.98 * len(offline[mode]), \
            f"{mode}: the live node answered {len(common)} of {len(offline[mode])} stamps"
        assert {online[mode][t][0] for t in common} == {offline[mode][t][0] for t in common} == {"odom_test"}
        worst = max(np.max(np.abs(online[mode][t][2] - offline[mode][t][2])) / np.max(np.abs(offline[mode][t][2]))
                    for t in common)
        # stationary: stateless, so identical; transient: a live run may take a cross-topic pair out of order,
        # which shifts later states a little
        assert worst <= rtol, f"{mode}: max relative difference {worst:.2e}"
        # the tip where the origin puts it (its mean deflection is mm, the offset 0.2 m): the same in both
        moved = max(np.max(np.abs(online[mode][t][1] - offline[mode][t][1])) for t in common)
        assert moved <= 1e-5, f"{mode}: the tip positions differ by {moved:.2e} m"
