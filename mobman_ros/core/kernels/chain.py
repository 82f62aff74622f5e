"""Rigid-body terms of planar and spatial chains: mass matrices, tip Jacobians, the free coordinates."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit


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
def _compose(A, B, out):
    """out = A @ B for 4 x 4 homogeneous transforms (plain loops: a BLAS call costs more at this size)."""
    for r in range(3):
        for c in range(4):
            v = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
            out[r, c] = v + A[r, 3] if c == 3 else v
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@_jit
def spatial_chain(theta, origins, axes, tip_transform, carrier, transforms, masses, inertias):
    """Rigid-body terms of a spatial chain over the base twist and the joints (see core.dynamics.spatial.chain_kinematics).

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
    T = np.empty((4, 4))
    pose = np.empty((4, 4))
    Iw = np.empty((3, 3))
    IJ = np.empty((3, F))
    for p in range(P):
        frames[0] = np.eye(4)
        for j in range(n):
            _compose(frames[j], origins[j], T)
            x, y, z = axes[j, 0], axes[j, 1], axes[j, 2]
            for r in range(3):
                axes_w[j, r] = T[r, 0] * x + T[r, 1] * y + T[r, 2] * z
                points[p, j, r] = T[r, 3]
            c, s = np.cos(theta[p, j]), np.sin(theta[p, j])
            C = 1.0 - c
            Rot[0, 0], Rot[0, 1], Rot[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
            Rot[1, 0], Rot[1, 1], Rot[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
            Rot[2, 0], Rot[2, 1], Rot[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
            _compose(T, Rot, frames[j + 1])
        _compose(frames[n], tip_transform, tips[p])
        for r in range(3):
            points[p, n, r] = tips[p, r, 3]
        for k in range(carrier.size + 1):
            if k < carrier.size:
                _compose(frames[carrier[k] + 1], transforms[k], pose)
                last = carrier[k]
            else:
                pose[:, :] = tips[p]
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
            # Iw = R I R^T (world axes), then M += m Jv^T Jv + Jw^T Iw Jw over the columns that move the body
            for a in range(3):
                for b in range(3):
                    v = 0.0
                    for u in range(3):
                        for w in range(3):
                            v += pose[a, u] * inertias[k, u, w] * pose[b, w]
                    Iw[a, b] = v
            cols = 7 + last
            for a in range(3):
                for c2 in range(cols):
                    IJ[a, c2] = Iw[a, 0] * Jw[0, c2] + Iw[a, 1] * Jw[1, c2] + Iw[a, 2] * Jw[2, c2]
            m = masses[k]
            for a in range(cols):
                for b in range(a, cols):
                    v = m * (Jv[0, a] * Jv[0, b] + Jv[1, a] * Jv[1, b] + Jv[2, a] * Jv[2, b])
                    v += Jw[0, a] * IJ[0, b] + Jw[1, a] * IJ[1, b] + Jw[2, a] * IJ[2, b]
                    M[p, a, b] += v
        for a in range(F):
            for b in range(a + 1, F):
                M[p, b, a] = M[p, a, b]
    return M, J, tips, points


#: kernels.spatial_linearize's status: some pose's joint positions are not finite
LINEARIZE_NOT_FINITE = 1
#: ... else some pose's mass matrix of the free coordinates is not positive definite
LINEARIZE_SINGULAR = 2


@_jit
def spatial_linearize(theta, origins, axes, tip_transform, carrier, transforms, masses, inertias, twist_map,
                      body_inertia, rotation, mount, free, n_body, K, C):
    """:func:`spatial_chain`, moved to the body, and the free coordinates' blocks (see core.dynamics.spatial).

    Parameters
    ----------
    theta ... inertias : as :func:`spatial_chain`.
    twist_map : (6 + n, 6 + n) body CG twist and joints -> root twist and joints (identity: a shaken base).
    body_inertia : (6, 6) the body's own over its CG twist (zeros: a shaken base).
    rotation : (6, 6) the mount's rotation on [linear; angular] rows; mount : (4, 4) root in the body frame.
    free : (f,) columns of the free coordinates among [base twist (6), joints (n)]; n_body : how many are the body's.
    K, C : (f, f) stiffness and damping.

    Returns
    -------
    D : (P, f, f) mass (exactly symmetric); A : (P, 2f, 2f) the state matrix of [q, qd], [[0, I], -D^-1 [K, C]]
    (zeros unless the status is 0); fwd : (P, f) -M_f,vx; base : (P, f, 6) -M_f,base;
    J, J_body : (P, 6, f) tip [displacement; rotation] per free coordinate (J_body without the body's columns);
    tip : (P, 4, 4); points : (P, n + 1, 3) in the body (or root) frame; status : 0, or LINEARIZE_NOT_FINITE
    if a pose's theta is not finite, else LINEARIZE_SINGULAR if a pose's D is not positive definite (one number,
    not a (P,) array to reduce: a numpy reduction costs more than these checks on a pose).
    """
    D, fwd, base, J, J_body, tip, points, status = spatial_blocks(
        theta, origins, axes, tip_transform, carrier, transforms, masses, inertias, twist_map, body_inertia, rotation,
        mount, free, n_body)
    P, f = D.shape[:2]
    A = np.zeros((P, 2 * f, 2 * f))
    if status != 0:
        return D, A, fwd, base, J, J_body, tip, points, status
    KC = np.empty((f, 2 * f))
    KC[:, :f] = K
    KC[:, f:] = C
    for p in range(P):
        X = np.linalg.solve(D[p], KC)
        for a in range(f):
            A[p, a, f + a] = 1.0
            for b in range(2 * f):
                A[p, f + a, b] = -X[a, b]
    return D, A, fwd, base, J, J_body, tip, points, status


@_jit
def spatial_blocks(theta, origins, axes, tip_transform, carrier, transforms, masses, inertias, twist_map, body_inertia,
                   rotation, mount, free, n_body):
    """:func:`spatial_linearize` without the state matrix: D, fwd, base, J, J_body, tip, points, status as there
    (D checked positive definite)."""
    status = 0
    for p in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not np.isfinite(theta[p, i]):
                status = LINEARIZE_NOT_FINITE
    M, Jc, tips, pts = spatial_chain(theta, origins, axes, tip_transform, carrier, transforms, masses, inertias)
    P = M.shape[0]
    f = free.size
    D = np.empty((P, f, f))
    fwd = np.empty((P, f))
    base = np.empty((P, f, 6))
    J = np.empty((P, 6, f))
    J_body = np.empty((P, 6, f))
    tip = np.empty((P, 4, 4))
    points = np.empty(pts.shape)
    T_t = np.ascontiguousarray(twist_map.T)
    R = np.ascontiguousarray(mount[:3, :3])
    for p in range(P):
        Mv = T_t @ M[p] @ twist_map
        Mv[:6, :6] += body_inertia
        Jv = rotation @ Jc[p] @ twist_map
        tip[p] = mount @ tips[p]
        for i in range(pts.shape[1]):
            for r in range(3):
                v = mount[r, 3]
                for c in range(3):
                    v += R[r, c] * pts[p, i, c]
                points[p, i, r] = v
        for a in range(f):
            for b in range(f):
                D[p, a, b] = 0.5 * (Mv[free[a], free[b]] + Mv[free[b], free[a]])
            fwd[p, a] = -Mv[free[a], 0]
            for b in range(6):
                base[p, a, b] = -Mv[free[a], b]
                J[p, b, a] = Jv[b, free[a]]
                J_body[p, b, a] = Jv[b, free[a]] if a >= n_body else 0.0
        if status == LINEARIZE_NOT_FINITE:
            continue
        if not _is_positive_definite(D[p], 1e-12):
            status = LINEARIZE_SINGULAR
    return D, fwd, base, J, J_body, tip, points, status
