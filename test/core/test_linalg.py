"""Dense primitives against scipy and direct quadrature."""

import math

import numpy as np
import pytest
import scipy.linalg
from scipy import integrate

from mobman_ros.core.dynamics.linalg import discretize_input, van_loan, van_loan_with_input
from planar_reference.kernels import solve_lyapunov_batched  # the direct solve (kernels.lyapunov) as a batch
from reference import lyapunov_loop

RNG = np.random.default_rng(3)


def stable(n, batch=()):
    return RNG.standard_normal(batch + (n, n)) - 3.0 * np.eye(n)


def test_batched_lyapunov_equals_bartels_stewart():
    for n in (1, 2, 5, 9):
        A = stable(n, (6,))
        B = RNG.standard_normal((6, n, 2))
        Q = B @ np.swapaxes(B, -1, -2)
        np.testing.assert_allclose(solve_lyapunov_batched(A, Q), lyapunov_loop(A, Q), rtol=1e-10, atol=1e-12)


def test_van_loan_against_quadrature():
    A = stable(4)
    B = RNG.standard_normal((4, 2))
    Q = B @ B.T
    Phi, Qd = van_loan(A, Q, 0.3)
    ref, _ = integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ Q @ scipy.linalg.expm(A * s).T, 0, 0.3,
                                epsrel=1e-12)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(A * 0.3), rtol=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-9, atol=1e-13)


def test_zero_order_hold_with_singular_matrix():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])  # double integrator: A is singular
    Phi, Gamma = discretize_input(A, np.array([0.0, 1.0]), 2.0)
    np.testing.assert_allclose(Gamma, [2.0, 2.0])  # x = t^2/2, v = t
    np.testing.assert_allclose(Phi, [[1.0, 2.0], [0.0, 1.0]])


