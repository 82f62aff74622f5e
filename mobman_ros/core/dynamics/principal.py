"""Principal variances and directions of a planar covariance (pure functions).

R = Rot(angle) diag(major, minor) Rot(angle)^T with the major-axis angle
measured from +x toward +z (MODEL.md 5.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..errors import NumericalError


class _PrincipalVariances:
    """What follows from principal variances alone (``variances``, major first)."""

    variances: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """Principal standard deviations, major first."""
        return np.sqrt(self.variances)

    def semi_axes(self, k: float = 1.0) -> np.ndarray:
        """k-sigma semi-axes of the ellipse (ellipsoid), major first."""
        return k * self.std


@dataclass(frozen=True)
class PrincipalAxes(_PrincipalVariances):
    """Principal decomposition of a batch of 2 x 2 covariances.

    Attributes
    ----------
    variances : (..., 2) [major, minor], m^2 (or the unit of the input).
    major_axis_angle : (...,) rad in (-pi/2, pi/2], from +x toward +z.
    """

    variances: np.ndarray
    major_axis_angle: np.ndarray

    ellipse_semi_axes = _PrincipalVariances.semi_axes


@dataclass(frozen=True)
class SpatialPrincipalAxes(_PrincipalVariances):
    """Eigen-decomposition of a 3 x 3 covariance.

    Attributes
    ----------
    variances : (3,) major, middle, minor, m^2.
    axes : (3, 3) right-handed; column k the direction of ``variances[k]``.
    """

    variances: np.ndarray
    axes: np.ndarray

    ellipsoid_semi_axes = _PrincipalVariances.semi_axes


def principal_axes_3d(cov: np.ndarray) -> SpatialPrincipalAxes:
    """Principal variances (major, middle, minor) and a right-handed eigenvector frame of (..., 3, 3) covariances.

    Raises ValueError and NumericalError as :func:`principal_axes` does, for a trailing shape other than (3, 3).
    """
    batch, (variances, axes) = _decomposed(cov, 3, kernels.principal_3x3)
    return SpatialPrincipalAxes(variances.reshape(batch + (3,)), axes.reshape(batch + (3, 3)))


def _decomposed(cov, n: int, kernel) -> tuple[tuple[int, ...], tuple[np.ndarray, np.ndarray]]:
    """The batch shape of (..., n, n) covariances and ``kernel``'s two outputs over them, checked."""
    cov = np.asarray(cov, dtype=float)
    if cov.shape[-2:] != (n, n):
        raise ValueError(f"expected (..., {n}, {n}) covariances, got shape {cov.shape}")
    *out, finite = kernel(np.ascontiguousarray(cov).reshape(-1, n, n))
    if not finite:
        raise NumericalError("covariance contains non-finite values")
    return cov.shape[:-2], tuple(out)


def principal_axes(cov: np.ndarray) -> PrincipalAxes:
    """Closed-form eigen-decomposition of symmetric 2 x 2 covariances.

    Parameters
    ----------
    cov : (..., 2, 2) symmetric positive semi-definite matrices.

    Raises
    ------
    ValueError
        If the trailing shape is not (2, 2).
    NumericalError
        If values are not finite.
    """
    batch, (variances, angle) = _decomposed(cov, 2, kernels.principal_2x2)
    return PrincipalAxes(variances.reshape(batch + (2,)), angle.reshape(batch))


def plane_principal_axes(position_covariance: np.ndarray) -> PrincipalAxes:
    """Principal axes in the x-z plane of a planar chain's (..., 3, 3) tip position covariances (x, y, z; the chain
    lies in the plane, so its y row and column are zero): the (x, z) block's, its major axis from +x toward +z."""
    return principal_axes(np.asarray(position_covariance)[..., ::2, ::2])


def _unit_circle(n: int) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n)
    return np.stack([np.cos(t), np.sin(t)], axis=-1)


def ellipse_points(center: np.ndarray, axes: PrincipalAxes, k: float = 1.0,
                   n: int = 64) -> np.ndarray:
    """Points (n, 2) of the k-sigma ellipse of one covariance around ``center``."""
    semi = axes.ellipse_semi_axes(k)
    ang = float(axes.major_axis_angle)
    c, s = math.cos(ang), math.sin(ang)
    # rows of the unit circle scaled to the semi-axes, then turned by the major-axis angle
    rot = np.array([[semi[0] * c, semi[0] * s], [-semi[1] * s, semi[1] * c]])
    return np.asarray(center, dtype=float) + _unit_circle(n) @ rot
