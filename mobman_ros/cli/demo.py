"""mobman-demo: a bundled drive replayed through a live tip_variance node, recorded and reported.

Starts three processes on this machine (the node, a recorder, the replay),
all on one ROS domain with discovery kept on loopback (the demo is local by
design; the node itself never forces that), then writes a report.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..bag.reader import BagReader, decode_messages
from ..core.model.robot import load_any_model
from ..messages import planar_covariance, stamp_seconds
from ..resources import model_file, resource
from ..sim.recording import EPOCH_NS, JOINT_STATES, ODOM, TRUTH_COV, TRUTH_METADATA
from .common import CliError, DefaultsHelpFormatter, run

OUTPUT_TOPICS = ["/tip_variance/pose", "/tip_variance/principal", "/tip_variance/markers", "/diagnostics"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-demo", formatter_class=DefaultsHelpFormatter,
        description="Replay a bundled drive through a live tip_variance node over DDS, record its outputs and "
                    "write a report (PNG) of the tip variance against the Monte Carlo truth; then the bundled UR5e "
                    "on a four-wheeled base panning while it drives, its tip ellipsoid against the core (PNG).")
    parser.add_argument("--bag", default="quarter_car_drive.mcap", help="a bag path or a bundled bag name")
    parser.add_argument("--model", default=None, help="model file (default: the bundled model of the bag)")
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--rate", type=float, default=1.0, help="replay speed factor (default 1)")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: a random free-ish one)")
    parser.add_argument("--no-pan", action="store_true",
                        help="skip the spatial part (the bundled UR5e on a four-wheeled base panning while it drives)")
    return parser


BUNDLED_MODELS = {"quarter_car_drive.mcap": "quarter_car_two_link.yaml", "half_car_drive.mcap": "half_car_two_link.yaml",
                  "ship_deck.mcap": "nonwheeled_two_link.yaml"}


def _bag_path(name: str) -> Path:
    path = Path(name)
    if path.exists():
        return path
    try:
        return resource("bags", name)
    except FileNotFoundError as err:
        raise CliError(str(err)) from err


def _spawn(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    handle = open(log, "w")
    return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=handle, stderr=subprocess.STDOUT,
                            text=True)


def _wait_until_ready(node: subprocess.Popen, log: Path, timeout: float) -> None:
    """Until the node has its kernels loaded (it subscribes right after), or fail with where to look."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if node.poll() is not None:
            raise CliError(f"the node exited: see {log}")
        if "numerical kernels ready" in log.read_text(errors="replace"):
            return
        time.sleep(0.2)
    raise CliError(f"the node was not ready after {timeout:.0f} s: see {log}")


def _stop(proc: subprocess.Popen, timeout: float = 15.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _live_run(model_path: Path, bag: Path, recorded: Path, out: Path, prefix: str, env: dict, rate: float) -> Path:
    """A live tip_variance node and a recorder, the bag's inputs replayed into them; returns the node's log."""
    node_log = out / f"{prefix}node.log"
    node = _spawn(["mobman_ros.nodes.tip_variance", "--ros-args", "-p", f"model_file:={model_path}"], env, node_log)
    recorder = _spawn(["mobman_ros.cli.record", str(recorded), *OUTPUT_TOPICS], env, out / f"{prefix}record.log")
    try:
        _wait_until_ready(node, node_log, timeout=180.0)
        time.sleep(2.0)  # both up and discovered before the first message
        print(f"replaying at {rate:g}x ...")
        replay = subprocess.run([sys.executable, "-m", "mobman_ros.cli.replay", str(bag), "--rate", str(rate),
                                 "--quiet", "--delay", "2", "--topics", JOINT_STATES, ODOM], env=env,
                                capture_output=True, text=True)
        if replay.returncode != 0:
            raise CliError(f"replay failed: {replay.stderr.strip()}")
        time.sleep(2.0)  # the last outputs and a diagnostics tick
    finally:
        _stop(recorder)
        _stop(node)
    if not recorded.exists():
        raise CliError(f"nothing was recorded: see {out / f'{prefix}record.log'}")
    return node_log


def _planar(cov6) -> np.ndarray:
    return planar_covariance(cov6)[:2, :2]


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    bag = _bag_path(args.bag)
    model_arg = args.model or BUNDLED_MODELS.get(bag.name)
    if model_arg is None:
        raise CliError("--model is needed for a bag that is not bundled")
    model_path = model_file(model_arg)
    spec = load_any_model(model_path)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recorded = out / "demo_outputs.mcap"
    recorded.unlink(missing_ok=True)
    domain = args.domain if args.domain is not None else random.randint(1, 101)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_LOGGING_BUFFERED_STREAM="0")  # the ready line reaches node.log at once
    print(f"demo: {bag} through tip_variance ({model_path.name}), ROS_DOMAIN_ID={domain}, discovery on loopback")

    from ..estimator import TipVarianceEstimator

    print("loading the numerical kernels (compiling them on this machine's first run takes about a minute) ...",
          flush=True)
    print(f"  ready in {TipVarianceEstimator(spec).warm_up():.1f} s")
    _live_run(model_path, bag, recorded, out, "", env, args.rate)
    status = _report(spec, bag, recorded, out)
    if status == 0 and not args.no_pan:
        status = _pan_demo(out, env, args.rate)
    return status


