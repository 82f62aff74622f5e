"""The excitation per window, with its 95 % interval, against the model file's value."""

from __future__ import annotations

import numpy as np

from ..core.analysis.excitation_estimate import RoadEstimate


def plot_excitation(path: str, result, spec) -> None:
    """Road sigma in mm (wheeled) or each axis's intensity (non-wheeled) per window, error bars the 95 % interval;
    the whole bag's estimate as a band, the model file's value as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    windows = [w for w in result.windows if w.estimate is not None]
    mid = np.array([0.5 * (w.t_start + w.t_end) for w in windows])
    if isinstance(result.estimate, RoadEstimate):
        def sigma_mm(x: float) -> float:
            return 1e3 * float(np.sqrt(max(x, 0.0)))

        values = [w.estimate.variance for w in windows]
        y = np.array([sigma_mm(v.value) for v in values])
        err = np.array([[y_i - sigma_mm(v.low) for y_i, v in zip(y, values)],
                        [sigma_mm(v.high) - y_i for y_i, v in zip(y, values)]]).reshape(2, -1)
        ax.errorbar(mid, y, yerr=err, fmt="o", capsize=3, label="per window (95 %)")
        whole = result.estimate.variance
        ax.axhspan(sigma_mm(whole.low), sigma_mm(whole.high), color="#1f77b4", alpha=0.15,
                   label=f"whole bag, ISO 8608 class {result.estimate.iso8608_class}")
        road = spec.road
        ax.axhline(sigma_mm(road.variance), color="k", ls="--", label="model file")
        ax.set_ylabel("road sigma (mm)")
    else:
        for axis, q in result.estimate.intensity.items():
            y = np.array([w.estimate.intensity[axis].value for w in windows])
            ax.semilogy(mid, np.maximum(y, 1e-300), "o-", label=f"{axis} ({q.value:.3g})")
        ax.set_ylabel("white acceleration intensity (SI)")
    ax.set_xlabel("time in the bag (s)")
    ax.set_title("excitation estimated from the IMU")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
