"""Plot a pose sweep the way the thesis's figures 4.4-4.6 show it."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_sweep(path: str | Path, axes: dict[str, np.ndarray], values: dict[str, np.ndarray],
               title: str = "") -> None:
    """Write a PNG with one panel per quantity.

    With one grid axis, or a second axis of at most 12 values, each panel
    draws curves against the first axis (one curve per value of the
    second), as the thesis does; a denser 2-D grid becomes a colour map.

    Parameters
    ----------
    path
        Output PNG.
    axes
        Grid axes in order, name -> values (rad).
    values
        Quantity label -> array shaped like the grid.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(axes)
    n = len(values)
    fig, panels = plt.subplots(n, 1, figsize=(8, 3.2 * n), squeeze=False)
    for ax, (label, data) in zip(panels[:, 0], values.items()):
        x = np.degrees(axes[names[0]])
        if len(names) == 1:
            ax.plot(x, data)
        elif len(names) == 2 and len(axes[names[1]]) <= 12:
            for j, v in enumerate(axes[names[1]]):
                ax.plot(x, data[:, j], label=f"{names[1]} = {np.degrees(v):.1f} deg")
            ax.legend(fontsize=7, ncol=2)
        elif len(names) == 2:
            y = np.degrees(axes[names[1]])
            mesh = ax.pcolormesh(x, y, data.T, shading="auto")
            fig.colorbar(mesh, ax=ax)
            ax.set_ylabel(f"{names[1]} (deg)")
        else:
            ax.text(0.5, 0.5, "plots take one or two grid axes", ha="center", transform=ax.transAxes)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel(f"{names[0]} (deg)")
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
