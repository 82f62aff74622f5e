#!/usr/bin/env python3
"""The cost of one excitation estimate from a base IMU (what the node runs on its worker every
excitation_period); prints numbers, asserts nothing.

60 s of 100 Hz IMU samples (white noise stands in: the cost does not depend on the values), 10 s segments with
half overlap, the default band: the road for the quarter car and the bundled UR5e full car, the variance alone
and with alpha fitted; the shaken two-link's six intensities and the tip band they make (three stationary
solutions).

Run: python benchmarks/bench_excitation.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mobman_ros.blas import one_blas_thread
from mobman_ros.core.analysis.decisions import linear_model
from mobman_ros.core.analysis.excitation_estimate import EstimateSettings, Stretch, estimate_road
from mobman_ros.core.model.robot import load_any_model

CONFIG = Path(__file__).resolve().parents[1] / "config"


def main() -> None:
    one_blas_thread()
    imu = 9.81 + 0.1 * np.random.default_rng(0).standard_normal(6000)
    for name, theta in (("quarter_car_two_link.yaml", [0.3, 0.5]),
                        ("ur5e_husky.yaml", [0.0, -1.2, 1.6, -1.9, -1.57, 0.0])):
        spec = load_any_model(CONFIG / name)
        model = linear_model(spec, theta)
        for fit in (False, True):
            settings = EstimateSettings(window=10.0, fit_alpha=fit)
            estimate_road(model, Stretch(imu, 1.0), 100.0, settings)
            runs = 5 if fit else 20
            start = time.perf_counter()
            for _ in range(runs):
                estimate_road(model, Stretch(imu, 1.0), 100.0, settings)
            cost = (time.perf_counter() - start) / runs
            print(f"{spec.name or spec.model}: 60 s of IMU, {'variance and alpha' if fit else 'variance'}: "
                  f"{cost * 1e3:.1f} ms an estimate")
    from mobman_ros.estimator.excitation import ExcitationSettings, OnlineBaseExcitation

    spec = load_any_model(CONFIG / "nonwheeled_two_link.yaml")
    online = OnlineBaseExcitation(spec, ExcitationSettings(window=60.0))
    rng = np.random.default_rng(1)
    snapshot = (rng.standard_normal((6000, 3)) + [0.0, 0.0, 9.81], 0.01 * rng.standard_normal((6000, 3)), 100.0)
    online.estimate(snapshot, [0.3, 0.5])
    start = time.perf_counter()
    for _ in range(20):
        online.estimate(snapshot, [0.3, 0.5])
    print(f"{spec.name}: 60 s of IMU, six intensities and the tip band: "
          f"{(time.perf_counter() - start) / 20 * 1e3:.1f} ms an estimate")


if __name__ == "__main__":
    main()
