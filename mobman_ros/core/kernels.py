"""Compiled inner loops (numba): one code path for one pose and for a sweep.

Each kernel loops over a leading batch axis, so the single-pose update of a
node and a sweep over 100,000 poses run the same code. With many small
matrices (7 x 7 here) numpy spends its time in per-call overhead (5-10 us a
call on a small VM); compiled loops do not. Kernels release the GIL, so sweep
threads run on all cores. ``cache=True`` keeps the compiled code next to the
source (or in numba's user cache when that is read-only), so only the first
run on a machine pays the compile time.

The kernels take and return plain float64 arrays and know nothing of model
specs; the modules that call them own shapes, names and error messages.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_jit = njit(cache=True, nogil=True)

# full coordinate layout [bx, bz, b_th, q_1..q_n] (see builder)
_BX, _BZ, _BTH, _NB = 0, 1, 2, 3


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
def _is_positive_definite(D, rel_shift):
    """Cholesky of D - rel_shift * max(diag) I succeeds (D is small, so a loop is cheapest)."""
    n = D.shape[0]
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(D[i, i]))
    L = D.copy()
    for i in range(n):
        L[i, i] -= rel_shift * scale
    for j in range(n):
        d = L[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            v = L[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    return True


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
def state_matrices(D, K, C, road_k, road_c, decay, mech_inputs, fwd_input):
    """State matrix and input columns of y = [q, qd, road] (see statespace).

    Parameters
    ----------
    D : (P, f, f) mass; K, C : (f, f).
    road_k, road_c : (s, f) road input vectors f_d, f_v (s = 0 without road).
    decay : alpha |v|, 1/s, the road states' decay rate.
    mech_inputs : (P, f, w) input columns acting through D^-1 (base
        accelerations); w = 0 for wheeled models, whose noise inputs are the
        road innovations.
    fwd_input : (P, f) forward-acceleration input.

    Returns
    -------
    A : (P, N, N); B : (P, N, s + w); accel : (P, N).
    """
    P, f, _ = D.shape
    s = road_k.shape[0]
    w = mech_inputs.shape[2]
    N = 2 * f + s
    A = np.zeros((P, N, N))
    B = np.zeros((P, N, s + w))
    accel = np.zeros((P, N))
    rhs = np.empty((f, 2 * f + 2 * s + w + 1))
    for p in range(P):
        # one solve for every column that D^-1 multiplies
        for a in range(f):
            for b in range(f):
                rhs[a, b] = K[a, b]
                rhs[a, f + b] = C[a, b]
            for k in range(s):
                rhs[a, 2 * f + k] = road_k[k, a] - decay * road_c[k, a]
                rhs[a, 2 * f + s + k] = road_c[k, a]
            for k in range(w):
                rhs[a, 2 * f + 2 * s + k] = mech_inputs[p, a, k]
            rhs[a, 2 * f + 2 * s + w] = fwd_input[p, a]
        X = np.linalg.solve(D[p], rhs)
        for a in range(f):
            A[p, a, f + a] = 1.0
            for b in range(f):
                A[p, f + a, b] = -X[a, b]
                A[p, f + a, f + b] = -X[a, f + b]
            for k in range(s):
                A[p, f + a, 2 * f + k] = X[a, 2 * f + k]
                B[p, f + a, k] = X[a, 2 * f + s + k]
            for k in range(w):
                B[p, f + a, s + k] = X[a, 2 * f + 2 * s + k]
            accel[p, f + a] = X[a, 2 * f + 2 * s + w]
        for k in range(s):
            A[p, 2 * f + k, 2 * f + k] = -decay
            B[p, 2 * f + k, k] = 1.0
    return A, B, accel


@_jit
def lyapunov(A, Q):
    """Symmetric P with A P + P A^T + Q = 0 for each (N, N) pair of a batch.

    Solves for the N(N+1)/2 unknowns of the symmetric solution by LU; raises
    numpy's LinAlgError when the operator is singular (an undamped mode).
    """
    P, n, _ = A.shape
    m = n * (n + 1) // 2
    index = np.empty((n, n), dtype=np.int64)
    rows = np.empty(m, dtype=np.int64)
    cols = np.empty(m, dtype=np.int64)
    e = 0
    for r in range(n):
        for c in range(r, n):
            index[r, c] = e
            index[c, r] = e
            rows[e] = r
            cols[e] = c
            e += 1
    out = np.empty((P, n, n))
    L = np.empty((m, m))
    rhs = np.empty(m)
    for p in range(P):
        L[:, :] = 0.0
        for e in range(m):
            r = rows[e]
            c = cols[e]
            rhs[e] = -Q[p, r, c]
            # (A P + P A^T)_{rc} = sum_k A_{rk} P_{kc} + A_{ck} P_{rk}
            for k in range(n):
                L[e, index[k, c]] += A[p, r, k]
                L[e, index[r, k]] += A[p, c, k]
        x = np.linalg.solve(L, rhs)
        for r in range(n):
            for c in range(n):
                out[p, r, c] = x[index[r, c]]
    return out


@_jit
def _matmul_into(A, B, out):
    """out = A @ B in plain loops (a BLAS call costs more than the arithmetic on these few-state matrices)."""
    m, k = A.shape
    n = B.shape[1]
    for i in range(m):
        for j in range(n):
            v = 0.0
            for c in range(k):
                v += A[i, c] * B[c, j]
            out[i, j] = v


@_jit
def _project_one(J, R, out, JR):
    """out = J R J^T for one (k, f) J and (f, f) R, symmetrised, diagonal clipped at 0; JR is scratch (k, f)."""
    k, f = J.shape
    _matmul_into(J, R, JR)
    for a in range(k):
        for b in range(a, k):
            v = 0.0
            w = 0.0
            for c in range(f):
                v += JR[a, c] * J[b, c]
                w += JR[b, c] * J[a, c]
            v = 0.5 * (v + w)
            out[a, b] = v
            out[b, a] = v
        if out[a, a] < 0.0:
            out[a, a] = 0.0


@_jit
def project_covariance(J, R):
    """J R J^T for each pose, symmetrised, with the diagonal clipped at 0.

    (A direction with no excitation, the tip's x at rest, comes out as -1e-22
    of rounding: a variance is never negative.)
    """
    P, k, f = J.shape
    out = np.empty((P, k, k))
    JR = np.empty((k, f))
    for p in range(P):
        _project_one(J[p], R[p], out[p], JR)
    return out


@_jit
def project_state(P, f, J, Jb):
    """Joint blocks of a (P, N, N) state covariance and their tip projections.

    Returns Rqq, Rvv (P, f, f), then J Rqq J^T, J Rvv J^T, Jb Rqq Jb^T, Jb Rvv Jb^T.
    """
    Rqq = np.ascontiguousarray(P[:, :f, :f])
    Rvv = np.ascontiguousarray(P[:, f:2 * f, f:2 * f])
    return (Rqq, Rvv, project_covariance(J, Rqq), project_covariance(J, Rvv), project_covariance(Jb, Rqq),
            project_covariance(Jb, Rvv))


@_jit
def stationary_solution(D, K, C, road_k, road_c, decay, mech_inputs, fwd_input, weights, J, Jb):
    """:func:`state_matrices`, Q = B diag(weights) B^T, :func:`lyapunov` and :func:`project_state` in one call.

    For noise of that form (non-wheeled, quarter car). Returns the state
    covariance and the six blocks of :func:`project_state`.
    """
    A, B, _ = state_matrices(D, K, C, road_k, road_c, decay, mech_inputs, fwd_input)
    P = lyapunov(A, noise_covariance(B, weights))
    Rqq, Rvv, tip, tip_v, tip_b, tip_vb = project_state(P, D.shape[1], J, Jb)
    return P, Rqq, Rvv, tip, tip_v, tip_b, tip_vb


@_jit
def _principal_one(a, b, c):
    """Major, minor variance and major-axis angle of [[a, b], [b, c]], and whether all were finite."""
    finite = np.isfinite(a) and np.isfinite(b) and np.isfinite(c)
    mean = 0.5 * (a + c)
    radius = np.hypot(0.5 * (a - c), b)
    ang = 0.5 * np.arctan2(2.0 * b, a - c)
    if ang <= -np.pi / 2 + 1e-15:
        ang += np.pi
    return mean + radius, max(mean - radius, 0.0), ang, finite  # rounding can dip below 0 for rank-1 R


@_jit
def principal_2x2(cov):
    """Closed-form eigen-decomposition of (P, 2, 2) symmetric matrices.

    Returns (P, 2) [major, minor] and (P,) the major-axis angle in
    (-pi/2, pi/2], from the first axis toward the second; ``finite`` False if
    any input is not finite.
    """
    P = cov.shape[0]
    variances = np.empty((P, 2))
    angle = np.empty(P)
    finite = True
    for p in range(P):
        major, minor, ang, ok = _principal_one(cov[p, 0, 0], 0.5 * (cov[p, 0, 1] + cov[p, 1, 0]), cov[p, 1, 1])
        variances[p, 0] = major
        variances[p, 1] = minor
        angle[p] = ang
        finite = finite and ok
    return variances, angle, finite


# Pade coefficients and 1-norm bounds of Higham (2005), "The scaling and
# squaring method for the matrix exponential revisited", table 2.3.
_THETA = np.array([1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1, 2.097847961257068e0,
                   5.371920351148152e0])
_B13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
                 129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
                 40840800.0, 960960.0, 16380.0, 182.0, 1.0])
_B_LOW = np.array([
    [120.0, 60.0, 12.0, 1.0, 0, 0, 0, 0, 0, 0],
    [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0, 0, 0, 0, 0],
    [17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0, 0, 0],
    [17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0,
     1.0]])


@_jit
def expm(A):
    """Matrix exponential of one square matrix: Pade [m/m] with scaling and squaring (Higham 2005).

    Accurate to rounding for the well-scaled Van Loan blocks used here
    (tested against scipy.linalg.expm over a range of norms).
    """
    n = A.shape[0]
    eye = np.eye(n)
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(A[i, j])
        norm = max(norm, col)
    A2 = A @ A
    for idx in range(4):
        if norm <= _THETA[idx]:
            m = 2 * idx + 3
            b = _B_LOW[idx]
            # Horner in A2: U = A (b_m A2^{(m-1)/2} + ... + b_1 I), V = b_{m-1} A2^{..} + ... + b_0 I
            U = b[m] * eye
            V = b[m - 1] * eye
            for k in range(m - 2, 0, -2):
                U = U @ A2 + b[k] * eye
                V = V @ A2 + b[k - 1] * eye
            U = A @ U
            return np.ascontiguousarray(np.linalg.solve(V - U, V + U))
    s = 0
    if norm > _THETA[4]:
        s = int(np.ceil(np.log2(norm / _THETA[4])))
    scale = 2.0 ** (-s)
    As = A * scale
    A2 = A2 * (scale * scale)
    A4 = A2 @ A2
    A6 = A4 @ A2
    b = _B13
    U = As @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    R = np.ascontiguousarray(np.linalg.solve(V - U, V + U))
    for _ in range(s):
        R = R @ R
    return R


@_jit
def expm_batched(A):
    """expm of each (n, n) matrix of a (P, n, n) batch."""
    out = np.empty_like(A)
    for p in range(A.shape[0]):
        out[p] = expm(np.ascontiguousarray(A[p]))
    return out


@_jit
def van_loan(A, Q, b, dt):
    """Exact discretisation over dt of dx = (A x + b u) dt + noise of intensity Q, u held constant.

    The input is carried as an extra state with zero dynamics, so Phi, Qd and
    the zero-order-hold column share one exponential of the Van Loan block
    matrix [[-A_aug, Q_aug], [0, A_aug^T]] dt. ``b`` may be all zeros.

    Returns Phi = expm(A dt), Qd = int_0^dt expm(A s) Q expm(A s)^T ds
    (symmetric) and gamma = int_0^dt expm(A s) ds b.
    """
    n = A.shape[0]
    m = n + 1
    F = np.zeros((2 * m, 2 * m))
    for i in range(n):
        for j in range(n):
            F[i, j] = -A[i, j] * dt
            F[i, m + j] = Q[i, j] * dt
            F[m + j, m + i] = A[i, j] * dt
        F[i, n] = -b[i] * dt
        F[m + n, m + i] = b[i] * dt
    E = expm(F)
    Phi = np.empty((n, n))
    gamma = np.empty(n)
    for i in range(n):
        for j in range(n):
            Phi[i, j] = E[m + j, m + i]
        gamma[i] = E[m + n, m + i]
    # Qd = Phi_aug E12, restricted to the state block
    Qd = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(m):
                v += E[m + k, m + i] * E[k, m + j]
            Qd[i, j] = v
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (Qd[i, j] + Qd[j, i])
            Qd[i, j] = v
            Qd[j, i] = v
    return Phi, Qd, gamma


@_jit
def _propagate_into(P, mean, Phi, Qd, gamma, accel, P_out, mean_out):
    """Phi P Phi^T + Qd (exactly symmetric) into P_out, Phi mean + gamma accel into mean_out.

    P_out may be P itself (P is read only before P_out is written); mean_out must not be mean.
    """
    n = P.shape[0]
    work = np.empty((n, n))
    _matmul_into(Phi, P, work)
    for i in range(n):
        for j in range(i, n):
            v = 0.0
            for k in range(n):
                v += work[i, k] * Phi[j, k]
            v += 0.5 * (Qd[i, j] + Qd[j, i])
            P_out[i, j] = v
            P_out[j, i] = v
    for i in range(n):
        v = gamma[i] * accel
        for k in range(n):
            v += Phi[i, k] * mean[k]
        mean_out[i] = v


@_jit
def propagate(P, mean, Phi, Qd, gamma, accel):
    """One exact step: Phi P Phi^T + Qd (exactly symmetric) and Phi mean + gamma accel, as new arrays.

    Plain loops: for the 5-15 states of these models a BLAS call costs more
    than the arithmetic.
    """
    n = P.shape[0]
    out = np.empty((n, n))
    new_mean = np.empty(n)
    _propagate_into(P, mean, Phi, Qd, gamma, accel, out, new_mean)
    return out, new_mean


#: length of the flat tip-moments vector: mean (3), covariance (9), velocity covariance (9), major, minor
#: variance, major-axis angle, finite flag
TIP_MOMENTS_SIZE = 25


@_jit
def _tip_moments_into(P, mean, J, out):
    f = J.shape[1]
    for a in range(3):
        v = 0.0
        for c in range(f):
            v += J[a, c] * mean[c]
        out[a] = v
    tips = out[3:21].reshape(2, 3, 3)
    JR = np.empty((3, f))
    _project_one(J, P[:f, :f], tips[0], JR)
    _project_one(J, P[f:2 * f, f:2 * f], tips[1], JR)
    major, minor, ang, finite = _principal_one(out[3], out[4], out[7])
    out[21] = major
    out[22] = minor
    out[23] = ang
    out[24] = 1.0 if finite else 0.0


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


@_jit
def spatial_chain(theta, origins, axes, tip_transform, carrier, transforms, masses, inertias):
    """Rigid-body terms of a spatial chain over the base twist and the joints (see core.spatial.chain_kinematics).

    Parameters
    ----------
    theta : (P, n) joint positions, rad.
    origins : (n, 4, 4) each joint's frame in the previous one's; axes : (n, 3) unit axes in the joint frames.
    tip_transform : (4, 4) tip in the last joint's frame.
    carrier : (b,) each body's carrying joint (-1: the root); transforms : (b, 4, 4) inertial frames there.
    masses : (b,); inertias : (b, 3, 3) centroidal, inertial axes.

    Returns
    -------
    M : (P, 6 + n, 6 + n); J : (P, 6, 6 + n) tip [linear; angular]; tip : (P, 4, 4);
    points : (P, n + 1, 3) joint origins and the tip, all in the root frame.
    """
    P, n = theta.shape
    F = 6 + n
    M = np.zeros((P, F, F))
    J = np.zeros((P, 6, F))
    tips = np.empty((P, 4, 4))
    points = np.empty((P, n + 1, 3))
    frames = np.empty((n + 1, 4, 4))
    axes_w = np.empty((n, 3))
    Jv = np.zeros((3, F))
    Jw = np.zeros((3, F))
    Rot = np.zeros((4, 4))
    Rot[3, 3] = 1.0
    for p in range(P):
        T = np.eye(4)
        frames[0] = T
        for j in range(n):
            T = T @ origins[j]
            x, y, z = axes[j, 0], axes[j, 1], axes[j, 2]
            for r in range(3):
                axes_w[j, r] = T[r, 0] * x + T[r, 1] * y + T[r, 2] * z
                points[p, j, r] = T[r, 3]
            c, s = np.cos(theta[p, j]), np.sin(theta[p, j])
            C = 1.0 - c
            Rot[0, 0], Rot[0, 1], Rot[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
            Rot[1, 0], Rot[1, 1], Rot[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
            Rot[2, 0], Rot[2, 1], Rot[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
            T = T @ Rot
            frames[j + 1] = T
        tip = frames[n] @ tip_transform
        tips[p] = tip
        for r in range(3):
            points[p, n, r] = tip[r, 3]
        for k in range(carrier.size + 1):
            if k < carrier.size:
                pose = frames[carrier[k] + 1] @ transforms[k]
                last = carrier[k]
            else:
                pose = tip
                last = n - 1
            px, py, pz = pose[0, 3], pose[1, 3], pose[2, 3]
            Jv[:, :] = 0.0
            Jw[:, :] = 0.0
            for r in range(3):
                Jv[r, r] = 1.0
                Jw[r, 3 + r] = 1.0
            # v + w x p: the angular base columns carry -skew(p)
            Jv[0, 4], Jv[0, 5] = pz, -py
            Jv[1, 3], Jv[1, 5] = -pz, px
            Jv[2, 3], Jv[2, 4] = py, -px
            for j in range(last + 1):
                ax, ay, az = axes_w[j, 0], axes_w[j, 1], axes_w[j, 2]
                dx, dy, dz = px - points[p, j, 0], py - points[p, j, 1], pz - points[p, j, 2]
                Jv[0, 6 + j] = ay * dz - az * dy
                Jv[1, 6 + j] = az * dx - ax * dz
                Jv[2, 6 + j] = ax * dy - ay * dx
                Jw[0, 6 + j], Jw[1, 6 + j], Jw[2, 6 + j] = ax, ay, az
            if k == carrier.size:
                J[p, :3] = Jv
                J[p, 3:] = Jw
                continue
            R = np.ascontiguousarray(pose[:3, :3])
            Iw = R @ inertias[k] @ np.ascontiguousarray(R.T)
            M[p] += masses[k] * (Jv.T @ Jv) + Jw.T @ (Iw @ Jw)
        for a in range(F):
            for b in range(a + 1, F):
                v = 0.5 * (M[p, a, b] + M[p, b, a])
                M[p, a, b] = v
                M[p, b, a] = v
    return M, J, tips, points
