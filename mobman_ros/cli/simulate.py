"""mobman-simulate: make recordings (bags) from a model, with ground truth."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from ..sim.drive import SpeedProfile, simulate_drive
from ..sim.recording import write_drive_bag
from ..sim.campaign import SensorNoise
from .common import (CliError, DefaultsHelpFormatter, add_model_argument, load_model_or_exit, parse_angles,
                     parse_pose, run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mobman-simulate",
                                     description="Simulate recordings from a model (Monte Carlo, exact "
                                                 "discretisation) and write them as ROS 2 MCAP bags.")
    sub = parser.add_subparsers(dest="what", required=True)
    drive = sub.add_parser("drive", formatter_class=DefaultsHelpFormatter,
                           help="the arm held still while the base moves: /joint_states, /odom (wheeled), and the "
                                "ground-truth tip deflection and covariance; any model, planar or URDF")
    add_model_argument(drive)
    drive.add_argument("-o", "--output", required=True, help="output .mcap")
    drive.add_argument("--theta", required=True, help="arm pose, the joints' positions, comma-separated (rad)")
    drive.add_argument("--degrees", action="store_true", help="--theta in degrees")
    drive.add_argument("--rate", type=float, default=100.0, help="sample rate, Hz")
    drive.add_argument("--duration", type=float, default=None,
                       help="s (default: the quarter car's speed profile; 10 s at --speed or shaken; 8 s already "
                            "driving)")
    drive.add_argument("--speed", type=float, default=None,
                       help="any wheeled base: this constant speed from a standing start (the vehicle at rest on the "
                            "road at t = 0), m/s")
    drive.add_argument("--accel", type=float, default=1.0, help="quarter car without --speed: m/s^2")
    drive.add_argument("--cruise-speed", type=float, default=4.0, help="quarter car without --speed: m/s")
    drive.add_argument("--cruise-time", type=float, default=6.0, help="quarter car without --speed: s")
    drive.add_argument("--moving-speed", type=float, default=2.5,
                       help="half and full car without --speed: already driving at this speed (the recording starts "
                            "stationary), m/s, adjusted so the wheelbase is a whole number of samples of road")
    drive.add_argument("--imu-topic", default="/base_imu",
                       help="where the base IMU's readings go when the model file places one (imu:)")
    drive.add_argument("--imu-noise", type=float, default=0.01, help="the IMU's accelerometer noise, m/s^2")
    drive.add_argument("--realisations", type=int, default=400,
                       help="Monte Carlo realisations for the truth covariance")
    drive.add_argument("--seed", type=int, default=0, help="random seed")
    camp = sub.add_parser("campaign", formatter_class=DefaultsHelpFormatter,
                          help="a shaker campaign for identification: /joint_states, /base_imu, /tip_pose (the model "
                               "of a shaken base, planar or URDF, as the actual robot)")
    add_model_argument(camp)
    camp.add_argument("-o", "--output", required=True, help="output .mcap")
    camp.add_argument("--poses",
                      help='joint positions of each pose, ";"-separated, each comma-separated, e.g. "0,0;10,45.5"')
    camp.add_argument("--frequencies",
                      help="excitation frequencies in Hz, comma-separated; each pose is tested at each")
    camp.add_argument("--tests", default=None,
                      help="a planned campaign instead of --poses and --frequencies: the YAML mobman-identify "
                           "--plan-output writes (each test's pose in rad, frequency, axis, and dwell: at least --dwell)")
    camp.add_argument("--degrees", action="store_true", help="--poses in degrees")
    camp.add_argument("--amplitude", type=float, default=1.0,
                      help="base acceleration amplitude, m/s^2 (rad/s^2 about an axis)")
    camp.add_argument("--axes", default="z",
                      help="shaker axes, comma-separated, of x, y, z, roll, pitch, yaw (chain root); each pose and "
                           "frequency is tested along each")
    camp.add_argument("--dwell", type=float, default=8.0, help="s of shaking per test (the shaker starts abruptly)")
    camp.add_argument("--move-time", type=float, default=2.0, help="s the arm takes from one pose to the next")
    camp.add_argument("--rate", type=float, default=200.0, help="sample rate of every sensor, Hz")
    noise = SensorNoise()
    camp.add_argument("--imu-noise", type=float, default=noise.imu, help="accelerometer noise, m/s^2")
    camp.add_argument("--gyro-noise", type=float, default=noise.gyro, help="gyro noise, rad/s")
    camp.add_argument("--tip-noise", type=float, default=noise.tip_position, help="motion capture position noise, m")
    camp.add_argument("--tip-angle-noise", type=float, default=noise.tip_angle,
                      help="motion capture orientation noise, rad per axis")
    camp.add_argument("--seed", type=int, default=0, help="random seed")
    return parser


def _crossed_tests(args, spec) -> list:
    """Every pose of --poses at every frequency of --frequencies along every axis of --axes."""
    from ..core.model.robot import BASE_AXES
    from ..sim.campaign import CampaignTest

    if not args.poses or not args.frequencies:
        raise CliError("--poses and --frequencies are needed (or --tests, a planned campaign)")
    poses = [parse_angles(p, args.degrees, "--poses") for p in args.poses.split(";") if p.strip()]
    for pose in poses:
        if len(pose) != spec.n_links:
            raise CliError(f"--poses: the model has {spec.n_links} joints ({', '.join(spec.joint_names)}), got {pose}")
    try:
        freqs = [float(f) for f in args.frequencies.split(",") if f.strip()]
    except ValueError as err:
        raise CliError("--frequencies: comma-separated numbers (Hz)") from err
    if not freqs or min(freqs) <= 0:
        raise CliError("--frequencies must be positive")
    axes = [a.strip() for a in args.axes.split(",") if a.strip()]
    if not axes or any(a not in BASE_AXES for a in axes):
        raise CliError(f"--axes: comma-separated of {', '.join(BASE_AXES)}, got {args.axes!r}")
    return [CampaignTest(tuple(p), 2 * math.pi * f, axis, args.amplitude) for p in poses for f in freqs
            for axis in axes]


def _planned_tests(args, spec) -> list:
    """The tests of a plan file (mobman-identify --plan-output), each with its own dwell (at least --dwell)."""
    import yaml

    from ..core.model.robot import BASE_AXES
    from ..sim.campaign import CampaignTest

    if args.poses or args.frequencies:
        raise CliError("--tests replaces --poses and --frequencies: give one or the other")
    try:
        rows = yaml.safe_load(Path(args.tests).read_text(encoding="utf-8"))["tests"]
        tests = []
        for i, row in enumerate(rows):
            theta = [float(v) for v in row["theta"]]
            if len(theta) != spec.n_links or row["axis"] not in BASE_AXES or not float(row["frequency_hz"]) > 0:
                raise ValueError(f"tests[{i}]: {spec.n_links} joint positions, an axis of {', '.join(BASE_AXES)} "
                                 "and a positive frequency_hz")
            dwell = max(float(row.get("dwell", args.dwell)), args.dwell)
            tests.append(CampaignTest(tuple(theta), 2 * math.pi * float(row["frequency_hz"]), row["axis"],
                                      args.amplitude, dwell))
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise CliError(f"--tests {args.tests}: {err}") from err
    if not tests:
        raise CliError(f"--tests {args.tests}: no tests")
    return tests


def _campaign(args) -> int:
    from ..sim.campaign import simulate_campaign, write_campaign_bag

    spec = load_model_or_exit(args.model)
    if spec.wheeled:
        raise CliError("a shaker campaign needs the model of a shaken base (model: nonwheeled)")
    for name in ("dwell", "rate"):
        if not getattr(args, name) > 0:
            raise CliError(f"--{name} must be positive")
    for name in ("move_time", "imu_noise", "gyro_noise", "tip_noise", "tip_angle_noise"):
        if not getattr(args, name) >= 0:
            raise CliError(f"--{name.replace('_', '-')} must be >= 0")
    tests = _planned_tests(args, spec) if args.tests else _crossed_tests(args, spec)
    print(f"simulating {len(tests)} tests ...", file=sys.stderr)
    campaign = simulate_campaign(spec, tests, rate=args.rate, dwell=args.dwell, move_time=args.move_time,
                                 noise=SensorNoise(args.imu_noise, args.gyro_noise, args.tip_noise,
                                                   args.tip_angle_noise), seed=args.seed)
    counts = write_campaign_bag(args.output, spec, campaign)
    for topic, count in sorted(counts.items()):
        print(f"  {topic:<34} {count:6d} messages")
    print(f"wrote {args.output} ({len(tests)} tests, {campaign.times[-1]:.1f} s)")
    return 0


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.what == "campaign":
        return _campaign(args)
    spec = load_model_or_exit(args.model)
    theta = parse_pose(spec, args.theta, args.degrees)
    if args.realisations < 2:
        raise CliError("--realisations must be at least 2")
    for name in ("accel", "cruise_speed", "moving_speed", "rate"):
        if not getattr(args, name) > 0:
            raise CliError(f"--{name.replace('_', '-')} must be positive")
    if args.speed is not None and not (args.speed > 0 and spec.wheeled):
        raise CliError("--speed: a positive speed, for a wheeled model" if spec.wheeled else
                       "--speed: a nonwheeled model has a shaken base, no forward speed")
    if args.duration is not None and not args.duration > 0:
        raise CliError("--duration must be positive")
    if not args.imu_noise >= 0:
        raise CliError("--imu-noise must be >= 0")
    print(f"simulating {args.realisations} realisations ...", file=sys.stderr)
    profile = SpeedProfile(accel=args.accel, cruise_speed=args.cruise_speed, cruise_time=args.cruise_time)
    drive = simulate_drive(spec, theta, rate=args.rate, duration=args.duration, profile=profile, speed=args.speed,
                           cruise_speed=args.moving_speed, n_realisations=args.realisations, seed=args.seed)
    counts = write_drive_bag(args.output, spec, drive, imu_topic=args.imu_topic if spec.imu.placed else "",
                             imu_noise=args.imu_noise, seed=args.seed)
    for topic, count in sorted(counts.items()):
        print(f"  {topic:<34} {count:6d} messages")
    print(f"wrote {args.output} ({drive.times[-1]:.2f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-simulate``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
