"""Stationary covariance: closed forms and frequency-domain integrals."""

import numpy as np
import pytest

from conftest import rod, single_link
from planar_reference.builder import build_linear_model
from planar_reference.covariance import stationary_covariance
from mobman_ros.core.errors import NoStationaryCovarianceError
from mobman_ros.core.model.spec import parse_model
from reference import frequency_domain_covariance

POSES = [(0.0, 0.0), (0.3, 0.5), (np.pi / 2, 0.0), (1.1, -2.3)]


@pytest.mark.parametrize("theta", [0.0, 0.4, 1.2, -2.5])
def test_single_link_closed_form(theta):
    q, k, c = 0.7, 4000.0, 8.0
    spec = single_link(q=q, stiffness=k, damping=c)
    link = spec.links[0]
    a1 = link.inertia + link.mass * link.com ** 2
    a2 = link.mass * link.com
    wn = np.sqrt(k / a1)
    xi = c / (2 * np.sqrt(k * a1))
    b = a2 * np.cos(theta) / a1
    var_q = q * b ** 2 / (4 * xi * wn ** 3)  # MODEL.md section 4
    cov = stationary_covariance(build_linear_model(spec, [theta]))
    assert cov.joint_covariance[0, 0, 0] == pytest.approx(var_q, rel=1e-10)
    assert cov.joint_velocity_covariance[0, 0, 0] == pytest.approx(var_q * wn ** 2, rel=1e-10)
    J = link.length * np.array([-np.sin(theta), np.cos(theta)])
    np.testing.assert_allclose(cov.tip_covariance[0], var_q * np.outer(J, J), rtol=1e-10, atol=1e-18)  # (4.15)
    assert cov.principal.variances[0, 1] == pytest.approx(0.0, abs=1e-15 + 1e-9 * var_q)


@pytest.mark.parametrize("theta", POSES)
def test_nonwheeled_equals_frequency_integral(theta):
    spec = parse_model(dict(model="nonwheeled", links=[rod("a"), rod("b", damping=3.0)],
                            base_excitation={"intensity": {"x": 0.3, "z": 1.0, "pitch": 0.2}}))
    m = build_linear_model(spec, theta)
    cov = stationary_covariance(m)
    Rq = np.zeros((2, 2))
    Rv = np.zeros((2, 2))
    for axis, q in enumerate((0.3, 1.0, 0.2)):  # independent axes add
        f = m.base_accel_inputs[0, :, axis]
        rq, rv = frequency_domain_covariance(m.mass[0], m.damping, m.stiffness,
                                             lambda w, q=q: np.full(w.shape, q / (2 * np.pi)),
                                             lambda w, f=f: np.tile(f.astype(complex), (w.size, 1)))
        Rq += rq
        Rv += rv
    # (reached 1.5e-14 and 4.9e-15 of the largest entry)
    np.testing.assert_allclose(cov.joint_covariance[0], Rq, rtol=1e-12, atol=1e-12 * np.abs(Rq).max())
    np.testing.assert_allclose(cov.joint_velocity_covariance[0], Rv, rtol=1e-12, atol=1e-12 * np.abs(Rv).max())


def road_psd(road, v):
    return lambda w: road.variance * road.alpha * abs(v) / (np.pi * (w * w + (road.alpha * v) ** 2))


@pytest.mark.parametrize("theta", POSES)
@pytest.mark.parametrize("speed", [0.5, 5.0])
def test_quarter_car_equals_frequency_integral(quarter_car, theta, speed):
    m = build_linear_model(quarter_car, theta)
    cov = stationary_covariance(m, speed)
    fd, fv = m.road_stiffness_inputs[0], m.road_damping_inputs[0]
    Rq, Rv = frequency_domain_covariance(m.mass[0], m.damping, m.stiffness, road_psd(quarter_car.road, speed),
                                         lambda w: fd + 1j * w[:, None] * fv)
    # (reached 1.6e-14, 2.3e-14 and 1.6e-14 of the largest entry)
    np.testing.assert_allclose(cov.joint_covariance[0], Rq, rtol=1e-12, atol=1e-12 * np.abs(Rq).max())
    np.testing.assert_allclose(cov.joint_velocity_covariance[0], Rv, rtol=1e-12, atol=1e-12 * np.abs(Rv).max())
    J = m.tip_jacobian[0, :2]
    np.testing.assert_allclose(cov.tip_covariance[0], J @ Rq @ J.T, rtol=1e-12, atol=1e-12 * np.abs(Rq).max())


@pytest.mark.parametrize("theta", POSES)
@pytest.mark.parametrize("speed", [3.0, -3.0])
def test_half_car_equals_frequency_integral(half_car, theta, speed):
    m = build_linear_model(half_car, theta)
    cov = stationary_covariance(m, speed)
    tau = half_car.wheelbase / abs(speed)
    lead, trail = (0, 1) if speed > 0 else (1, 0)  # driving backward, the rear wheel leads
    g_lead = lambda w: m.road_stiffness_inputs[lead] + 1j * w[:, None] * m.road_damping_inputs[lead]  # noqa: E731
    g_trail = lambda w: m.road_stiffness_inputs[trail] + 1j * w[:, None] * m.road_damping_inputs[trail]  # noqa: E731
    Rq, Rv = frequency_domain_covariance(m.mass[0], m.damping, m.stiffness, road_psd(half_car.road, speed),
                                         lambda w: g_lead(w) + g_trail(w) * np.exp(-1j * w * tau)[:, None], tau=tau)
    # (reached 4.1e-13 and 1.5e-6 of the largest entry: the reference's velocity integral, whose tail beyond
    # the resolved oscillation of the delay decays only as 1 / omega^2, is the coarser)
    np.testing.assert_allclose(cov.joint_covariance[0], Rq, rtol=1e-11, atol=1e-11 * np.abs(Rq).max())
    np.testing.assert_allclose(cov.joint_velocity_covariance[0], Rv, rtol=1e-6, atol=1e-6 * np.abs(Rv).max())


