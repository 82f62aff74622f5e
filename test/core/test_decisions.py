"""Speed and acceleration limits against a brute-force scan and an ODE solver."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import CONFIG
from mobman_ros.core.analysis.decisions import acceleration_limit, major_sigma, speed_limit
from mobman_ros.core.errors import ModelSpecError
from mobman_ros.core.model.robot import load_any_model


def brute_force_limit(spec, theta, tolerance, sigma_level, top, measure, n=1500):
    """The first crossing on an even grid of n speeds from top / 1000, bisected to 1e-9."""
    grid = np.linspace(top * 1e-3, top, n)
    values = np.array([sigma_level * major_sigma(spec, theta, v, measure) for v in grid])
    above = np.flatnonzero(values > tolerance)
    if not above.size:
        return top
    if above[0] == 0:
        return 0.0
    lo, hi = grid[above[0] - 1], grid[above[0]]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if sigma_level * major_sigma(spec, theta, mid, measure) > tolerance else (mid, hi)
    return lo


@pytest.mark.parametrize("model,theta,tolerance,measure", [
    ("quarter_car_two_link.yaml", [0.0, 0.6], 0.02, "body"),
    ("half_car_two_link.yaml", [0.0, 0.6], 0.05, "level"),
    ("half_car_two_link.yaml", [0.0, 0.6], 0.3, "velocity"),
    ("ur5e_husky.yaml", [0.0, -1.2, 1.6, -1.9, -1.57, 0.0], 1e-3, "body"),
])
def test_speed_limit_equals_a_brute_force_scan(model, theta, tolerance, measure):
    spec = load_any_model(CONFIG / model)
    got = speed_limit(spec, theta, tolerance, measure=measure)
    ref = brute_force_limit(spec, theta, tolerance, 2.0, got.max_speed, measure, n=300 if "ur5e" in model else 1500)
    assert got.limited and got.speed_limit == pytest.approx(ref, rel=2e-6)
    assert got.sigma_major_at_limit * 2.0 == pytest.approx(tolerance, rel=1e-5)


def test_the_first_crossing_where_the_variance_is_not_monotonic():
    """The half car's body measure at this pose peaks near 1.7 m/s (8.0 mm), dips (7.3 mm) and rises again: a
    tolerance between the two is first crossed before the peak, though faster speeds in the dip keep it."""
    spec = load_any_model(CONFIG / "half_car_two_link.yaml")
    theta = [1.2, -0.5]
    tolerance = 2.0 * 7.7e-3
    got = speed_limit(spec, theta, tolerance)
    ref = brute_force_limit(spec, theta, tolerance, 2.0, got.max_speed, "body")
    assert got.speed_limit == pytest.approx(ref, rel=2e-6) and got.speed_limit < 1.74
    dip = np.linspace(got.speed_limit, 10.0, 400)
    assert min(2.0 * major_sigma(spec, theta, v, "body") for v in dip) < tolerance  # not monotonic: back below


def test_unlimited_and_limited_to_zero():
    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    theta = [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
    free = speed_limit(spec, theta, 0.05)
    assert not free.limited and free.speed_limit == 1.0 == free.max_speed  # the model's limits.max_speed
    stopped = speed_limit(load_any_model(CONFIG / "quarter_car_two_link.yaml"), [0.0, 0.6], 1e-4, measure="level")
    assert stopped.limited and stopped.speed_limit == 0.0


@pytest.mark.parametrize("kwargs,key", [({"tolerance": 0.0}, "tolerance"), ({"tolerance": -1.0}, "tolerance"),
                                        ({"sigma_level": 0.0}, "sigma_level"), ({"measure": "tip"}, "measure"),
                                        ({"max_speed": -2.0}, "max_speed")])
def test_bad_requests_name_the_key(kwargs, key):
    spec = load_any_model(CONFIG / "quarter_car_two_link.yaml")
    args = {"tolerance": 0.01, **kwargs}
    tolerance = args.pop("tolerance")
    with pytest.raises(ModelSpecError) as err:
        speed_limit(spec, [0.0, 0.6], tolerance, **args)
    assert err.value.key == key
    with pytest.raises(ModelSpecError) as err:
        speed_limit(load_any_model(CONFIG / "nonwheeled_two_link.yaml"), [0.0, 0.6], 0.01)
    assert err.value.key == "model"


def test_acceleration_limit_equals_an_ode_solution():
    """The step response of the mean deflection by scipy's ODE solver from the second-order equations."""
    from planar_reference.builder import build_linear_model

    from mobman_ros.core.model.spec import load_model

    spec = load_any_model(CONFIG / "quarter_car_two_link.yaml")
    theta = [0.0, 0.6]
    got = acceleration_limit(spec, theta, 5e-3)
    model = build_linear_model(load_model(CONFIG / "quarter_car_two_link.yaml"), theta)  # the planar builder's
    D, C, K, f = model.mass[0], model.damping, model.stiffness, model.forward_accel_input[0]
    J = model.tip_jacobian_body[0][:2]
    n = D.shape[0]

    def rhs(t, y):
        return np.concatenate([y[n:], np.linalg.solve(D, f - C @ y[n:] - K @ y[:n])])

    sol = solve_ivp(rhs, (0.0, 20.0), np.zeros(2 * n), max_step=1e-3, rtol=1e-10, atol=1e-13)
    peak = np.linalg.norm(J @ sol.y[:n], axis=0).max()
    static = np.linalg.norm(J @ np.linalg.solve(K, f))
    assert got.quasi_static == pytest.approx(5e-3 / static, rel=1e-12)
    assert got.acceleration_limit == pytest.approx(5e-3 / peak, rel=4e-5)  # (reached: 1.2e-5, the sampled peak)
    assert 1.0 < got.overshoot <= 2.0 + 1e-9


