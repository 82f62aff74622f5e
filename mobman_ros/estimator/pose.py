"""What both estimators ask of a pose and a covariance: whether the arm moved, and how large a deflection is."""

from __future__ import annotations

import math

import numpy as np


def major_and_mean(cov: np.ndarray, mean: np.ndarray | None) -> tuple[float, float]:
    """sqrt of the largest eigenvalue of ``cov`` and |mean| (0 for None)."""
    major = float(np.linalg.eigvalsh(cov)[-1])
    return math.sqrt(max(major, 0.0)), (float(np.linalg.norm(mean)) if mean is not None else 0.0)


def pose_moved(theta, angles, tolerance: float) -> bool:
    """True when a joint of ``theta`` is more than ``tolerance`` (rad) from ``angles`` (the pose in use)."""
    for a, b in zip(theta, angles):
        if abs(a - b) > tolerance:
            return True
    return False
