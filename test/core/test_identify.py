"""Identification: propagation matrix, rank, recovery, calibrated errors, experiment design.

The thesis's two-link arm with table 10.1's nominal and actual values (the
tables are inconsistent, MODEL.md says: validate synthetically). Under base
excitation the exciting force is inertial too, so scaling K, D and F0
together leaves every tip amplitude unchanged: stiffness and inertia are
identifiable only up to one overall scale, and with the lengths known the
thesis's a3 = l1 a4. The true rank of (k1, k2, m1, h1, J1, m2, h2, J2) is
therefore 6 independent combinations (k1, k2, a1, a2, a4, a5) minus the
scale: 5. One known parameter (a joint stiffness from a static test) fixes
the scale.
"""

import numpy as np
import pytest

from conftest import CONFIG
from mobman_ros.core.identification.identify import (PLANE_COMPONENTS, HarmonicTest, IdentificationError, identifiability,
                                                     identifiability_index, identify, parameter_names,
                                                     parameter_values, plan_experiment, propagation_matrix,
                                                     tip_amplitudes, with_parameters)
from mobman_ros.core.model.robot import load_any_model, planar_as_chain
from mobman_ros.core.model.spec import parse_model


def arm(k1, k2, m1, m2, I1, I2, c1, c2, damping=0.0):
    return planar_as_chain(parse_model(dict(model="nonwheeled", links=[
        dict(name="j1", length=1.0, mass=m1, com=c1, inertia=I1, stiffness=k1, damping=damping),
        dict(name="j2", length=1.0, mass=m2, com=c2, inertia=I2, stiffness=k2, damping=damping)],
        base_excitation={"intensity": {"z": 1.0}})))


NOMINAL = arm(4596, 3215, 5.6, 3.5, 2.5, 1.9, 0.35, 0.45)  # table 10.1
ACTUAL = arm(4656, 3325, 6.0, 3.9, 2.7, 2.2, 0.45, 0.35)
CASE1 = np.radians([[0, 0], [10, 45.5], [0, 85.6], [45, 135], [115, 180]])  # table 10.2
FREQS = (10.0, 35.0, 80.0)  # rad/s, away from the resonances (17.7 and 56 rad/s nominal)


def lumped(spec):
    """The thesis's a1, a2, a4 (= a3 / l1), a5 and k1, k2 (4.26-4.30, corrected); both links 1 m long."""
    k1, k2, m2, J1, J2, h1, h2 = parameter_values(spec, ["j1.stiffness", "j2.stiffness", "j2.mass", "j1.joint_inertia",
                                                         "j2.joint_inertia", "j1.first_moment", "j2.first_moment"])
    return np.array([k1, k2, J1 + m2 + J2, J2, h2, h1 + m2])


def in_plane(x):
    """Amplitudes of a planar arm as measured: x, z and the rotation about y; the rest not measured."""
    out = np.full(x.shape, np.nan + 0j)
    out[..., PLANE_COMPONENTS] = x[..., PLANE_COMPONENTS]
    return out


def make_tests(actual, poses, freqs=FREQS, noise=1e-9, rng=None, axes=("z",)):
    tests = [HarmonicTest(th, w, axis, 1.0 + 0j, np.zeros(6, complex), np.full(6, noise))
             for th in poses for w in freqs for axis in axes]
    x = tip_amplitudes(actual, tests)
    if rng is not None:
        x = x + noise * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape))
    if actual.plane:
        x = in_plane(x)
    return [HarmonicTest(t.theta, t.omega, t.axis, t.base_amplitude, x[i], t.noise) for i, t in enumerate(tests)]


def test_propagation_matrix_against_finite_differences():
    tests = make_tests(ACTUAL, CASE1)
    names = parameter_names(NOMINAL)
    P = propagation_matrix(NOMINAL, tests, names)
    values = parameter_values(NOMINAL, names)
    for j, name in enumerate(names):
        h = 1e-6 * max(values[j], 1.0)
        up = tip_amplitudes(with_parameters(NOMINAL, [name], [values[j] + h]), tests)
        down = tip_amplitudes(with_parameters(NOMINAL, [name], [values[j] - h]), tests)
        fd = (up - down) / (2 * h)
        np.testing.assert_allclose(P[:, :, j], fd, rtol=1e-5, atol=1e-9 * np.abs(P).max())


def test_rank_is_the_true_rank():
    tests = make_tests(ACTUAL, CASE1)
    names = [n for n in parameter_names(NOMINAL) if not n.endswith("damping")]
    ident = identifiability(NOMINAL, tests, names)
    assert ident.rank == 5
    assert ident.kappa[4] > 1e6 and np.all(ident.kappa[:4] < 100)
    # the rank of the map to the lumped terms, minus the scale, says the same
    J = np.array([(lumped(with_parameters(NOMINAL, [n], [v * 1.001])) - lumped(NOMINAL)) / (v * 0.001)
                  for n, v in zip(names, parameter_values(NOMINAL, names))])
    assert np.linalg.matrix_rank(J / np.abs(J).max(axis=0), tol=1e-8) - 1 == ident.rank


