"""mobman-covariance: tip and joint covariance of one pose."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

import numpy as np

from ..core.dynamics.principal import plane_principal_axes
from ..core.dynamics.spatial import spatial_stationary_covariance
from .common import CliError, DefaultsHelpFormatter, add_model_argument, load_model_or_exit, parse_pose, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-covariance", formatter_class=DefaultsHelpFormatter,
        description="Stationary covariance of the joint deflections and of the arm tip's vibration "
                    "for one pose (and forward speed), with its principal variances and direction.")
    add_model_argument(parser)
    parser.add_argument("--theta", required=True,
                        help="joint positions in chain order (base to tip), comma-separated, as the JointState "
                             "gives them (rad unless --degrees)")
    parser.add_argument("--degrees", action="store_true", help="--theta is in degrees")
    parser.add_argument("--speed", type=float, default=0.0,
                        help="forward speed in m/s (wheeled models; default 0 = at rest)")
    parser.add_argument("--sigma", type=float, default=2.0, help="k of the k-sigma ellipse axes (default 2)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of a table: model, name, urdf, joints, coordinates, "
                             "theta, speed, frame, joint_covariance, joint_velocity_covariance, tip_position, "
                             "tip_covariance (3x3), tip_orientation_covariance, tip_velocity_covariance, "
                             "tip_pose_covariance (6x6), principal (variances, std, axes, ellipsoid_semi_axes); "
                             "wheeled: the same _body; planar: plane (the x-z block and major axis angle); units")
    return parser


#: the schema's units, said once (README and --help point here)
UNITS = {"theta": "rad (joint positions, chain order)", "speed": "m/s", "tip_covariance": "m^2",
         "tip_orientation_covariance": "rad^2", "tip_velocity_covariance": "m^2/s^2",
         "tip_pose_covariance": "x y z rot_x rot_y rot_z (ROS order), m and rad",
         "axes": "columns, major to minor", "coordinates": "heave m; roll, pitch rad (REP-103); joints rad",
         "plane": "a planar model's (x, z) block; major_axis_angle rad from +x toward +z"}


def covariance_report(spec, theta: list[float], speed: float, sigma: float) -> dict:
    """The JSON-ready stationary covariance of one pose, one schema for every model (plain lists, SI units).

    A planar model's chain lies in the x-z plane: its y row and column are zero, and ``plane`` adds the in-plane
    figures (the (x, z) block, the rotation variance about -y, the major axis angle, the ellipse semi-axes).
    """
    cov = spatial_stationary_covariance(spec, theta, speed)
    frame = "vehicle frame (x forward, y left, z up; origin at the body CG)" if spec.wheeled else "chain root frame"

    def principal(axes) -> dict:
        return {"variances": axes.variances.tolist(), "std": axes.std.tolist(), "axes": axes.axes.tolist(),
                "sigma": sigma, "ellipsoid_semi_axes": axes.ellipsoid_semi_axes(sigma).tolist()}

    report = {
        "model": spec.model,
        "name": spec.name,
        "urdf": spec.urdf,
        "joints": list(spec.joint_names),
        "coordinates": list(cov.coordinates),
        "theta": list(map(float, theta)),
        "speed": float(speed) if spec.wheeled else None,
        "frame": frame,
        "joint_covariance": cov.joint_covariance.tolist(),
        "joint_velocity_covariance": cov.joint_velocity_covariance.tolist(),
        "tip_position": cov.model.tip_pose[:3, 3].tolist(),
        "tip_covariance": cov.tip_covariance.tolist(),
        "tip_orientation_covariance": cov.tip_orientation_covariance.tolist(),
        "tip_velocity_covariance": cov.tip_velocity_covariance.tolist(),
        "tip_pose_covariance": cov.tip_pose_covariance.tolist(),
        "principal": principal(cov.principal),
    }
    if spec.wheeled:
        report.update(tip_covariance_body=cov.tip_covariance_body.tolist(),
                      tip_pose_covariance_body=cov.tip_pose_covariance_body.tolist(),
                      principal_body=principal(cov.principal_body))
    if spec.plane:
        report["plane"] = plane_view(cov.tip_pose_covariance, sigma)
        if spec.wheeled:
            report["plane_body"] = plane_view(cov.tip_pose_covariance_body, sigma)
    report["units"] = UNITS
    return report


def plane_view(pose_covariance: np.ndarray, sigma: float) -> dict:
    """The in-plane figures of a planar chain's (6, 6) tip pose covariance (x, z at 0 and 2, the rotation about -y
    at rot y, 4)."""
    axes = plane_principal_axes(pose_covariance[:3, :3])
    return {"tip_covariance": pose_covariance[:3:2, :3:2].tolist(), "rotation_variance": float(pose_covariance[4, 4]),
            "variances": axes.variances.tolist(), "major_axis_angle": float(axes.major_axis_angle),
            "ellipse_semi_axes": axes.ellipse_semi_axes(sigma).tolist()}


def format_table(report: dict) -> str:
    """Readable text of :func:`covariance_report`."""
    source = f"URDF chain {report['urdf']}" if report["urdf"] else "planar chain"
    lines = [f"model {report['model']} ({source})" + (f", {report['name']}" if report["name"] else "")]
    lines.append("pose  " + ", ".join(f"{j}={math.degrees(t):.2f} deg" for j, t in zip(report["joints"], report["theta"])))
    if report["speed"] is not None:
        lines.append(f"speed {report['speed']:.3f} m/s")
    lines.append("")
    lines.append("coordinate std (displacement, velocity)")
    jc, jv = np.array(report["joint_covariance"]), np.array(report["joint_velocity_covariance"])
    for i, name in enumerate(report["coordinates"]):
        unit = ("m", "m/s") if name == "heave" else ("rad", "rad/s")
        lines.append(f"  {name:<22} {math.sqrt(max(jc[i, i], 0.0)):.4e} {unit[0]:<4} "
                     f"{math.sqrt(max(jv[i, i], 0.0)):.4e} {unit[1]}")
    lines.append("")
    lines.append(f"tip displacement covariance (x, y, z; {report['frame']}), m^2")
    for row in report["tip_covariance"]:
        lines.append("  " + "  ".join(f"{v: .4e}" for v in row))
    measures = [("principal", "")] + ([("principal_body", " (relative to the body)")] if "principal_body" in report
                                      else [])
    for key, label in measures:
        p = report[key]
        axes = np.array(p["axes"])
        lines.append("")
        for k, which in enumerate(("major", "middle", "minor")):
            lines.append(f"principal std{label} {which:<6} {p['std'][k] * 1e3:.4f} mm along "
                         f"({axes[0, k]: .3f}, {axes[1, k]: .3f}, {axes[2, k]: .3f})")
    if "plane" in report:
        p = report["plane"]
        lines.append("")
        lines.append(f"in the x-z plane: major axis {math.degrees(p['major_axis_angle']):.2f} deg from +x toward +z; "
                     f"{report['principal']['sigma']:g}-sigma ellipse semi-axes "
                     f"{p['ellipse_semi_axes'][0] * 1e3:.4f} mm, {p['ellipse_semi_axes'][1] * 1e3:.4f} mm")
    return "\n".join(lines)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    theta = parse_pose(spec, args.theta, args.degrees)
    if not math.isfinite(args.speed):
        raise CliError("--speed must be finite")
    if not (math.isfinite(args.sigma) and args.sigma > 0):
        raise CliError("--sigma must be a positive number")
    if args.speed and not spec.wheeled:
        raise CliError(f"--speed: a {spec.model} model has a shaken base, no forward speed")
    report = covariance_report(spec, theta, args.speed, args.sigma)
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_table(report))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-covariance``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
