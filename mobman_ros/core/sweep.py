"""Vectorised pose sweeps: which poses shake least?"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .builder import build_linear_model, normalize_theta
from .covariance import stationary_covariance
from .spec import ModelSpec


@dataclass(frozen=True)
class SweepResult:
    """Stationary results over a batch of poses.

    Attributes
    ----------
    theta : (P, n) model joint angles, rad.
    coordinates : names of the free coordinates.
    principal_variances : (P, 2) [major, minor] tip variance, m^2.
    major_axis_angle : (P,) rad from +x toward +z.
    joint_variances : (P, f) variances of the free coordinates.
    joint_covariance : (P, f, f).
    tip_covariance : (P, 2, 2) m^2.
    principal_variances_body : (P, 2) body-measure principal variances, m^2.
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
