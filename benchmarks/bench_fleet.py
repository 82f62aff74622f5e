#!/usr/bin/env python3
"""mobman-fleet's throughput: bags per minute against the number of Ray workers; prints numbers, asserts nothing.

Simulates --bags quarter-car drives of --seconds each (100 Hz), then runs the real ``mobman-fleet`` command on
them, in a fresh process and a fresh report directory per run, with --jobs 1 and 2 (a local Ray), and
sequentially (no Ray) for the floor. The figure includes Ray's start (a few seconds); the per-bag rate without it
is the difference of two runs of different sizes.

Run: python benchmarks/bench_fleet.py [--bags 8] [--seconds 60]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mobman_ros.core.model.spec import load_model
from mobman_ros.cli.common import ScriptHelpFormatter
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag

MODEL = Path(__file__).resolve().parents[1] / "config" / "quarter_car_two_link.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=ScriptHelpFormatter)
    parser.add_argument("--bags", type=int, default=8, help="simulated bags in the fleet")
    parser.add_argument("--seconds", type=float, default=60.0, help="s of drive per bag")
    args = parser.parse_args()
    spec = load_model(MODEL)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bags"
        root.mkdir()
        t0 = time.perf_counter()
        for k in range(args.bags):
            drive = simulate_drive(spec, [0.1 * k, 0.5], rate=100.0, n_realisations=2, seed=k,
                                   profile=SpeedProfile(accel=1.0, cruise_speed=2.0,
                                                        cruise_time=max(args.seconds - 6.0, 1.0)))
            write_drive_bag(root / f"bag{k}.mcap", spec, drive)
        print(f"simulated {args.bags} bags of {args.seconds:g} s in {time.perf_counter() - t0:.1f} s")
        for label, extra in (("sequential (no Ray)", ["--sequential"]), ("Ray, 1 worker", ["--jobs", "1"]),
                             ("Ray, 2 workers", ["--jobs", "2"])):
            report = Path(tmp) / f"report_{len(extra)}_{extra[-1]}"
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "mobman_ros.cli.fleet", str(root), "--model", str(MODEL),
                                   "-o", str(report), "--quiet", *extra], capture_output=True, text=True)
            wall = time.perf_counter() - start
            if done.returncode != 0:
                sys.exit(done.stderr)
            print(f"  {label:<20} {wall:6.1f} s: {60.0 * args.bags / wall:5.1f} bags/min, "
                  f"{args.bags * args.seconds / wall:6.1f}x real time")


if __name__ == "__main__":
    main()