def test_van_loan_with_input_equals_the_separate_pieces():
    # against the quadrature-checked van_loan and a direct quadrature of the ZOH integral
    A = stable(3)
    B = RNG.standard_normal((3, 2))
    b = RNG.standard_normal(3)
    Phi, Qd, Gamma = van_loan_with_input(A, B @ B.T, b, 0.2)
    Phi_ref, Qd_ref = van_loan(A, B @ B.T, 0.2)
    gamma_ref, _ = integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ b, 0, 0.2, epsrel=1e-12)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-12)
    np.testing.assert_allclose(Qd, Qd_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(Gamma, gamma_ref, rtol=1e-10, atol=1e-14)


def test_a_long_step_of_a_fast_decaying_system_stays_exact(tmp_path, monkeypatch):
    """The full car of the spatial tests over 0.3 s: inside Van Loan's block expm(-A dt) is huge; the step is made
    of halves. Against Qd = X - Phi X Phi^T, A X + X A^T + Q = 0 (exact for constant Q and a Hurwitz A)."""
    from core.test_spatial import SPATIAL_THETA, full_car
    from mobman_ros.core.dynamics import linalg
    from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_state_space

    ss = spatial_state_space(build_spatial_model(full_car(tmp_path), SPATIAL_THETA), 1.3)
    A, B = ss.A, ss.noise_inputs
    Q = B @ B.T
    X = scipy.linalg.solve_continuous_lyapunov(A, -Q)

    def error(dt):
        Phi, Qd, gamma = van_loan_with_input(A, Q, ss.accel_input, dt)
        E = scipy.linalg.expm(A * dt)
        ref = X - E @ X @ E.T
        np.testing.assert_allclose(Phi, E, rtol=0, atol=1e-11 * np.abs(E).max())
        return np.abs(Qd - ref).max() / np.abs(ref).max()

    for dt in (0.003, 0.05, 0.3):
        assert error(dt) < 1e-10, dt  # (reached: 6e-12 to 3e-11, the reference's own rounding at short steps)
    monkeypatch.setattr(linalg, "_LOG_GROWTH", math.inf)
    assert error(0.3) > 1e-3  # one exponential cannot take the long step


def test_expm_equals_scipy_over_norms():
    # the compiled Pade 13 against scipy's (Al-Mohy & Higham 2009) over the
    # degree switch points and into scaling and squaring, real and batched
    from mobman_ros.core.dynamics.linalg import expm

    for norm in (0.0, 1e-3, 0.01, 0.2, 0.9, 2.0, 5.0, 40.0, 900.0):
        for n in (1, 3, 8, 16):
            A = RNG.standard_normal((n, n))
            A *= norm / max(np.abs(A).sum(axis=0).max(), 1e-300)
            # expm's own condition number grows with the norm: so does the tolerance
            np.testing.assert_allclose(expm(A), scipy.linalg.expm(A), rtol=1e-13 * max(10.0, norm),
                                       atol=1e-14)
    # a stiff stable matrix, the kind Van Loan builds from a damped mode
    A = np.array([[0.0, 1.0], [-4.0e4, -2.0]])
    np.testing.assert_allclose(expm(A * 0.05), scipy.linalg.expm(A * 0.05), rtol=1e-9, atol=1e-12)
    batch = RNG.standard_normal((3, 2, 5, 5))
    np.testing.assert_allclose(expm(batch), np.array([[scipy.linalg.expm(a) for a in b] for b in batch]),
                               rtol=1e-12, atol=1e-14)


def test_lyapunov_broadcasts_and_takes_any_layout():
    A = stable(4, (5,))
    Q = np.eye(4)
    ref = lyapunov_loop(A, np.broadcast_to(Q, A.shape))
    np.testing.assert_allclose(solve_lyapunov_batched(A, Q), ref, rtol=1e-10, atol=1e-12)
    # Fortran-ordered and strided inputs give the same answer
    np.testing.assert_allclose(solve_lyapunov_batched(np.asfortranarray(A[1]), Q), ref[1], rtol=1e-10)
    big = np.zeros((5, 8, 8))
    big[:, ::2, ::2] = A
    np.testing.assert_allclose(solve_lyapunov_batched(big[:, ::2, ::2], Q), ref, rtol=1e-10, atol=1e-12)


def test_lyapunov_names_an_undamped_mode():
    import pytest

    from mobman_ros.core.errors import NoStationaryCovarianceError

    A = np.array([[0.0, 1.0], [-4.0, 0.0]])  # an undamped oscillator: lambda_i + lambda_j = 0
    with pytest.raises(NoStationaryCovarianceError, match="undamped"):
        solve_lyapunov_batched(A, np.diag([0.0, 1.0]))


def test_semidefinite_to_rounding():
    """PSD with a margin of 1e-9 of the largest variance: rounding passes, a real negative direction fails."""
    from mobman_ros.core.dynamics.linalg import semidefinite

    Q, _ = np.linalg.qr(RNG.standard_normal((6, 6)))
    for smallest, want in ((0.0, True), (-1e-13, True), (-1e-7, False), (1e-3, True)):
        cov = Q @ np.diag([4.0, 2.0, 1.0, 0.5, 0.1, smallest]) @ Q.T
        assert semidefinite(0.5 * (cov + cov.T)) is want, smallest
    assert semidefinite(np.zeros((6, 6)))
    bad = np.eye(6)
    bad[2, 3] = bad[3, 2] = np.nan
    assert not semidefinite(bad)


def test_semidefinite_at_the_scale_of_the_covariance_projected():
    """A block that is zero up to the rounding of the larger covariance it was projected from (a vehicle at rest:
    its velocities) passes at that scale, and fails on its own; a real negative direction fails at either."""
    import pytest

    from mobman_ros.core.dynamics.linalg import semidefinite

    position = np.diag([1e-4, 2e-5])  # the tip's pose block, at the scale of the state it came from
    rounding = np.array([[1e-33, -2e-20], [-2e-20, 0.0]])  # its velocities: eigenvalue -2e-20, rounding
    assert not semidefinite(rounding)
    assert semidefinite(position, rounding) and semidefinite(rounding, position)
    real = np.array([[1e-6, 2e-6], [2e-6, 1e-6]])  # eigenvalue -1e-6
    assert not semidefinite(position, real)
    with pytest.raises(ValueError, match="square"):
        semidefinite(np.zeros((2, 3)))


def test_tip_moments_equal_numpys():
    """The fused tip projection (kernels.tip_moments) against numpy written out: J P J^T of the positions and the
    rates in both measures, the means, eigh's principal variances and axes (right-handed), and its check: the one
    semidefinite() makes (a covariance with a real negative direction is flagged)."""
    from mobman_ros.core import kernels
    from mobman_ros.core.dynamics.linalg import semidefinite
    from mobman_ros.core.kernels import moments as M

    f, N = 5, 13
    X = RNG.standard_normal((N, N))
    P = X @ X.T * 1e-6
    mean = RNG.standard_normal(N) * 1e-3
    J, Jb = RNG.standard_normal((6, f)), RNG.standard_normal((6, f))
    Jb[:, :2] = 0.0
    out = np.empty(M.TIP_MOMENTS_SIZE)
    kernels.tip_moments(P, mean, J, Jb, out)
    pose, twist = J @ P[:f, :f] @ J.T, J @ P[f:2 * f, f:2 * f] @ J.T
    for start, want in ((M.POSE, pose), (M.TWIST, twist), (M.POSE_BODY, Jb @ P[:f, :f] @ Jb.T)):
        np.testing.assert_allclose(out[start:start + 36].reshape(6, 6), want, rtol=1e-12, atol=1e-15 * abs(want).max())
    np.testing.assert_allclose(out[M.MEAN:M.MEAN + 6], J @ mean[:f], rtol=1e-12)
    np.testing.assert_allclose(out[M.BODY_MEAN:M.BODY_MEAN + 3], Jb[:3] @ mean[:f], rtol=1e-12)
    values, vectors = np.linalg.eigh(pose[:3, :3])
    np.testing.assert_allclose(out[M.VARIANCES:M.VARIANCES + 3], values[::-1], rtol=1e-12)
    axes = out[M.AXES:M.AXES + 9].reshape(3, 3)
    np.testing.assert_allclose(np.abs(axes.T @ vectors[:, ::-1]), np.eye(3), atol=1e-9)
    assert np.linalg.det(axes) == pytest.approx(1.0, abs=1e-12)
    assert out[M.VALID] == 1.0 and semidefinite(pose, twist)
    bad = P.copy()
    bad[:f, :f] -= 1e-3 * np.outer(J[0], J[0])  # pushes the pose covariance's x variance negative
    kernels.tip_moments(bad, mean, J, Jb, out)
    assert out[M.VALID] == 0.0
    assert not semidefinite(out[M.POSE:M.POSE + 36].reshape(6, 6), out[M.TWIST:M.TWIST + 36].reshape(6, 6))


def _python(code: str) -> list[str]:
    """Lines ``code`` prints in a fresh interpreter (what it imports is its own)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_the_kernels_run_on_scipys_lapack_loaded_without_scipy_linalg():
    """The kernels' matrix products and LAPACK calls (numba binds scipy's cython_blas and cython_lapack) work in a
    process that never imported scipy.linalg: the exponential against scipy's, computed after; the two modules
    are scipy's own files, the same objects an import of them gives later, and one_blas_thread limits scipy's BLAS
    library, loaded with them, to one thread."""
    lines = _python("""
