"""Rigid-body terms of a chain: mass matrices, tip Jacobians, the free coordinates."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit
from .records import Linearized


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
def spatial_linearize(theta, terms):
    """:func:`spatial_chain`, moved to the body, and the free coordinates' blocks (see core.dynamics.spatial).

    Parameters
    ----------
    theta : (P, n) joint positions.
    terms : the chain's and the model's pose-free arrays (:class:`~.records.ChainTerms`).

    Returns
    -------
    :class:`~.records.Linearized`: D (P, f, f) exactly symmetric; the state matrix of [q, qd],
    [[0, I], -D^-1 [K, C]] (zeros unless the status is 0); fwd (P, f) -M_f,vx; base (P, f, 6) -M_f,base;
    J, J_body (P, 6, f) tip [displacement; rotation] per free coordinate (J_body without the body's columns);
    tip (P, 4, 4); points (P, n + 1, 3) in the body (or root) frame; status 0, or LINEARIZE_NOT_FINITE if a
    pose's theta is not finite, else LINEARIZE_SINGULAR if a pose's D is not positive definite (one number, not
    a (P,) array to reduce: a numpy reduction costs more than these checks on a pose).
    """
    lin = spatial_blocks(theta, terms)
    D = lin.mass
    P, f = D.shape[:2]
    A = np.zeros((P, 2 * f, 2 * f))
    if lin.status == 0:
        KC = np.empty((f, 2 * f))
        KC[:, :f] = terms.stiffness
        KC[:, f:] = terms.damping
        for p in range(P):
            X = np.linalg.solve(D[p], KC)
            for a in range(f):
                A[p, a, f + a] = 1.0
                for b in range(2 * f):
                    A[p, f + a, b] = -X[a, b]
    return Linearized(D, A, lin.forward_accel_input, lin.base_accel_inputs, lin.tip_jacobian, lin.tip_jacobian_body,
                      lin.tip_pose, lin.points, lin.status)


@_jit
def spatial_blocks(theta, terms):
    """:func:`spatial_linearize` without the state matrix (an empty (P, 0, 0) in its place), D checked positive
    definite."""
    free, n_body, twist_map, mount = terms.free, terms.n_body, terms.twist_map, terms.mount
    status = 0
    for p in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not np.isfinite(theta[p, i]):
                status = LINEARIZE_NOT_FINITE
    M, Jc, tips, pts = spatial_chain(theta, terms.origins, terms.axes, terms.tip_transform, terms.carrier,
                                     terms.transforms, terms.masses, terms.inertias)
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
        Mv[:6, :6] += terms.body_inertia
        Jv = terms.mount_rotation @ Jc[p] @ twist_map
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
    return Linearized(D, np.zeros((P, 0, 0)), fwd, base, J, J_body, tip, points, status)
