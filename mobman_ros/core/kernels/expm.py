"""Matrix exponential (Pade 13, scaling and squaring) and the Van Loan discretisation."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit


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
