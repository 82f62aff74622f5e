"""The generic builder against the thesis's two-link formulas (corrected per MODEL.md)
and against numerically differentiated forward kinematics for any chain."""

import numpy as np
import pytest

from conftest import rod
from planar_reference.builder import build_linear_model, full_mass_matrix, modal_frequencies
from mobman_ros.core.errors import SingularMassMatrixError
from mobman_ros.core.model.spec import parse_model
from reference import numeric_mass_matrix

RNG = np.random.default_rng(7)


def thesis_nonwheeled_terms(spec):
    l1 = spec.links[0]
    l2 = spec.links[1]
    a1 = l1.inertia + l1.mass * l1.com ** 2 + l2.mass * l1.length ** 2 + l2.inertia + l2.mass * l2.com ** 2  # (4.26) corrected
    a2 = l2.inertia + l2.mass * l2.com ** 2
    a3 = l2.mass * l2.com * l1.length
    a4 = l2.mass * l2.com
    a5 = l1.mass * l1.com + l2.mass * l1.length
    return a1, a2, a3, a4, a5


def test_nonwheeled_two_link_matches_chapter_4():
    # unequal links so that the (4.26) erratum (m2 l1^2, not m2 l2^2) matters
    spec = parse_model(dict(model="nonwheeled", links=[rod("a", length=0.8, mass=4.0), rod("b", length=1.3, mass=2.0)],
                            base_excitation={"intensity": {"z": 1.0}}))
    a1, a2, a3, a4, a5 = thesis_nonwheeled_terms(spec)
    for t1, t2 in RNG.uniform(-np.pi, np.pi, (20, 2)):
        m = build_linear_model(spec, [t1, t2])
        D = np.array([[a1 + 2 * a3 * np.cos(t2), a2 + a3 * np.cos(t2)], [a2 + a3 * np.cos(t2), a2]])
        np.testing.assert_allclose(m.mass[0], D, rtol=1e-12, atol=1e-12)
        f2 = np.array([a5 * np.cos(t1) + a4 * np.cos(t1 + t2), a4 * np.cos(t1 + t2)])  # (4.42)-(4.43)
        np.testing.assert_allclose(-m.base_accel_inputs[0, :, 1], f2, atol=1e-12)  # force = -f2 * a_z
        l1, l2 = 0.8, 1.3
        J = np.array([[-l1 * np.sin(t1) - l2 * np.sin(t1 + t2), -l2 * np.sin(t1 + t2)],
                      [l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l2 * np.cos(t1 + t2)]])  # (4.49)-(4.52)
        np.testing.assert_allclose(m.tip_jacobian[0, :2], J, atol=1e-12)


def test_mode_reversal_and_sqrt3():
    # D12 = a2 + a3 cos(theta2) = 0 at +-131.81 deg for uniform 1 m rods (4.57)
    nonwheeled = parse_model(dict(model="nonwheeled", links=[rod("a"), rod("b")],
                                  base_excitation={"intensity": {"z": 1.0}}))
    grid = np.radians(np.linspace(-180, 180, 3601))
    m = build_linear_model(nonwheeled, np.stack([np.zeros_like(grid), grid], axis=1))
    d12 = m.mass[:, 0, 1]
    i = np.flatnonzero(np.sign(d12[:-1]) != np.sign(d12[1:]))
    crossings = grid[i] - d12[i] * (grid[i + 1] - grid[i]) / (d12[i + 1] - d12[i])  # linear interpolation
    np.testing.assert_allclose(np.sort(np.abs(np.degrees(crossings))), [131.81, 131.81], atol=0.005)
    exact = np.arccos(-2.0 / 3.0)
    for t2 in (exact, -exact):
        w = modal_frequencies(build_linear_model(nonwheeled, [0.4, t2]))[0]
        assert abs(build_linear_model(nonwheeled, [0.4, t2]).mass[0, 0, 1]) < 1e-12
        assert w[1] / w[0] == pytest.approx(np.sqrt(3.0), rel=1e-12)


def thesis_wheeled_terms(spec):
    """a1..a6 of (6.2)-(6.7) = (8.2)-(8.7); (6.3)-(6.6) use the first arm link's length (erratum)."""
    first, second = spec.links
    return (spec.body.mass + first.mass + second.mass,
            first.inertia + first.mass * first.com ** 2 + second.mass * first.length ** 2,
            second.inertia + second.mass * second.com ** 2,
            second.mass * second.com * first.length,
            first.mass * first.com + second.mass * first.length,
            second.mass * second.com)


def test_quarter_car_matches_chapter_6(quarter_car):
    spec = quarter_car
    l2, l3 = spec.links
    a1, a2, a3, a4, a5, a6 = thesis_wheeled_terms(spec)
    for t2, t3 in RNG.uniform(-np.pi, np.pi, (20, 2)):
        m = build_linear_model(spec, [t2, t3])
        c2, c23 = np.cos(t2), np.cos(t2 + t3)
        D = np.array([[a1, a5 * c2 + a6 * c23, a6 * c23],
                      [a5 * c2 + a6 * c23, a2 + a3 + 2 * a4 * np.cos(t3), a3 + a4 * np.cos(t3)],
                      [a6 * c23, a3 + a4 * np.cos(t3), a3]])
        np.testing.assert_allclose(m.mass[0], D, rtol=1e-12, atol=1e-12)
        f3 = np.array([0.0, a5 * np.sin(t2) + a6 * np.sin(t2 + t3), a6 * np.sin(t2 + t3)])  # (6.32)
        np.testing.assert_allclose(m.forward_accel_input[0], f3, atol=1e-12)
        k1, c1 = spec.suspensions[0].stiffness, spec.suspensions[0].damping
        np.testing.assert_allclose(m.stiffness, np.diag([k1, l2.stiffness, l3.stiffness]))
        np.testing.assert_allclose(m.road_stiffness_inputs[0], [k1, 0, 0])  # (6.30)
        np.testing.assert_allclose(m.road_damping_inputs[0], [c1, 0, 0])  # (6.31)
        J = np.array([[0.0, -l2.length * np.sin(t2) - l3.length * np.sin(t2 + t3), -l3.length * np.sin(t2 + t3)],
                      [1.0, l2.length * np.cos(t2) + l3.length * np.cos(t2 + t3), l3.length * np.cos(t2 + t3)]])
        np.testing.assert_allclose(m.tip_jacobian[0, :2], J, atol=1e-12)  # (6.43)-(6.48)
        np.testing.assert_allclose(m.tip_jacobian_body[0, :, 0], 0.0)


