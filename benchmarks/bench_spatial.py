#!/usr/bin/env python3
"""Benchmark of the spatial (URDF chain) core; prints numbers, asserts nothing.

The bundled UR5e on a four-wheeled base (config/ur5e_husky.yaml: 6 joints on a full car, 18 + 4 states):

* one stationary update (new pose and speed -> tip principal variances), median and p99: at a pose far from
  the last, and at the next pose of an arm moving at up to 1 rad/s fed at 500 Hz (what a node sees);
* one transient step (new pose every step, both kinds, and the same pose), median and p99;
* the estimator's whole update per joint state while the arm pans;
* a pose sweep through mobman-sweep's core, 1 and 2 worker processes, poses/s.

Run: python benchmarks/bench_spatial.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mobman_ros.cli.common import ScriptHelpFormatter
from mobman_ros.blas import one_blas_thread
from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_stationary_covariance
from mobman_ros.core.model.robot import load_any_model
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator
from mobman_ros.core.analysis.sweep import sweep_poses
from mobman_ros.estimator import EstimatorConfig, TipVarianceEstimator

from bench_core import timeit  # (the scripts' folder is on the path)

CONFIG = Path(__file__).resolve().parents[1] / "config"
POSE = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=ScriptHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and a smaller sweep")
    args = parser.parse_args()
    one_blas_thread()  # as the commands and nodes run (mobman_ros.blas)
    reps = 200 if args.quick else 2000
    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    rng = np.random.default_rng(0)
    poses = POSE + rng.uniform(-0.5, 0.5, (reps, 6))
    speeds = rng.uniform(0.2, 1.0, reps)
    print(f"{spec.name}: {len(spec.coordinates)} free coordinates, {2 * len(spec.coordinates) + 4} states")
    lyapunov, exponential = _machine_scales()
    print(f"  this machine now: scipy's Lyapunov solve at 20 states takes {lyapunov * 110:.0f} us, {lyapunov:.2f}x "
          f"the issue's 110 us, and its expm {exponential * 22:.0f} us, {exponential:.2f}x the issue's 22 us "
          f"(compare the aims at those scales)")
    spatial_stationary_covariance(spec, POSE, 0.5)
    med, p99 = timeit(lambda i: spatial_stationary_covariance(spec, poses[i], speeds[i]).principal, reps)
    print(f"  stationary update, a pose far from the last (modes afresh): median {med:.0f} us, p99 {p99:.0f} us")
    # what a node sees: joint states at 500 Hz from an arm whose every joint moves at up to 1 rad/s, so each pose
    # is 2 ms of motion from the last and its modes are refined from the last one's
    panning = POSE + 0.5 * np.sin(2.0 * 0.002 * np.arange(reps)[:, None] + np.arange(6))
    last = [build_spatial_model(spec, panning[-1])]

    def stationary_panning(i):
        last[0] = build_spatial_model(spec, panning[i], near=last[0])
        spatial_stationary_covariance(spec, panning[i], speeds[i], model=last[0]).principal

    med, p99 = timeit(stationary_panning, reps)
    print(f"  stationary update, the next pose of a moving arm: median {med:.0f} us, p99 {p99:.0f} us "
          f"(aim < 150 us; {_at_issue(med, lyapunov, exponential)})")
    med, p99 = timeit(lambda i: build_spatial_model(spec, poses[i]), reps)
    print(f"    of which the model at a new pose: median {med:.0f} us")
    prop = SpatialTransientPropagator(spec)
    prop.initialize(POSE, 0.5)
    med, p99 = timeit(lambda i: prop.step(0.002, poses[i], 0.5 + 0.001 * (i % 100), 0.5), reps)
    print(f"  transient step, a pose far from the last: median {med:.0f} us, p99 {p99:.0f} us")
    med, p99 = timeit(lambda i: prop.step(0.002, panning[i], 0.5 + 0.001 * (i % 100), 0.5), reps)
    print(f"  transient step, the next pose of a moving arm: median {med:.0f} us, p99 {p99:.0f} us "
          f"(aim < 150 us; {_at_issue(med, lyapunov, exponential)})")
    model = build_spatial_model(spec, POSE)
    med, p99 = timeit(lambda i: prop.step(0.002, POSE, 0.5, 0.0, model=model), reps)
    print(f"  transient step, the same pose and speed: median {med:.0f} us, p99 {p99:.0f} us")
    est = TipVarianceEstimator(spec, EstimatorConfig())
    est.warm_up()
    names = list(spec.joint_names)
    theta = POSE.copy()

    def update(i):
        t = 0.002 * (i + 1)
        est.on_odometry(t, 0.5)
        theta[0] = 0.5 * np.sin(t)
        est.on_joint_state(t, names, theta.tolist())

    med, p99 = timeit(update, reps)
    print(f"  estimator, one joint state while the arm pans (transient): median {med:.0f} us, p99 {p99:.0f} us")
    n = 2000 if args.quick else 20000
    grid = POSE + np.zeros((n, 6))
    grid[:, 0] = np.linspace(-np.pi, np.pi, n)
    for workers in (1, 2):
        t0 = time.perf_counter()
        sweep_poses(spec, grid, 0.8, workers=workers)
        print(f"  sweep, {workers} worker process(es): {n / (time.perf_counter() - t0):.0f} poses/s "
              f"(aim 10,000 on two cores)")


def _at_issue(median: float, lyapunov: float, exponential: float) -> str:
    """A median (us) at the issue's machine's speed, by each of its two yardsticks."""
    return f"there ~{median / lyapunov:.0f} us by the Lyapunov yardstick, ~{median / exponential:.0f} us by expm's"


def _machine_scales() -> tuple[float, float]:
    """This machine's speed now against the one the aims were set on, by the issue's two figures for 20 states
    (one BLAS thread): scipy's solve_continuous_lyapunov ~110 us and its expm ~22 us. The ratios of the medians;
    they disagree here by ~30 %, so the aims are compared at both."""
    from scipy.linalg import expm, solve_continuous_lyapunov

    rng = np.random.default_rng(1)
    A = rng.standard_normal((20, 20)) - 8.0 * np.eye(20)
    lyapunov, _ = timeit(lambda i: solve_continuous_lyapunov(A, np.eye(20)), 300)
    exponential, _ = timeit(lambda i: expm(A * 0.01), 300)  # a step's transition
    return lyapunov / 110.0, exponential / 22.0


if __name__ == "__main__":
    main()
