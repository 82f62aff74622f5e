"""The identification plot: the parameters' deviations with their errors, and the singular values."""

from __future__ import annotations

import numpy as np


def plot_identification(path: str, result) -> None:
    """Two panels: estimate / nominal - 1 per parameter (grey: kept at nominal), and one singular value per
    fitted parameter against the rank."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    rel = result.estimate / result.nominal - 1.0
    err = np.where(result.identified, result.std_error / result.nominal, 0.0)
    colours = ["#1f77b4" if ok else "#bbbbbb" for ok in result.identified]
    a.bar(range(len(rel)), 100 * rel, yerr=100 * err, color=colours, capsize=3)
    a.set_xticks(range(len(rel)), result.names, rotation=60, ha="right", fontsize=8)
    a.set_ylabel("estimate / nominal - 1 (%)")
    kept = not all(result.identified)
    a.set_title("parameter deviations" + (" (grey: not identifiable, kept at nominal)" if kept else ""))
    # one singular value per fitted parameter: those the tests cannot see are zero (drawn at the floor)
    n = len(result.names)
    s = np.zeros(n)
    given = result.identifiability.singular_values[:n]
    s[:given.size] = given
    floor = max(float(s[s > 0].min()) if np.any(s > 0) else 1.0, 1e-300) * 1e-3
    seen = s > 0
    b.semilogy(np.arange(1, n + 1)[seen], s[seen], "o-", color="#1f77b4", label="singular value")
    if not seen.all():
        b.semilogy(np.arange(1, n + 1)[~seen], np.full((~seen).sum(), floor), "o", mfc="none", color="#1f77b4",
                   label="zero (a direction no test sees)")
    rank = result.identifiability.rank
    b.axvline(rank + 0.5, color="r", ls="--", label=f"rank {rank} of {n}")
    b.set_xlabel("index")
    b.set_ylabel("singular value (scaled)")
    b.legend(fontsize=8)
    b.set_title("singular values of the propagation matrix")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
