"""Vectorised pose sweeps: which poses shake least?"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from ..errors import ModelSpecError
from ..dynamics.spatial import spatial_stationary_covariance


@dataclass(frozen=True)
class SweepResult:
    """Stationary results over a batch of poses.

    Attributes
    ----------
    theta : (P, n) joint positions, rad.
    coordinates : names of the free coordinates.
    principal_variances : (P, 3) major, middle, minor tip variance, m^2.
    principal_axes : (P, 3, 3) their directions (columns, major to minor).
    joint_variances : (P, f) variances of the free coordinates.
    joint_covariance : (P, f, f).
    tip_covariance : (P, 3, 3) of (x, y, z), m^2.
    principal_variances_body : (P, 3) body-measure principal variances, m^2.
    """

    theta: np.ndarray
    coordinates: tuple[str, ...]
    principal_variances: np.ndarray
    principal_axes: np.ndarray
    joint_variances: np.ndarray
    joint_covariance: np.ndarray
    tip_covariance: np.ndarray
    principal_variances_body: np.ndarray


def sweep_poses(spec, theta: np.ndarray, speed: float = 0.0, *, chunk: int = 2048,
                progress: Callable[[int, int], None] | None = None, workers: int | None = None) -> SweepResult:
    """Stationary covariance at every pose: batches of ``chunk`` poses on worker processes (numpy's small batched
    operations hold the GIL).

    Parameters
    ----------
    spec
        The model.
    theta
        (P, n) joint positions, rad.
    speed
        Forward speed, m/s (wheeled models).
    chunk
        Poses per vectorised batch.
    progress
        Called as ``progress(done, total)`` after each chunk.
    workers
        Processes (default: the CPU count).

    Raises
    ------
    ModelSpecError
        If ``theta`` is not (P, n).
    """
    from concurrent.futures import ProcessPoolExecutor

    from ...blas import one_blas_thread

    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 2 or theta.shape[1] != spec.n_links:
        raise ModelSpecError("theta", f"expected {spec.n_links} joint angle(s) per pose, got shape {theta.shape}")
    total = theta.shape[0]
    starts = list(range(0, total, chunk))
    workers = min(workers or os.cpu_count() or 1, len(starts))
    parts = []
    if workers <= 1:
        results = (_chunk(spec, theta[s:s + chunk], speed) for s in starts)
        pool = None
    else:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=one_blas_thread)
        results = pool.map(_chunk, [spec] * len(starts), [theta[s:s + chunk] for s in starts],
                           [speed] * len(starts))
    try:
        for start, part in zip(starts, results):
            parts.append(part)
            if progress is not None:
                progress(min(start + chunk, total), total)
    finally:
        if pool is not None:
            pool.shutdown()
    whole = _Part(*(np.concatenate(arrays, axis=0) for arrays in zip(*parts)))
    return SweepResult(theta, spec.coordinates, whole.principal_variances, whole.principal_axes,
                       np.diagonal(whole.joint_covariance, axis1=1, axis2=2).copy(), whole.joint_covariance,
                       whole.tip_covariance, whole.principal_variances_body)


def pose_grid(spec, axes: dict[str, np.ndarray], hold: np.ndarray) -> np.ndarray:
    """Cartesian grid of poses: the named joints take the axis values, others ``hold``.

    Returns
    -------
    (prod(len(axis)), n) joint angles, axes in the given order with the last varying fastest.
    """
    names = list(spec.joint_names)
    mesh = np.meshgrid(*axes.values(), indexing="ij")
    theta = np.tile(np.asarray(hold, dtype=float), (mesh[0].size, 1))
    for name, values in zip(axes, mesh):
        theta[:, names.index(name)] = values.ravel()
    return theta


class _Part(NamedTuple):
    """One batch's share of a :class:`SweepResult` (what a worker process sends back)."""

    principal_variances: np.ndarray
    principal_axes: np.ndarray
    joint_covariance: np.ndarray
    tip_covariance: np.ndarray
    principal_variances_body: np.ndarray


def _chunk(spec, theta: np.ndarray, speed: float) -> _Part:
    """The stationary solution of a batch of poses."""
    cov = spatial_stationary_covariance(spec, theta, speed)
    return _Part(cov.principal.variances, cov.principal.axes, cov.joint_covariance, cov.tip_covariance,
                 cov.principal_body.variances)
