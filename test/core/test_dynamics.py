"""Modal forms against the dense ones (Pade, Van Loan, Bartels-Stewart) and against quadrature."""

import numpy as np
import pytest
from scipy import integrate
from scipy.linalg import expm as scipy_expm, solve_continuous_lyapunov

from mobman_ros.core import kernels
from mobman_ros.core.dynamics.modes import COND_LIMIT, DenseDynamics, ModalDynamics, mechanical_modes
from mobman_ros.core.errors import NoStationaryCovarianceError
from mobman_ros.core.kernels.records import RefineSettings


def damped_system(n: int, seed: int) -> np.ndarray:
    """[[0, I], [-K, -C]] with random SPD K and C: a stable second-order system of n coordinates."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    K, C = a @ a.T + n * np.eye(n), 0.2 * (b @ b.T) + 0.1 * np.eye(n)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-K, -C]])


def with_road_modes(mech, A, decay):
    """The modes of [[A_m, A_r], [0, -decay I]] appended to A_m's in closed form, as core.dynamics.spatial.state_at_speed has
    them computed (kernels.road_modes), and whether usable."""
    lam, V, W, ok = kernels.road_modes(mech.flat(), A[None], float(decay), COND_LIMIT)
    return ModalDynamics(lam[0], V[0], W[0]), ok[0]


def road_system(seed: int, decay: float) -> np.ndarray:
    """The mechanical block coupled to c = 3 road states decaying at ``decay`` (block triangular)."""
    A_m = damped_system(4, seed)
    rng = np.random.default_rng(seed + 1)
    A = np.zeros((11, 11))
    A[:8, :8] = A_m
    A[4:8, 8:] = rng.normal(size=(4, 3))
    A[8:, 8:] = -decay * np.eye(3)
    return A


def test_modal_operations_equal_the_dense_ones():
    A = damped_system(5, 0)
    modes, ok = mechanical_modes(A)
    assert ok
    rng = np.random.default_rng(1)
    b = rng.normal(size=10)
    G = rng.normal(size=(10, 3))
    Q = G @ G.T
    dense = DenseDynamics(A)
    np.testing.assert_allclose(modes.transition(0.37), scipy_expm(0.37 * A), rtol=0, atol=1e-12)
    np.testing.assert_allclose(modes.response(0.37, b), scipy_expm(0.37 * A) @ b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(modes.response(0.37, G), scipy_expm(0.37 * A) @ G, rtol=0, atol=1e-12)
    for got, want in zip(modes.discretize(0.05, b), dense.discretize(0.05, b)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
    np.testing.assert_allclose(modes.noise(Q, 0.05), dense.noise(Q, 0.05), rtol=0, atol=1e-13)
    P = modes.lyapunov(Q)
    np.testing.assert_allclose(P, solve_continuous_lyapunov(A, -Q), rtol=0, atol=1e-12 * np.abs(P).max())
    np.testing.assert_allclose(A @ P + P @ A.T + Q, 0.0, atol=1e-11 * np.abs(Q).max())


def test_noise_integral_against_quadrature():
    A = damped_system(3, 2)
    modes, _ = mechanical_modes(A)
    Q = np.diag([0.0, 0.0, 0.0, 1.0, 2.0, 0.5])
    want = integrate.quad_vec(lambda s: scipy_expm(A * s) @ Q @ scipy_expm(A * s).T, 0.0, 0.4, epsrel=1e-12)[0]
    np.testing.assert_allclose(modes.noise(Q, 0.4), want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("decay", [0.0, 0.4, 7.0])
def test_road_modes_in_closed_form_equal_an_eigendecomposition(decay):
    """The road modes appended to the mechanical ones, with a resting road (decay 0) too."""
    A = road_system(3, decay)
    mech, ok = mechanical_modes(A[:8, :8])
    modes, road_ok = with_road_modes(mech, A, decay)
    assert ok and road_ok
    np.testing.assert_allclose(modes.V @ np.diag(modes.lam) @ modes.W, A, rtol=0, atol=1e-12 * np.abs(A).max())
    np.testing.assert_allclose(modes.W @ modes.V, np.eye(11), rtol=0, atol=1e-12)
    np.testing.assert_allclose(modes.transition(0.8), scipy_expm(0.8 * A), rtol=0, atol=1e-12)
    G = np.random.default_rng(4).normal(size=(11, 2))
    np.testing.assert_allclose(modes.noise(G @ G.T, 0.02), DenseDynamics(A).noise(G @ G.T, 0.02), rtol=0,
                               atol=1e-14)


def test_a_defective_matrix_is_left_to_the_dense_form():
    """Critically damped: one eigenvalue twice with one eigenvector; the modes are refused, not used."""
    A = np.array([[0.0, 1.0], [-4.0, -4.0]])
    _, ok = mechanical_modes(A)
    assert not ok


def test_a_road_decay_on_a_real_mechanical_eigenvalue_is_left_to_the_dense_form():
    A = np.zeros((3, 3))
    A[:2, :2] = [[0.0, 1.0], [-2.0, -3.0]]  # eigenvalues -1 and -2
    A[1, 2] = 1.0
    mech, ok = mechanical_modes(A[:2, :2])
    assert ok
    assert not with_road_modes(mech, A, 2.0 * (1 + 1e-12))[1]
    assert with_road_modes(mech, A, 1.5)[1]


def test_batched_modes_equal_one_by_one():
    A = np.stack([damped_system(3, s) for s in range(4)])
    modes, ok = mechanical_modes(A)
    assert ok.all()
    Q = np.eye(6)
    P = modes.lyapunov(Q)
    for i in range(4):
        np.testing.assert_allclose(P[i], solve_continuous_lyapunov(A[i], -Q), rtol=0, atol=1e-12 * np.abs(P[i]).max())


def test_an_undamped_mode_is_named():
    A = np.array([[0.0, 1.0], [-4.0, 0.0]])
    modes, _ = mechanical_modes(A)
    with pytest.raises(NoStationaryCovarianceError, match="undamped"):
        modes.check_stable("the test model")


def test_modes_of_a_matrix_with_real_and_complex_eigenvalues_equal_numpys():
    """LAPACK's modes as numpy's eig gives them: the same eigenvalues in the same order, the pairs conjugate,
    V diag(lam) W = A; a non-finite matrix is named, not solved."""
    from mobman_ros.core.errors import NumericalError

    rng = np.random.default_rng(7)
    A = np.zeros((7, 7))
    A[:4, :4] = damped_system(2, 3)  # two complex pairs
    A[4:, 4:] = np.diag([-1.0, -2.5, -4.0]) + np.triu(rng.normal(size=(3, 3)), 1)  # three real modes
    A[:4, 4:] = rng.normal(size=(4, 3))
    modes, ok = mechanical_modes(A)
    assert ok
    np.testing.assert_allclose(modes.lam, np.linalg.eigvals(A), rtol=1e-12)
    np.testing.assert_allclose(modes.V @ np.diag(modes.lam) @ modes.W, A, rtol=0, atol=1e-12)
    assert np.sum(modes.lam.imag != 0.0) == 4 and np.allclose(modes.V[:, modes.lam.imag == 0.0].imag, 0.0)
    lam, V = np.linalg.eig(A)  # the modes are LAPACK's as numpy's eig returns them, in its order
    np.testing.assert_array_equal(modes.lam, lam)
    np.testing.assert_array_equal(modes.V, V)
    with pytest.raises(NumericalError, match="non-finite"):
        mechanical_modes(np.full((3, 3), np.nan))
    for bad in (np.nan, np.inf):  # refined from usable modes too: the refinement refuses it, dgeev names it
        B = A.copy()
        B[2, 5] = bad
        with pytest.raises(NumericalError, match="non-finite"):
            mechanical_modes(B, near=modes)


def test_a_matrix_whose_eigenvalues_do_not_converge_is_refused_pose_by_pose(monkeypatch):
    """LAPACK's dgeev can fail to converge on one matrix of a batch, and numpy's eig then raises for the whole
    batch: that pose is not usable (its W NaN), the others' modes are still found, each as on its own."""
    A = np.stack([damped_system(3, s) for s in range(3)])
    alone = [mechanical_modes(A[p])[0] for p in (0, 2)]
    eig = np.linalg.eig

    def eig_failing_on_the_second(a):
        if any(np.array_equal(m, A[1]) for m in a.reshape(-1, *A.shape[1:])):
            raise np.linalg.LinAlgError("Eigenvalues did not converge")
        return eig(a)

    monkeypatch.setattr(np.linalg, "eig", eig_failing_on_the_second)
    modes, ok = mechanical_modes(A)
    assert ok.tolist() == [True, False, True]
    assert np.isnan(modes.W[1]).all()
    for p, single in zip((0, 2), alone):
        np.testing.assert_array_equal(modes.lam[p], single.lam)
        np.testing.assert_array_equal(modes.V[p], single.V)


