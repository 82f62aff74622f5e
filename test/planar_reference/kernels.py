"""The planar formulation's compiled kernels (test-only): the planar chain's mass matrix, its dense Lyapunov
solve and the flat tip-moments vector of (x, z, angle)."""

from __future__ import annotations

import numpy as np

from mobman_ros.core.kernels.chain import _is_positive_definite
from mobman_ros.core.dynamics.linalg import SINGULAR_LYAPUNOV
from mobman_ros.core.errors import NoStationaryCovarianceError
from mobman_ros.core.kernels.compiled import jit as _jit
from mobman_ros.core.kernels.lyapunov import lyapunov, project_into, project_state
from mobman_ros.core.kernels.moments import _propagate_into, principal_one
from mobman_ros.core.kernels.moments import propagate  # noqa: F401 - the planar modules' kernels.propagate
from mobman_ros.core.kernels.records import StateInputs
from mobman_ros.core.kernels.statespace import state_matrices

# full coordinate layout [bx, bz, b_th, q_1..q_n] (see builder)
_BX, _BZ, _BTH, _NB = 0, 1, 2, 3

# The flat tip-moments vector, the one layout the compiled step writes and every reader reads (by these names):
#: (3,) mean tip deflection (x, z, planar angle), m / rad
MEAN = 0
#: (3, 3) row-major covariance of the tip displacement (x, z, angle)
COVARIANCE = 3
#: (3, 3) row-major covariance of the tip rates
VELOCITY_COVARIANCE = 12
#: the (x, z) block's major and minor variance, m^2, and its major-axis angle, rad from +x toward +z
MAJOR, MINOR, ANGLE = 21, 22, 23
#: 1.0 when every value before it is finite, else 0.0
FINITE = 24
TIP_MOMENTS_SIZE = 25


@_jit
def chain_model(theta, lengths, coms, masses, inertias, mount_x, mount_z, body_mass, body_pitch_inertia):
    """Full-coordinate mass matrix, tip Jacobian and joint positions of a planar chain.

    Parameters
    ----------
    theta : (P, n) joint angles, rad.
    lengths, coms, masses, inertias : (n,) link data, m / m / kg / kg m^2.
    mount_x, mount_z : first joint from the body CG (or the base origin), m.
    body_mass, body_pitch_inertia : vehicle body, added on (bx, bz, b_th); 0 for a prescribed base.

    Returns
    -------
    M : (P, 3 + n, 3 + n) sum m J_v^T J_v + I J_w^T J_w (+ body).
    tip : (P, 2, 3 + n) d(tip x, z) / d(full coordinates).
    joints : (P, n + 1, 2) joint and tip positions, m.
    """
    P, n = theta.shape
    F = _NB + n
    M = np.zeros((P, F, F))
    tip = np.zeros((P, 2, F))
    joints = np.zeros((P, n + 1, 2))
    dseg = np.empty((n, 2))  # l_k du_k / d phi
    prior = np.empty((n + 1, 2))  # sum_{k<i} dseg_k
    jac = np.empty((2, F))
    for p in range(P):
        phi = 0.0
        joints[p, 0, 0] = mount_x
        joints[p, 0, 1] = mount_z
        prior[0, 0] = 0.0
        prior[0, 1] = 0.0
        for i in range(n):
            phi += theta[p, i]
            c = np.cos(phi)
            s = np.sin(phi)
            joints[p, i + 1, 0] = joints[p, i, 0] + lengths[i] * c
            joints[p, i + 1, 1] = joints[p, i, 1] + lengths[i] * s
            dseg[i, 0] = -lengths[i] * s
            dseg[i, 1] = lengths[i] * c
            prior[i + 1, 0] = prior[i, 0] + dseg[i, 0]
            prior[i + 1, 1] = prior[i, 1] + dseg[i, 1]
            # centroid Jacobian of link i: du_i scaled by its centroid distance
            ox = -coms[i] * s
            oz = coms[i] * c
            jac[:, :] = 0.0
            jac[0, _BX] = 1.0
            jac[1, _BZ] = 1.0
            # base pitch rotates the whole arm about the CG: R'(0) h + every link angle moves
            jac[0, _BTH] = -mount_z + prior[i, 0] + ox
            jac[1, _BTH] = mount_x + prior[i, 1] + oz
            for j in range(i + 1):
                # sum_{j<=k<i} l_k du_k + c_i du_i
                jac[0, _NB + j] = prior[i, 0] - prior[j, 0] + ox
                jac[1, _NB + j] = prior[i, 1] - prior[j, 1] + oz
            m = masses[i]
            for a in range(_NB + i + 1):
                for b in range(_NB + i + 1):
                    M[p, a, b] += m * (jac[0, a] * jac[0, b] + jac[1, a] * jac[1, b])
            # angular Jacobian: d phi_i / d b_th = 1, d phi_i / d q_j = [j <= i]
            inertia = inertias[i]
            M[p, _BTH, _BTH] += inertia
            for a in range(i + 1):
                M[p, _BTH, _NB + a] += inertia
                M[p, _NB + a, _BTH] += inertia
                for b in range(i + 1):
                    M[p, _NB + a, _NB + b] += inertia
        M[p, _BX, _BX] += body_mass
        M[p, _BZ, _BZ] += body_mass
        M[p, _BTH, _BTH] += body_pitch_inertia
        tip[p, 0, _BX] = 1.0
        tip[p, 1, _BZ] = 1.0
        tip[p, 0, _BTH] = -mount_z + prior[n, 0]
        tip[p, 1, _BTH] = mount_x + prior[n, 1]
        for j in range(n):
            # d tip / d q_j = sum_{k >= j} l_k du_k
            tip[p, 0, _NB + j] = prior[n, 0] - prior[j, 0]
            tip[p, 1, _NB + j] = prior[n, 1] - prior[j, 1]
    return M, tip, joints


