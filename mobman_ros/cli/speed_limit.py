"""mobman-speed-limit: how fast may the base drive with the arm where it is, and how hard may it accelerate."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

from ..core.analysis.decisions import MEASURES, acceleration_limit, speed_limit
from .common import CliError, DefaultsHelpFormatter, add_model_argument, load_model_or_exit, parse_pose, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-speed-limit", formatter_class=DefaultsHelpFormatter,
        description="The largest steady forward speed at which every speed below keeps the tip's k-sigma major "
                    "vibration within a tolerance (scanned, not assumed monotonic), and the largest forward "
                    "acceleration whose mean tip deflection stays within it, for one pose.")
    add_model_argument(parser)
    parser.add_argument("--theta", required=True,
                        help="joint angles, comma-separated (rad unless --degrees; URDF positions for a chain model)")
    parser.add_argument("--degrees", action="store_true", help="--theta is in degrees")
    parser.add_argument("--tolerance", type=float, required=True,
                        help="m (m/s for --measure velocity): the k-sigma major vibration allowed")
    parser.add_argument("--sigma-level", type=float, default=2.0, help="k")
    parser.add_argument("--max-speed", type=float, default=None,
                        help="m/s, the highest speed considered (default: the model's limits.max_speed, else 30)")
    parser.add_argument("--measure", choices=MEASURES, default="body",
                        help="body: the tip's deflection relative to the vehicle; level: the thesis's measure (the "
                             "vehicle's own motion on long road wavelengths included); velocity: the tip velocity")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    theta = parse_pose(spec, args.theta, args.degrees)
    for flag, value in (("--tolerance", args.tolerance), ("--sigma-level", args.sigma_level),
                        ("--max-speed", 1.0 if args.max_speed is None else args.max_speed)):
        if not (math.isfinite(value) and value > 0):
            raise CliError(f"{flag}: must be a positive number, got {value:g}")
    limit = speed_limit(spec, theta, args.tolerance, sigma_level=args.sigma_level, max_speed=args.max_speed,
                        measure=args.measure)
    accel = acceleration_limit(spec, theta, args.tolerance, measure=args.measure)
    report = {"speed_limit": limit.speed_limit, "limited": limit.limited,
              "sigma_major_at_limit": limit.sigma_major_at_limit, "acceleration_limit": accel.acceleration_limit,
              "acceleration_limit_quasi_static": accel.quasi_static, "overshoot": accel.overshoot,
              "tolerance": limit.tolerance, "sigma_level": limit.sigma_level, "measure": limit.measure,
              "max_speed": limit.max_speed, "lowest_speed": limit.lowest_speed, "theta": list(map(float, theta)),
              "units": {"speed_limit": "m/s", "sigma_major_at_limit": "m/s" if args.measure == "velocity" else "m",
                        "acceleration_limit": "m/s^2", "tolerance": "m/s" if args.measure == "velocity" else "m"}}
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    unit, scale = ("m/s", 1.0) if args.measure == "velocity" else ("mm", 1e3)
    what = f"{args.sigma_level:g}-sigma major {args.measure} vibration <= {args.tolerance * scale:g} {unit}"
    if not limit.limited:
        print(f"speed: not limited by the tolerance up to {limit.max_speed:g} m/s ({what}; "
              f"{args.sigma_level * limit.sigma_major_at_limit * scale:.3g} {unit} there)")
    elif limit.speed_limit == 0.0:
        print(f"speed limit 0: even {limit.lowest_speed:g} m/s exceeds the tolerance ({what}; "
              f"{args.sigma_level * limit.sigma_major_at_limit * scale:.3g} {unit} there)")
    else:
        print(f"speed limit {limit.speed_limit:.4g} m/s ({what})")
    print(f"acceleration limit {accel.acceleration_limit:.4g} m/s^2 with the overshoot of a step "
          f"(x{accel.overshoot:.2f}); quasi-static {accel.quasi_static:.4g} m/s^2" if math.isfinite(accel.quasi_static)
          else "acceleration: the forward acceleration does not deflect the tip at this pose")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-speed-limit``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