#: the spatial part of the demo: the bundled UR5e on a four-wheeled base, panning at a steady speed
PAN_MODEL = "ur5e_husky.yaml"
PAN_POSE = (0.0, -1.2, 1.6, -1.9, -1.57, 0.0)
PAN_SPEED = 0.8  # m/s
PAN_SECONDS, PAN_RATE = 8.0, 50.0  # s, Hz


def _write_pan_bag(path: Path, spec) -> None:
    """/joint_states (the pan from -90 to +90 deg) and /odom (a steady speed) at PAN_RATE."""
    from ..sim.recording import write_input_bag

    times = np.arange(int(PAN_SECONDS * PAN_RATE) + 1) / PAN_RATE
    positions = np.tile(PAN_POSE, (times.size, 1))
    positions[:, 0] = -math.pi / 2 + math.pi * times / PAN_SECONDS
    write_input_bag(path, spec.joint_names, times, positions, np.full(times.size, PAN_SPEED))


def _pan_demo(out: Path, env: dict, rate: float) -> int:
    """The UR5e panning while its base drives: live node, recorded, its ellipsoid against the core."""
    from ..core.dynamics.spatial import spatial_stationary_covariance
    from ..report.pan_plot import PanSeries, plot_pan

    model_path = resource("config", PAN_MODEL)
    spec = load_any_model(model_path)
    pan_bag, recorded = out / "ur5e_pan_input.mcap", out / "ur5e_pan_outputs.mcap"
    _write_pan_bag(pan_bag, spec)
    recorded.unlink(missing_ok=True)
    print(f"\ndemo, spatial: {spec.name} panning at {PAN_SPEED} m/s through tip_variance ({PAN_MODEL})")
    node_log = _live_run(model_path, pan_bag, recorded, out, "ur5e_", env, rate)
    poses = []
    with BagReader(recorded) as reader:
        for raw, msg in decode_messages(reader):
            if raw.topic == "/tip_variance/pose":
                p = msg.pose.pose.position
                poses.append((stamp_seconds(msg.header.stamp), np.reshape(msg.pose.covariance, (6, 6))[:3, :3],
                              (p.x, p.y, p.z)))
    if not poses:
        print(f"error: the node published no estimates (see {node_log})", file=sys.stderr)
        return 5
    poses.sort(key=lambda item: item[0])
    start = EPOCH_NS * 1e-9
    pan = np.array([-math.pi / 2 + math.pi * (t - start) / PAN_SECONDS for t, _, _ in poses])
    from ..core.dynamics.spatial import build_spatial_model

    reference, joints = [], []
    for angle in pan:
        theta = (angle,) + PAN_POSE[1:]
        reference.append(spatial_stationary_covariance(spec, theta, PAN_SPEED).tip_covariance)
        joints.append(build_spatial_model(spec, theta).joint_positions)
    series = PanSeries(pan, np.array([c for _, c, _ in poses]), np.array(reference),
                       np.array([tip for _, _, tip in poses]), np.array(joints))
    png = out / "ur5e_pan.png"
    plot_pan(png, series, f"{spec.name}: tip vibration while the arm pans at {PAN_SPEED} m/s")
    print(f"{'pan (deg)':>10} {'node major std':>16} {'core major std':>16} {'ratio':>7}")
    for k in np.linspace(0, len(pan) - 1, 7).round().astype(int):
        node_std = math.sqrt(np.linalg.eigvalsh(series.covariance[k])[-1])
        core_std = math.sqrt(np.linalg.eigvalsh(series.reference[k])[-1])
        print(f"{math.degrees(pan[k]):10.1f} {node_std * 1e3:13.3f} mm {core_std * 1e3:13.3f} mm "
              f"{node_std / core_std:7.3f}")
    print(f"\noutputs:\n  {recorded}   (recorded node outputs)\n  {png}   (report)\n  {node_log}")
    return 0


