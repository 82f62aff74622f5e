"""A linear system's modal algebra, A = V diag(lam) W (W = V^-1), over a batch (see core.dynamics.modes).

The eigendecomposition itself is LAPACK's (dgeev), or refined from the modes
of a nearby matrix (:func:`refined_modes`: the arm's last pose); these loops
do the rest of a covariance update in a few calls, each over a (P, ...)
batch, with complex lam (P, N), V and W (P, N, N).
"""

from __future__ import annotations

import numpy as np

from .chain import spatial_blocks
from .compiled import jit as _jit
from .moments import _propagate_into
from .records import Linearized, Modes, PoseAtSpeed, SpeedState, StateInputs
from .statespace import state_matrices


@_jit
def _condition_ok(V, W, limit):
    """||V||_1 ||W||_1 below ``limit``, everything finite."""
    n = V.shape[0]
    nv = 0.0
    nw = 0.0
    for j in range(n):
        sv = 0.0
        sw = 0.0
        # |z| as sqrt(re^2 + im^2), not hypot (it overflows only far beyond limit; the gain: docs/fast-paths.md)
        for i in range(n):
            v, w = V[i, j], W[i, j]
            sv += np.sqrt(v.real * v.real + v.imag * v.imag)
            sw += np.sqrt(w.real * w.real + w.imag * w.imag)
        nv = max(nv, sv)
        nw = max(nw, sw)
    cond = nv * nw
    return np.isfinite(cond) and cond < limit


@_jit
def _empty_modes(P, N):
    """Uninitialised lam (P, N), V and W (P, N, N), complex, and ok (P,) for the modes of P systems."""
    return (np.empty((P, N), dtype=np.complex128), np.empty((P, N, N), dtype=np.complex128),
            np.empty((P, N, N), dtype=np.complex128), np.empty(P, dtype=np.bool_))


@_jit
def inverse_modes(V, converged, limit):
    """W = V^-1 of each pose's complex eigenvectors V (P, N, N, as columns: LAPACK dgeev's, as numpy's eig gives
    them) and where the modal form is usable (dgeev ``converged`` and the 1-norm condition of V below ``limit``).
    An exactly singular V (a defective matrix) is not usable, its W NaN."""
    P, N = V.shape[:2]
    W = np.empty((P, N, N), dtype=np.complex128)
    ok = np.empty(P, dtype=np.bool_)
    for p in range(P):
        ok[p] = converged[p]
        if ok[p]:
            try:
                W[p] = np.linalg.inv(V[p])
            except Exception:  # exactly singular (defective): no modal form here
                ok[p] = False
        if ok[p]:
            ok[p] = _condition_ok(V[p], W[p], limit)
        else:
            W[p] = np.nan
    return W, ok


@_jit
def _road_modes_into(mech, A_r, decay, limit, out):
    """One system's modes with its road's (see :func:`road_modes`; ``mech`` its mechanical :class:`Modes`) into
    ``out``'s (zeroed); whether usable."""
    lam_m, V_m, W_m = mech.lam, mech.V, mech.W
    lam, V, W = out.lam, out.V, out.W
    n = lam_m.size
    c = A_r.shape[1]
    G = W_m @ np.ascontiguousarray(A_r).astype(np.complex128)
    for i in range(n):
        g = 1.0 / (lam_m[i] + decay)
        for k in range(c):
            G[i, k] *= g
    VG = V_m @ G
    for i in range(n):
        lam[i] = lam_m[i]
        for j in range(n):
            V[i, j] = V_m[i, j]
            W[i, j] = W_m[i, j]
        for k in range(c):
            V[i, n + k] = -VG[i, k]
            W[i, n + k] = G[i, k]
    for k in range(c):
        lam[n + k] = -decay
        V[n + k, n + k] = 1.0
        W[n + k, n + k] = 1.0
    return _condition_ok(V, W, limit)