def test_an_exactly_singular_eigenvector_matrix_is_refused_pose_by_pose():
    """A batch where one pose's eigenvectors are exactly singular (a zero column: W NaN) and one's nearly (two
    equal columns: refused by their condition): neither is usable, the others are, and their W inverts their V."""
    from mobman_ros.core import kernels

    rng = np.random.default_rng(8)
    vr = rng.normal(size=(4, 4, 4))
    vr[1, :, 3] = 0.0
    vr[3, :, 3] = vr[3, :, 0]
    W, ok = kernels.inverse_modes(vr.astype(complex), np.ones(4, dtype=bool), 1e12)
    V = vr
    assert ok.tolist() == [True, False, True, False]
    assert np.isnan(W[1]).all()
    for p in (0, 2):
        np.testing.assert_allclose(W[p] @ V[p], np.eye(4), atol=1e-10)


def mixed_system(seed: int) -> np.ndarray:
    """Two complex pairs coupled to three real modes (7 states)."""
    rng = np.random.default_rng(seed)
    A = np.zeros((7, 7))
    A[:4, :4] = damped_system(2, seed)
    A[4:, 4:] = np.diag([-1.0, -2.5, -4.0]) + np.triu(rng.normal(size=(3, 3)), 1)
    A[:4, 4:] = rng.normal(size=(4, 3))
    return A