def known_k1():
    """The nominal model with k1 measured (a static test): it fixes the scale."""
    return with_parameters(NOMINAL, ["j1.stiffness"], parameter_values(ACTUAL, ["j1.stiffness"]))


FREE = ["j1.first_moment", "j1.joint_inertia", "j2.stiffness", "j2.first_moment", "j2.joint_inertia"]


def test_noise_free_recovery_of_the_identifiable_combinations():
    result = identify(known_k1(), make_tests(ACTUAL, CASE1), FREE)
    assert result.converged and result.identifiability.rank == 5 and result.identified.all()
    np.testing.assert_allclose(lumped(result.corrected(known_k1())), lumped(ACTUAL), rtol=1e-7)
    assert result.residual_rms_after < 1e-6 * result.residual_rms_before


def test_noisy_estimates_lie_within_their_standard_errors():
    rng = np.random.default_rng(3)
    scale = np.nanmean(np.abs(in_plane(tip_amplitudes(ACTUAL, make_tests(ACTUAL, CASE1)))))
    z = []
    for _ in range(40):
        tests = make_tests(ACTUAL, CASE1, noise=0.01 * scale, rng=rng)
        result = identify(known_k1(), tests, FREE)
        assert result.converged
        # the values the free parameters take when the combinations are right (masses stay nominal)
        truth = identify(known_k1(), make_tests(ACTUAL, CASE1), FREE).estimate
        z.extend((result.estimate - truth) / result.std_error)
    z = np.array(z)
    assert 0.5 < np.mean(z ** 2) < 1.6  # calibrated: chi-square per degree of freedom ~ 1
    assert np.mean(np.abs(z) < 2) > 0.85


def test_too_few_tests_names_how_many_more():
    only_z = [HarmonicTest(t.theta, t.omega, t.axis, t.base_amplitude,
                           np.where(np.arange(6) == 2, t.tip_amplitude, np.nan), t.noise)
              for t in make_tests(ACTUAL, CASE1[:2], freqs=(10.0,))]
    with pytest.raises(IdentificationError, match=r"4 real measurements for 5 .* at least 1 more test"):
        identify(known_k1(), only_z, FREE)


def test_plan_beats_random_plans():
    grid = np.radians([[a, b] for a in range(0, 180, 30) for b in range(-150, 180, 30)])
    candidates = make_tests(ACTUAL, grid, freqs=(10.0, 35.0, 80.0))
    plan = plan_experiment(known_k1(), candidates, 6, FREE)
    planned = identifiability_index(known_k1(), [candidates[i] for i in plan], FREE)
    rng = np.random.default_rng(0)
    random_ids = [identifiability_index(known_k1(), [candidates[i] for i in rng.choice(len(candidates), 6, False)],
                                        FREE) for _ in range(30)]
    assert planned > max(random_ids)


def lumped_error(result, spec):
    """Thesis (9.43) over the identifiable combinations (k2, a1, a2, a4, a5; k1 is known)."""
    from mobman_ros.core.identification.identify import relative_error

    return relative_error(lumped(result.corrected(spec))[1:], lumped(ACTUAL)[1:])


