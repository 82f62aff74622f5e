"""The identification node as a real process: trigger, latched report, hand-over to tip_variance."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_peer import DOMAINS  # noqa: E402

import pytest

ROOT = Path(__file__).resolve().parents[2]
CASES = {  # bundled campaign, nominal model, the actual robot it was simulated on
    "planar": ("thesis_campaign.mcap", "thesis_arm_nominal", "thesis_arm_actual"),
    "urdf": ("ur5e_campaign.mcap", "ur5e_shaker_nominal", "ur5e_shaker_actual"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_trigger_report_and_hand_over(case, tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rcl_interfaces.srv import GetParameters
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from mobman_ros.core.identification.parameters import parameter_values
    from mobman_ros.core.model.robot import load_any_model

    bag, nominal, truth = CASES[case]
    BAG, NOMINAL = ROOT / "bags" / bag, nominal
    actual = load_any_model(truth)
    domain = next(DOMAINS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "corrected.yaml"
    # a planar arm's link inertias are unknown: one stiffness from a static test fixes the scale
    known = f"j1.stiffness={parameter_values(actual, ['j1.stiffness'])[0]}" if case == "planar" else ""
    procs = [
        subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.tip_variance", "--ros-args", "-p",
                          f"model_file:={NOMINAL}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([sys.executable, "-m", "mobman_ros.nodes.identification", "--ros-args",
                          "-p", f"model_file:={NOMINAL}", "-p", f"bag_path:={BAG}",
                          *(["-p", f"known:={known}"] if known else []),
                          "-p", f"output_file:={out}", "-p", "tip_variance_node:=/tip_variance"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("test_identification", context=ctx)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        trigger = node.create_client(Trigger, "/identification/run")
        assert trigger.wait_for_service(timeout_sec=30), "the identification node did not appear"
        getter = node.create_client(GetParameters, "/tip_variance/get_parameters")
        assert getter.wait_for_service(timeout_sec=30)
        # tip_variance is ready once it publishes (its parameter service exists from the start)
        end = time.monotonic() + 60
        while node.count_publishers("/tip_variance/pose") == 0 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        assert node.count_publishers("/tip_variance/pose") > 0, "tip_variance did not finish starting"
        future = trigger.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=120)
        response = future.result()
        assert response is not None and response.success, response and response.message
        assert "model replaced" in response.message
        # a late subscriber still gets the latched report
        reports = []
        node.create_subscription(String, "/identification/report", lambda m: reports.append(m.data),
                                 QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        end = time.monotonic() + 10
        while not reports and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        report = json.loads(reports[-1])
        assert report["success"] and report["rank"] >= 5 and report["handed_to"]["accepted"]
        corrected = load_any_model(out)
        # the outcome: every identified joint stiffness and damping within 3.5 of its standard errors of the actual
        # robot (a planar link's inertial terms absorb its unknown mass: not the actual's), and the corrected file
        # carries every estimate
        for name, p in report["parameters"].items():
            if p["identified"] and name.endswith(("stiffness", "damping")):
                assert abs(p["estimate"] - parameter_values(actual, [name])[0]) < 3.5 * p["std_error"], (name, p)
            if p["identified"]:
                assert parameter_values(corrected, [name])[0] == pytest.approx(p["estimate"], rel=1e-12)
        request = GetParameters.Request(names=["model_file"])
        got = getter.call_async(request)
        executor.spin_until_future_complete(got, timeout_sec=10)
        assert got.result().values[0].string_value == str(out)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        for proc in procs:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_bad_model_refuses_to_start(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(DOMAINS)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, "-m", "mobman_ros.nodes.identification", "--ros-args", "-p",
                           f"model_file:={ROOT / 'config' / 'quarter_car_two_link.yaml'}"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "non-wheeled" in proc.stderr