@_jit
def partition_free(M, tip, free, n_base, pitch_free):
    """Free-coordinate blocks of the full model, and a positive-definiteness check.

    Returns
    -------
    D : (P, f, f) free mass matrix.
    M_fp : (P, f, 3) coupling to the prescribed (bx, bz, b_th) coordinates.
    tip_jac : (P, 3, f) rows (x, z, angle); the angle row is 1 on the joints
        (and on the pitch when it is free).
    tip_body : (P, 3, f) the same with the base columns zeroed.
    positive : (P,) bool, D positive definite (relative threshold 1e-12).
    """
    P = M.shape[0]
    f = free.size
    D = np.empty((P, f, f))
    M_fp = np.empty((P, f, 3))
    tip_jac = np.zeros((P, 3, f))
    tip_body = np.zeros((P, 3, f))
    positive = np.empty(P, dtype=np.bool_)
    for p in range(P):
        for a in range(f):
            for b in range(f):
                D[p, a, b] = M[p, free[a], free[b]]
            for b in range(3):
                M_fp[p, a, b] = M[p, free[a], b]
            for r in range(2):
                tip_jac[p, r, a] = tip[p, r, free[a]]
            if a >= n_base:
                tip_jac[p, 2, a] = 1.0
        if pitch_free:
            tip_jac[p, 2, 1] = 1.0  # pitch rotates the tip too (level measure)
        for r in range(3):
            for a in range(n_base, f):
                tip_body[p, r, a] = tip_jac[p, r, a]
        positive[p] = _is_positive_definite(D[p], 1e-12)
    return D, M_fp, tip_jac, tip_body, positive


@_jit
def linearize(theta, lengths, coms, masses, inertias, mount_x, mount_z, body_mass, body_pitch_inertia, free,
              n_base, pitch_free):
    """:func:`chain_model` then :func:`partition_free`, in one call (the per-update path).

    Returns D, M_fp, the forward-acceleration input -M_fp[:, :, 0], tip_jac,
    tip_body, joint positions, whether every D is positive definite and
    whether every angle is finite.
    """
    finite = True
    for p in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not np.isfinite(theta[p, i]):
                finite = False
    M, tip, joints = chain_model(theta, lengths, coms, masses, inertias, mount_x, mount_z, body_mass,
                                 body_pitch_inertia)
    D, M_fp, tip_jac, tip_body, positive = partition_free(M, tip, free, n_base, pitch_free)
    fwd = np.empty((M.shape[0], free.size))
    for p in range(M.shape[0]):
        for a in range(free.size):
            fwd[p, a] = -M_fp[p, a, 0]
    return D, M_fp, fwd, tip_jac, tip_body, joints, positive.all(), finite


@_jit
def stationary_solution(D, K, C, road_k, road_c, decay, mech_inputs, fwd_input, weights, J, Jb):
    """:func:`state_matrices`, Q = B diag(weights) B^T, :func:`lyapunov` and :func:`project_state` in one call.

    For noise of that form (non-wheeled, quarter car). Returns the state
    covariance and the six blocks of :func:`project_state`.
    """
    A, B, _ = state_matrices(StateInputs(D, K, C, road_k, road_c, decay, mech_inputs, fwd_input))
    P = lyapunov(A, noise_covariance(B, weights))
    Rqq, Rvv, tip, tip_v, tip_b, tip_vb = project_state(P, D.shape[1], J, Jb)
    return P, Rqq, Rvv, tip, tip_v, tip_b, tip_vb


