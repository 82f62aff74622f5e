"""A linear system's exponentials, Van Loan integrals and Lyapunov solution, from its modes or dense.

For A = V diag(lam) W (W = V^-1), everything the covariance needs follows
from one eigendecomposition, in O(N^3) and batched over leading axes:

* expm(A t) = V diag(e^{lam t}) W;
* int_0^t expm(A s) ds b = V (phi1(lam, t) W b), phi1(z, t) = (e^{z t} - 1) / z;
* int_0^t expm(A s) Q expm(A s)^T ds = V [(W Q W^H)_ij phi1(lam_i + conj lam_j, t)] V^H;
* A P + P A^T + Q = 0: P = V [-(W Q W^H)_ij / (lam_i + conj lam_j)] V^H.

A wheeled model's state matrix is block triangular, [[A_m, A_r], [0, -d I]]
(mechanical states, then the road heights decaying at d = alpha |v|): its
modes are the mechanical ones, which depend on the pose only, and c road
modes at -d with vectors [-(A_m + d)^-1 A_r e_k; e_k] in closed form, so a
new speed costs O(N^2 c), not an eigendecomposition
(:func:`~mobman_ros.core.kernels.modal.road_modes`, in the one pass of
:func:`~mobman_ros.core.dynamics.spatial.state_at_speed`).

The modal form is only as good as its eigenvectors: a (nearly) defective
matrix (a critically damped mode) or a road decay that meets a real
mechanical eigenvalue makes V ill-conditioned, and :func:`mechanical_modes`
and the road's modes say so (their usable flag False there);
callers then use :class:`DenseDynamics` (Pade exponentials and
Bartels-Stewart), which needs no eigenvectors.

At the next pose of a moving arm the mechanical modes are refined from the
last pose's (Newton's iteration, a few real matrix products) instead of
decomposed afresh; where that does not converge (a far pose, modes that
meet), LAPACK decomposes afresh.

The algebra after the eigendecomposition is compiled (:mod:`~mobman_ros.core.kernels.modal`); its gain over
the dense operations: docs/fast-paths.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..kernels.records import Modes, RefineSettings
from ..errors import NoStationaryCovarianceError, NumericalError
from .linalg import check_eigenvalues, check_hurwitz, discretize_input, expm, van_loan, van_loan_with_input

#: largest 1-norm condition number of the eigenvectors accepted for the modal form (10 digits of 16 left)
COND_LIMIT = 1e6

#: refinement from a nearby matrix's modes: stop when what a step leaves is below this fraction of the largest
#: mode (the exponentials then agree with dgeev's to ~2e-12 along a UR5e full car's panning), after at most this
#: many steps
REFINE_TOLERANCE = 1e-11
REFINE_STEPS = 4


def refine_settings() -> RefineSettings:
    """The refinement's settings as the kernels take them (read at each call: the tests change them)."""
    return RefineSettings(COND_LIMIT, REFINE_TOLERANCE, REFINE_STEPS)