@pytest.mark.parametrize("make", [lambda s: damped_system(9, s), mixed_system])
def test_modes_refined_from_a_nearby_matrix_equal_a_fresh_decomposition(make):
    """From the modes of A0, the refinement's of A1 = A0 + a relative change of 1e-5 to 1e-3 (a batch): it
    converges (no fallback), and its eigenvalues equal numpy's and its exponential scipy's to the refinement's
    tolerance (a backward error of REFINE_TOLERANCE of the largest mode), W V = I, the pairs conjugate."""
    from mobman_ros.core import kernels
    from mobman_ros.core.dynamics.modes import COND_LIMIT, REFINE_STEPS, REFINE_TOLERANCE

    A0 = make(3)
    rng = np.random.default_rng(5)
    A1 = np.stack([A0 + size * np.abs(A0).max() * rng.normal(size=A0.shape) * (A0 != 0.0)
                   for size in (1e-5, 1e-4, 1e-3)])
    seed, ok = mechanical_modes(np.broadcast_to(A0, A1.shape))
    assert ok.all()
    lam, V, W, refined = kernels.refined_modes(A1, seed.flat(),
                                               RefineSettings(COND_LIMIT, REFINE_TOLERANCE, REFINE_STEPS))
    assert refined.all()
    modes, ok = mechanical_modes(A1, near=seed)
    assert ok.all()
    np.testing.assert_array_equal(modes.lam, lam)
    for p, A in enumerate(A1):
        want = np.linalg.eigvals(A)
        nearest = np.abs(want[:, None] - modes.lam[p][None, :]).min(axis=0)
        assert nearest.max() < REFINE_TOLERANCE * np.abs(want).max()
        np.testing.assert_allclose(modes.W[p] @ modes.V[p], np.eye(len(A)), rtol=0, atol=1e-12)
        want = scipy_expm(0.3 * A)
        np.testing.assert_allclose(modes.transition(0.3)[p], want, rtol=0, atol=REFINE_TOLERANCE * np.abs(want).max())
        pairs = np.flatnonzero(modes.lam[p].imag > 0.0)
        np.testing.assert_array_equal(modes.V[p][:, pairs + 1], np.conj(modes.V[p][:, pairs]))
        np.testing.assert_array_equal(modes.lam[p][pairs + 1], np.conj(modes.lam[p][pairs]))


