"""Vectorised pose sweeps: which poses shake least?"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .builder import build_linear_model, normalize_theta
from .covariance import stationary_covariance
from .spatial import spatial_stationary_covariance
from .spec import ModelSpec


@dataclass(frozen=True)
class SweepResult:
    """Stationary results over a batch of poses.

    Attributes
    ----------
    theta : (P, n) model joint angles, rad.
    coordinates : names of the free coordinates.
    principal_variances : (P, 2) [major, minor] tip variance, m^2; (P, 3) major, middle, minor of a spatial model.
    major_axis_angle : (P,) rad from +x toward +z (planar); for a spatial model (P, 3, 3) the principal axes
        (columns, major to minor).
    joint_variances : (P, f) variances of the free coordinates.
    joint_covariance : (P, f, f).
    tip_covariance : (P, 2, 2) m^2 (x, z); (P, 3, 3) (x, y, z) of a spatial model.
    principal_variances_body : (P, 2) or (P, 3) body-measure principal variances, m^2.
    """

    theta: np.ndarray
    coordinates: tuple[str, ...]
    principal_variances: np.ndarray
    major_axis_angle: np.ndarray
    joint_variances: np.ndarray
    joint_covariance: np.ndarray
    tip_covariance: np.ndarray
    principal_variances_body: np.ndarray


def sweep_poses(spec: ModelSpec, theta: np.ndarray, speed: float = 0.0, *, chunk: int = 4096,
                progress: Callable[[int, int], None] | None = None, workers: int | None = None) -> SweepResult:
    """Stationary covariance at every pose, in vectorised chunks.

    Parameters
    ----------
    spec
        The model.
    theta
        (P, n) joint angles, rad.
    speed
        Forward speed, m/s (wheeled models).
    chunk
        Poses per vectorised batch (bounds the memory of the batched solve).
    progress
        Called as ``progress(done, total)`` after each chunk.
    workers
        Threads (default: the CPU count); numpy's linear algebra releases the
        GIL, so chunks run on all cores.
    """
    if spec.spatial:
        return _sweep_spatial(spec, np.asarray(theta, dtype=float), speed, chunk=min(chunk, 256), progress=progress,
                              workers=workers)
    theta = normalize_theta(spec, theta)
    total = theta.shape[0]

    def one(start: int):
        model = build_linear_model(spec, theta[start:start + chunk])
        cov = stationary_covariance(model, speed)
        pa = cov.principal
        return (pa.variances, pa.major_axis_angle, cov.joint_covariance, cov.tip_covariance,
                cov.principal_body.variances)

    starts = list(range(0, total, chunk))
    parts = []
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for start, part in zip(starts, pool.map(one, starts)):  # in order
            parts.append(part)
            if progress is not None:
                progress(min(start + chunk, total), total)
    var, ang, jc, tc, vb = (np.concatenate(p, axis=0) for p in zip(*parts))
    return SweepResult(theta, spec.coordinates, var, ang, np.diagonal(jc, axis1=1, axis2=2).copy(), jc, tc, vb)


def pose_grid(spec: ModelSpec, axes: dict[str, np.ndarray], hold: np.ndarray) -> np.ndarray:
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


def _spatial_chunk(spec, theta: np.ndarray, speed: float) -> tuple:
    """The stationary solution of a batch of poses."""
    cov = spatial_stationary_covariance(spec, theta, speed)
    p, pb = cov.principal, cov.principal_body
    return p.variances, p.axes, cov.joint_covariance, cov.tip_covariance, pb.variances


def _sweep_spatial(spec, theta: np.ndarray, speed: float, *, chunk: int, progress, workers) -> SweepResult:
    """:func:`sweep_poses` of a spatial model: chunks of poses on worker processes (numpy's small batched
    operations hold the GIL)."""
    from concurrent.futures import ProcessPoolExecutor

    from ..blas import one_blas_thread

    if theta.ndim != 2 or theta.shape[1] != spec.n_links:
        from .errors import ModelSpecError

        raise ModelSpecError("theta", f"expected {spec.n_links} joint angle(s) per pose, got shape {theta.shape}")
    total = theta.shape[0]
    starts = list(range(0, total, chunk))
    workers = min(workers or os.cpu_count() or 1, len(starts))
    parts = []
    if workers <= 1:
        results = (_spatial_chunk(spec, theta[s:s + chunk], speed) for s in starts)
        pool = None
    else:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=one_blas_thread)
        results = pool.map(_spatial_chunk, [spec] * len(starts), [theta[s:s + chunk] for s in starts],
                           [speed] * len(starts))
    try:
        for start, part in zip(starts, results):
            parts.append(part)
            if progress is not None:
                progress(min(start + chunk, total), total)
    finally:
        if pool is not None:
            pool.shutdown()
    var, axes, jc, tc, vb = (np.concatenate(p, axis=0) for p in zip(*parts))
    return SweepResult(theta, spec.coordinates, var, axes, np.diagonal(jc, axis1=1, axis2=2).copy(), jc, tc, vb)