@_jit
def road_modes(mech, A, decay, limit):
    """Modes of (P, N, N) A = [[A_m, A_r], [0, -decay I]] from A_m's (``mech``: n of them).

    The road modes are at -decay with vectors [-(A_m + decay)^-1 A_r e_k; e_k]: W = [[W_m, G], [0, I]],
    V = [[V_m, -V_m G], [0, I]], G = W_m A_r / (lam_m + decay). Returns lam, V, W and where usable.
    """
    lam_m, V_m, W_m = mech.lam, mech.V, mech.W
    P, n = lam_m.shape
    N = A.shape[2]
    lam = np.empty((P, N), dtype=np.complex128)
    V = np.zeros((P, N, N), dtype=np.complex128)
    W = np.zeros((P, N, N), dtype=np.complex128)
    ok = np.empty(P, dtype=np.bool_)
    for p in range(P):
        ok[p] = _road_modes_into(Modes(lam_m[p], V_m[p], W_m[p]), A[p, :n, n:], decay, limit,
                                 Modes(lam[p], V[p], W[p]))
    return lam, V, W, ok


@_jit
def _road_correlation(B, q, side_by_side, R, weights):
    """(N, c) X_j = q (sum_k side_by_side_kj B_k + sum_i weights_ij R_i): the state's correlation with each corner's
    road innovation (core.dynamics.spatial.delayed_road_intensity)."""
    return q * (B @ side_by_side + R @ weights)


@_jit
def _delayed_intensity_into(B, q, side_by_side, R, weights, Q):
    """One system's :func:`delayed_intensity` into Q."""
    N, c = B.shape
    X = _road_correlation(B, q, side_by_side, R, weights)
    for a in range(N):
        for b in range(a, N):
            v = 0.0
            for j in range(c):
                v += X[a, j] * B[b, j] + B[a, j] * X[b, j]
            Q[a, b] = v
            Q[b, a] = v


@_jit
def delayed_intensity(B, q, side_by_side, R, weights):
    """Q = X B^T + B X^T with X of :func:`_road_correlation` (core.dynamics.spatial.delayed_road_intensity).

    B : (P, N, c) the corners' innovation columns; R : (P, N, C) the state's responses to the leading corners'
    innovations (core.dynamics.spatial.DelayColumns), entering X with ``weights`` (C, c).
    """
    P, N, c = B.shape
    Q = np.empty((P, N, N))
    for p in range(P):
        _delayed_intensity_into(np.ascontiguousarray(B[p]), q, side_by_side, np.ascontiguousarray(R[p]), weights,
                                Q[p])
    return Q


@_jit
def _modal_road_intensity(W, B, q, side_by_side, R, weights):
    """W Q W^H of one system's :func:`delayed_intensity` Q = X B^T + B X^T (W (N, N)): (W X)(W B)^H + (W B)(W X)^H,
    products with the c columns instead of two N x N ones."""
    X = _road_correlation(B, q, side_by_side, R, weights)
    WX = W @ X.astype(np.complex128)
    WB = W @ B.astype(np.complex128)
    S = WX @ np.ascontiguousarray(np.conj(WB).T)
    S += np.ascontiguousarray(np.conj(S).T)
    return S


@_jit
def modal_road_noise(modes, road, t):
    """(N, N) int_0^t expm(A s) Q expm(A s)^T ds of one system's :func:`delayed_intensity` Q = X B^T + B X^T
    (``road``: :class:`~.records.RoadNoise`), from its :class:`Modes` (lam (1, N), V, W (1, N, N)), without
    forming Q (:func:`_modal_road_intensity`)."""
    lam, V, W = modes.lam, modes.V, modes.W
    N = lam.shape[1]
    out = np.empty((N, N))
    _integrated_into(lam[0], V[0], _modal_road_intensity(W[0], road.B, road.intensity, road.side_by_side,
                                                         road.responses, road.weights), t, out)
    return out


@_jit
def modal_road_step(modes, road, t, P, mean, Phi, gamma, accel):
    """One step of the state covariance and mean (:func:`~mobman_ros.core.kernels.moments.propagate`: Phi P Phi^T
    + Qd, Phi mean + gamma accel) whose Qd is :func:`modal_road_noise`'s, as new arrays."""
    Qd = modal_road_noise(modes, road, t)
    P_out = np.empty_like(P)
    mean_out = np.empty_like(mean)
    _propagate_into(P, mean, Phi, Qd, gamma, accel, P_out, mean_out)
    return P_out, mean_out


