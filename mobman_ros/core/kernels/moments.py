"""The covariance step, principal axes and the tip moments in one flat vector (its layout defined here, once)."""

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
    BLAS, faster than plain loops at a UR5e full car's 22 states (docs/fast-paths.md).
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


# The flat tip-moments vector of one pose's state, the one layout the compiled projection writes and every reader
# reads (by these names): (6, 6) row-major blocks in the ROS order (x, y, z, rot x, rot y, rot z)
#: the tip pose's covariance, level measure (vehicle frame; a shaken base's root frame)
POSE = 0
#: the tip twist's covariance ([linear; angular] velocity)
TWIST = 36
#: the tip pose's covariance relative to the vehicle body
POSE_BODY = 72
#: (6,) the mean tip [displacement; rotation] deflection, level measure
MEAN = 108
#: (3,) the mean tip displacement relative to the body
BODY_MEAN = 114
#: (3,) the tip position's principal variances, major first, m^2, and (3, 3) row-major their right-handed axes
VARIANCES = 117
AXES = 120
#: 1.0 when every value is finite and the pose and twist covariances positive semi-definite to rounding
VALID = 129
TIP_MOMENTS_SIZE = 130
#: the rounding margin of that check, relative to the largest variance of the two
SEMIDEFINITE_MARGIN = 1e-9


@_jit
def _definite_when_shifted(C, shift):
    """Whether symmetric C + shift I is positive definite (its smallest eigenvalue above -shift), by Cholesky's
    pivots; shift 0 accepts only C = 0."""
    n = C.shape[0]
    if shift == 0.0:
        for i in range(n):
            for j in range(n):
                if C[i, j] != 0.0:
                    return False
        return True
    L = np.zeros((n, n))
    for j in range(n):
        d = C[j, j] + shift
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = C[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return True


@_jit
def semidefinite_to(C, rel_margin):
    """Whether each symmetric C[k] of a stack is finite with its smallest eigenvalue >= -rel_margin times the
    largest |diagonal entry| of the whole stack (positive semi-definite to rounding): the one check, by
    :func:`_definite_when_shifted`, that :func:`tip_moments` makes too."""
    if not np.isfinite(C).all():
        return False
    scale = 0.0
    for k in range(C.shape[0]):
        for i in range(C.shape[1]):
            scale = max(scale, abs(C[k, i, i]))
    for k in range(C.shape[0]):
        if not _definite_when_shifted(C[k], rel_margin * scale):
            return False
    return True


@_jit
def tip_moments(P, mean, J, Jb, out):
    """The tip's moments of one (N, N) state covariance ``P`` and (N,) mean into ``out`` (TIP_MOMENTS_SIZE,).

    J and Jb are the (6, f) tip Jacobians (level and body measure) over the free coordinates, the first f
    states; the velocities are the next f. One call per estimate instead of the projections, the principal
    axes and the check apart.
    """
    f = J.shape[1]
    JR = np.empty((6, f))
    project_into(J, P[:f, :f], out[POSE:POSE + 36].reshape(6, 6), JR)
    project_into(J, P[f:2 * f, f:2 * f], out[TWIST:TWIST + 36].reshape(6, 6), JR)
    project_into(Jb, P[:f, :f], out[POSE_BODY:POSE_BODY + 36].reshape(6, 6), JR)
    for a in range(6):
        v = 0.0
        for c in range(f):
            v += J[a, c] * mean[c]
        out[MEAN + a] = v
    for a in range(3):
        v = 0.0
        for c in range(f):
            v += Jb[a, c] * mean[c]
        out[BODY_MEAN + a] = v
    finite = np.isfinite(out[:VARIANCES]).all()
    valid = finite
    if finite:
        pose = out[POSE:POSE + 36].reshape(6, 6)
        # together: both are projections of one state covariance and round at its scale
        valid = semidefinite_to(out[POSE:POSE + 72].reshape(2, 6, 6), SEMIDEFINITE_MARGIN)
        cov = np.empty((1, 3, 3))
        for i in range(3):
            for j in range(3):
                cov[0, i, j] = pose[i, j]
        variances, axes, _ = principal_3x3(cov)
        out[VARIANCES:VARIANCES + 3] = variances[0]
        out[AXES:AXES + 9] = axes[0].ravel()
    else:
        out[VARIANCES:VALID] = np.nan
    out[VALID] = 1.0 if valid else 0.0
