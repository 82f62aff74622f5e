#!/usr/bin/env python3
"""Benchmark of the numerical core on a planar model (its chain model); prints numbers, asserts nothing.

* one full update (new pose and speed -> tip principal variances), quarter
  car two-link, median and p99 over repeated calls, stationary and transient;
* a 361 x 361 pose sweep, vectorised, next to a straightforward per-pose
  scipy loop measured in the same run (on a subset, extrapolated);
* update cost against the number of links, 1 to 7.

Run: python benchmarks/bench_core.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import scipy.linalg

from mobman_ros.cli.common import ScriptHelpFormatter
from mobman_ros.blas import one_blas_thread
from mobman_ros.core.analysis.sweep import sweep_poses
from mobman_ros.core.dynamics.principal import principal_axes_3d
from mobman_ros.core.dynamics.spatial import (build_spatial_model, spatial_state_space, spatial_stationary_covariance,
                                              undelayed_intensity)
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator
from mobman_ros.core.model.robot import as_chain, load_any_model
from mobman_ros.core.model.spec import parse_model

CONFIG = Path(__file__).resolve().parents[1] / "config"


def timeit(fn, n):
    times = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        times[i] = time.perf_counter() - t0
    return np.median(times) * 1e6, np.percentile(times, 99) * 1e6


def scipy_loop_update(spec, theta, speed):
    """The straightforward way: build, scipy Lyapunov, project, numpy eigh."""
    m = build_spatial_model(spec, theta)
    ss = spatial_state_space(m, speed)
    P = scipy.linalg.solve_continuous_lyapunov(ss.A, -undelayed_intensity(spec, ss, speed))  # (one corner)
    f = m.n_free
    J = m.tip_jacobian[:3]
    return np.linalg.eigvalsh(J @ P[:f, :f] @ J.T)[-1]


def chain(n):
    links = [dict(name=f"j{i}", length=0.5, mass=3.0, com=0.25, inertia=0.06, stiffness=3000.0, damping=6.0)
             for i in range(n)]
    return as_chain(parse_model(dict(model="quarter_car", links=links, body={"mass": 40.0},
                                     suspensions=[{"stiffness": 8000.0, "damping": 300.0}],
                                     road={"type": "exponential", "variance": 1e-4, "alpha": 0.45})))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=ScriptHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and a smaller sweep")
    args = parser.parse_args()
    one_blas_thread()  # as the commands and nodes run (mobman_ros.blas)
    reps = 300 if args.quick else 3000
    spec = load_any_model(CONFIG / "quarter_car_two_link.yaml")
    rng = np.random.default_rng(0)
    poses = rng.uniform(-np.pi, np.pi, (reps, 2))
    speeds = rng.uniform(1.0, 8.0, reps)

    def update(i):
        cov = spatial_stationary_covariance(spec, poses[i], speeds[i])
        return principal_axes_3d(cov.tip_covariance).variances

    prop = SpatialTransientPropagator(spec)
    prop.initialize(poses[0], 2.0)

    def transient_update(i):
        prop.step(0.002, poses[i], speeds[i], 0.5)
        return principal_axes_3d(prop.result().tip_covariance).variances

    print("quarter car, two links: one update (new pose and speed -> tip principal variance)")
    for label, fn in (("stationary (this package)", update), ("stationary, per-pose scipy loop",
                                                               lambda i: scipy_loop_update(spec, poses[i], speeds[i])),
                      ("transient step (Van Loan)", transient_update)):
        med, p99 = timeit(fn, reps)
        print(f"  {label:<34} median {med:8.1f} us   p99 {p99:8.1f} us")

    n_axis = 121 if args.quick else 361
    grid = np.linspace(-np.pi, np.pi, n_axis)
    theta = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
    t0 = time.perf_counter()
    sweep_poses(spec, theta, 5.0)
    dt = time.perf_counter() - t0
    sub = theta[:: max(1, theta.shape[0] // 2000)]
    t1 = time.perf_counter()
    for th in sub:
        scipy_loop_update(spec, th, 5.0)
    loop_rate = sub.shape[0] / (time.perf_counter() - t1)
    print(f"\n{n_axis} x {n_axis} pose sweep ({theta.shape[0]} poses)")
    print(f"  vectorised sweep          {dt:7.2f} s   {theta.shape[0] / dt:9.0f} poses/s")
    print(f"  per-pose scipy loop       {theta.shape[0] / loop_rate:7.2f} s   {loop_rate:9.0f} poses/s "
          f"(measured on {sub.shape[0]} poses)")

    print("\nupdate cost against the number of links (quarter car, stationary / transient step)")
    for n in range(1, 8):
        s = chain(n)
        th = rng.uniform(-1, 1, (reps, n))
        med, _ = timeit(lambda i: principal_axes_3d(spatial_stationary_covariance(s, th[i], 3.0).tip_covariance),
                        reps // 3)
        p = SpatialTransientPropagator(s)
        p.initialize(th[0], 3.0)
        med_t, _ = timeit(lambda i: (p.step(0.002, th[i], 3.0), principal_axes_3d(p.result().tip_covariance)),
                          reps // 3)
        print(f"  {n} link(s): state size {2 * (n + 1) + 1:2d}   stationary {med:8.1f} us   transient {med_t:8.1f} us")


if __name__ == "__main__":
    main()