@_jit
def _modal_intensity(W, Q):
    """W Q W^H of a real (N, N) Q: the intensity in the modes' coordinates."""
    return W @ Q.astype(np.complex128) @ np.ascontiguousarray(np.conj(W).T)


@_jit
def _pair_at(lam, j):
    """Whether modes j, j + 1 are a pair, as the kernels keep them: the one with Im lam > 0 first, the next its
    conjugate."""
    return lam[j].imag > 0.0 and j + 1 < lam.size


@_jit
def _mode_blocks(lam):
    """The modes' blocks: start (nb,) and size (nb,), 2 for a pair (:func:`_pair_at`), 1 for a real mode; nb."""
    N = lam.size
    start = np.empty(N, dtype=np.int64)
    size = np.empty(N, dtype=np.int64)
    nb = 0
    j = 0
    while j < N:
        start[nb] = j
        size[nb] = 2 if _pair_at(lam, j) else 1
        j += size[nb]
        nb += 1
    return start, size, nb


@_jit
def _real_basis(lam, V):
    """The modes' real basis Vr, V = Vr T: a pair's vectors (:func:`_pair_at`) as Re v, Im v, so
    T = [[1, 1], [i, -i]] on the pair; a real mode's as Re v (T = 1). The N^3 products that follow are then real,
    a quarter of the arithmetic of complex ones."""
    N = lam.size
    Vr = np.empty((N, N))
    j = 0
    while j < N:
        pair = _pair_at(lam, j)
        for i in range(N):
            Vr[i, j] = V[i, j].real
            if pair:
                Vr[i, j + 1] = V[i, j].imag
        j += 2 if pair else 1
    return Vr


@_jit
def _real_rows(lam, W, t):
    """The real rows Z = T diag(e^{lam t}) W (T of :func:`_real_basis`): a pair's 2 Re(e w), -2 Im(e w) (w the row
    of its first mode, e its e^{lam t}), a real mode's Re(e w). At t = 0, Vr's inverse."""
    N = lam.size
    Z = np.empty((N, W.shape[1]))
    j = 0
    while j < N:
        pair = _pair_at(lam, j)
        e = np.exp(lam[j] * t)
        for i in range(W.shape[1]):
            z = e * W[j, i]
            if pair:
                Z[j, i] = 2.0 * z.real
                Z[j + 1, i] = -2.0 * z.imag
            else:
                Z[j, i] = z.real
        j += 2 if pair else 1
    return Z


@_jit
def _real_back_into(lam, V, S, out):
    """out = Re(V S V^H) for a Hermitian S, exactly symmetric: Vr Re(T S T^H) Vr^T (:func:`_real_basis`). S is
    overwritten."""
    N = lam.size
    M = np.empty((N, N))
    j = 0
    while j < N:  # the rows of T S: a pair's (a, b) -> (a + b, i (a - b))
        if _pair_at(lam, j):
            for k in range(N):
                x, y = S[j, k], S[j + 1, k]
                S[j, k], S[j + 1, k] = x + y, 1j * (x - y)
            j += 2
        else:
            j += 1
    j = 0
    while j < N:  # then its columns times T^H: (x, y) -> (x + y, i (y - x))
        if _pair_at(lam, j):
            for i in range(N):
                x, y = S[i, j], S[i, j + 1]
                M[i, j], M[i, j + 1] = (x + y).real, (1j * (y - x)).real
            j += 2
        else:
            for i in range(N):
                M[i, j] = S[i, j].real
            j += 1
    Vr = _real_basis(lam, V)
    X = Vr @ M @ np.ascontiguousarray(Vr.T)
    for i in range(N):
        for k in range(i, N):
            v = 0.5 * (X[i, k] + X[k, i])
            out[i, k] = v
            out[k, i] = v


@_jit
def _lyapunov_into(lam, V, W, Q, out):
    _lyapunov_of_into(lam, V, _modal_intensity(W, Q), out)


