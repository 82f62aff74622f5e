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

from .errors import ModelSpecError, SingularMassMatrixError
from .spec import ModelSpec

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


def normalize_theta(spec: ModelSpec, theta: np.ndarray | list | tuple) -> np.ndarray:
    """Return joint angles as a float array of shape (P, n), checked.

    Raises
    ------
    ModelSpecError
        If the last axis does not match the number of links or values are not finite.
    """
    arr = np.asarray(theta, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != spec.n_links:
        raise ModelSpecError("theta", f"expected {spec.n_links} joint angle(s) per pose, got shape {np.shape(theta)}")
    if not np.all(np.isfinite(arr)):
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


@lru_cache(maxsize=16)
def _chain_masks(n: int) -> tuple[np.ndarray, np.ndarray]:
    """between[i, j, k] = [j <= k < i], upto[i, j] = [j <= i]."""
    i_idx = np.arange(n)[:, None, None]
    j_idx = np.arange(n)[None, :, None]
    k_idx = np.arange(n)[None, None, :]
    between = ((j_idx <= k_idx) & (k_idx < i_idx)).astype(float)
    upto = (np.arange(n)[None, :] <= np.arange(n)[:, None]).astype(float)
    return between, upto


def _kinematics(spec: ModelSpec, theta: np.ndarray, mount: tuple[float, float]):
    """Positions and full-coordinate Jacobians of link centroids and the tip.

    Returns
    -------
    centroid_jac : (P, n, 2, 3 + n) d(centroid)/d(full coordinates)
    tip_jac : (P, 2, 3 + n)
    joint_pos : (P, n + 1, 2) nominal joint positions and tip, from the vehicle CG
    """
    n = spec.n_links
    lengths = np.array([l.length for l in spec.links])
    coms = np.array([l.com for l in spec.links])
    hx, hz = mount
    phi = np.cumsum(theta, axis=1)  # absolute link angles at b_th = 0
    c, s = np.cos(phi), np.sin(phi)
    u = np.stack([c, s], axis=-1)  # (P, n, 2) link directions
    du = np.stack([-s, c], axis=-1)  # d u / d phi

    P = theta.shape[0]
    full = N_BASE_FULL + n
    # joint positions: mount + cumulative link vectors
    seg = lengths[None, :, None] * u
    joint_pos = np.concatenate([np.zeros((P, 1, 2)), np.cumsum(seg, axis=1)], axis=1)
    joint_pos = joint_pos + np.array([hx, hz])

    # d(point)/d(q_j) for point = joint_i + d u_i: sum_{j<=k<i} l_k du_k + [j<=i] d du_i
    dseg = lengths[None, :, None] * du  # (P, n, 2)
    between, upto = _chain_masks(n)
    # (P, i, 2, j): between (i*j, k) @ dseg (P, k, 2), plus the centroid's own term
    cen_dq = (between.reshape(n * n, n) @ dseg).reshape(P, n, n, 2).transpose(0, 1, 3, 2)
    cen_dq = cen_dq + (coms[None, :, None] * du)[:, :, :, None] * upto[None, :, None, :]

    centroid_jac = np.zeros((P, n, 2, full))
    centroid_jac[:, :, 0, BX] = 1.0
    centroid_jac[:, :, 1, BZ] = 1.0
    # base pitch rotates the whole arm about the CG: R'(0) h + every link angle moves
    prior = np.cumsum(dseg, axis=1) - dseg  # sum_{k<i} l_k du_k
    centroid_jac[:, :, :, BTH] = np.array([-hz, hx]) + prior + coms[None, :, None] * du
    centroid_jac[:, :, :, N_BASE_FULL:] = cen_dq

    tip_jac = np.zeros((P, 2, full))
    tip_jac[:, 0, BX] = 1.0
    tip_jac[:, 1, BZ] = 1.0
    tip_jac[:, :, BTH] = np.array([-hz, hx]) + dseg.sum(axis=1)
    # d tip / d q_j = sum_{k >= j} l_k du_k
    tail = np.flip(np.cumsum(np.flip(dseg, axis=1), axis=1), axis=1)  # (P, j, 2)
    tip_jac[:, :, N_BASE_FULL:] = np.transpose(tail, (0, 2, 1))
    return centroid_jac, tip_jac, joint_pos


def full_mass_matrix(spec: ModelSpec, theta: np.ndarray) -> np.ndarray:
    """Mass matrix over all coordinates [bx, bz, b_th, q_1..q_n], shape (P, 3+n, 3+n).

    Includes the vehicle body for wheeled models (the non-wheeled base is
    prescribed, so its own inertia never enters the free equations).
    """
    theta = normalize_theta(spec, theta)
    mount = spec.body.mount if spec.wheeled and spec.body is not None else (0.0, 0.0)
    return _mass_from_jacobians(spec, _kinematics(spec, theta, mount)[0])


def _mass_from_jacobians(spec: ModelSpec, centroid_jac: np.ndarray) -> np.ndarray:
    masses = np.array([l.mass for l in spec.links])
    inertias = np.array([l.inertia for l in spec.links])
    n = spec.n_links
    full = N_BASE_FULL + n
    P = centroid_jac.shape[0]
    weighted = (centroid_jac * np.sqrt(masses)[None, :, None, None]).reshape(P, 2 * n, full)
    M = np.swapaxes(weighted, -1, -2) @ weighted  # sum_i m_i J_i^T J_i
    # angular Jacobian of link i: d phi_i / d b_th = 1, d phi_i / d q_j = [j <= i]
    jw = np.zeros((n, full))
    jw[:, BTH] = 1.0
    jw[:, N_BASE_FULL:] = np.tril(np.ones((n, n)))
    M = M + np.einsum("i,ia,ib->ab", inertias, jw, jw)[None]
    if spec.wheeled and spec.body is not None:
        M[:, BX, BX] += spec.body.mass
        M[:, BZ, BZ] += spec.body.mass
        M[:, BTH, BTH] += spec.body.pitch_inertia
    return M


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
    theta = normalize_theta(spec, theta)
    n = spec.n_links
    mount = spec.body.mount if spec.wheeled and spec.body is not None else (0.0, 0.0)
    centroid_jac, tip_full, joint_pos = _kinematics(spec, theta, mount)
    M = _mass_from_jacobians(spec, centroid_jac)
    free = _free_indices(spec)
    nb = len(free) - n
    D = M[:, free][:, :, free]
    prescribed = [BX, BZ, BTH]
    M_fp = M[:, free][:, :, prescribed]

    f = len(free)
    K, C, f_d, f_v = _pose_independent(spec)

    tip_jac = np.zeros((theta.shape[0], 3, f))
    tip_jac[:, :2, :] = tip_full[:, :, free]
    tip_jac[:, 2, nb:] = 1.0
    if spec.model == "half_car":
        tip_jac[:, 2, 1] = 1.0  # pitch rotates the tip too (level measure)
    tip_body = tip_jac.copy()
    tip_body[:, :, :nb] = 0.0

    if check:
        check_mass_matrix(D, theta)
    return LinearModel(
        spec=spec, theta=theta, coordinates=spec.coordinates, mass=D, damping=C, stiffness=K,
        road_stiffness_inputs=f_d, road_damping_inputs=f_v,
        forward_accel_input=-M_fp[:, :, 0], base_accel_inputs=-M_fp,
        tip_jacobian=tip_jac, tip_jacobian_body=tip_body,
        tip_position=joint_pos[:, -1, :], joint_positions=joint_pos)


@lru_cache(maxsize=64)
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
