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
(:func:`with_road_modes`).

The modal form is only as good as its eigenvectors: a (nearly) defective
matrix (a critically damped mode) or a road decay that meets a real
mechanical eigenvalue makes V ill-conditioned, and :func:`mechanical_modes`
and :func:`with_road_modes` say so (their second value False there);
callers then use :class:`DenseDynamics` (Pade exponentials and
Bartels-Stewart), which needs no eigenvectors.

Measured on the bundled UR5e full car (22 states, benchmarks/bench_spatial.py, one BLAS thread): the stationary
update 0.75 ms (dense) -> 0.4-0.5 ms, the transient step at one pose 1.5 ms -> 0.13-0.24 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import NoStationaryCovarianceError, NumericalError
from .linalg import check_eigenvalues, check_hurwitz, discretize_input, expm, van_loan

#: largest 1-norm condition number of the eigenvectors accepted for the modal form (10 digits of 16 left)
COND_LIMIT = 1e6


def _phi1(z: np.ndarray, t: float, growth: np.ndarray | None = None) -> np.ndarray:
    """(e^{z t} - 1) / z, with its limit t at z = 0; ``growth``: e^{z t} if already at hand.

    Below |z t| = 1e-4 by its series (error under 5e-14 of it), above by the difference (rounding under 1e-12).
    """
    zt = z * t
    if growth is None:
        growth = np.exp(zt)
    small = np.abs(zt) < 1e-4  # (few: the road's own modes at a crawl)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (growth - 1.0) / z
    if small.any():
        out[small] = t * (1.0 + zt[small] * (0.5 + zt[small] / 6.0))
    return out


def _herm(X: np.ndarray) -> np.ndarray:
    return np.conj(np.swapaxes(X, -1, -2))


def _real_symmetric(X: np.ndarray) -> np.ndarray:
    X = X.real
    return 0.5 * (X + np.swapaxes(X, -1, -2))


@dataclass(frozen=True, eq=False)
class ModalDynamics:
    """A = V diag(lam) W, batched over leading axes: lam (..., N), V and W (..., N, N), complex."""

    lam: np.ndarray
    V: np.ndarray
    W: np.ndarray

    def transition(self, t: float) -> np.ndarray:
        """expm(A t), real."""
        return ((self.V * np.exp(self.lam * t)[..., None, :]) @ self.W).real

    def response(self, t: float, b: np.ndarray) -> np.ndarray:
        """expm(A t) @ b for b (..., N) or (..., N, k), real."""
        return self._through(np.exp(self.lam * t), b)

    def _through(self, weights: np.ndarray, b: np.ndarray) -> np.ndarray:
        vector = b.ndim == self.lam.ndim
        cols = b[..., None] if vector else b
        out = (self.V @ (weights[..., :, None] * (self.W @ cols))).real
        return out[..., 0] if vector else out

    def discretize(self, t: float, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """expm(A t) and the zero-order-hold input int_0^t expm(A s) ds b."""
        return self.transition(t), self._through(_phi1(self.lam, t), b)

    def _modal(self, Q: np.ndarray) -> np.ndarray:
        return self.W @ Q @ _herm(self.W)

    def _pairs(self) -> np.ndarray:
        """lam_i + conj lam_j."""
        return self.lam[..., :, None] + np.conj(self.lam[..., None, :])

    def noise(self, Q: np.ndarray, t: float) -> np.ndarray:
        """int_0^t expm(A s) Q expm(A s)^T ds, symmetric."""
        e = np.exp(self.lam * t)
        growth = e[..., :, None] * np.conj(e[..., None, :])
        return _real_symmetric(self.V @ (self._modal(Q) * _phi1(self._pairs(), t, growth)) @ _herm(self.V))

    def lyapunov(self, Q: np.ndarray) -> np.ndarray:
        """P of A P + P A^T + Q = 0 (A Hurwitz: see :meth:`check_stable`)."""
        return _real_symmetric(self.V @ (-self._modal(Q) / self._pairs()) @ _herm(self.V))

    def check_stable(self, what: str) -> None:
        """Raise :class:`NoStationaryCovarianceError` unless every mode decays."""
        check_eigenvalues(self.lam, what)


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

    def lyapunov(self, Q: np.ndarray) -> np.ndarray:
        from scipy.linalg import solve_continuous_lyapunov

        P = solve_continuous_lyapunov(self.A, -Q)  # Bartels-Stewart, O(N^3)
        if not np.isfinite(P).all():
            raise NoStationaryCovarianceError("the stationary covariance is not finite")
        return 0.5 * (P + P.T)

    def check_stable(self, what: str) -> None:
        check_hurwitz(self.A, what)


def _well_conditioned(V: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(...,) True where ||V||_1 ||W||_1 (W = V^-1) is below COND_LIMIT and everything is finite."""
    cond = np.abs(V).sum(axis=-2).max(axis=-1) * np.abs(W).sum(axis=-2).max(axis=-1)
    return np.isfinite(cond) & (cond < COND_LIMIT)


def mechanical_modes(A: np.ndarray) -> tuple[ModalDynamics, np.ndarray]:
    """Modes of (..., N, N) A and (...,) where they are usable (False: use :class:`DenseDynamics` there)."""
    if not np.isfinite(A).all():
        raise NumericalError("state matrix: non-finite entries")
    lam, V = np.linalg.eig(A)
    ok = np.ones(lam.shape[:-1], dtype=bool)
    try:
        W = np.linalg.inv(V)
    except np.linalg.LinAlgError:  # exactly defective somewhere in the batch: invert one by one
        W = np.empty_like(V)
        for idx in np.ndindex(*lam.shape[:-1]):
            try:
                W[idx] = np.linalg.inv(V[idx])
            except np.linalg.LinAlgError:
                W[idx], ok[idx] = np.nan, False
    return ModalDynamics(lam, V, W), ok & _well_conditioned(V, W)


def with_road_modes(mech: ModalDynamics, A: np.ndarray, decay: float) -> tuple[ModalDynamics, np.ndarray]:
    """Modes of the block-triangular [[A_m, A_r], [0, -decay I]] from the modes of A_m (see the module text).

    Returns the modal form and (...,) where it is usable: False where -decay (nearly) meets a mechanical
    eigenvalue, so that the road vectors blow up.
    """
    n = mech.lam.shape[-1]
    c = A.shape[-1] - n
    gap = mech.lam + decay
    G = (mech.W @ A[..., :n, n:]) / gap[..., :, None]  # W_m A_r / (lam_m + d)
    batch = mech.lam.shape[:-1]
    V = np.zeros(batch + (n + c, n + c), dtype=complex)
    W = np.zeros_like(V)
    V[..., :n, :n] = mech.V
    V[..., :n, n:] = -mech.V @ G
    W[..., :n, :n] = mech.W
    W[..., :n, n:] = G
    idx = np.arange(n, n + c)
    V[..., idx, idx] = 1.0
    W[..., idx, idx] = 1.0
    lam = np.concatenate([mech.lam, np.full(batch + (c,), -decay, dtype=complex)], axis=-1)
    return ModalDynamics(lam, V, W), _well_conditioned(V, W)