@_jit
def _lyapunov_of_into(lam, V, S, out):
    """out = P of A P + P A^T + Q = 0 from Q's intensity in the modes' coordinates S = W Q W^H (overwritten)."""
    N = lam.size
    for i in range(N):  # the divisors are Hermitian, exactly: each pair of entries from one sum
        S[i, i] = -S[i, i] / (lam[i] + np.conj(lam[i]))
        for j in range(i + 1, N):
            z = lam[i] + np.conj(lam[j])
            S[i, j] = -S[i, j] / z
            S[j, i] = -S[j, i] / np.conj(z)
    _real_back_into(lam, V, S, out)


@_jit
def modal_lyapunov(lam, V, W, Q):
    """P of A P + P A^T + Q = 0 for each pose: V [-(W Q W^H)_ij / (lam_i + conj lam_j)] V^H, real symmetric."""
    P, N = lam.shape
    out = np.empty((P, N, N))
    for p in range(P):
        _lyapunov_into(lam[p], V[p], W[p], np.ascontiguousarray(Q[p]), out[p])
    return out


@_jit
def steady_road_state(mech, A, B, decay, q, side_by_side, delays, speed, limit):
    """Stationary state covariance in steady driving at ``speed`` (m/s, > 0) for each pose: the road's modes
    (:func:`road_modes` from ``mech``), the delays' responses expm(A L_i / v) B_k (one per column of ``delays``, a
    :class:`~.records.DelayTerms`), :func:`delayed_intensity` in the modes' coordinates without forming it
    (:func:`_modal_road_intensity`) and :func:`modal_lyapunov` in one pass. Returns P (P, N, N) and where the modal
    form was usable (elsewhere P is not computed)."""
    lam_m, V_m, W_m = mech.lam, mech.V, mech.W
    corner, distance, weights = delays.corner, delays.distance, delays.weights
    P, N, c = B.shape
    E = corner.size
    out = np.zeros((P, N, N))
    ok = np.empty(P, dtype=np.bool_)
    lam = np.empty(N, dtype=np.complex128)
    V = np.empty((N, N), dtype=np.complex128)
    W = np.empty((N, N), dtype=np.complex128)
    gains = np.empty((N, E))
    growth = np.empty(N, dtype=np.complex128)
    column = np.empty((N, 1))
    gain = np.empty((N, 1))
    for p in range(P):
        V[:, :] = 0.0
        W[:, :] = 0.0
        ok[p] = _road_modes_into(Modes(lam_m[p], V_m[p], W_m[p]), A[p, :lam_m.shape[1], lam_m.shape[1]:], decay,
                                 limit, Modes(lam, V, W))
        if not ok[p]:
            continue
        Bp = np.ascontiguousarray(B[p])
        for e in range(E):
            for i in range(N):
                growth[i] = np.exp(lam[i] * (distance[e] / speed))
                column[i, 0] = Bp[i, corner[e]]
            _through_into(V, W, growth, column, gain)
            gains[:, e] = gain[:, 0]
        _lyapunov_of_into(lam, V, _modal_road_intensity(W, Bp, q, side_by_side, gains, weights), out[p])
    return out, ok


@_jit
def _phi1(z, t, growth):
    """(e^{z t} - 1) / z with its limit t at z = 0, ``growth`` = e^{z t}: below |z t| = 1e-4 by its series
    (error under 5e-14 of it), above by the difference (rounding under 1e-12)."""
    zt = z * t
    z2 = z.real * z.real + z.imag * z.imag  # squared moduli, no hypot, and no complex division: N^2 of these a step
    if z2 * t * t < 1e-8:
        return t * (1.0 + zt * (0.5 + zt / 6.0))
    return (growth - 1.0) * np.conj(z) / z2


@_jit
def _transition_into(lam, V, W, t, out):
    """out = Re(V diag(e^{lam t}) W) = Vr T diag(e^{lam t}) W, real products (:func:`_real_basis`,
    :func:`_real_rows`)."""
    out[:, :] = _real_basis(lam, V) @ _real_rows(lam, W, t)