def test_half_car_delay_terms_matter(half_car):
    # dropping the wheel-to-wheel correlation changes the tip variance by tens of percent
    m = build_linear_model(half_car, [0.0, 0.0])
    cov = stationary_covariance(m, 3.0)
    Rq_indep = sum(frequency_domain_covariance(
        m.mass[0], m.damping, m.stiffness, road_psd(half_car.road, 3.0),
        lambda w, s=s: m.road_stiffness_inputs[s] + 1j * w[:, None] * m.road_damping_inputs[s])[0] for s in (0, 1))
    J = m.tip_jacobian[0, :2]
    ratio = cov.tip_covariance[0, 1, 1] / (J @ Rq_indep @ J.T)[1, 1]
    assert abs(ratio - 1.0) > 0.1


def test_at_rest_is_the_vehicle_resting_on_the_road(quarter_car, half_car):
    for spec in (quarter_car, half_car):
        m = build_linear_model(spec, [0.3, 0.5])
        rest = stationary_covariance(m, 0.0)
        slow = stationary_covariance(m, 1e-4)
        assert np.all(np.isfinite(rest.state_covariance))
        # the body sits on undeflected springs: heave + x_s pitch = y_s for every wheel,
        # the wheels' road heights correlated by e^{-alpha L}; the arm is undeflected
        var = spec.road.variance
        if spec.model == "quarter_car":
            heave_pitch = np.array([[var]])
        else:
            (xf, xr), L = (s.x for s in spec.suspensions), spec.wheelbase
            rho = np.exp(-spec.road.alpha * L)
            T = np.linalg.inv(np.array([[1.0, xf], [1.0, xr]]))  # (heave, pitch) from (y_f, y_r)
            heave_pitch = T @ (var * np.array([[1.0, rho], [rho, 1.0]])) @ T.T
        nb = heave_pitch.shape[0]
        np.testing.assert_allclose(rest.joint_covariance[0, :nb, :nb], heave_pitch, rtol=1e-12)
        np.testing.assert_allclose(rest.joint_covariance[0, nb:, :], 0.0, atol=1e-30)
        np.testing.assert_allclose(rest.joint_velocity_covariance, 0.0, atol=1e-30)
        # nothing vibrates relative to the body
        np.testing.assert_allclose(rest.tip_covariance_body, 0.0, atol=1e-30)
        np.testing.assert_allclose(slow.tip_covariance, rest.tip_covariance, rtol=2e-3,
                                   atol=2e-3 * rest.tip_covariance.max())  # the v -> 0+ limit


def test_undamped_mode_is_named():
    spec = single_link(damping=0.0)
    with pytest.raises(NoStationaryCovarianceError, match="undamped"):
        stationary_covariance(build_linear_model(spec, [0.2]))


def test_body_measure_grows_with_speed(quarter_car):
    m = build_linear_model(quarter_car, [0.0, 0.0])
    body = [stationary_covariance(m, v).principal_body.variances[0, 0] for v in (0.5, 2.0, 8.0)]
    assert body[0] < body[1] < body[2]


def test_quiet_base_gives_zero_covariance_not_a_singular_solve():
    spec = parse_model(dict(model="nonwheeled", links=[rod("j1")], base_excitation=dict(intensity=dict(z=0.0))))
    cov = stationary_covariance(build_linear_model(spec, [[0.2], [1.0]]))
    assert cov.state_covariance.shape == (2, 2, 2)
    assert not cov.state_covariance.any() and not cov.tip_covariance.any()
    # undamped too: nothing excites it, so there is nothing to be unbounded (not an "undamped" error)
    quiet_undamped = single_link(q=0.0, damping=0.0)
    assert not stationary_covariance(build_linear_model(quiet_undamped, [0.3])).state_covariance.any()


def test_mode_damped_only_through_coupling_takes_the_eigenvalue_path():
    # the elbow has no damper of its own but the shoulder's damps it through the mass coupling: C is only
    # semi-definite, so the compiled fast path is not taken; the general path must agree with scipy
    import scipy.linalg

    from planar_reference.statespace import build_state_space, noise_intensity

    spec = parse_model(dict(model="nonwheeled", links=[rod("j1"), rod("j2", damping=0.0)],
                            base_excitation=dict(intensity=dict(z=1.0, x=0.3))))
    model = build_linear_model(spec, [0.4, 0.9])
    cov = stationary_covariance(model)
    ss = build_state_space(model)
    ref = scipy.linalg.solve_continuous_lyapunov(ss.A[0], -noise_intensity(model, ss, 0.0)[0])
    np.testing.assert_allclose(cov.state_covariance[0], ref, rtol=1e-8, atol=1e-12 * np.abs(ref).max())
