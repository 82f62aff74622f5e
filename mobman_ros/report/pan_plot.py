"""The demo's spatial report: a UR5e on a four-wheeled base panning while it drives, its tip ellipsoid."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.dynamics.principal import ellipse_points, principal_axes, principal_axes_3d


@dataclass(frozen=True)
class PanSeries:
    """The node's estimates along the pan, and the core's stationary solution at the same poses.

    Attributes
    ----------
    pan : (K,) shoulder pan angle, rad.
    covariance : (K, 3, 3) the node's tip position covariance, m^2 (vehicle frame).
    reference : (K, 3, 3) the core's stationary covariance at the pose and speed.
    tips : (K, 3) the tip, m; joints : (K, n + 1, 3) the arm's joints and tip.
    """

    pan: np.ndarray
    covariance: np.ndarray
    reference: np.ndarray
    tips: np.ndarray
    joints: np.ndarray


def plot_pan(path: str | Path, series: PanSeries, title: str, marks: int = 5, exaggeration: float = 5.0,
             sigma: float = 3.0) -> None:
    """Three panels: the principal stds against the pan angle (node and core), and the arm with its
    k-sigma ellipsoid seen from above (x-y) and from the side (x-z), exaggerated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 8.5))
    ax = fig.add_subplot(2, 1, 1)
    deg = np.degrees(series.pan)
    node = np.sqrt(np.array([principal_axes_3d(c).variances for c in series.covariance])) * 1e3
    core = np.sqrt(np.array([principal_axes_3d(c).variances for c in series.reference])) * 1e3
    for i, (label, colour) in enumerate((("major", "#d62728"), ("middle", "#ff7f0e"), ("minor", "#1f77b4"))):
        ax.plot(deg, node[:, i], color=colour, lw=1.6, label=f"{label}: tip_variance node (live)")
        ax.plot(deg, core[:, i], color="k", lw=0.8, ls="--", label="core, stationary at the pose" if i == 0 else None)
    ax.set_xlabel("shoulder pan angle (deg)")
    ax.set_ylabel("principal tip std (mm)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    picks = np.linspace(0, len(series.pan) - 1, marks).round().astype(int)
    for col, (rows, label) in enumerate((((0, 1), "from above: x forward, y left"),
                                         ((0, 2), "from the side: x forward, z up"))):
        view = fig.add_subplot(2, 2, 3 + col)
        for k in picks:
            pts = series.joints[k][:, rows]
            view.plot(pts[:, 0], pts[:, 1], "-", color="#1f77b4", lw=1.2, alpha=0.6)
            axes = principal_axes(series.covariance[k][np.ix_(rows, rows)] * exaggeration ** 2)
            ring = ellipse_points(series.tips[k, list(rows)], axes, k=sigma)
            view.plot(ring[:, 0], ring[:, 1], color="#d62728", lw=1.3)
            view.annotate(f"{deg[k]:.0f} deg", series.tips[k, list(rows)], fontsize=7, ha="center", va="bottom")
        view.set_aspect("equal")
        view.set_title(f"{sigma:g}-sigma ellipsoid x{exaggeration:g}, {label}", fontsize=9)
        view.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