@_jit
def _through_into(V, W, weights, b, out):
    Wb = W @ b.astype(np.complex128)
    for i in range(Wb.shape[0]):
        for c in range(Wb.shape[1]):
            Wb[i, c] *= weights[i]
    out[:, :] = (V @ Wb).real


@_jit
def modal_transition(lam, V, W, t):
    """(P, N, N) expm(A t) = Re(V diag(e^{lam t}) W)."""
    P, N = lam.shape
    out = np.empty((P, N, N))
    for p in range(P):
        _transition_into(lam[p], V[p], W[p], t, out[p])
    return out


@_jit
def modal_response(lam, V, W, t, b):
    """(P, N, k) expm(A t) b = Re(V diag(e^{lam t}) W b) for real (P, N, k) b."""
    P, N, k = b.shape
    out = np.empty((P, N, k))
    for p in range(P):
        _through_into(V[p], W[p], np.exp(lam[p] * t), np.ascontiguousarray(b[p]), out[p])
    return out


@_jit
def modal_discretize(lam, V, W, t, b):
    """expm(A t) (P, N, N) and the zero-order-hold input int_0^t expm(A s) ds b (P, N, k) for real (P, N, k) b."""
    P, N, k = b.shape
    Phi = np.empty((P, N, N))
    gamma = np.empty((P, N, k))
    weights = np.empty(N, dtype=np.complex128)
    for p in range(P):
        _transition_into(lam[p], V[p], W[p], t, Phi[p])
        for i in range(N):
            weights[i] = _phi1(lam[p, i], t, np.exp(lam[p, i] * t))
        _through_into(V[p], W[p], weights, np.ascontiguousarray(b[p]), gamma[p])
    return Phi, gamma


@_jit
def modal_noise(lam, V, W, Q, t):
    """(P, N, N) int_0^t expm(A s) Q expm(A s)^T ds = V [(W Q W^H)_ij phi1(lam_i + conj lam_j, t)] V^H, real
    symmetric."""
    P, N = lam.shape
    out = np.empty((P, N, N))
    for p in range(P):
        _integrated_into(lam[p], V[p], _modal_intensity(W[p], np.ascontiguousarray(Q[p])), t, out[p])
    return out


@_jit
def _integrated_into(lam, V, S, t, out):
    """out = V [S_ij phi1(lam_i + conj lam_j, t)] V^H, real symmetric, for the intensity S = W Q W^H in the modes'
    coordinates (S is overwritten)."""
    N = lam.size
    e = np.exp(lam * t)
    for i in range(N):  # the weights are Hermitian, exactly: each pair of entries from one evaluation
        S[i, i] *= _phi1(lam[i] + np.conj(lam[i]), t, e[i] * np.conj(e[i]))
        for j in range(i + 1, N):
            w = _phi1(lam[i] + np.conj(lam[j]), t, e[i] * np.conj(e[j]))
            S[i, j] *= w
            S[j, i] *= np.conj(w)
    _real_back_into(lam, V, S, out)


@_jit
def fastest_felt_rate(lam, V, W, B, J):
    """max_k |lam_k| sqrt(s_k) for one system's modes (core.dynamics.modes.mechanical_rate): s_k is mode k's tip
    amplitude, max_w |(W B)_kw| ||J V_k||, over the largest mode's. B : (N, w) real inputs; J : (r, f) tip rows on
    the first f states."""
    N = lam.size
    r, f = J.shape
    WB = W @ np.ascontiguousarray(B).astype(np.complex128)
    JV = J.astype(np.complex128) @ np.ascontiguousarray(V[:f, :])
    amplitude = np.empty(N)
    for k in range(N):
        a = 0.0
        for w in range(WB.shape[1]):
            a = max(a, abs(WB[k, w]))
        n2 = 0.0
        for i in range(r):
            n2 += abs(JV[i, k]) ** 2
        amplitude[k] = a * np.sqrt(n2)
    top = amplitude.max()
    rate = 0.0
    for k in range(N):
        share = amplitude[k] / top if top > 0.0 else 1.0
        rate = max(rate, abs(lam[k]) * np.sqrt(share))
    return rate


