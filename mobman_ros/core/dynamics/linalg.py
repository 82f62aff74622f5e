"""Small dense primitives: matrix exponentials, Van Loan integrals, stability and definiteness checks.

Kept free of model knowledge so each is tested alone.
"""

from __future__ import annotations

import math

import numpy as np

from .. import kernels
from ..errors import NoStationaryCovarianceError, NumericalError

SINGULAR_LYAPUNOV = "the Lyapunov operator is singular: a mode is undamped, so no stationary covariance exists"


def damping_is_definite(C: np.ndarray) -> bool:
    """True when C is positive definite: with D and K positive definite every mode is then damped.

    (The energy strictly decreases for any motion, so the mechanical system is
    asymptotically stable; the road states are decoupled and decay at
    alpha |v|.) Saves the batched eigenvalue check in sweeps.
    """
    C = np.asarray(C, dtype=float)
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return False
    return True


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential of one (n, n) or a batch (..., n, n) of matrices (compiled Pade 13)."""
    A = np.asarray(A, dtype=float)
    try:
        if A.ndim == 2:
            return kernels.expm(np.ascontiguousarray(A))
        n = A.shape[-1]
        return kernels.expm_batched(np.ascontiguousarray(A).reshape(-1, n, n)).reshape(A.shape)
    except np.linalg.LinAlgError as err:  # non-finite entries
        raise NumericalError(f"matrix exponential: {err}") from err


def van_loan(A: np.ndarray, Q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of dx = A x dt + noise of intensity Q over dt.

    Returns
    -------
    Phi : expm(A dt)
    Qd : int_0^dt expm(A s) Q expm(A s)^T ds
    """
    Phi, Qd, _ = van_loan_with_input(A, Q, np.zeros(np.shape(A)[0]), dt)
    return Phi, Qd


def van_loan_with_input(A: np.ndarray, Q: np.ndarray, b: np.ndarray,
                        dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, Qd of :func:`van_loan` and the zero-order-hold input column Gamma, from one expm.

    The constant input is carried as an extra state with zero dynamics, so
    the covariance step and the mean step share their matrix exponential.
    Van Loan's block holds expm(-A dt), which grows with the modes' decay,
    up to e^(-trace(A) dt), and Qd is computed through it: a step whose
    bound exceeds :data:`VAN_LOAN_GROWTH` is made of two halves, exactly,
    Qd(2h) = Phi(h) Qd(h) Phi(h)^T + Qd(h).
    """
    def arr(x):
        return np.ascontiguousarray(x, dtype=float)

    A, Q, b = arr(A), arr(Q), arr(b)
    if -float(np.trace(A)) * dt > _LOG_GROWTH:
        Phi, Qd, gamma = van_loan_with_input(A, Q, b, 0.5 * float(dt))
        return Phi @ Phi, Phi @ Qd @ Phi.T + Qd, Phi @ gamma + gamma
    try:
        return kernels.van_loan(A, Q, b, float(dt))
    except np.linalg.LinAlgError as err:  # non-finite entries
        raise NumericalError(f"step discretisation: {err}") from err


#: largest growth of expm(-A dt) accepted in one Van Loan exponential (3 of 16 digits)
VAN_LOAN_GROWTH = 1e3
_LOG_GROWTH = math.log(VAN_LOAN_GROWTH)


def discretize_input(A: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = expm(A dt) and Gamma = int_0^dt expm(A s) ds @ b (zero-order-hold input).

    Valid for singular A (the road states at rest), unlike A^-1 (Phi - I) b.
    Gamma has the shape of ``b``: (n,) or (n, k).
    """
    n = A.shape[0]
    b = np.asarray(b, dtype=float)
    cols = b.reshape(n, -1)
    F = np.zeros((n + cols.shape[1], n + cols.shape[1]))
    F[:n, :n] = A
    F[:n, n:] = cols
    E = expm(F * dt)
    # contiguous copies: the compiled step kernels take C-ordered arrays
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:]).reshape(b.shape)


def check_hurwitz(A: np.ndarray, what: str = "the model") -> None:
    """Raise :class:`NoStationaryCovarianceError` unless every A in the batch is stable."""
    check_eigenvalues(np.linalg.eigvals(A), what)


def check_eigenvalues(eig: np.ndarray, what: str = "the model") -> None:
    """Raise :class:`NoStationaryCovarianceError` unless every eigenvalue of the (..., n) batch decays."""
    eig = np.asarray(eig)
    # compiled: numpy's six calls on a few eigenvalues cost more than the arithmetic (docs/fast-paths.md)
    worst = kernels.slowest_decay(np.ascontiguousarray(eig.reshape(-1, eig.shape[-1]), dtype=complex))
    # max of a list, not worst.max(), and count_nonzero for ok in spatial_stationary_covariance: numpy reductions on a
    # pose's few values cost a UR5e full car's stationary update 3 %
    if max(worst.tolist()) > -1e-10:
        idx = np.unravel_index(int(np.argmax(worst)), eig.shape[:-1])
        ev = eig[idx]
        bad = ev[np.argmax(ev.real)]
        raise NoStationaryCovarianceError(
            f"{what} has an undamped or unstable mode (eigenvalue {bad.real:.3g}{bad.imag:+.3g}j 1/s, "
            f"{abs(bad.imag) / (2 * np.pi):.3g} Hz): no stationary covariance exists; "
            "add damping or use the transient propagator")


def semidefinite(*covariances: np.ndarray, rel_margin: float = 1e-9) -> bool:
    """Whether symmetric (n, n) covariances are finite and positive semi-definite to rounding: each one's smallest
    eigenvalue at least -rel_margin times the largest variance among them all. Give together the projections of
    one larger covariance (a tip's pose and velocity blocks of one state covariance): they round at its scale,
    and a block that is zero up to rounding (a vehicle at rest's velocities) is "indefinite" on its own tiny one."""
    stack = np.array(covariances, dtype=float)
    if stack.ndim != 3 or stack.shape[1] != stack.shape[2]:
        raise ValueError(f"expected square covariances of one size, got shape {stack.shape[1:]}")
    return bool(kernels.semidefinite_to(stack, float(rel_margin)))
