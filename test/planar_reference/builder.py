"""One generic planar builder: mass matrix, inputs and tip Jacobians.

Every model (non-wheeled, quarter car, half car, any number of links, any
mount point) is linearised the same way (MODEL.md section 3): the kinetic
energy of all bodies over the full coordinate set [bx, bz, b_th, q_1..q_n]
gives one symmetric mass matrix M = sum m J_v^T J_v + I J_w^T J_w, which is
then partitioned into free and prescribed coordinates. Nothing here is a
per-model hand formula; the thesis's two-link formulas are test cases.

All functions are vectorised over poses: ``theta`` has shape ``(P, n)`` (or
``(n,)`` for one pose) and every pose-dependent output gets a leading ``P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import kernels
from mobman_ros.core.errors import ModelSpecError, SingularMassMatrixError
from mobman_ros.core.model.spec import ModelSpec

# Indices of the prescribed/base coordinates in the full coordinate vector.
BX, BZ, BTH = 0, 1, 2
N_BASE_FULL = 3


@dataclass(frozen=True)
class LinearModel:
    """Linearised equations of motion of the free coordinates at a batch of poses.

    ``mass @ qdd + damping @ qd + stiffness @ q = inputs`` with

    * non-wheeled: ``base_accel_inputs @ [ax, az, a_th]``;
    * wheeled: ``sum_s road_stiffness_inputs[s] y_s + road_damping_inputs[s] yd_s
      + forward_accel_input * a_x``.

    Attributes
    ----------
    spec : the model description.
    theta : (P, n) model joint angles, rad.
    coordinates : names of the free coordinates (heave, pitch, joints).
    mass : (P, f, f) mass matrix D, kg / kg m / kg m^2.
    damping : (f, f) damping matrix C.
    stiffness : (f, f) stiffness matrix K.
    road_stiffness_inputs : (s, f) vectors f_d,s = k_s e_s (wheeled; else (0, f)).
    road_damping_inputs : (s, f) vectors f_v,s = c_s e_s.
    forward_accel_input : (P, f) vector -M_f,bx multiplying the forward acceleration.
    base_accel_inputs : (P, f, 3) matrix -M_f,p for (ax, az, a_th) (non-wheeled).
    tip_jacobian : (P, 3, f) rows (x, z, planar angle); level measure for wheeled
        models, base frame for the non-wheeled model (MODEL.md section 2).
    tip_jacobian_body : (P, 3, f) the body measure (heave and pitch columns zeroed).
    tip_position : (P, 2) nominal tip (x, z), m, from the vehicle CG (wheeled)
        or from the mount point (non-wheeled).
    joint_positions : (P, n + 1, 2) nominal joint and tip positions, same origin.
    """

    spec: ModelSpec
    theta: np.ndarray
    coordinates: tuple[str, ...]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    road_stiffness_inputs: np.ndarray
    road_damping_inputs: np.ndarray
    forward_accel_input: np.ndarray
    base_accel_inputs: np.ndarray
    tip_jacobian: np.ndarray
    tip_jacobian_body: np.ndarray
    tip_position: np.ndarray
    joint_positions: np.ndarray

    @property
    def n_poses(self) -> int:
        """Number of poses in the batch."""
        return self.theta.shape[0]

    @property
    def n_free(self) -> int:
        """Number of free coordinates f."""
        return len(self.coordinates)

    @property
    def n_base(self) -> int:
        """Number of free base coordinates (0, 1 or 2)."""
        return self.n_free - self.spec.n_links


def normalize_theta(spec: ModelSpec, theta: np.ndarray | list | tuple, *, check_finite: bool = True) -> np.ndarray:
    """Return joint angles as a contiguous float array of shape (P, n), checked.

    ``check_finite=False`` is for callers that check finiteness themselves.

    Raises
    ------
    ModelSpecError
        If the last axis does not match the number of links or values are not finite.
    """
    if type(theta) is np.ndarray and theta.dtype == np.float64 and theta.flags.c_contiguous:
        arr = theta  # the per-update case: no conversion to pay for
    else:
        arr = np.ascontiguousarray(theta, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != spec.n_links:
        raise ModelSpecError("theta", f"expected {spec.n_links} joint angle(s) per pose, got shape {np.shape(theta)}")
    if check_finite and not np.isfinite(arr).all():
        raise ModelSpecError("theta", "joint angles must be finite")
    return arr


def _free_indices(spec: ModelSpec) -> list[int]:
    n = spec.n_links
    joints = list(range(N_BASE_FULL, N_BASE_FULL + n))
    if spec.model == "nonwheeled":
        return joints
    if spec.model == "quarter_car":
        return [BZ] + joints
    return [BZ, BTH] + joints


@dataclass(frozen=True)
class _ChainData:
    """The spec as the kernels want it: plain arrays and scalars."""

    lengths: np.ndarray
    coms: np.ndarray
    masses: np.ndarray
    inertias: np.ndarray
    mount: tuple[float, float]
    body_mass: float
    body_pitch_inertia: float
    free: np.ndarray
    n_base: int
    pitch_free: bool
    coordinates: tuple[str, ...]


@lru_cache(maxsize=64)  # pose-free, asked at every new pose (docs/performance.md)
def _chain_data(spec: ModelSpec) -> _ChainData:
    def arr(attr: str) -> np.ndarray:
        return np.array([getattr(link, attr) for link in spec.links], dtype=float)

    body = spec.body if spec.wheeled else None
    free = np.array(_free_indices(spec), dtype=np.int64)
    return _ChainData(
        lengths=arr("length"), coms=arr("com"), masses=arr("mass"), inertias=arr("inertia"),
        mount=tuple(float(x) for x in body.mount) if body is not None else (0.0, 0.0),
        body_mass=float(body.mass) if body is not None else 0.0,
        body_pitch_inertia=float(body.pitch_inertia or 0.0) if body is not None else 0.0,
        free=free, n_base=free.size - spec.n_links, pitch_free=spec.model == "half_car",
        coordinates=spec.coordinates)


def _chain(spec: ModelSpec, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full-coordinate mass matrix (P, 3+n, 3+n), tip Jacobian (P, 2, 3+n), joint positions (P, n+1, 2).

    The kinetic energy of every link (centroid velocity and link rotation)
    and of the vehicle body over [bx, bz, b_th, q_1..q_n]; base pitch rotates
    the whole arm about the CG. The non-wheeled base is prescribed, so its
    own inertia never enters the free equations.
    """
    d = _chain_data(spec)
    return kernels.chain_model(theta, d.lengths, d.coms, d.masses, d.inertias, d.mount[0], d.mount[1],
                               d.body_mass, d.body_pitch_inertia)