@_jit
def _block_modes(T, start, size, nb, mu, S, Sinv):
    """The eigenvalues ``mu`` and eigenvector matrices ``S`` (``Sinv`` its inverse) of T's diagonal blocks, a
    pair's eigenvalue with Im > 0 first; False if a pair's eigenvalues are real."""
    for b in range(nb):
        j = start[b]
        if size[b] == 1:
            mu[b, 0] = T[j, j]
            S[b, 0, 0] = 1.0
            Sinv[b, 0, 0] = 1.0
            continue
        a, bb, c, d = T[j, j], T[j, j + 1], T[j + 1, j], T[j + 1, j + 1]
        disc = 0.25 * (a - d) ** 2 + bb * c
        if disc >= 0.0:
            return False
        m = 0.5 * (a + d) + 1j * np.sqrt(-disc)
        if abs(bb) >= abs(c):  # (D - m) s = 0, from the row that is not (nearly) zero
            s0, s1 = bb + 0j, m - a
        else:
            s0, s1 = m - d, c + 0j
        det = s0 * np.conj(s1) - np.conj(s0) * s1
        S[b, 0, 0], S[b, 0, 1], S[b, 1, 0], S[b, 1, 1] = s0, np.conj(s0), s1, np.conj(s1)
        Sinv[b, 0, 0], Sinv[b, 0, 1] = np.conj(s1) / det, -np.conj(s0) / det
        Sinv[b, 1, 0], Sinv[b, 1, 1] = -s1 / det, s0 / det
        mu[b, 0], mu[b, 1] = m, np.conj(m)
    return True


@_jit
def _blocks_left(X, T, start, size, nb, out):
    """out = X T for X block diagonal (X[b]: block b's 1 x 1 or 2 x 2); T X is its transpose's, with X[b]^T."""
    N = T.shape[1]
    for b in range(nb):
        r = start[b]
        if size[b] == 1:
            for i in range(N):
                out[r, i] = X[b, 0, 0] * T[r, i]
        else:
            for i in range(N):
                t0, t1 = T[r, i], T[r + 1, i]
                out[r, i] = X[b, 0, 0] * t0 + X[b, 0, 1] * t1
                out[r + 1, i] = X[b, 1, 0] * t0 + X[b, 1, 1] * t1


@_jit
def _over_gap(t, gap):
    """t / gap, or NaN where |t| > |gap| / 4; 0 for t = gap = 0 (equal modes not coupled at all: identical joints
    apart, nothing to remove). Squared moduli and t conj(gap) / |gap|^2: no square roots, no complex division."""
    gap2 = gap.real * gap.real + gap.imag * gap.imag
    if not t.real * t.real + t.imag * t.imag <= 0.0625 * gap2:
        return complex(np.nan, 0.0)
    return t * np.conj(gap) / gap2 if gap2 != 0.0 else 0j


