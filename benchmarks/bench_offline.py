#!/usr/bin/env python3
"""Offline processing speed of mobman-process; prints numbers, asserts nothing.

Simulates a --minutes long quarter-car drive at --rate Hz (accelerate, cruise,
brake, repeated; arm held still), writes it as a bag, and times
process_bag in transient and stationary mode, with the outputs written by a
second process (jobs 2, the default on two cores) and in one process
(jobs 1), as a multiple of real time.

Run: python benchmarks/bench_offline.py [--minutes 10] [--rate 100]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mobman_ros.core.spec import load_model
from mobman_ros.estimator import EstimatorConfig
from mobman_ros.offline import process_bag
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag

CONFIG = Path(__file__).resolve().parents[1] / "config"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--jobs", type=int, nargs="+", default=[2, 1],
                        help="process_bag jobs to time (2: outputs in a second process; 1: one process)")
    args = parser.parse_args()
    print(f"machine speed: a 10^7-step Python loop takes {_python_loop_seconds():.2f} s (compare runs by it)")
    spec = load_model(CONFIG / "quarter_car_two_link.yaml")
    seconds = args.minutes * 60.0
    profile = SpeedProfile(accel=1.0, cruise_speed=4.0, cruise_time=seconds - 10.0, rest_before=1.0, rest_after=1.0)
    t0 = time.perf_counter()
    drive = simulate_drive(spec, [0.0, 0.6], rate=args.rate, profile=profile, n_realisations=2, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "drive.mcap"
        counts = write_drive_bag(bag, spec, drive)
        print(f"simulated and wrote {seconds:.0f} s at {args.rate:g} Hz ({sum(counts.values())} messages, "
              f"{bag.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
        for jobs in args.jobs:
            for mode in ("transient", "stationary"):
                start = time.perf_counter()
                report = process_bag(bag, spec, Path(tmp) / f"out_{mode}.mcap", estimator=EstimatorConfig(mode=mode),
                                     jobs=jobs)
                elapsed = time.perf_counter() - start
                n = report.used["/joint_states"]
                print(f"  jobs {jobs}, {mode:<10} {elapsed:7.1f} s = {report.bag_seconds / elapsed:6.1f}x real time, "
                      f"{elapsed / n * 1e6:7.1f} us per joint state, accounting balanced: {report.balanced()}")


def _python_loop_seconds() -> float:
    """Wall time of a plain 10^7-step Python loop: this VM's speed varies by +-30 % from hour to hour."""
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