@pytest.mark.parametrize("seed_damping, damping", [(1.9, 2.1), (2.1, 1.9), (1.0, 1.0)])
def test_the_refinement_refuses_where_modes_meet_or_the_matrix_is_far(seed_damping, damping):
    """An oscillator whose pair turns real (or real modes that turn a pair) across critical damping, and a matrix
    unrelated to the seed's: the refinement does not converge there, and mechanical_modes decomposes afresh."""
    from mobman_ros.core import kernels
    from mobman_ros.core.dynamics.modes import COND_LIMIT, REFINE_STEPS, REFINE_TOLERANCE

    if seed_damping == damping:  # far: another system altogether
        A0, A1 = damped_system(4, 1), damped_system(4, 2)
    else:
        A0, A1 = (np.array([[0.0, 1.0], [-1.0, -c]]) for c in (seed_damping, damping))
    seed, _ = mechanical_modes(A0[None])
    *_, refined = kernels.refined_modes(A1[None], seed.flat(), RefineSettings(COND_LIMIT, REFINE_TOLERANCE,
                                                                              REFINE_STEPS))
    assert not refined[0]
    modes, ok = mechanical_modes(A1[None], near=seed)
    assert ok[0]
    np.testing.assert_allclose(modes.lam[0], np.linalg.eigvals(A1), rtol=1e-12)


def test_equal_uncoupled_modes_are_refined_without_dividing_by_their_gap():
    """Two identical oscillators apart (a pair of equal eigenvalues, uncoupled: their gap and coupling both
    exactly 0), refined from their own modes and from a slightly changed copy: the modes of numpy and the
    exponential of scipy, no division by zero."""
    osc = np.array([[0.0, 1.0], [-4.0, -0.4]])
    A = np.zeros((4, 4))
    A[:2, :2] = A[2:, 2:] = osc
    seed, _ = mechanical_modes(A[None])
    changed = A.copy()
    changed[3, 2] -= 1e-3
    from mobman_ros.core import kernels
    from mobman_ros.core.dynamics.modes import COND_LIMIT, REFINE_STEPS, REFINE_TOLERANCE

    for target in (A, changed):
        *_, refined = kernels.refined_modes(target[None], seed.flat(),
                                            RefineSettings(COND_LIMIT, REFINE_TOLERANCE, REFINE_STEPS))
        assert refined[0]  # refined, not decomposed afresh
        modes, ok = mechanical_modes(target[None], near=seed)
        assert ok[0]
        want = np.linalg.eigvals(target)
        assert np.abs(want[:, None] - modes.lam[0][None, :]).min(axis=0).max() < 1e-12 * np.abs(want).max()
        np.testing.assert_allclose(modes.transition(0.3)[0], scipy_expm(0.3 * target), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="near"):
        mechanical_modes(np.stack([A, A]), near=seed)