@_jit
def _refine_into(A, seed, settings, out):
    """One system's :func:`refined_modes` from its ``seed`` :class:`Modes` into ``out``'s; whether it converged to
    usable modes."""
    lam0, V0, W0 = seed.lam, seed.V, seed.W
    lam, V, W = out.lam, out.V, out.W
    limit, tol, max_iter = settings.cond_limit, settings.tolerance, settings.max_steps
    N = lam0.size
    start, size, nb = _mode_blocks(lam0)
    Vr = _real_basis(lam0, V0)  # the seed's real basis, and its inverse from the complex rows
    Wr = _real_rows(lam0, W0, 0.0)
    E = np.zeros((N, N))
    mu = np.zeros((nb, 2), dtype=np.complex128)
    S = np.zeros((nb, 2, 2), dtype=np.complex128)
    Sinv = np.zeros((nb, 2, 2), dtype=np.complex128)
    R = np.empty((N, N), dtype=np.complex128)
    Tt = np.empty((N, N), dtype=np.complex128)
    converged = False
    for _ in range(max_iter):
        T = Wr @ (A @ Vr)
        if not _block_modes(T, start, size, nb, mu, S, Sinv):  # a pair's eigenvalues turned real
            return False
        scale = 0.0
        for b in range(nb):
            scale = max(scale, abs(mu[b, 0]))
        # the coupling in the blocks' eigenvectors, Tt = Sinv T S (S block diagonal), over the eigenvalues' gaps
        _blocks_left(Sinv, T.astype(np.complex128), start, size, nb, R)
        _blocks_left(S.transpose((0, 2, 1)), R.T, start, size, nb, Tt.T)
        coupling = 0.0
        for I in range(nb):
            r, p = start[I], size[I]
            for J in range(nb):
                c, q = start[J], size[J]
                for a in range(p):
                    for b in range(q):
                        if I == J:
                            Tt[r + a, c + b] = 0.0
                            continue
                        coupling = max(coupling, abs(T[r + a, c + b]))
                        x = _over_gap(Tt[r + a, c + b], mu[J, b] - mu[I, a])
                        if not np.isfinite(x.real):  # far from the seed's modes, or modes meet
                            return False
                        Tt[r + a, c + b] = x
        # E = S Et Sinv solves T_II E_IJ - E_IJ T_JJ = -T_IJ for every pair of blocks (real)
        _blocks_left(S, Tt, start, size, nb, R)
        _blocks_left(Sinv.transpose((0, 2, 1)), R.T, start, size, nb, Tt.T)
        largest = 0.0
        for i in range(N):
            for k in range(N):
                E[i, k] = Tt[i, k].real
                largest = max(largest, abs(E[i, k]))
        Vr = Vr + Vr @ E
        try:
            Wr[:, :] = np.linalg.inv(Vr)  # kept C-ordered: one array layout for the products
        except Exception:
            return False
        if coupling * largest <= tol * scale:  # what the step leaves is second order in it
            converged = True
            break
    if not converged:
        return False
    for b in range(nb):  # back to complex modes, each vector of unit length (as LAPACK's)
        j, p = start[b], size[b]
        for a in range(p):
            lam[j + a] = mu[b, a]
        norm = 0.0
        for i in range(N):
            v = 0j
            for k in range(p):
                v += Vr[i, j + k] * S[b, k, 0]
            V[i, j] = v
            norm += v.real * v.real + v.imag * v.imag
        norm = np.sqrt(norm)
        for i in range(N):
            w = 0j
            for k in range(p):
                w += Sinv[b, 0, k] * Wr[j + k, i]
            V[i, j] /= norm
            W[j, i] = w * norm
            if p == 2:
                V[i, j + 1] = np.conj(V[i, j])
                W[j + 1, i] = np.conj(W[j, i])
    return _condition_ok(V, W, limit)


@_jit
def refined_modes(A, seed, settings):
    """Modes of real (P, N, N) A refined from the modes of a nearby matrix (``seed``, lam0, V0, W0 as
    LAPACK's dgeev gives them: a pair's vectors side by side, the one with Im lam > 0 first), in real
    arithmetic; ``settings`` a :class:`~.records.RefineSettings`.

    Newton's iteration for the block diagonalisation: with T = V^-1 A V in the real basis of the seed's modes,
    each step removes the first-order coupling of T's diagonal blocks (a 1 x 1 per real mode, 2 x 2 per pair: the
    Sylvester equations T_II E_IJ - E_IJ T_JJ = -T_IJ, solved in the blocks' own eigenvectors) and re-inverts V,
    so the coupling falls quadratically. It stops when what is left after a step, estimated as the coupling times
    the step's largest correction, is below ``tol`` of the largest |eigenvalue| (LAPACK's dgeev's backward error
    is of the order of tol ~ 1e-15). Returns lam, V, W in the seed's layout and, per system, whether it converged
    within ``max_iter`` steps to usable modes (the condition of V below ``limit``): False where the matrix is too far from the seed's, where two
    modes meet, or where a pair's eigenvalues turn real; there the caller decomposes afresh.
    """
    lam0, V0, W0 = seed.lam, seed.V, seed.W
    P, N = lam0.shape
    lam, V, W, ok = _empty_modes(P, N)
    for p in range(P):
        ok[p] = _refine_into(np.ascontiguousarray(A[p]), Modes(lam0[p], V0[p], W0[p]), settings,
                             Modes(lam[p], V[p], W[p]))
    return lam, V, W, ok


