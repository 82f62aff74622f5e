"""The fleet's report: the table (Parquet, pyarrow), a one-screen summary, a summary plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .rows import COLUMNS


def table_rows(results: dict[str, dict], bags: list) -> list[dict]:
    """The rows of ``bags`` (in their order) from the results."""
    return [row for bag in bags for row in results[str(bag)]["rows"]]


def write_table(path: Path, rows: list[dict]) -> None:
    """The rows as a Parquet table with :data:`~.rows.COLUMNS`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {name: [row.get(name) for row in rows] for name in COLUMNS}
    pq.write_table(pa.table(columns), path)


def read_table(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def summary_lines(rows: list[dict], tolerance: float) -> list[str]:
    """A one-screen summary: bags, failures, the worst bags by time above the tolerance, the fleet's sigma."""
    whole = [r for r in rows if r["regime"] == "all"]
    failed = [r for r in whole if r["error"] and not r["estimates"]]
    fine = [r for r in whole if r["estimates"]]
    out = [f"{len(whole)} bag(s): {len(fine)} processed, {len(failed)} failed"]
    if fine:
        hours = sum(r["duration"] for r in fine) / 3600.0
        km = sum(r["distance"] for r in fine) / 1000.0
        above = sum(r["time_above_tolerance"] for r in fine)
        out.append(f"{hours:.3g} h, {km:.3g} km; the tip's major sigma above {tolerance * 1e3:g} mm for {above:.1f} s "
                   f"({100 * above / max(hours * 3600, 1e-9):.2g} % of the time)")
        worst = max(fine, key=lambda r: r["sigma_major_max"])
        out.append(f"largest major sigma {worst['sigma_major_max'] * 1e3:.3g} mm (body {worst['body_sigma_major_max'] * 1e3:.3g}"
                   f" mm) in {Path(worst['bag']).name} at {worst['worst_speed']:.3g} m/s, pose [{worst['worst_theta']}]")
        out.append("most time above the tolerance:")
        for r in sorted(fine, key=lambda r: -r["time_above_tolerance"])[:5]:
            out.append(f"  {Path(r['bag']).name:<40} {r['time_above_tolerance']:8.1f} s   p95 "
                       f"{r['sigma_major_p95'] * 1e3:7.3g} mm")
    for r in failed[:10]:
        out.append(f"failed: {Path(r['bag']).name}: {r['error']}")
    return out


def plot_summary(path: Path, rows: list[dict], sigmas: list[float], tolerance: float) -> None:
    """Two panels: the distribution of the tip's major sigma over the fleet (mm), time above the tolerance per bag."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    values = 1e3 * np.asarray([s for s in sigmas if math.isfinite(s)])
    if values.size:
        a.hist(values, bins=60, color="#1f77b4")
    a.axvline(tolerance * 1e3, color="r", ls="--", label=f"tolerance {tolerance * 1e3:g} mm")
    a.set_xlabel("major tip sigma, level measure (mm)")
    a.set_ylabel("estimates (sampled per bag)")
    a.legend(fontsize=8)
    a.set_title("the fleet's tip vibration")
    whole = [r for r in rows if r["regime"] == "all" and r["estimates"]]
    names = [Path(r["bag"]).stem for r in whole]
    b.bar(range(len(whole)), [r["time_above_tolerance"] for r in whole], color="#d62728")
    b.set_xticks(range(len(whole)), names, rotation=60, ha="right", fontsize=7)
    b.set_ylabel("time above the tolerance (s)")
    b.set_title("per bag")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
