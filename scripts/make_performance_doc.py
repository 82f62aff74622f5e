#!/usr/bin/env python3
"""Regenerate docs/performance.md from the benchmarks' own output.

Runs each script of ``benchmarks/`` (one after the other: they time, so nothing else should run meanwhile) and
writes their output verbatim under the command that produced it, with the machine's speed and the date. The
figures in the document are only ever these: nothing is typed in by hand. Why each fast path or cache is there,
with the gain that keeps it, is docs/fast-paths.md.

Run: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python scripts/make_performance_doc.py [--only core,spatial] [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))
from machine import python_loop_seconds  # noqa: E402

#: name -> (what it measures, its arguments, its arguments with --quick)
BENCHMARKS = {
    "core": ("one update, a pose sweep and the cost against the number of links, on the planar quarter car's chain",
             [], ["--quick"]),
    "spatial": ("the bundled UR5e on a full car: stationary update, transient step, the estimator's update, sweep",
                [], ["--quick"]),
    "node": ("the tip_variance node over DDS on the planar quarter car: latency and answers against an echo "
             "node's floor",
             ["--rate", "500,1000,2000", "--seconds", "8"], ["--rate", "500,2000", "--seconds", "4"]),
    "node_overload": ("the node above its rate (planar quarter car): the newest joint state answered, against the "
                      "echo node's floor", ["--rate", "4000,8000", "--seconds", "5"],
                      ["--rate", "4000,8000", "--seconds", "3"]),
    "node_arm7": ("the node with a 7-joint arm on a full car (config/arm7_full_car.yaml), every joint moving, at "
                  "1 kHz", ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--rate", "1000", "--seconds",
                            "8", "--speed", "0.6", "--move", "all"],
                  ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--rate", "1000", "--seconds", "4",
                   "--speed", "0.6", "--move", "all"]),
    "offline": ("mobman-process as a whole command, a multiple of real time, and the hand-written bag I/O against "
                "the libraries", ["--minutes", "10", "--repeat", "3"], ["--minutes", "2"]),
    "offline_arm7": ("mobman-process on a 7-joint arm on a full car (held pose, steady speed) against the rosbags "
                     "floor", ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--minutes", "2", "--no-io",
                               "--repeat", "5"],
                     ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--minutes", "1", "--no-io"]),
    "offline_arm7_500hz": ("the same at 500 Hz, a torque-controlled arm's rate (the per-message cost, not the "
                           "start-up, decides)", ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--minutes",
                                                  "2", "--rate", "500", "--no-io", "--jobs", "2", "--repeat", "3"],
                           ["--model", str(ROOT / "config" / "arm7_full_car.yaml"), "--minutes", "1", "--rate", "500",
                            "--no-io", "--jobs", "2"]),
    "excitation": ("one excitation estimate from a base IMU", [], []),
    "fleet": ("mobman-fleet's bags per minute, sequentially and on a local Ray", ["--bags", "16", "--seconds", "120"],
              ["--bags", "4", "--seconds", "30"]),
}


def _run(name: str, args: list[str]) -> tuple[str, float]:
    script = BENCH / f"bench_{name.split('_')[0]}.py"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
               MPLBACKEND="Agg")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(script), *args], cwd=BENCH, env=env, capture_output=True, text=True,
                          check=False)
    seconds = time.perf_counter() - start
    text = done.stdout.rstrip()
    if done.returncode != 0:
        text += f"\n(exit code {done.returncode})\n{done.stderr.strip()[-2000:]}"
    return text, seconds


def _sections(path: Path) -> dict[str, str]:
    """The benchmark sections of an existing document, by benchmark name."""
    if not path.exists():
        return {}
    out = {}
    for chunk in path.read_text(encoding="utf-8").split("\n## ")[1:]:
        heading = chunk.split(":", 1)[0]
        out[heading.replace(" ", "_")] = "## " + chunk.rstrip("\n") + "\n"
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", default="", help="comma-separated benchmarks to run, their sections replaced in "
                                                   "the document as it is (default: all, a new document): "
                                                   + ", ".join(BENCHMARKS))
    parser.add_argument("--quick", action="store_true", help="the benchmarks' shorter runs")
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "performance.md"),
                        help="the document to write (default docs/performance.md)")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"--only: unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    loop = python_loop_seconds()
    lines = ["# Performance", "",
             f"Generated by `scripts/make_performance_doc.py{' --quick' if args.quick else ''}` on "
             f"{datetime.date.today().isoformat()}: every figure below is a benchmark's own output "
             f"(`benchmarks/`, scripts that print numbers; no test times anything). Machine: {os.cpu_count()} cores, "
             f"{platform.python_implementation()} {platform.python_version()}, a 10^7-step Python loop "
             f"{loop:.2f} s (compare runs by it: this VM's speed varies by up to 30 % from hour to hour). Why each "
             "fast path and cache is there, and the gain that keeps it: [fast-paths.md](fast-paths.md).", ""]
    sections = _sections(Path(args.output)) if args.only else {}
    for name in names:
        what, full, quick = BENCHMARKS[name]
        bench_args = quick if args.quick else full
        print(f"running bench_{name.split('_')[0]}.py {' '.join(bench_args)} ...", flush=True)
        text, seconds = _run(name, bench_args)
        command = " ".join([f"python benchmarks/bench_{name.split('_')[0]}.py", *bench_args]).replace(str(ROOT) + "/", "")
        sections[name] = "\n".join([f"## {name.replace('_', ' ')}: {what}", "", f"`{command}` ({seconds:.0f} s):", "",
                                    "```", text, "```", ""])
    body = [sections[name] for name in BENCHMARKS if name in sections]
    Path(args.output).write_text("\n".join(lines + body), encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