@_jit
def noise_covariance(B, weights):
    """Q = B diag(weights) B^T for each (N, w) input matrix of a (P, N, w) batch."""
    P, N, w = B.shape
    Q = np.zeros((P, N, N))
    for p in range(P):
        for k in range(w):
            wk = weights[k]
            if wk == 0.0:
                continue
            for a in range(N):
                v = wk * B[p, a, k]
                if v == 0.0:
                    continue
                for b in range(N):
                    Q[p, a, b] += v * B[p, b, k]
    return Q


@_jit
def _tip_moments_into(P, mean, J, out):
    f = J.shape[1]
    for a in range(3):
        v = 0.0
        for c in range(f):
            v += J[a, c] * mean[c]
        out[MEAN + a] = v
    JR = np.empty((3, f))
    project_into(J, P[:f, :f], out[COVARIANCE:COVARIANCE + 9].reshape(3, 3), JR)
    project_into(J, P[f:2 * f, f:2 * f], out[VELOCITY_COVARIANCE:VELOCITY_COVARIANCE + 9].reshape(3, 3), JR)
    major, minor, ang, finite = principal_one(out[COVARIANCE], out[COVARIANCE + 1], out[COVARIANCE + 4])
    out[MAJOR] = major
    out[MINOR] = minor
    out[ANGLE] = ang
    out[FINITE] = 1.0 if finite else 0.0


@_jit
def tip_moments(P, mean, J):
    """Tip mean and covariances of one state covariance, with the principal axes, in one flat array.

    J is the (3, f) tip Jacobian. Returns [J mean (3), J Rqq J^T (9),
    J Rvv J^T (9), major, minor variance of the (x, z) block, major-axis
    angle, finite (1 or 0)]: one call per update instead of four.
    """
    out = np.empty(TIP_MOMENTS_SIZE)
    _tip_moments_into(P, mean, J, out)
    return out


@_jit
def step_moments(P, mean, Phi, Qd, gamma, accel, J, out):
    """:func:`propagate` in place (P and mean updated), then :func:`tip_moments` of the new state into ``out``.

    One call per estimator update, returning nothing: boxing returned arrays
    cost more than the arithmetic (~1 us each).
    """
    new_mean = np.empty(mean.shape[0])
    _propagate_into(P, mean, Phi, Qd, gamma, accel, P, new_mean)
    mean[:] = new_mean
    _tip_moments_into(P, mean, J, out)


def solve_lyapunov_batched(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Solve A P + P A^T + Q = 0 for symmetric P, batched over leading axes.

    Works on the n(n+1)/2 unknowns of the symmetric solution: the operator
    restricted to symmetric matrices is assembled and LU-solved per matrix in
    a compiled loop, as fast for one pose as for thousands (a Python loop over
    ``scipy.linalg.solve_continuous_lyapunov`` is not).

    Parameters
    ----------
    A : (..., n, n) state matrices, all Hurwitz (check with :func:`check_hurwitz`).
    Q : (..., n, n) symmetric intensities.

    Returns
    -------
    P : (..., n, n) symmetric solution.

    Raises
    ------
    NoStationaryCovarianceError
        If the operator is singular (an undamped mode).
    """
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = A.shape[-1]
    if A.ndim == 2 and A.shape == Q.shape:  # one system: a batch of one without the reshapes
        try:
            return lyapunov(np.ascontiguousarray(A)[None], np.ascontiguousarray(Q)[None])[0]
        except np.linalg.LinAlgError as err:
            raise NoStationaryCovarianceError(SINGULAR_LYAPUNOV) from err
    if A.ndim == 3 and A.shape == Q.shape:  # the usual case: no broadcasting to pay for
        batch = A.shape[:1]
    else:
        batch = np.broadcast_shapes(A.shape[:-2], Q.shape[:-2])
        A = np.broadcast_to(A, batch + (n, n)).reshape(-1, n, n)
        Q = np.broadcast_to(Q, batch + (n, n)).reshape(-1, n, n)
    A = np.ascontiguousarray(A)
    Q = np.ascontiguousarray(Q)
    try:
        P = lyapunov(A, Q)
    except np.linalg.LinAlgError as err:
        raise NoStationaryCovarianceError(SINGULAR_LYAPUNOV) from err
    return P.reshape(batch + (n, n))
