"""The covariance step and the tip moments in one flat vector (its layout defined here, once)."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit
from .lyapunov import project_into


@_jit
def principal_one(a, b, c):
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
        major, minor, ang, ok = principal_one(cov[p, 0, 0], 0.5 * (cov[p, 0, 1] + cov[p, 1, 0]), cov[p, 1, 1])
        variances[p, 0] = major
        variances[p, 1] = minor
        angle[p] = ang
        finite = finite and ok
    return variances, angle, finite


@_jit
def product(A, B):
    """A @ B, compiled (see core.dynamics.delay._ProductQueue)."""
    return A @ B


@_jit
def chain_apply(A, B, C, D, x):
    """A @ (B @ (C @ (D @ x))): square matrices applied to x's few columns, right to left, in one call."""
    return A @ (B @ (C @ (D @ x)))


@_jit
def _propagate_into(P, mean, Phi, Qd, gamma, accel, P_out, mean_out):
    """Phi P Phi^T + Qd (exactly symmetric) into P_out, Phi mean + gamma accel into mean_out.

    P_out may be P itself (P is read only before P_out is written); mean_out must not be mean. The products by
    BLAS, faster than plain loops at a UR5e full car's 22 states (docs/performance.md).
    """
    n = P.shape[0]
    X = (Phi @ P) @ np.ascontiguousarray(Phi.T)
    for i in range(n):
        for j in range(i, n):
            v = 0.5 * (X[i, j] + X[j, i] + Qd[i, j] + Qd[j, i])
            P_out[i, j] = v
            P_out[j, i] = v
    for i in range(n):
        v = gamma[i] * accel
        for k in range(n):
            v += Phi[i, k] * mean[k]
        mean_out[i] = v


@_jit
def propagate(P, mean, Phi, Qd, gamma, accel):
    """One exact step: Phi P Phi^T + Qd (exactly symmetric) and Phi mean + gamma accel, as new arrays."""
    n = P.shape[0]
    out = np.empty((n, n))
    new_mean = np.empty(n)
    _propagate_into(P, mean, Phi, Qd, gamma, accel, out, new_mean)
    return out, new_mean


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


@_jit
def principal_3x3(cov):
    """Eigen-decomposition of (P, 3, 3) symmetric matrices: (P, 3) variances, largest first, clipped at 0, and
    (P, 3, 3) right-handed axes (column k the direction of variance k); ``finite`` False if any input is not."""
    P = cov.shape[0]
    variances = np.empty((P, 3))
    axes = np.empty((P, 3, 3))
    finite = True
    for p in range(P):
        C = np.ascontiguousarray(cov[p])
        if not np.isfinite(C).all():
            finite = False
            variances[p] = np.nan
            axes[p] = np.nan
            continue
        values, vectors = np.linalg.eigh(C)  # ascending
        for k in range(3):
            variances[p, k] = max(values[2 - k], 0.0)
            for r in range(3):
                axes[p, r, k] = vectors[r, 2 - k]
        a = axes[p]
        det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
               + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        if det < 0.0:
            for r in range(3):
                a[r, 2] = -a[r, 2]
    return variances, axes, finite


@_jit
def semidefinite_to(C, rel_margin):
    """Whether each symmetric C[k] of a stack is finite with its smallest eigenvalue >= -rel_margin times the
    largest |diagonal entry| of the whole stack (positive semi-definite to rounding)."""
    if not np.isfinite(C).all():
        return False
    scale = 0.0
    for k in range(C.shape[0]):
        for i in range(C.shape[1]):
            scale = max(scale, abs(C[k, i, i]))
    for k in range(C.shape[0]):
        if np.linalg.eigvalsh(np.ascontiguousarray(C[k]))[0] < -rel_margin * scale:
            return False
    return True
