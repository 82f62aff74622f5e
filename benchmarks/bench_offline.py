#!/usr/bin/env python3
"""Offline processing speed of mobman-process; prints numbers, asserts nothing.

Simulates a --minutes long drive at --rate Hz of --model (the quarter car by
default: accelerate, cruise, brake; a half or full car at a steady speed; the
arm held still), writes it as a bag, then runs the real ``mobman-process``
command on it in a fresh process per run, in transient and stationary mode,
with the outputs written by a second process (jobs 2, the default on two
cores) and in one process (jobs 1). First the floor: rosbags alone reading
and deserialising the same input messages, in this process and as a whole
command. Two figures per run, as a multiple of real time:

* the command's own (what it prints): from opening the bag to the last output
  written, the numerical kernels' first load in the process included (~0.3 s:
  numba's set-up and the kernels' load from its cache);
* the whole command: Python's start and the imports too.

Then the same in a process that ran the bag once before (a fleet worker's next
bag: the kernels loaded). With --repeat N the configurations run in turns, N
times, and the figures are medians. ``--speed-noise`` puts a wheel odometry's noise on
the recorded speed (``--speed-tolerance`` is then the command's).

Run: python benchmarks/bench_offline.py [--minutes 10] [--rate 100] [--repeat 1] [--model config/arm7_full_car.yaml]
     [--speed-noise 0.003 --speed-tolerance 0.01]
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mobman_ros.core.model.robot import load_any_model
from mobman_ros.cli.common import ScriptHelpFormatter
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import write_drive_bag

from machine import python_loop_seconds  # (the scripts' folder is on the path)

CONFIG = Path(__file__).resolve().parents[1] / "config"
MODEL = CONFIG / "quarter_car_two_link.yaml"
MODEL_IN_USE = MODEL  # the --model of this run
SPEED_TOLERANCE = 0.0  # the --speed-tolerance of this run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=ScriptHelpFormatter)
    parser.add_argument("--model", default=str(MODEL), help="model file (default the planar quarter car)")
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the simulated drive, min")
    parser.add_argument("--rate", type=float, default=100.0, help="joint-state (and odometry) rate, Hz")
    parser.add_argument("--jobs", type=int, nargs="+", default=[2, 1],
                        help="mobman-process --jobs to time (2: outputs in a second process; 1: one process)")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each configuration")
    parser.add_argument("--speed-noise", type=float, default=0.0,
                        help="m/s: white noise on the recorded odometry's speed (a wheel odometry's; default 0)")
    parser.add_argument("--speed-tolerance", type=float, default=0.0,
                        help="mobman-process --speed-tolerance, m/s (default 0)")
    parser.add_argument("--no-io", dest="io", action="store_false",
                        help="skip the comparison of the hand-written bag I/O with the libraries")
    args = parser.parse_args()
    global MODEL_IN_USE
    MODEL_IN_USE = args.model
    reference = None
    print(f"machine speed: a 10^7-step Python loop takes {python_loop_seconds():.2f} s (compare runs by it)")
    spec = load_any_model(args.model)
    seconds = args.minutes * 60.0
    theta = POSES.get(spec.n_links, [0.3] * spec.n_links)
    t0 = time.perf_counter()
    if spec.model == "quarter_car":
        profile = SpeedProfile(accel=1.0, cruise_speed=4.0, cruise_time=seconds - 10.0, rest_before=1.0,
                               rest_after=1.0)
        drive = simulate_drive(spec, theta, rate=args.rate, profile=profile, n_realisations=2, seed=0)
    else:  # held pose, steady speed: 80 % of the model's limit, at most 2.5 m/s
        cruise = min(2.5, 0.8 * (spec.limits.max_speed or 2.5))
        drive = simulate_drive(spec, theta, rate=args.rate, duration=seconds, cruise_speed=cruise, n_realisations=2,
                               seed=0)
    if args.speed_noise:
        noise = args.speed_noise * np.random.default_rng(1).standard_normal(drive.speed.shape)
        drive = dataclasses.replace(drive, speed=drive.speed + noise)
        print(f"odometry speed with white noise of {args.speed_noise:g} m/s; mobman-process --speed-tolerance "
              f"{args.speed_tolerance:g}")
    global SPEED_TOLERANCE
    SPEED_TOLERANCE = args.speed_tolerance
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "drive.mcap"
        counts = write_drive_bag(bag, spec, drive)
        n_joint_states = counts["/joint_states"]
        print(f"{spec.name or spec.model} ({spec.n_links} joints, {len(spec.coordinates)} free coordinates): simulated "
              f"and wrote {seconds:.0f} s at {args.rate:g} Hz ({sum(counts.values())} messages, "
              f"{bag.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
        # the configurations in turns (the machine's speed drifts from minute to minute): medians over --repeat
        configs = [(jobs, mode) for jobs in args.jobs for mode in ("transient", "stationary")]
        floors, floors_whole, runs, warm = [], [], {c: [] for c in configs}, {c: [] for c in configs}
        for _ in range(args.repeat):
            floors.append(_rosbags_seconds(bag))
            floors_whole.append(_rosbags_command_seconds(bag))
            for jobs, mode in configs:
                runs[jobs, mode].append(_run_command(bag, Path(tmp) / f"out_{mode}.mcap", mode, jobs))
            for jobs, mode in configs:  # a fleet worker's next bag: the kernels loaded by the one before
                warm[jobs, mode].append(_warm_process_seconds(bag, Path(tmp) / f"warm_{mode}.mcap", mode, jobs))
        floor, floor_whole = float(np.median(floors)), float(np.median(floors_whole))
        print(f"  floor: rosbags alone reads and deserialises the inputs in {floor:.2f} s = {seconds / floor:6.1f}x "
              f"real time (half of it: {seconds / floor / 2:.0f}x); as a whole command (Python's start and the "
              f"imports too) {floor_whole:.2f} s = {seconds / floor_whole:.1f}x "
              f"(half: {seconds / floor_whole / 2:.0f}x)")
        spread = f" (medians of {args.repeat}; range of the whole command's)" if args.repeat > 1 else ""
        print(f"  mobman-process{spread}:")
        for jobs, mode in configs:
            own, wall = (float(np.median(x)) for x in zip(*runs[jobs, mode]))
            walls = [w for _, w in runs[jobs, mode]]
            rng = f" ({seconds / max(walls):.0f}-{seconds / min(walls):.0f}x)" if args.repeat > 1 else ""
            print(f"  jobs {jobs}, {mode:<10} command {own:5.2f} s = {seconds / own:6.1f}x real time "
                  f"({own / n_joint_states * 1e6:5.1f} us per joint state); whole command {wall:5.2f} s "
                  f"= {seconds / wall:6.1f}x{rng}")
            # each round's whole command against half the floor's whole command of the same round (the machine's
            # speed drifts between rounds, less within one): >= 1 meets "half the floor"
            ratios = [2.0 * f / w for f, w in zip(floors_whole, walls)]
            print(f"  {'':<20} against half the floor, round by round: {np.median(ratios):.2f} "
                  f"({min(ratios):.2f}-{max(ratios):.2f}; >= 1 in {sum(r >= 1.0 for r in ratios)} of {len(ratios)})")
            if jobs == 1 and mode == "transient":
                reference = own
        for jobs, mode in configs:
            seconds_warm = float(np.median(warm[jobs, mode]))
            print(f"  jobs {jobs}, {mode:<10} in a process that ran one bag before: {seconds_warm:5.2f} s = "
                  f"{seconds / seconds_warm:6.1f}x real time ({seconds_warm / n_joint_states * 1e6:5.1f} us per "
                  f"joint state)")
        if args.io:
            if reference is None:
                reference, _ = _run_command(bag, Path(tmp) / "out_transient.mcap", "transient", 1)
            _io_comparison(bag, Path(tmp) / "out_transient.mcap", Path(tmp), reference, seconds)
    print(f"machine speed at the end: {python_loop_seconds():.2f} s (it drifts; the figures of one run compare)")


def _io_comparison(bag: Path, outputs: Path, tmp: Path, command_seconds: float, seconds: float) -> None:
    """The hand-written bag I/O (bag/reader.py's chunk reader, bag/cdr.py's decoders, bag/mcap_writer.py) against
    the libraries doing the same work on the same files, and what each would make of the whole command
    (jobs 1, transient: its time less the hand-written part's, plus the library's)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.typesys import Stores, get_typestore

    from mobman_ros.bag import BagReader
    from mobman_ros.bag.cdr import DECODERS

    inputs = ["/joint_states", "/odom"]

    def timed(fn) -> float:
        start = time.perf_counter()
        fn()
        return time.perf_counter() - start

    def read_ours():
        with BagReader(bag) as reader:
            for raw in reader.messages(topics=inputs):
                DECODERS[raw.msgtype](raw.data)

    def read_mcap_ros2():
        with open(bag, "rb") as f:
            for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=inputs):
                pass

    store = get_typestore(Stores.ROS2_JAZZY)

    def read_mcap_rosbags():
        with open(bag, "rb") as f:
            for schema, _, message in make_reader(f).iter_messages(topics=inputs):
                store.deserialize_cdr(message.data, schema.name)

    import io

    from mcap.writer import Writer

    from mobman_ros.bag.mcap_writer import McapWriter

    with open(outputs, "rb") as f:  # the command's output bag: its schemas, channels and messages, in file order
        summary = make_reader(f).get_summary()
        f.seek(0)
        written = [(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
                   for _, _, m in make_reader(f).iter_messages(log_time_order=False)]

    def write(writer) -> None:
        writer.start(profile="ros2", library="mobman_ros")
        for schema in summary.schemas.values():
            writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in summary.channels.values():
            writer.register_channel(channel.topic, channel.message_encoding, channel.schema_id, channel.metadata)
        for message in written:
            writer.add_message(*message)
        writer.finish()

    parts = [("read and decode the inputs", read_ours, [("mcap + mcap-ros2", read_mcap_ros2),
                                                        ("mcap + rosbags", read_mcap_rosbags)]),
             (f"write the outputs ({len(written)} messages)", lambda: write(McapWriter(io.BytesIO())),
              [("mcap's writer", lambda: write(Writer(io.BytesIO())))])]
    print(f"hand-written bag I/O against the libraries, the same files (whole command, jobs 1, transient: "
          f"{command_seconds:.2f} s = {seconds / command_seconds:.0f}x real time):")
    for what, ours, libraries in parts:
        t_ours = timed(ours)
        print(f"  {what}: hand-written {t_ours:.2f} s")
        for name, lib in libraries:
            t_lib = timed(lib)
            whole = command_seconds - t_ours + t_lib
            print(f"    {name:<18} {t_lib:.2f} s: the command would take {whole:.2f} s "
                  f"({seconds / whole:.0f}x real time; the hand-written part makes it {whole / command_seconds:.2f}x "
                  f"faster)")


#: the pose held per number of joints: the planar two-link's, the UR5e's
POSES = {2: [0.0, 0.6], 6: [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]}


def _rosbags_seconds(bag: Path) -> float:
    """Seconds for rosbags alone to read and deserialise the bag's joint states and odometry (in this process)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    start = time.perf_counter()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/joint_states", "/odom")]
        for connection, _, data in reader.messages(connections=wanted):
            reader.deserialize(data, connection.msgtype)
    return time.perf_counter() - start


def _rosbags_command_seconds(bag: Path) -> float:
    """Wall seconds of a fresh Python process that imports rosbags and does what :func:`_rosbags_seconds` does."""
    script = ("import sys; from pathlib import Path; from rosbags.highlevel import AnyReader; "
              "from rosbags.typesys import Stores, get_typestore\n"
              "with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:\n"
              "    for c, _, d in r.messages(connections=[c for c in r.connections if c.topic in "
              "('/joint_states', '/odom')]):\n"
              "        r.deserialize(d, c.msgtype)\n")
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", script, str(bag)], check=True)
    return time.perf_counter() - start


def _warm_process_seconds(bag: Path, out: Path, mode: str, jobs: int) -> float:
    """Seconds of process_bag on the bag in this process, after a first run that loaded everything it uses."""
    from mobman_ros.estimator.online import EstimatorConfig
    from mobman_ros.offline import process_bag

    spec = load_any_model(MODEL_IN_USE)
    config = EstimatorConfig(mode=mode, speed_tolerance=SPEED_TOLERANCE)
    process_bag(bag, spec, out, estimator=config, jobs=jobs)
    start = time.perf_counter()
    process_bag(bag, spec, out, estimator=config, jobs=jobs)
    return time.perf_counter() - start


def _run_command(bag: Path, out: Path, mode: str, jobs: int) -> tuple[float, float]:
    """(the command's own seconds, as it prints them; the wall seconds of the whole command)."""
    command = [sys.executable, "-m", "mobman_ros.cli.process", str(bag), "--model", str(MODEL_IN_USE), "-o", str(out),
               "--mode", mode, "--jobs", str(jobs), "--speed-tolerance", str(SPEED_TOLERANCE)]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    found = re.search(r"s of bag in ([0-9.]+) s", done.stdout)
    if done.returncode != 0 or found is None:
        sys.exit(f"mobman-process failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return float(found.group(1)), wall


if __name__ == "__main__":
    main()
