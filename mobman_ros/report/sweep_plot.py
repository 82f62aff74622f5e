"""Plot a pose sweep: the tip's major sigma first and large, each coordinate's map beside the others."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def plain_formatter():
    """A tick formatter in plain units: no offset ("+1.117e1" over ticks of 1e-5), scientific only for the very small
    or large."""
    from matplotlib.ticker import ScalarFormatter

    formatter = ScalarFormatter(useOffset=False)
    formatter.set_powerlimits((-3, 4))
    return formatter


def plot_sweep(path: str | Path, axes: dict[str, np.ndarray], values: dict[str, np.ndarray],
               title: str = "") -> None:
    """Write a PNG: the first quantity (the tip's major sigma) large on top, the others in a grid below.

    With one grid axis, or a second axis of at most 12 values, each panel
    draws curves against the first axis (one curve per value of the
    second), as the thesis's figures 4.4-4.6 do; a denser 2-D grid becomes a
    colour map with its colour bar in plain units.

    Parameters
    ----------
    path
        Output PNG.
    axes
        Grid axes in order, name -> values (rad).
    values
        Quantity label -> array shaped like the grid; the first is drawn large.
    title
        Above the figure, clear of the panels.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = list(values.items())
    rest = items[1:]
    columns = max(1, min(3, len(rest)))
    rows = math.ceil(len(rest) / columns)
    fig = plt.figure(figsize=(4.3 * max(columns, 2), 4.6 + 3.1 * rows), layout="constrained")
    grid = fig.add_gridspec(1 + rows, columns, height_ratios=[1.5] + [1.0] * rows)
    panels = [fig.add_subplot(grid[0, :])]
    panels += [fig.add_subplot(grid[1 + k // columns, k % columns]) for k in range(len(rest))]
    for k, (ax, (label, data)) in enumerate(zip(panels, items)):
        _draw(fig, ax, axes, data, legend=k == 0)
        ax.set_title(label, fontsize=11 if k == 0 else 9)
    if title:
        fig.suptitle(title, fontsize=12)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw(fig, ax, axes: dict[str, np.ndarray], data: np.ndarray, legend: bool) -> None:
    """One quantity over the grid: curves (one or two axes, the second short) or a colour map."""
    names = list(axes)
    x = np.degrees(axes[names[0]])
    if len(names) == 1:
        ax.plot(x, data)
        ax.yaxis.set_major_formatter(plain_formatter())
    elif len(names) == 2 and len(axes[names[1]]) <= 12:
        for j, v in enumerate(axes[names[1]]):
            ax.plot(x, data[:, j], label=f"{names[1]} = {np.degrees(v):.1f} deg")
        ax.yaxis.set_major_formatter(plain_formatter())
        if legend:
            ax.legend(fontsize=7, ncol=2)
    elif len(names) == 2:
        y = np.degrees(axes[names[1]])
        mesh = ax.pcolormesh(x, y, data.T, shading="auto")
        bar = fig.colorbar(mesh, ax=ax, format=plain_formatter())
        bar.ax.tick_params(labelsize=7)
        ax.set_ylabel(f"{names[1]} (deg)")
    else:
        ax.text(0.5, 0.5, "plots take one or two grid axes", ha="center", transform=ax.transAxes)
    ax.set_xlabel(f"{names[0]} (deg)")
    ax.grid(True, alpha=0.3)