def _report(spec, bag: Path, recorded: Path, out: Path) -> int:
    from ..report.demo_plot import DemoSeries, plot_demo

    truth_t, truth_cov, speed_t, speed, theta, t0 = [], [], [], [], None, None
    with BagReader(bag) as reader:
        n_truth = int(reader.metadata(TRUTH_METADATA).get("realisations", 0))
        for raw, msg in decode_messages(reader):
            t = raw.log_time_ns * 1e-9
            t0 = t if t0 is None else t0
            if raw.topic == TRUTH_COV:
                truth_t.append(t - t0)
                truth_cov.append(_planar(msg.pose.covariance))
            elif raw.topic == ODOM:
                speed_t.append(t - t0)
                speed.append(msg.twist.twist.linear.x)
            elif raw.topic == JOINT_STATES and theta is None:
                index = {n: i for i, n in enumerate(msg.name)}
                theta = np.array([msg.position[index[name]] for name in spec.joint_names])
    est_t, est_cov, regime_t, regime = [], [], [], []
    last_diag = None
    with BagReader(recorded) as reader:
        for raw, msg in decode_messages(reader):
            if raw.topic == "/tip_variance/pose":
                est_t.append(stamp_seconds(msg.header.stamp) - t0)
                est_cov.append(_planar(msg.pose.covariance))
            elif raw.topic == "/tip_variance/markers":
                # the label marker says the regime of its estimate, stamped in drive time
                label = next((m.text for m in msg.markers if m.text), "")
                if ", " in label:
                    regime_t.append(stamp_seconds(msg.markers[0].header.stamp) - t0)
                    regime.append(label.rsplit(", ", 1)[1])
            elif raw.topic == "/diagnostics":
                values = {v.key: v.value for v in msg.status[0].values}
                if int(values.get("published", "0")) > 0:
                    last_diag = values
    if not est_t:
        print(f"error: the node published no estimates (see {out / 'node.log'})", file=sys.stderr)
        return 5
    order = np.argsort(est_t)
    est_t = np.array(est_t)[order]
    est_cov = np.array(est_cov)[order]
    from ..core.dynamics.principal import principal_axes

    est_std = np.sqrt(principal_axes(est_cov).variances[:, 0])
    order_r = np.argsort(regime_t)
    regime_times = np.array(regime_t)[order_r]
    regime = [regime[i] for i in order_r]
    series = DemoSeries(est_t, est_std, est_cov, np.array(truth_t), np.array(truth_cov).reshape(-1, 2, 2), n_truth,
                        np.array(speed_t), np.array(speed), regime_times, regime)
    span = est_t[-1] - est_t[0]
    moments = [est_t[0] + f * span for f in (0.03, 0.2, 0.5, 0.8, 0.97)]
    png = out / "demo_report.png"
    plot_demo(png, spec, theta, series, moments)
    if truth_t:
        truth_std = np.sqrt(principal_axes(np.array(truth_cov)).variances[:, 0])
        truth_at_est = np.interp(est_t, np.array(truth_t), truth_std)
    else:  # a bag without ground truth
        truth_at_est = np.full(est_t.shape, math.nan)
    print(f"\n{'regime':<14} {'samples':>8} {'node major std':>16} {'truth major std':>16} {'ratio':>7}")
    labels = _regime_per_sample(est_t, regime_times, regime)
    for name in dict.fromkeys(labels):
        mask = np.array([lab == name for lab in labels])
        e, tr = est_std[mask].mean(), truth_at_est[mask].mean()
        print(f"{name:<14} {mask.sum():8d} {e * 1e3:13.3f} mm {tr * 1e3:13.3f} mm {e / tr if tr else math.nan:7.3f}")
    if last_diag:
        dropped = {k: v for k, v in last_diag.items() if k.startswith("dropped")}
        print(f"\nnode: received {last_diag.get('received_joint_states')} joint states, published "
              f"{last_diag.get('published')} estimates, dropped {dropped or 'none'}, "
              f"update cost {last_diag.get('update_cost_ms')} ms")
    print(f"\noutputs:\n  {recorded}   (recorded node outputs)\n  {png}   (report)\n  {out / 'node.log'}")
    return 0


def _regime_per_sample(times: np.ndarray, regime_t: np.ndarray, regime: list[str]) -> list[str]:
    if not regime:
        return ["(unknown)"] * len(times)
    idx = np.clip(np.searchsorted(regime_t, times, side="right") - 1, 0, len(regime) - 1)
    return [regime[i] for i in idx]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-demo``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
