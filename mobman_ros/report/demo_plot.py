"""The demo report: estimated tip variance over a drive against Monte Carlo truth."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.dynamics.principal import PrincipalAxes, ellipse_points, principal_axes
from ..core.dynamics.spatial import build_spatial_model
from ..core.model.robot import SpatialModelSpec


@dataclass(frozen=True)
class DemoSeries:
    """Time series for the report (times in s from the drive start).

    Attributes
    ----------
    est_t, est_major_std : the node's major principal std, m.
    est_cov : (K, 2, 2) the node's tip covariance (x, z).
    truth_t, truth_cov : (M, 2, 2) Monte Carlo sample covariance of the tip.
    n_realisations : behind the truth.
    speed_t, speed : forward speed, m/s (wheeled).
    regime_t, regime : the regime the node reported on /diagnostics.
    """

    est_t: np.ndarray
    est_major_std: np.ndarray
    est_cov: np.ndarray
    truth_t: np.ndarray
    truth_cov: np.ndarray
    n_realisations: int
    speed_t: np.ndarray
    speed: np.ndarray
    regime_t: np.ndarray
    regime: list[str]


REGIME_COLOURS = {"at rest": "#dddddd", "accelerating": "#ffd9b3", "stationary": "#d6ecff", "modulated": "#e8d9ff"}


def plot_demo(path: str | Path, spec: SpatialModelSpec, theta: np.ndarray, series: DemoSeries,
              moments: list[float], exaggeration: float = 20.0, sigma: float = 3.0) -> None:
    """Two panels: major std over time (estimate vs truth, regime shading, speed), and ellipses on the arm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # the arm's panel is drawn to scale (aspect equal) and wide: a short one, so no blank band is left under it
    fig, (ax, arm) = plt.subplots(2, 1, figsize=(11, 6.6), gridspec_kw={"height_ratios": [2.8, 1.0]},
                                  layout="constrained")
    # regime shading
    for k, name in enumerate(series.regime):
        t0 = series.regime_t[k]
        t1 = series.regime_t[k + 1] if k + 1 < len(series.regime_t) else series.est_t[-1]
        ax.axvspan(t0, t1, color=REGIME_COLOURS.get(name, "#ffffff"), lw=0)
    if series.truth_t.size and series.n_realisations > 1:
        truth_std = np.sqrt(principal_axes(series.truth_cov).variances[:, 0])
        # sampling band of a std from n samples: +-2 sqrt(1/(2(n-1))) relative
        band = 2.0 * math.sqrt(1.0 / (2.0 * (series.n_realisations - 1)))
        ax.fill_between(series.truth_t, truth_std * (1 - band) * 1e3, truth_std * (1 + band) * 1e3,
                        color="#2ca02c", alpha=0.3,
                        label=f"Monte Carlo truth, {series.n_realisations} realisations (+-2 s.e.)")
    ax.plot(series.est_t, series.est_major_std * 1e3, color="#d62728", lw=1.4, label="tip_variance node (live)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("major principal tip std (mm)")
    ax.set_title(f"{spec.name or spec.model}: tip vibration during the drive")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for n, c in REGIME_COLOURS.items() if n in set(series.regime)]
    labels = [n for n in REGIME_COLOURS if n in set(series.regime)]
    first = ax.legend(loc="upper left", fontsize=8)
    ax.add_artist(first)
    if handles:
        ax.legend(handles, labels, loc="upper right", fontsize=8, title="regime (node)")
    if series.speed.size:
        twin = ax.twinx()
        twin.plot(series.speed_t, series.speed, color="#555555", lw=0.8, ls="--")
        twin.set_ylabel("forward speed (m/s)", color="#555555")
    ax.grid(True, alpha=0.3)

    # the arm at several moments with its k-sigma ellipse (exaggerated), as thesis figures 4.11 / 6.9
    joints = build_spatial_model(spec, theta).joint_positions[:, [0, 2]]  # a planar chain's (x, z)
    reach = float(np.max(np.linalg.norm(joints - joints[0], axis=1))) + 0.3
    top = float(joints[:, 1].max()) + 0.6
    for j, t in enumerate(moments):
        k = int(np.argmin(np.abs(series.est_t - t)))
        offset = np.array([j * 2.2 * reach, 0.0])
        pts = joints + offset
        arm.plot(pts[:, 0], pts[:, 1], "-o", color="#1f77b4", lw=3, ms=4)
        cov = series.est_cov[k]
        pa = principal_axes(cov[None])
        scaled = PrincipalAxes(pa.variances[0] * exaggeration ** 2, pa.major_axis_angle[0])
        ring = ellipse_points(pts[-1], scaled, k=sigma)
        arm.plot(ring[:, 0], ring[:, 1], color="#d62728", lw=1.5)
        direction = np.array([math.cos(pa.major_axis_angle[0]), math.sin(pa.major_axis_angle[0])])
        semi = scaled.ellipse_semi_axes(sigma)[0] * direction
        arm.plot([pts[-1, 0] - semi[0], pts[-1, 0] + semi[0]], [pts[-1, 1] - semi[1], pts[-1, 1] + semi[1]],
                 color="#ff7f0e", lw=1)
        idx = int(np.searchsorted(series.regime_t, series.est_t[k], side="right")) - 1
        regime = series.regime[idx] if series.regime and idx >= 0 else ""
        arm.annotate(f"t = {series.est_t[k]:.1f} s, {regime}\nmajor std {series.est_major_std[k] * 1e3:.2f} mm",
                     (offset[0], top + 0.25), fontsize=8, ha="left", va="bottom")
    arm.set_aspect("equal")
    arm.set_ylim(min(-0.3, float(joints[:, 1].min()) - 0.5), top + 0.9)
    arm.set_title(f"{sigma:g}-sigma tip ellipses on the arm (ellipses x{exaggeration:g}), x forward, z up")
    arm.set_xlabel("x (m)")
    arm.set_ylabel("z (m)")
    arm.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
