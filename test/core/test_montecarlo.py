"""Analytic covariances of the planar models, as the chain models every tool takes, against Monte Carlo.

The simulator draws sample paths (exact discretisation; the road simulated
in space, both wheels of the half car on the same drawn road). Tolerances
come from the sampling error of a Gaussian sample covariance:
Var(S_ij) = (R_ii R_jj + R_ij^2) / n.
"""

import numpy as np
import pytest

from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_stationary_covariance
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator
from mobman_ros.core.model.robot import as_chain
from mobman_ros.core.simulation import (cell_schedule_constant_accel, cell_schedule_constant_speed,
                                       simulate_road_drive, simulate_white_base)

Z_MAX = 4.5  # many elements are compared: keep false alarms negligible


def assert_sample_covariance(samples, R, what):
    n = samples.shape[0]
    S = np.cov(samples, rowvar=False, bias=False)
    d = np.sqrt(np.diag(R))
    se = np.sqrt((np.outer(d, d) ** 2 + R ** 2) / n)
    mask = np.diag(R) > 1e-14 * np.diag(R).max()
    z = np.abs(S - R)[np.ix_(mask, mask)] / se[np.ix_(mask, mask)]
    assert z.max() < Z_MAX, f"{what}: max z-score {z.max():.2f}"
    return z.max()


def tip_samples(model, states):
    """The tip's pose deflection (6) and velocity (3) of each sample."""
    f = model.n_free
    J = model.tip_jacobian
    return np.concatenate([states[:, :f] @ J.T, states[:, f:2 * f] @ J[:3].T], axis=1)


def tip_cov(model, P):
    f = model.n_free
    J = model.tip_jacobian
    T = np.zeros((9, P.shape[0]))
    T[:6, :f] = J
    T[6:, f:2 * f] = J[:3]
    return T @ P @ T.T


def test_nonwheeled_white_base(nonwheeled):
    theta = [0.2, 0.9]
    rng = np.random.default_rng(11)
    states = simulate_white_base(nonwheeled, theta, 0.01, 800, 12000, rng)
    spec = as_chain(nonwheeled)
    model = build_spatial_model(spec, theta)
    prop = SpatialTransientPropagator(spec)
    prop.initialize(theta)
    prop.P = np.zeros_like(prop.P)  # from rest, as the samples start
    for k in range(800):
        prop.step(0.01, theta)
        if (k + 1) in (50, 800):
            assert_sample_covariance(states[k + 1], prop.P, f"joint state at step {k + 1}")
            assert_sample_covariance(tip_samples(model, states[k + 1]), tip_cov(model, prop.P), "tip")
    stat = spatial_stationary_covariance(spec, theta).state_covariance
    assert_sample_covariance(states[-1], stat, "stationary")


def propagate_schedule(spec, theta, schedule, record_every, start_up=True):
    """The propagator's state covariance from rest along ``schedule``; ``start_up`` False zeroes the start-up term
    (the thesis's (7.22): no correlation of the initial state with the road between the wheels)."""
    prop = SpatialTransientPropagator(as_chain(spec))
    prop.initialize(theta, speed=0.0)
    if not start_up:
        for line in prop._lines:
            line.restart(np.zeros_like(line.c0), line.direction)
    out = [prop.P.copy()]
    for k, (dt, v) in enumerate(zip(schedule.dt, schedule.speed)):
        prop.step(dt, theta, speed=v)
        if (k + 1) % record_every == 0:
            out.append(prop.P.copy())
    return out


@pytest.mark.parametrize("which", ["quarter_car", "half_car"])
def test_accelerating_start_from_rest(which, request):
    spec = request.getfixturevalue(which)
    theta = [0.0, 0.6]
    dx = spec.wheelbase / 26 if spec.model == "half_car" else 0.05
    schedule = cell_schedule_constant_accel(1.0, dx, 520)
    rng = np.random.default_rng(5)
    times, states = simulate_road_drive(spec, theta, schedule, 10000, rng, record_every=20)
    analytic = propagate_schedule(spec, theta, schedule, 20)
    model = build_spatial_model(as_chain(spec), theta)
    for k in range(0, len(times), 4):
        assert_sample_covariance(states[k], analytic[k], f"state at t = {times[k]:.2f} s")
        assert_sample_covariance(tip_samples(model, states[k]), tip_cov(model, analytic[k]), "tip")


def test_half_car_start_up_cross_term(half_car):
    """MODEL.md 5.3: with the start-up term the variance agrees; with the thesis's zero it does not."""
    theta = [0.0, 0.6]
    dx = half_car.wheelbase / 26
    schedule = cell_schedule_constant_speed(3.0, dx, 60)  # the rear wheel reaches x0 at cell 26
    rng = np.random.default_rng(9)
    n = 20000
    times, states = simulate_road_drive(half_car, theta, schedule, n, rng, record_every=2)
    analytic = propagate_schedule(half_car, theta, schedule, 2)
    worst_right = max(assert_sample_covariance(states[k], analytic[k], f"t = {times[k]:.3f}")
                      for k in range(1, len(times)))
    wrong = propagate_schedule(half_car, theta, schedule, 2, start_up=False)
    pitch = 1
    rel = max(abs(wrong[k][pitch, pitch] / analytic[k][pitch, pitch] - 1) for k in range(1, len(times)))
    assert rel > 0.1, f"the start-up term should matter: {rel:.3f}"
    se = np.sqrt(2.0 / n)
    sample = [np.var(states[k][:, pitch]) for k in range(len(times))]
    z_wrong = max(abs(sample[k] - wrong[k][pitch, pitch]) / (se * wrong[k][pitch, pitch]) for k in range(1, len(times)))
    assert z_wrong > Z_MAX and worst_right < Z_MAX