def full_mass_matrix(spec: ModelSpec, theta: np.ndarray) -> np.ndarray:
    """Mass matrix over all coordinates [bx, bz, b_th, q_1..q_n], shape (P, 3+n, 3+n).

    Includes the vehicle body for wheeled models (the non-wheeled base is
    prescribed, so its own inertia never enters the free equations).
    """
    return _chain(spec, normalize_theta(spec, theta))[0]


def build_linear_model(spec: ModelSpec, theta: np.ndarray | list | tuple, *,
                       check: bool = True) -> LinearModel:
    """Linearise the model at a batch of poses.

    Parameters
    ----------
    spec
        The model description.
    theta
        Model joint angles, rad, shape (n,) or (P, n).
    check
        Verify that the mass matrix is positive definite at every pose.

    Raises
    ------
    SingularMassMatrixError
        If the free-coordinate mass matrix is not positive definite.
    """
    theta = normalize_theta(spec, theta, check_finite=False)
    d = _chain_data(spec)
    D, M_fp, fwd, tip_jac, tip_body, joint_pos, positive, finite = kernels.linearize(
        theta, d.lengths, d.coms, d.masses, d.inertias, d.mount[0], d.mount[1], d.body_mass, d.body_pitch_inertia,
        d.free, d.n_base, d.pitch_free)
    if not finite:
        raise ModelSpecError("theta", "joint angles must be finite")
    K, C, f_d, f_v = _pose_independent(spec)
    if check and not positive:
        check_mass_matrix(D, theta)
    return LinearModel(
        spec=spec, theta=theta, coordinates=d.coordinates, mass=D, damping=C, stiffness=K,
        road_stiffness_inputs=f_d, road_damping_inputs=f_v,
        forward_accel_input=fwd, base_accel_inputs=-M_fp,
        tip_jacobian=tip_jac, tip_jacobian_body=tip_body,
        tip_position=joint_pos[:, -1, :], joint_positions=joint_pos)


@lru_cache(maxsize=64)  # pose-free, asked at every new pose (docs/performance.md)
def _pose_independent(spec: ModelSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """K, C and the road input vectors f_d, f_v: they do not depend on the pose.

    Cached per (frozen, hashable) spec; the arrays are made read-only so a
    caller cannot corrupt the cache.
    """
    n = spec.n_links
    f = len(_free_indices(spec))
    nb = f - n
    K = np.zeros((f, f))
    C = np.zeros((f, f))
    for i, link in enumerate(spec.links):
        K[nb + i, nb + i] = link.stiffness
        C[nb + i, nb + i] = link.damping
    ns = len(spec.suspensions)
    f_d = np.zeros((ns, f))
    f_v = np.zeros((ns, f))
    for s, susp in enumerate(spec.suspensions):
        e = np.zeros(f)
        e[0] = 1.0
        if spec.model == "half_car":
            e[1] = susp.x
        K += susp.stiffness * np.outer(e, e)
        C += susp.damping * np.outer(e, e)
        f_d[s] = susp.stiffness * e
        f_v[s] = susp.damping * e
    for arr in (K, C, f_d, f_v):
        arr.flags.writeable = False
    return K, C, f_d, f_v


def check_mass_matrix(D: np.ndarray, theta: np.ndarray) -> None:
    """Raise :class:`SingularMassMatrixError` unless every D in the batch is positive definite."""
    # relative threshold on the smallest eigenvalue: a point mass on a massless
    # arm segment gives an exactly singular D, rounding makes it ~1e-17.
    # Cholesky of D shifted down by that threshold is the cheap test.
    scale = np.abs(np.diagonal(D, axis1=-2, axis2=-1)).max(axis=-1)
    try:
        np.linalg.cholesky(D - 1e-12 * scale[:, None, None] * np.eye(D.shape[-1]))
        return
    except np.linalg.LinAlgError:
        pass
    eig = np.linalg.eigvalsh(D)
    bad = eig[:, 0] <= 1e-12 * np.maximum(eig[:, -1], 1e-300)
    if np.any(bad):
        idx = int(np.flatnonzero(bad)[0])
        raise SingularMassMatrixError(
            f"the mass matrix is singular at pose theta = {theta[idx].tolist()} rad "
            f"(smallest eigenvalue {eig[idx, 0]:.3g}): a coordinate carries no inertia")


def modal_frequencies(model: LinearModel) -> np.ndarray:
    """Undamped natural frequencies, rad/s, shape (P, f), ascending."""
    # generalized symmetric eigenproblem K u = w^2 D u via Cholesky of D
    L = np.linalg.cholesky(model.mass)
    Linv = np.linalg.inv(L)
    Kt = Linv @ model.stiffness @ np.swapaxes(Linv, -1, -2)
    w2 = np.linalg.eigvalsh(Kt)
    return np.sqrt(np.clip(w2, 0.0, None))