def test_the_settled_gate_waits_for_the_dwell_and_holds_through_the_hysteresis_band():
    from mobman_ros.core.analysis.decisions import SettledGate

    gate = SettledGate(tolerance=0.01, sigma_level=2.0, hysteresis=0.2, dwell=0.5)
    assert gate.update(0.0, 0.006, 0.0) is False  # 2 sigma = 12 mm > 10 mm
    assert gate.update(0.1, 0.0035, 0.0) is False  # 7 mm <= 8 mm: the dwell starts
    assert gate.update(0.5, 0.0035, 0.0) is False  # 0.4 s below
    assert gate.update(0.6, 0.0035, 0.0) is True  # 0.5 s below
    assert gate.update(0.7, 0.0045, 0.0) is True  # 9 mm: in the band, still settled
    assert gate.update(0.8, 0.0, 0.0101) is False  # the mean alone exceeds
    assert gate.update(0.9, 0.0045, 0.0) is False  # in the band: not settled again without the dwell
    assert gate.update(1.0, 0.001, 0.0) is False  # below from 1.0 s
    assert gate.update(1.4, 0.0045, 0.0) is False  # back in the band: the dwell is broken
    assert gate.update(1.6, 0.001, 0.0) is False
    assert gate.update(2.1, 0.001, 0.0) is True
    assert gate.update(2.2, float("nan"), 0.0) is False  # a non-finite reading is never settled


@pytest.mark.parametrize("key,kwargs", [("tolerance", {"tolerance": 0.0}), ("tolerance", {"tolerance": -1.0}),
                                        ("sigma_level", {"tolerance": 0.01, "sigma_level": 0.0}),
                                        ("settled_hysteresis", {"tolerance": 0.01, "hysteresis": 1.0}),
                                        ("settled_dwell", {"tolerance": 0.01, "dwell": -0.1})])
def test_a_bad_settled_gate_is_refused_by_name(key, kwargs):
    from mobman_ros.core.analysis.decisions import SettledGate

    with pytest.raises(ModelSpecError, match=key):
        SettledGate(**kwargs)
