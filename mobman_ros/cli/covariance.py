"""mobman-covariance: tip and joint covariance of one pose."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

import numpy as np

from ..core.builder import build_linear_model
from ..core.covariance import stationary_covariance
from ..core.spatial import spatial_stationary_covariance
from .common import CliError, add_model_argument, load_model_or_exit, parse_pose, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-covariance",
        description="Stationary covariance of the joint deflections and of the arm tip's vibration "
                    "for one pose (and forward speed), with its principal variances and direction.")
    add_model_argument(parser)
    parser.add_argument("--theta", required=True,
                        help="model joint angles, base to tip, comma-separated (rad unless --degrees); for a URDF "
                             "chain model the URDF joint positions in chain order")
    parser.add_argument("--degrees", action="store_true", help="--theta is in degrees")
    parser.add_argument("--speed", type=float, default=0.0,
                        help="forward speed in m/s (wheeled models; default 0 = at rest)")
    parser.add_argument("--sigma", type=float, default=2.0, help="k of the k-sigma ellipse axes (default 2)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return parser


def covariance_report(spec, theta: list[float], speed: float, sigma: float) -> dict:
    """The JSON-ready result of one pose (plain lists, SI units)."""
    model = build_linear_model(spec, theta)
    cov = stationary_covariance(model, speed)
    principal = cov.principal
    body = cov.principal_body
    variances = principal.variances[0]
    return {
        "model": spec.model,
        "name": spec.name,
        "coordinates": list(model.coordinates),
        "theta": list(map(float, theta)),
        "speed": float(speed) if spec.wheeled else None,
        "joint_covariance": cov.joint_covariance[0].tolist(),
        "joint_velocity_covariance": cov.joint_velocity_covariance[0].tolist(),
        "tip_covariance": cov.tip_covariance[0].tolist(),
        "tip_velocity_covariance": cov.tip_velocity_covariance[0].tolist(),
        "tip_rotation_variance": float(cov.tip_covariance_full[0, 2, 2]),
        "tip_covariance_body": cov.tip_covariance_body[0].tolist(),
        "tip_position": model.tip_position[0].tolist(),
        "principal": {
            "variances": variances.tolist(),
            "std": np.sqrt(variances).tolist(),
            "major_axis_angle": float(principal.major_axis_angle[0]),
            "sigma": sigma,
            "ellipse_semi_axes": principal.ellipse_semi_axes(sigma)[0].tolist(),
        },
        "principal_body": {
            "variances": body.variances[0].tolist(),
            "major_axis_angle": float(body.major_axis_angle[0]),
        },
        "units": {"tip_covariance": "m^2", "tip_velocity_covariance": "m^2/s^2",
                  "theta": "rad", "speed": "m/s", "major_axis_angle": "rad from +x toward +z"},
    }


def spatial_covariance_report(spec, theta: list[float], speed: float, sigma: float) -> dict:
    """The JSON-ready result of one pose of a URDF chain model (vehicle or root frame, SI units)."""
    cov = spatial_stationary_covariance(spec, theta, speed)
    frame = "vehicle frame (x forward, y left, z up; origin at the body CG)" if spec.wheeled else "chain root frame"

    def principal(axes) -> dict:
        return {"variances": axes.variances.tolist(), "std": axes.std.tolist(), "axes": axes.axes.tolist(),
                "sigma": sigma, "ellipsoid_semi_axes": axes.ellipsoid_semi_axes(sigma).tolist()}

    return {
        "model": spec.model,
        "name": spec.name,
        "spatial": True,
        "urdf": spec.urdf,
        "joints": list(spec.joint_names),
        "coordinates": list(cov.coordinates),
        "theta": list(map(float, theta)),
        "speed": float(speed) if spec.wheeled else None,
        "frame": frame,
        "joint_covariance": cov.joint_covariance.tolist(),
        "joint_velocity_covariance": cov.joint_velocity_covariance.tolist(),
        "tip_covariance": cov.tip_covariance.tolist(),
        "tip_orientation_covariance": cov.tip_orientation_covariance.tolist(),
        "tip_covariance_body": cov.tip_covariance_body.tolist(),
        "tip_velocity_covariance": cov.tip_velocity_covariance.tolist(),
        "tip_pose_covariance": cov.tip_pose_covariance.tolist(),
        "tip_pose_covariance_body": cov.tip_pose_covariance_body.tolist(),
        "tip_position": cov.model.tip_pose[:3, 3].tolist(),
        "principal": principal(cov.principal),
        "principal_body": principal(cov.principal_body),
        "units": {"tip_covariance": "m^2", "tip_orientation_covariance": "rad^2",
                  "tip_velocity_covariance": "m^2/s^2", "theta": "rad (URDF positions)", "speed": "m/s",
                  "tip_pose_covariance": f"x y z rot_x rot_y rot_z, {frame}",
                  "axes": "columns, major to minor", "coordinates": "heave m; roll, pitch rad (REP-103); joints rad"},
    }


def format_spatial_table(report: dict) -> str:
    """Readable text of :func:`spatial_covariance_report`."""
    lines = [f"model {report['model']} (URDF chain {report['urdf']})" + (f", {report['name']}" if report["name"] else "")]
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
    measures = [("principal", "")] + ([("principal_body", " (relative to the body)")] if report["speed"] is not None
                                      else [])
    for key, label in measures:
        p = report[key]
        axes = np.array(p["axes"])
        lines.append("")
        for k, which in enumerate(("major", "middle", "minor")):
            lines.append(f"principal std{label} {which:<6} {p['std'][k] * 1e3:.4f} mm along "
                         f"({axes[0, k]: .3f}, {axes[1, k]: .3f}, {axes[2, k]: .3f})")
    return "\n".join(lines)


def format_table(report: dict) -> str:
    """Readable text of :func:`covariance_report`."""
    if report.get("spatial"):
        return format_spatial_table(report)
    lines = [f"model {report['model']}" + (f" ({report['name']})" if report["name"] else "")]
    lines.append("pose  " + ", ".join(f"{c}={math.degrees(t):.2f} deg" for c, t in
                                      zip(report["coordinates"][-len(report["theta"]):], report["theta"])))
    if report["speed"] is not None:
        lines.append(f"speed {report['speed']:.3f} m/s")
    lines.append("")
    lines.append("joint deflection std (coordinate: displacement, velocity)")
    jc = np.array(report["joint_covariance"])
    jv = np.array(report["joint_velocity_covariance"])
    for i, name in enumerate(report["coordinates"]):
        unit = ("m", "m/s") if name == "heave" else ("rad", "rad/s")
        lines.append(f"  {name:<12} {math.sqrt(max(jc[i, i], 0.0)):.4e} {unit[0]:<4} "
                     f"{math.sqrt(max(jv[i, i], 0.0)):.4e} {unit[1]}")
    tc = np.array(report["tip_covariance"])
    lines.append("")
    lines.append("tip displacement covariance (x, z), m^2")
    for row in tc:
        lines.append("  " + "  ".join(f"{v: .4e}" for v in row))
    p = report["principal"]
    lines.append("")
    lines.append(f"principal std major {p['std'][0] * 1e3:.4f} mm, minor {p['std'][1] * 1e3:.4f} mm, "
                 f"major axis {math.degrees(p['major_axis_angle']):.2f} deg from +x toward +z")
    lines.append(f"{p['sigma']:g}-sigma ellipse semi-axes {p['ellipse_semi_axes'][0] * 1e3:.4f} mm, "
                 f"{p['ellipse_semi_axes'][1] * 1e3:.4f} mm")
    return "\n".join(lines)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model, spatial=True)
    theta = parse_pose(spec, args.theta, args.degrees)
    if not math.isfinite(args.speed):
        raise CliError("--speed must be finite")
    if not (math.isfinite(args.sigma) and args.sigma > 0):
        raise CliError("--sigma must be a positive number")
    if args.speed and not spec.wheeled:
        raise CliError(f"--speed: a {spec.model} model has a shaken base, no forward speed")
    if spec.spatial:
        report = spatial_covariance_report(spec, theta, args.speed, args.sigma)
    else:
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