def test_half_car_matches_chapter_8_corrected(half_car):
    # thesis chapter 8 mounts the arm at the CG: compare with mount (0, 0)
    from dataclasses import replace
    spec = replace(half_car, body=replace(half_car.body, mount=(0.0, 0.0)))
    l3, l4 = spec.links
    (sf, sr) = spec.suspensions
    I2 = spec.body.pitch_inertia
    a1, a2, a3, a4, a5, a6 = thesis_wheeled_terms(spec)  # (8.2)-(8.7)
    for t2, t3 in RNG.uniform(-np.pi, np.pi, (10, 2)):
        m = build_linear_model(spec, [t2, t3])
        c2, c23, c3 = np.cos(t2), np.cos(t2 + t3), np.cos(t3)
        h = a5 * c2 + a6 * c23
        arm = a2 + a3 + 2 * a4 * c3
        D = np.array([[a1, h, h, a6 * c23], [h, I2 + arm, arm, a3 + a4 * c3],
                      [h, arm, arm, a3 + a4 * c3], [a6 * c23, a3 + a4 * c3, a3 + a4 * c3, a3]])
        np.testing.assert_allclose(m.mass[0], D, rtol=1e-12, atol=1e-12)  # (8.12)-(8.27)
        k1, k2, x1, x2 = sf.stiffness, sr.stiffness, sf.x, sr.x
        K_base = np.array([[k1 + k2, k1 * x1 + k2 * x2], [k1 * x1 + k2 * x2, k1 * x1 ** 2 + k2 * x2 ** 2]])  # errata
        np.testing.assert_allclose(m.stiffness[:2, :2], K_base)
        np.testing.assert_allclose(m.road_stiffness_inputs[0, :2], [k1, k1 * x1])  # (8.62) corrected, = (8.67)
        np.testing.assert_allclose(m.road_damping_inputs[1, :2], [sr.damping, sr.damping * x2])
        f3 = a5 * np.sin(t2) + a6 * np.sin(t2 + t3)
        np.testing.assert_allclose(m.forward_accel_input[0], [0.0, f3, f3, a6 * np.sin(t2 + t3)], atol=1e-12)


@pytest.mark.parametrize("kind", ["nonwheeled", "quarter_car", "half_car"])
@pytest.mark.parametrize("n_links", [1, 3, 7])
def test_any_chain_against_numeric_kinematics(kind, n_links):
    links = [dict(name=f"j{i}", length=float(RNG.uniform(0.3, 1.2)), mass=float(RNG.uniform(0.5, 5)),
                  com=0.0, inertia=float(RNG.uniform(0.01, 0.3)), stiffness=1000.0, damping=2.0)
             for i in range(n_links)]
    for link in links:
        link["com"] = float(RNG.uniform(0, link["length"]))
    data = dict(model=kind, links=links)
    if kind == "nonwheeled":
        data["base_excitation"] = {"intensity": {"z": 1.0}}
    else:
        data["body"] = {"mass": 30.0, "pitch_inertia": 6.0, "mount": [0.31, 0.27]}
        data["suspensions"] = [{"stiffness": 9000.0, "damping": 200.0, "x": 0.5}]
        if kind == "half_car":
            data["suspensions"].append({"stiffness": 8000.0, "damping": 250.0, "x": -0.6})
        data["road"] = {"type": "exponential", "variance": 1e-4, "alpha": 0.3}
    spec = parse_model(data)
    thetas = RNG.uniform(-np.pi, np.pi, (4, n_links))
    M_batch = full_mass_matrix(spec, thetas)
    model = build_linear_model(spec, thetas)
    for p, theta in enumerate(thetas):
        M_ref, Jt = numeric_mass_matrix(spec, theta)
        np.testing.assert_allclose(M_batch[p], M_ref, rtol=1e-6, atol=1e-7)
        free = {"nonwheeled": [], "quarter_car": [1], "half_car": [1, 2]}[kind] + list(range(3, 3 + n_links))
        np.testing.assert_allclose(model.tip_jacobian[p, :2], Jt[:, free], atol=1e-7)


def test_singular_mass_matrix_is_named():
    # last link: point mass at its joint, no inertia: its angle carries no inertia
    spec = parse_model(dict(model="nonwheeled", links=[rod("a"), dict(name="b", length=1.0, mass=1.0, com=0.0,
                                                                       inertia=0.0, stiffness=10.0, damping=1.0)],
                            base_excitation={"intensity": {"z": 1.0}}))
    with pytest.raises(SingularMassMatrixError, match="singular"):
        build_linear_model(spec, [0.1, 0.2])
