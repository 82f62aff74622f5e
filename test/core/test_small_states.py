"""Small states (up to DIRECT_STATES, no road delay): the direct Lyapunov solve and the one-exponential step
against scipy's Bartels-Stewart and matrix exponential on the chain's own state space."""

import numpy as np
import pytest
import scipy.linalg

from conftest import CONFIG
from mobman_ros.core.dynamics.spatial import (DIRECT_STATES, build_spatial_model, spatial_state_space,
                                              stationary_state_covariance, undelayed_intensity)
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator
from mobman_ros.core.model.robot import as_chain, load_any_model
from mobman_ros.core.model.spec import parse_model

RNG = np.random.default_rng(8)


def three_links():
    links = [dict(name=f"j{i}", length=0.4, mass=2.0, com=0.2, inertia=0.03, stiffness=2000.0 + 500 * i,
                  damping=4.0) for i in range(3)]
    return as_chain(parse_model(dict(model="quarter_car", links=links, body={"mass": 40.0},
                                     suspensions=[{"stiffness": 8000.0, "damping": 300.0}],
                                     road={"type": "exponential", "variance": 1e-4, "alpha": 0.45})))


MODELS = {"quarter car": lambda: load_any_model(CONFIG / "quarter_car_two_link.yaml"),
          "shaken base": lambda: load_any_model(CONFIG / "nonwheeled_two_link.yaml"),
          "three links": three_links}


@pytest.mark.parametrize("name", MODELS)
def test_direct_stationary_solve_equals_bartels_stewart(name):
    spec = MODELS[name]()
    for _ in range(5):
        theta = RNG.uniform(-1.5, 1.5, spec.n_links)
        speed = float(RNG.uniform(0.5, 6.0))
        model = build_spatial_model(spec, theta)
        ss = spatial_state_space(model, speed)
        assert ss.A.shape[0] <= DIRECT_STATES
        reference = scipy.linalg.solve_continuous_lyapunov(ss.A, -undelayed_intensity(spec, ss, speed))
        P = stationary_state_covariance(model, speed)
        np.testing.assert_allclose(P, reference, rtol=0, atol=1e-10 * np.abs(reference).max())
        assert np.array_equal(P, P.T)


@pytest.mark.parametrize("name", MODELS)
def test_a_small_state_step_equals_scipys_exponentials(name):
    """One step of 10 ms at a new pose and speed under a forward acceleration: Phi P Phi^T + Qd and Phi m + gamma a
    with Phi, Qd (Van Loan's block) and gamma (the augmented exponential) from scipy's expm."""
    spec = MODELS[name]()
    theta0, theta1 = RNG.uniform(-1.0, 1.0, (2, spec.n_links))
    prop = SpatialTransientPropagator(spec)
    prop.initialize(theta0, 2.0, forward_accel=0.7)
    P0, m0 = prop.P.copy(), prop.mean.copy()
    dt, speed, accel = 0.01, 2.5, -1.3
    prop.step(dt, theta1, speed, accel)
    ss = spatial_state_space(build_spatial_model(spec, theta1), speed)
    A, Q, b = ss.A, undelayed_intensity(spec, ss, speed), ss.accel_input
    N = A.shape[0]
    E = scipy.linalg.expm(np.block([[-A, Q], [np.zeros((N, N)), A.T]]) * dt)
    Phi = E[N:, N:].T
    Qd = Phi @ E[:N, N:]
    F = scipy.linalg.expm(np.block([[A, b[:, None]], [np.zeros((1, N + 1))]]) * dt)
    P1 = Phi @ P0 @ Phi.T + Qd
    np.testing.assert_allclose(prop.P, P1, rtol=0, atol=1e-11 * np.abs(P1).max())
    m1 = Phi @ m0 + F[:N, N] * accel
    np.testing.assert_allclose(prop.mean, m1, rtol=0, atol=1e-11 * np.abs(m1).max())