CASES = {  # table 10.2 pose sets (deg), table 10.3 estimation errors, and the mean error reached here
    1: ([[0, 0], [10, 45.5], [0, 85.6], [45, 135], [115, 180]], 0.0858, 0.0030),
    2: ([[0, 90], [170, 45.5], [60, 177], [45, 90], [120, 160], [45, 45]], 0.1487, 0.0023),
    3: ([[0, 90], [170, 45.5], [60, 177], [45, 90], [120, 160], [45, 45], [66, 204], [130, 140], [37, 53]], 0.1702,
        0.0020),
    4: ([[0, 0], [10, 45.5], [0, 85.6], [45, 135], [115, 180], [90, 90], [90, 45.5], [177, 60], [90, 45],
         [120, 160], [45, 45]], 2.80, 0.0015),
    5: ([[0, 90], [90, 45.5], [90, 180], [270, 0], [0, 270], [45, 45], [71, 199], [185, 85], [90, 10], [0, 270],
         [11, 79], [20, 56], [87, 42]], 2.25, 0.0021),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_relative_error_beats_table_10_3(case):
    # the same pose sets, with 1 % amplitude noise (the thesis states none): far below the thesis's errors, and
    # within 3x of the mean reached over these 10 seeded repetitions
    poses, thesis_error, reached = CASES[case]
    poses = np.radians(poses)
    rng = np.random.default_rng(11 + case)
    scale = np.nanmean(np.abs(in_plane(tip_amplitudes(ACTUAL, make_tests(ACTUAL, poses)))))
    errors = [lumped_error(identify(known_k1(), make_tests(ACTUAL, poses, noise=0.01 * scale, rng=rng), FREE),
                           known_k1()) for _ in range(10)]
    assert np.mean(errors) < min(thesis_error, 3.0 * reached)


def test_planned_tests_estimate_better_than_random_ones():
    grid = np.radians([[a, b] for a in range(0, 180, 30) for b in range(-150, 180, 30)])
    candidates = make_tests(ACTUAL, grid, freqs=(10.0, 35.0, 80.0))
    scale = np.nanmean(np.abs(in_plane(tip_amplitudes(ACTUAL, candidates))))
    plan = plan_experiment(known_k1(), candidates, 6, FREE)
    rng = np.random.default_rng(5)

    def error(indices):
        picked = [candidates[i] for i in indices]
        x = in_plane(tip_amplitudes(ACTUAL, picked))
        x = x + 0.02 * scale * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape))
        tests = [HarmonicTest(t.theta, t.omega, t.axis, t.base_amplitude, x[k], np.full(6, 0.02 * scale))
                 for k, t in enumerate(picked)]
        return lumped_error(identify(known_k1(), tests, FREE), known_k1())

    planned = np.mean([error(plan) for _ in range(15)])
    random_plans = [rng.choice(len(candidates), 6, replace=False) for _ in range(15)]
    randomised = np.mean([error(p) for p in random_plans])
    assert planned < randomised


def test_urdf_arm_standard_errors_are_honest():
    """A 7-joint URDF arm, 16 tests along x, y and z: over 40 noisy repetitions every identified stiffness and damping
    lies within its standard errors as often as a normal error would (chi-square per parameter, 99.9 % bounds with a
    Bonferroni share), and the fit of exact amplitudes is exact."""
    from scipy.stats import chi2

    from mobman_ros.core.dynamics.modes import natural_frequencies
    from mobman_ros.core.dynamics.spatial import build_spatial_model

    nominal = load_any_model(CONFIG / "arm7_shaker.yaml")
    names = parameter_names(nominal)
    values = parameter_values(nominal, names)
    change = np.resize([0.06, -0.04, 0.08, -0.05, 0.03], len(names))
    poses = np.random.default_rng(4).uniform(-2.0, 2.0, (8, 7))
    tests = []
    for theta in poses:
        model = build_spatial_model(nominal, theta)
        wn = natural_frequencies(model.mass, model.stiffness)
        tests += [HarmonicTest(theta, w, axis, 1.0, np.zeros(6, complex), np.zeros(6))
                  for w in (0.6 * wn[0], np.sqrt(wn[1] * wn[2])) for axis in "xyz"]
    noise = np.array([1.2e-6] * 3 + [2e-6] * 3)  # 30 um and 50 urad over 1200 samples

    def measured(spec):
        x = tip_amplitudes(spec, tests)
        return x, [HarmonicTest(t.theta, t.omega, t.axis, t.base_amplitude, x[i], noise) for i, t in enumerate(tests)]

    # which parameters the tests determine depends on the nominal model and the tests only; the actual robot
    # differs in those (what the tests cannot see stays nominal, so that the fit of exact amplitudes is exact)
    kept = identify(nominal, measured(nominal)[1], names, max_relative_error=0.3).identified
    actual = with_parameters(nominal, names, values * (1 + change * kept))
    x, exact = measured(actual)
    reference = identify(nominal, exact, names, max_relative_error=0.3)
    assert np.array_equal(reference.identified, kept) and 0 < (~kept).sum() < 4
    np.testing.assert_allclose(reference.estimate[kept], parameter_values(actual, names)[kept], rtol=1e-8)
    rng = np.random.default_rng(8)
    z = []
    for _ in range(40):
        noisy = x + noise * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape))
        result = identify(nominal, [HarmonicTest(t.theta, t.omega, t.axis, 1.0, noisy[i], noise)
                                    for i, t in enumerate(tests)], names, max_relative_error=0.3)
        assert result.converged and np.array_equal(result.identified, kept)
        z.append((result.estimate - parameter_values(actual, names)) / result.std_error)
    z2 = np.sum(np.array(z)[:, kept] ** 2, axis=0)
    share = 1e-3 / kept.sum()
    assert np.all(z2 > chi2.ppf(share / 2, 40)) and np.all(z2 < chi2.ppf(1 - share / 2, 40)), z2 / 40