import os, sys
import numpy as np
from mobman_ros.blas import one_blas_thread
from mobman_ros.core import kernels
one_blas_thread()
A = np.array([[-1.0, 2.0, 0.3], [-3.0, -0.5, 1.0], [0.2, -1.0, -2.0]])
E = kernels.expm(A)  # its Pade solve is LAPACK's dgesv, its products BLAS's dgemm
print('scipy.linalg' in sys.modules)
from threadpoolctl import threadpool_info
scipys = [i['num_threads'] for i in threadpool_info() if 'scipy.libs' in i['filepath']]
import scipy.linalg
import scipy.linalg.cython_lapack as cython_lapack
print(abs(E - scipy.linalg.expm(A)).max() / abs(E).max())
module = sys.modules['scipy.linalg.cython_lapack']
print(cython_lapack is module, os.path.dirname(module.__file__) == os.path.dirname(scipy.linalg.__file__))
print(scipys == [1])
""")
    assert lines[0] == "False"
    assert float(lines[1]) < 2e-14  # reached: 8.5e-15 (scaling and squaring against scipy's)
    assert lines[2:] == ["True", "True", "True"]


def test_scipys_lapack_already_imported_is_kept():
    """Where scipy.linalg came first (its import loaded the two modules, or not), the loader imports them the usual
    way: the package holds them as its attributes."""
    lines = _python("""
import sys
import scipy.linalg
from mobman_ros.core.kernels.lapack import MODULES, load_scipy_lapack
load_scipy_lapack()
print(all(sys.modules[name] is getattr(scipy.linalg, name.rpartition('.')[2]) for name in MODULES))
""")
    assert lines == ["True"]