@dataclass(eq=False)
class ModalDynamics:
    """A = V diag(lam) W, batched over leading axes: lam (..., N), V and W (..., N, N), complex."""

    lam: np.ndarray
    V: np.ndarray
    W: np.ndarray

    @classmethod
    def of(cls, modes: Modes) -> "ModalDynamics":
        """The dynamics of a kernel's :class:`~mobman_ros.core.kernels.records.Modes`."""
        return cls(modes.lam, modes.V, modes.W)

    def flat(self) -> Modes:
        """lam, V, W with the batch's leading axes flattened into one, as the kernels take them."""
        if self.lam.ndim == 1:  # one system, by views (see core.dynamics.spatial._linear_model for the gain)
            return Modes(self.lam[None], self.V[None], self.W[None])
        n = self.lam.shape[-1]
        return Modes(self.lam.reshape(-1, n), self.V.reshape(-1, n, n), self.W.reshape(-1, n, n))

    def _square(self, X: np.ndarray) -> np.ndarray:
        """(P, N, N) of an (N, N) or batched X, as the kernels take it."""
        n = self.lam.shape[-1]
        shape = self.lam.shape[:-1] + (n, n)
        return np.ascontiguousarray(np.broadcast_to(X, shape) if X.shape != shape else X).reshape(-1, n, n)

    def transition(self, t: float) -> np.ndarray:
        """expm(A t), real."""
        return kernels.modal_transition(*self.flat(), float(t)).reshape(self.V.shape)

    def response(self, t: float, b: np.ndarray) -> np.ndarray:
        """expm(A t) @ b for b (..., N) or (..., N, k), real."""
        cols, shape, vector = self._columns(b)
        out = kernels.modal_response(*self.flat(), float(t), cols).reshape(shape)
        return out[..., 0] if vector else out

    def _columns(self, b: np.ndarray) -> tuple[np.ndarray, tuple[int, ...], bool]:
        """b (..., N) or (..., N, k) as the kernels' (P, N, k), the result's shape, and whether b was a vector."""
        n = self.lam.shape[-1]
        vector = b.ndim == self.lam.ndim
        if self.lam.ndim == 1 and b.ndim <= 2:  # one system, by views (see flat)
            cols = np.ascontiguousarray(b[None, :, None] if vector else b[None], dtype=float)
            return cols, cols.shape[1:], vector
        cols = b[..., None] if vector else b
        shape = self.lam.shape[:-1] + (n, cols.shape[-1])
        cols = np.ascontiguousarray(np.broadcast_to(cols, shape) if cols.shape != shape else cols, dtype=float)
        return cols.reshape(-1, n, shape[-1]), shape, vector

    def discretize(self, t: float, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """expm(A t) and the zero-order-hold input int_0^t expm(A s) ds b."""
        cols, shape, vector = self._columns(b)
        Phi, gamma = kernels.modal_discretize(*self.flat(), float(t), cols)
        gamma = gamma.reshape(shape)
        return Phi.reshape(self.V.shape), gamma[..., 0] if vector else gamma

    def noise(self, Q: np.ndarray, t: float) -> np.ndarray:
        """int_0^t expm(A s) Q expm(A s)^T ds, symmetric."""
        return kernels.modal_noise(*self.flat(), self._square(Q), float(t)).reshape(self.V.shape)

    def step(self, t: float, Q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Qd, gamma) of a step of ``t`` s: :meth:`discretize` and :meth:`noise` together."""
        Phi, gamma = self.discretize(t, b)
        return Phi, self.noise(Q, t), gamma

    def lyapunov(self, Q: np.ndarray) -> np.ndarray:
        """P of A P + P A^T + Q = 0 (A Hurwitz: see :meth:`check_stable`)."""
        return kernels.modal_lyapunov(*self.flat(), self._square(Q)).reshape(self.V.shape)

    def check_stable(self, what: str) -> None:
        """Raise :class:`NoStationaryCovarianceError` unless every mode decays."""
        check_eigenvalues(self.lam, what)

    def shifted(self, s: float) -> "ModalDynamics":
        """The dynamics of A + s I: the same modes, each eigenvalue moved by s."""
        return ModalDynamics(self.lam + s, self.V, self.W)


@dataclass(frozen=True, eq=False)
class DenseDynamics:
    """The same operations for one (N, N) A without eigenvectors: Pade exponentials, Bartels-Stewart."""

    A: np.ndarray

    def transition(self, t: float) -> np.ndarray:
        return expm(self.A * t)

    def response(self, t: float, b: np.ndarray) -> np.ndarray:
        return expm(self.A * t) @ b

    def discretize(self, t: float, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return discretize_input(self.A, b, t)

    def noise(self, Q: np.ndarray, t: float) -> np.ndarray:
        return van_loan(self.A, Q, t)[1]

    def step(self, t: float, Q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return van_loan_with_input(self.A, Q, b, t)  # one exponential for the three

    def lyapunov(self, Q: np.ndarray) -> np.ndarray:
        from scipy.linalg import solve_continuous_lyapunov

        P = solve_continuous_lyapunov(self.A, -Q)  # Bartels-Stewart, O(N^3)
        if not np.isfinite(P).all():
            raise NoStationaryCovarianceError("the stationary covariance is not finite")
        return 0.5 * (P + P.T)

    def check_stable(self, what: str) -> None:
        check_hurwitz(self.A, what)

    def shifted(self, s: float) -> "DenseDynamics":
        """The dynamics of A + s I."""
        return DenseDynamics(self.A + s * np.eye(self.A.shape[0]))


def mechanical_modes(A: np.ndarray, near: ModalDynamics | None = None) -> tuple[ModalDynamics, np.ndarray]:
    """Modes of (..., N, N) A and (...,) where they are usable (False: use :class:`DenseDynamics` there).

    ``near``: the usable modes of a nearby matrix of the same batch shape (the arm's last pose), refined into
    A's by :func:`~mobman_ros.core.kernels.modal.refined_modes` where that converges (the gain:
    docs/fast-paths.md);
    elsewhere, and without ``near``, LAPACK's dgeev.
    """
    batch, n = A.shape[:-2], A.shape[-1]
    flat = A.reshape(-1, n, n)
    if near is not None:  # a non-finite matrix fails the refinement's comparisons, and dgeev's check names it
        if near.lam.shape != A.shape[:-1]:
            raise ValueError(f"near: modes of shape {near.lam.shape}, the matrices' are {A.shape[:-1]}")
        lam, V, W, ok = kernels.refined_modes(flat, near.flat(), refine_settings())
        if np.count_nonzero(ok) < ok.size:  # not ok.all(): see core.dynamics.spatial._usable_modes
            afresh = np.flatnonzero(~ok)
            lam[afresh], V[afresh], W[afresh], ok[afresh] = _eigendecomposed(flat[afresh])
    else:
        lam, V, W, ok = _eigendecomposed(flat)
    return (ModalDynamics(lam.reshape(batch + (n,)), V.reshape(batch + (n, n)), W.reshape(batch + (n, n))),
            ok.reshape(batch))


def _eigendecomposed(flat: np.ndarray) -> tuple[np.ndarray, ...]:
    """lam, V, W, usable of (P, N, N) matrices by LAPACK's dgeev (numpy's eig, one call for the batch).

    Raises
    ------
    NumericalError
        If a matrix has a non-finite entry.
    """
    if not np.isfinite(flat).all():
        raise NumericalError("state matrix: non-finite entries")
    converged = np.ones(flat.shape[0], dtype=bool)
    try:
        lam, V = np.linalg.eig(flat)
    except np.linalg.LinAlgError:  # dgeev did not converge for some matrix: find which
        lam, V = np.zeros(flat.shape[:2], dtype=complex), np.zeros(flat.shape, dtype=complex)
        for p in range(flat.shape[0]):
            try:
                lam[p], V[p] = np.linalg.eig(flat[p])
            except np.linalg.LinAlgError:
                converged[p] = False
    lam, V = (np.ascontiguousarray(x, dtype=np.complex128) for x in (lam, V))  # (real where every mode is)
    W, ok = kernels.inverse_modes(V, converged, COND_LIMIT)
    return lam, V, W, ok


def mechanical_rate(A: np.ndarray, B: np.ndarray, J: np.ndarray) -> float:
    """1/s, the rate that cuts transient steps with road delay terms: max_k |lambda_k| sqrt(s_k) over the modes of
    the mechanical block of one state matrix ``A`` (the first 2f states, J (r, f) the tip position rows).

    s_k is mode k's share of the tip's response to the inputs ``B`` (its tip displacement amplitude over the
    largest mode's): the trapezoid's error in a mode grows as (lambda_k h)^2 and reaches the tip in proportion to
    s_k, so a mode the tip hardly feels (the UR5e's 627 Hz wrist roll about the tool axis) does not cut the steps
    that the modes it does feel need. Where the modes are at hand, :func:`~mobman_ros.core.kernels.modal.
    fastest_felt_rate` gives the same from them (core.dynamics.spatial.state_at_speed).
    """
    f = J.shape[1]
    lam, V = np.linalg.eig(A[:2 * f, :2 * f])
    lam, V = lam.astype(complex), V.astype(complex)
    return float(kernels.fastest_felt_rate(lam, V, np.linalg.inv(V), np.ascontiguousarray(B[:2 * f]),
                                           np.ascontiguousarray(J)))


def natural_frequencies(mass: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """Undamped natural frequencies (rad/s, ascending, (..., f)) of K u = w^2 D u, batched over leading axes."""
    L_inv = np.linalg.inv(np.linalg.cholesky(mass))
    w2 = np.linalg.eigvalsh(L_inv @ stiffness @ np.swapaxes(L_inv, -1, -2))
    return np.sqrt(np.clip(w2, 0.0, None))
