"""mobman-sweep: principal tip variance and joint variances over a pose grid."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Sequence

import numpy as np

from ..core.analysis.decisions import MEASURES
from ..core.analysis.sweep import pose_grid, sweep_poses
from .common import CliError, DefaultsHelpFormatter, Progress, add_model_argument, load_model_or_exit, parse_pose, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobman-sweep", formatter_class=DefaultsHelpFormatter,
        description="Stationary major principal tip variance (and joint variances) over a grid of "
                    "poses: which poses shake least? Vectorised over the grid.")
    add_model_argument(parser)
    parser.add_argument("--grid", required=True,
                        help='axes "name=start:stop:count,...", joint names from the model, angles in rad '
                             "(deg with --degrees); last axis varies fastest")
    parser.add_argument("--theta", default=None,
                        help="angles of the joints not on the grid, all joints listed, comma-separated "
                             "(default 0)")
    parser.add_argument("--degrees", action="store_true", help="--grid and --theta are in degrees")
    parser.add_argument("--speed", type=float, default=0.0, help="forward speed, m/s (wheeled models)")
    parser.add_argument("-o", "--output", required=True, help="output .npz file")
    parser.add_argument("--plot", default=None, help="also write a PNG plot (standard deviations, mm and deg)")
    parser.add_argument("--variance", action="store_true", help="plot variances (m^2, rad^2) instead")
    parser.add_argument("--speed-limit", type=float, default=None, metavar="TOL",
                        help="also the speed limit at every pose for a tolerance TOL in m (see mobman-speed-limit; "
                             "up to the model's limits.max_speed): saved as speed_limit, plotted")
    parser.add_argument("--sigma-level", type=float, default=2.0, help="k of the speed limit's k-sigma")
    parser.add_argument("--measure", choices=MEASURES, default="body",
                        help="the vibration the speed limit bounds: body (relative to the vehicle), level or velocity "
                             "(then TOL is in m/s)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    return parser


def parse_grid(text: str, joint_names: Sequence[str], degrees: bool) -> dict[str, np.ndarray]:
    """Parse ``name=start:stop:count,...`` into ordered axes (rad)."""
    axes: dict[str, np.ndarray] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, rng = item.partition("=")
        name = name.strip()
        if not sep:
            raise CliError(f"--grid: {item!r} is not name=start:stop:count")
        if name not in joint_names:
            raise CliError(f"--grid: unknown joint {name!r} (model joints: {', '.join(joint_names)})")
        if name in axes:
            raise CliError(f"--grid: joint {name!r} given twice")
        parts = rng.split(":")
        if len(parts) != 3:
            raise CliError(f"--grid: {item!r} is not name=start:stop:count")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError as err:
            raise CliError(f"--grid: {item!r}: start and stop must be numbers, count an integer") from err
        if count < 1 or not (math.isfinite(start) and math.isfinite(stop)):
            raise CliError(f"--grid: {item!r}: count must be >= 1 and bounds finite")
        values = np.linspace(start, stop, count)
        axes[name] = np.radians(values) if degrees else values
    if not axes:
        raise CliError("--grid: no axes given")
    return axes


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    spec = load_model_or_exit(args.model)
    axes = parse_grid(args.grid, spec.joint_names, args.degrees)
    hold = np.zeros(spec.n_links)
    if args.theta:
        hold = np.array(parse_pose(spec, args.theta, args.degrees))
    if not math.isfinite(args.speed):
        raise CliError("--speed must be finite")
    if args.speed and not spec.wheeled:
        raise CliError(f"--speed: a {spec.model} model has a shaken base, no forward speed")
    theta = pose_grid(spec, axes, hold)
    shape = tuple(len(v) for v in axes.values())
    t0 = time.perf_counter()

    progress = Progress("poses", quiet=args.quiet)
    result = sweep_poses(spec, theta, args.speed, progress=progress)
    progress.close()
    limits = None
    if args.speed_limit is not None:
        from ..core.analysis.decisions import speed_limit

        if not (math.isfinite(args.speed_limit) and args.speed_limit > 0):
            raise CliError(f"--speed-limit: must be a positive tolerance in m, got {args.speed_limit:g}")
        if not (math.isfinite(args.sigma_level) and args.sigma_level > 0):
            raise CliError(f"--sigma-level: must be positive, got {args.sigma_level:g}")
        if not spec.wheeled:
            raise CliError(f"--speed-limit: a {spec.model} model has no forward speed to limit")
        progress = Progress("speed limits", quiet=args.quiet)
        limits = np.empty(theta.shape[0])
        for i, pose in enumerate(theta):
            limits[i] = speed_limit(spec, pose, args.speed_limit, sigma_level=args.sigma_level,
                                    measure=args.measure).speed_limit
            progress(i + 1, theta.shape[0])
        progress.close()
    elapsed = time.perf_counter() - t0
    grid_arrays = {f"axis_{name}": values for name, values in axes.items()}
    from pathlib import Path

    for target in filter(None, (args.output, args.plot)):
        Path(target).parent.mkdir(parents=True, exist_ok=True)
    # one schema for every model (mobman-covariance's names); a planar chain's in-plane major axis beside it
    plane = {}
    if spec.plane:
        from ..core.dynamics.principal import plane_principal_axes

        plane["plane_major_axis_angle"] = plane_principal_axes(result.tip_covariance).major_axis_angle.reshape(shape)
    np.savez_compressed(
        args.output, axis_names=np.array(list(axes)), theta=result.theta.reshape(shape + (spec.n_links,)),
        coordinates=np.array(result.coordinates), speed=args.speed,
        principal_variances=result.principal_variances.reshape(shape + (3,)),
        principal_axes=result.principal_axes.reshape(shape + (3, 3)),
        joint_variances=result.joint_variances.reshape(shape + (len(result.coordinates),)),
        tip_covariance=result.tip_covariance.reshape(shape + (3, 3)),
        principal_variances_body=result.principal_variances_body.reshape(shape + (3,)),
        **plane, **grid_arrays, **({} if limits is None else {"speed_limit": limits.reshape(shape)}))
    best = int(np.argmin(result.principal_variances[:, 0]))
    worst = int(np.argmax(result.principal_variances[:, 0]))
    print(f"{theta.shape[0]} poses in {elapsed:.2f} s ({theta.shape[0] / max(elapsed, 1e-9):.0f} poses/s)")
    for label, idx in (("least shaking", best), ("most shaking", worst)):
        pose = ", ".join(f"{n}={math.degrees(a):.1f} deg" for n, a in zip(spec.joint_names, result.theta[idx]))
        print(f"{label}: {pose}: major std {math.sqrt(result.principal_variances[idx, 0]) * 1e3:.4f} mm")
    if limits is not None:
        print(f"speed limit for {_tolerance_text(args)} ({args.sigma_level:g}-sigma, {args.measure} measure): "
              f"{limits.min():.3g} to {limits.max():.3g} m/s over the grid")
    print(f"wrote {args.output}")
    if args.plot:
        from ..report.sweep_plot import plot_sweep

        if args.variance:
            values = {"major principal tip variance (m^2)": result.principal_variances[:, 0].reshape(shape)}
            for i, name in enumerate(result.coordinates):
                unit = "m^2" if name == "heave" else "rad^2"
                values[f"variance of {name} ({unit})"] = result.joint_variances[:, i].reshape(shape)
        else:  # standard deviations, in the units a person reads: mm and degrees
            values = {"major principal tip std (mm)": 1e3 * np.sqrt(result.principal_variances[:, 0]).reshape(shape)}
            for i, name in enumerate(result.coordinates):
                std = np.sqrt(np.clip(result.joint_variances[:, i], 0.0, None)).reshape(shape)
                values[f"std of {name} ({'mm' if name == 'heave' else 'deg'})"] = (
                    1e3 * std if name == "heave" else np.degrees(std))
        if limits is not None:
            values[f"speed limit for {_tolerance_text(args)} (m/s)"] = limits.reshape(shape)
        plot_sweep(args.plot, axes, values,
                   title=f"{spec.name or spec.model}" + (f", v = {args.speed:g} m/s" if spec.wheeled else ""))
        print(f"wrote {args.plot}")
    return 0


def _tolerance_text(args) -> str:
    """The speed limit's tolerance as a person reads it: mm, or mm/s for the velocity measure."""
    return f"{args.speed_limit * 1e3:g} mm" + ("/s" if args.measure == "velocity" else "")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mobman-sweep``."""
    return run(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
