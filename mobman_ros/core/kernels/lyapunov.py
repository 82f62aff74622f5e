"""The direct Lyapunov solve over the symmetric unknowns (small systems), and projections of state covariances onto
the tip."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit
from .records import Projections
from .statespace import state_matrices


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
def matmul_into(A, B, out):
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
def project_into(J, R, out, JR):
    """out = J R J^T for one (k, f) J and (f, f) R, symmetrised, diagonal clipped at 0; JR is scratch (k, f)."""
    k, f = J.shape
    matmul_into(J, R, JR)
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
        project_into(J[p], R[p], out[p], JR)
    return out


@_jit
def project_state(P, f, J, Jb):
    """Joint blocks of a (P, N, N) state covariance and their tip projections (:class:`~.records.Projections`)."""
    Rqq = np.ascontiguousarray(P[:, :f, :f])
    Rvv = np.ascontiguousarray(P[:, f:2 * f, f:2 * f])
    return Projections(Rqq, Rvv, project_covariance(J, Rqq), project_covariance(J, Rvv), project_covariance(Jb, Rqq),
                       project_covariance(Jb, Rvv))


@_jit
def direct_stationary(inputs, W):
    """The stationary state covariance of the systems of :class:`~.records.StateInputs` under white noise of
    intensity Q = B W B^T ((w, w) ``W`` over the noise inputs), by :func:`lyapunov`: one call for a small state."""
    A, B, _ = state_matrices(inputs)
    P, N, _ = B.shape
    Q = np.empty((P, N, N))
    for p in range(P):
        Q[p] = (B[p] @ W) @ np.ascontiguousarray(B[p].T)
    return lyapunov(A, Q)