@_jit
def state_at_speed(inputs, seed, refine, J, settings):
    """One pose's state at a speed in one call: :func:`state_matrices` of ``inputs`` (P = 1), the modes of its
    mechanical block A_m (n = 2f states: the state matrix of
    :func:`~mobman_ros.core.kernels.chain.spatial_linearize`) refined from ``seed`` by :func:`refined_modes` if
    ``refine``, else the seed's, the state's modes by :func:`road_modes`, and the mechanical modes'
    :func:`fastest_felt_rate` over B's mechanical rows and ``J``'s (r, f) tip rows.

    Returns a :class:`~.records.SpeedState` of the one pose's arrays themselves (unbatched); where the
    refinement does not converge, the rest is not computed (the mechanical modes in its place).
    """
    A, B, accel = state_matrices(inputs)
    n = seed.lam.shape[1]
    if refine:
        lam_m, V_m, W_m, converged = refined_modes(np.ascontiguousarray(A[:, :n, :n]), seed, settings)
        mech = Modes(lam_m[0], V_m[0], W_m[0])
        if not converged[0]:
            return SpeedState(A[0], B[0], accel[0], mech, False, mech, False, 0.0)
        lam, V, W, usable = road_modes(Modes(lam_m, V_m, W_m), A, inputs.decay, settings.cond_limit)
    else:
        mech = Modes(seed.lam[0], seed.V[0], seed.W[0])
        lam, V, W, usable = road_modes(seed, A, inputs.decay, settings.cond_limit)
    rate = fastest_felt_rate(mech.lam, mech.V, mech.W, np.ascontiguousarray(B[0, :n]), J)
    return SpeedState(A[0], B[0], accel[0], mech, True, Modes(lam[0], V[0], W[0]), usable[0], rate)


@_jit
def pose_at_speed(theta, terms, road_k, road_c, decay, wheeled, seed, settings):
    """One pose's :func:`~mobman_ros.core.kernels.chain.spatial_linearize` (theta (1, n), ``terms`` as there) and
    its :func:`state_at_speed` (the road's inputs and decay; the mechanical modes refined from ``seed``; a shaken
    base's base inputs unless ``wheeled``) in one call: a :class:`~.records.PoseAtSpeed` (its linearisation's
    mechanical matrix the state matrix's block, one solve with D for both; the state not computed where the
    status is not 0)."""
    blocks = spatial_blocks(theta, terms)
    D, fwd, base = blocks.mass, blocks.forward_accel_input, blocks.base_accel_inputs
    if blocks.status != 0:
        none = np.empty(0, dtype=np.complex128)
        complex2 = np.empty((0, 0), dtype=np.complex128)
        empty = Modes(none, complex2, complex2)
        return PoseAtSpeed(blocks, SpeedState(np.empty((0, 0)), np.empty((0, 0)), np.empty(0), empty, False, empty,
                                              False, 0.0))
    mech = base[:, :, :0] if wheeled else base[:, :, :]
    state = state_at_speed(StateInputs(D, terms.stiffness, terms.damping, road_k, road_c, decay, mech, fwd), seed,
                           True, np.ascontiguousarray(blocks.tip_jacobian[0, :3]), settings)
    n = seed.lam.shape[1]
    linearized = Linearized(D, np.ascontiguousarray(state.A[None, :n, :n]), fwd, base, blocks.tip_jacobian,
                            blocks.tip_jacobian_body, blocks.tip_pose, blocks.points, blocks.status)
    return PoseAtSpeed(linearized, state)


@_jit
def slowest_decay(lam):
    """(P,) max_k Re lam_k / max_k |lam_k| over each system's eigenvalues (P, N): >= 0 where one does not decay."""
    P, N = lam.shape
    out = np.empty(P)
    for p in range(P):
        scale = 1e-300
        for k in range(N):
            scale = max(scale, abs(lam[p, k]))
        worst = -np.inf
        for k in range(N):
            worst = max(worst, lam[p, k].real / scale)
        out[p] = worst
    return out
