"""Principal variances and directions of a planar covariance (pure functions).

R = Rot(angle) diag(major, minor) Rot(angle)^T with the major-axis angle
measured from +x toward +z (MODEL.md 5.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PrincipalAxes:
    """Principal decomposition of a batch of 2 x 2 covariances.

    Attributes
    ----------
    variances : (..., 2) [major, minor], m^2 (or the unit of the input).
    major_axis_angle : (...,) rad in (-pi/2, pi/2], from +x toward +z.
    """

    variances: np.ndarray
    major_axis_angle: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """(..., 2) principal standard deviations."""
        return np.sqrt(self.variances)

    def ellipse_semi_axes(self, k: float = 1.0) -> np.ndarray:
        """(..., 2) k-sigma ellipse semi-axes [major, minor]."""
        return k * self.std


def principal_axes(cov: np.ndarray) -> PrincipalAxes:
    """Closed-form eigen-decomposition of symmetric 2 x 2 covariances.

    Parameters
    ----------
    cov : (..., 2, 2) symmetric positive semi-definite matrices.

    Raises
    ------
    ValueError
        If the trailing shape is not (2, 2) or values are not finite.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.shape[-2:] != (2, 2):
        raise ValueError(f"expected (..., 2, 2) covariances, got shape {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise ValueError("covariance contains non-finite values")
    a = cov[..., 0, 0]
    c = cov[..., 1, 1]
    b = 0.5 * (cov[..., 0, 1] + cov[..., 1, 0])
    mean = 0.5 * (a + c)
    radius = np.hypot(0.5 * (a - c), b)
    major = mean + radius
    minor = np.maximum(mean - radius, 0.0)  # rounding can dip below 0 for rank-1 R
    angle = 0.5 * np.arctan2(2.0 * b, a - c)
    angle = np.where(angle <= -np.pi / 2 + 1e-15, angle + np.pi, angle)
    return PrincipalAxes(np.stack([major, minor], axis=-1), angle)


def ellipse_points(center: np.ndarray, axes: PrincipalAxes, k: float = 1.0,
                   n: int = 64) -> np.ndarray:
    """Points (n, 2) of the k-sigma ellipse of one covariance around ``center``."""
    t = np.linspace(0.0, 2.0 * np.pi, n)
    semi = axes.ellipse_semi_axes(k)
    ang = float(axes.major_axis_angle)
    local = np.stack([semi[0] * np.cos(t), semi[1] * np.sin(t)], axis=-1)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    return np.asarray(center, dtype=float) + local @ rot.T
