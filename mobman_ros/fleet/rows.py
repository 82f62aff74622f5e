"""A bag's summary rows (pure): per regime, the tip's major sigma percentiles, time above a tolerance, the worst.

One row for the whole bag (``regime`` "all") and one per regime the
estimator reported ("at rest", "stationary", "accelerating"; a non-wheeled
base "stationary" or "modulated"). Each estimate stands for the time since
the previous one (the first for none).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: the table's columns, in order
COLUMNS = ("bag", "model", "regime", "duration", "distance", "estimates", "time_above_tolerance",
           "sigma_major_p50", "sigma_major_p95", "sigma_major_p99", "sigma_major_max",
           "body_sigma_major_p50", "body_sigma_major_p95", "body_sigma_major_p99", "body_sigma_major_max",
           "worst_speed", "worst_theta", "messages_read", "messages_rejected", "error")


@dataclass
class Samples:
    """What the fleet keeps of each estimate of a bag (appended in order): the level measure's major variance and
    the body measure's position covariance, whose major sigmas are taken for the whole bag at once."""

    stamp: list
    regime: list
    speed: list
    level_variance: list  # m^2, major, level measure (the estimate's principal)
    body_covariance: list  # (3, 3) m^2, the tip position relative to the vehicle
    theta: list

    @classmethod
    def empty(cls) -> "Samples":
        return cls([], [], [], [], [], [])

    def add(self, estimate) -> None:
        self.stamp.append(estimate.stamp)
        self.regime.append(estimate.regime)
        self.speed.append(estimate.speed)
        self.level_variance.append(float(estimate.principal_variances[0]))
        self.body_covariance.append(estimate.pose_covariance_body[:3, :3].copy())
        self.theta.append([float(v) for v in estimate.theta])

    def level_sigmas(self) -> np.ndarray:
        """m: every estimate's major sigma, level measure (:meth:`Estimate.deflection`'s)."""
        return np.sqrt(np.asarray(self.level_variance, dtype=float))

    def body_sigmas(self) -> np.ndarray:
        """m: every estimate's major sigma, body measure (:meth:`Estimate.deflection`'s), in one batched call."""
        if not self.body_covariance:
            return np.zeros(0)
        return np.sqrt(np.maximum(np.linalg.eigvalsh(np.asarray(self.body_covariance))[:, -1], 0.0))


def bag_key(path: str | Path) -> str:
    """What identifies a bag between runs: its path, size and modification time."""
    path = Path(path).resolve()
    stats = [path.stat()] if path.is_file() else [p.stat() for p in path.rglob("*") if p.is_file()]
    size = sum(s.st_size for s in stats)  # (a rosbag2 directory: all its files)
    mtime = max((s.st_mtime_ns for s in stats), default=path.stat().st_mtime_ns)
    return hashlib.sha1(f"{path}|{size}|{mtime}".encode()).hexdigest()[:16]


def _percentiles(values: np.ndarray, prefix: str) -> dict:
    names = ("p50", "p95", "p99")
    if values.size == 0:
        return {f"{prefix}_{n}": math.nan for n in names + ("max",)}
    out = {f"{prefix}_{n}": float(np.percentile(values, q)) for n, q in zip(names, (50, 95, 99))}
    out[f"{prefix}_max"] = float(values.max())
    return out


def error_row(bag: str, model: str, error: str) -> dict:
    """The one row of a bag that could not be processed."""
    row = dict.fromkeys(COLUMNS, math.nan)
    row.update(bag=bag, model=model, regime="all", estimates=0, messages_read=0, messages_rejected=0,
               worst_theta="", error=error)
    return row


def bag_rows(bag: str, model: str, samples: Samples, tolerance: float, read: int, rejected: int) -> list[dict]:
    """The bag's rows: "all", then each regime in the order first met."""
    t = np.asarray(samples.stamp, dtype=float)
    dt = np.r_[0.0, np.diff(t)] if t.size else t
    speed = np.asarray(samples.speed, dtype=float)
    sigma, body = samples.level_sigmas(), samples.body_sigmas()
    regimes = np.asarray(samples.regime, dtype=object)
    rows = []
    for regime in ["all"] + list(dict.fromkeys(samples.regime)):
        sel = np.ones(t.size, dtype=bool) if regime == "all" else regimes == regime
        worst = int(np.argmax(np.where(sel, sigma, -np.inf))) if sel.any() else None
        row = {"bag": bag, "model": model, "regime": regime, "duration": float(dt[sel].sum()),
               "distance": float((np.abs(speed) * dt)[sel].sum()), "estimates": int(sel.sum()),
               "time_above_tolerance": float(dt[sel & (sigma > tolerance)].sum()),
               **_percentiles(sigma[sel], "sigma_major"), **_percentiles(body[sel], "body_sigma_major"),
               "worst_speed": float(speed[worst]) if worst is not None else math.nan,
               "worst_theta": ",".join(f"{v:.6g}" for v in samples.theta[worst]) if worst is not None else "",
               "messages_read": read, "messages_rejected": rejected, "error": ""}
        rows.append(row)
    return rows
