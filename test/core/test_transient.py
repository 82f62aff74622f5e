"""Nonstationary propagator: steady limits, Duhamel quadrature, ODE mean."""

import numpy as np
import pytest
from scipy import integrate

from conftest import single_link
from planar_reference.builder import build_linear_model
from planar_reference.covariance import stationary_covariance
from mobman_ros.core.errors import ModelSpecError
from mobman_ros.core.model.spec import ModulationSpec
from planar_reference.transient import TransientPropagator
from dataclasses import replace


@pytest.mark.parametrize("which", ["quarter_car", "half_car"])
def test_steady_speed_reaches_the_stationary_solution(which, request):
    spec = request.getfixturevalue(which)
    theta = [0.3, 0.5]
    prop = TransientPropagator(spec)
    prop.initialize(theta, speed=0.0)  # from rest
    for _ in range(1500):  # 15 s at 4 m/s
        prop.step(0.01, theta, speed=4.0)
    ref = stationary_covariance(build_linear_model(spec, theta), 4.0)
    np.testing.assert_allclose(prop.result().tip_covariance, ref.tip_covariance, rtol=1e-11)  # (reached 3e-13)
    # and started already moving, it stays there
    prop.initialize(theta, speed=4.0)
    for _ in range(50):
        prop.step(0.01, theta, speed=4.0)
    np.testing.assert_allclose(prop.result().state_covariance, ref.state_covariance, rtol=1e-11,
                               atol=1e-11 * np.abs(ref.state_covariance).max())  # (reached 5e-14)


def test_modulated_single_link_against_duhamel_quadrature():
    mod = ModulationSpec(W=15.0, a1=0.1, a2=0.5)
    base = single_link(q=1.0, stiffness=400.0, damping=4.0)
    spec = replace(base, base_excitation=replace(base.base_excitation, modulation=mod))
    theta = [0.3]
    link = spec.links[0]
    a1 = link.inertia + link.mass * link.com ** 2
    wn = np.sqrt(link.stiffness / a1)
    xi = link.damping / (2 * np.sqrt(link.stiffness * a1))
    wd = wn * np.sqrt(1 - xi ** 2)
    b = link.mass * link.com * np.cos(theta[0]) / a1

    def h(t):
        return np.exp(-xi * wn * t) * np.sin(wd * t) / wd

    def omega(t):
        return mod.W * (np.exp(-mod.a1 * t) - np.exp(-mod.a2 * t))

    prop = TransientPropagator(spec)
    prop.initialize(theta)  # modulated: starts at rest
    t = 0.0
    for t_check in (0.5, 2.0, 6.0, 20.0):
        while t < t_check - 1e-12:
            prop.step(0.05, theta)
            t += 0.05
        # Var q(t) = q b^2 int_0^t h(t - s)^2 Omega(s)^2 ds  (and h' for the velocity)
        ref, _ = integrate.quad(lambda s: h(t - s) ** 2 * omega(s) ** 2, 0, t, limit=500, epsrel=1e-11)
        assert prop.result().joint_covariance[0, 0, 0] == pytest.approx(b ** 2 * ref, rel=1e-8)


def test_mean_deflection_against_ode_solver(quarter_car):
    spec = quarter_car
    theta = [np.pi / 2, 0.0]  # f_ax is largest with the arm vertical
    model = build_linear_model(spec, theta)
    D, C, K, f = model.mass[0], model.damping, model.stiffness, model.forward_accel_input[0]

    def accel(t):
        return 1.0 if t < 2.0 else -0.5  # accelerate, then brake

    def rhs(t, y):
        n = D.shape[0]
        q, qd = y[:n], y[n:]
        return np.concatenate([qd, np.linalg.solve(D, f * accel(t) - C @ qd - K @ q)])

    sol = integrate.solve_ivp(rhs, (0, 4.0), np.zeros(6), t_eval=[1.0, 2.0, 3.0, 4.0], rtol=1e-11, atol=1e-14,
                              max_step=0.01)
    prop = TransientPropagator(spec)
    prop.initialize(theta)
    t, speed, k = 0.0, 0.0, 0
    for _ in range(400):
        a = accel(t + 0.005)
        prop.step(0.01, theta, speed=speed + 0.5 * a * 0.01, forward_accel=a)
        speed += a * 0.01
        t += 0.01
        if abs(t - sol.t[k]) < 1e-9:
            np.testing.assert_allclose(prop.mean_state()[:3], sol.y[:3, k], rtol=1e-7, atol=1e-12)
            k += 1
    assert k == 4
    tip = prop.mean_tip()
    np.testing.assert_allclose(tip, model.tip_jacobian[0] @ sol.y[:3, -1], rtol=1e-7, atol=1e-12)


def test_bad_steps_are_rejected(quarter_car):
    prop = TransientPropagator(quarter_car)
    with pytest.raises(RuntimeError):
        prop.step(0.01, [0, 0], 1.0)
    prop.initialize([0, 0], 0.0)
    from mobman_ros.core.errors import ModelSpecError
    for dt in (0.0, -1.0, float("nan")):
        with pytest.raises(ModelSpecError):
            prop.step(dt, [0, 0], 1.0)
    with pytest.raises(ModelSpecError):
        prop.step(0.01, [0, float("nan")], 1.0)


def scipy_step(spec, P, mean, dt, theta, speed, accel):
    """One exact step of (P, mean) built here from scipy's expm of the Van Loan block (no propagator code)."""
    import scipy.linalg

    from planar_reference.statespace import build_state_space, noise_intensity

    model = build_linear_model(spec, theta)
    ss = build_state_space(model, speed)
    A, Q, b = ss.A[0], noise_intensity(model, ss, speed)[0], ss.accel_input[0]
    n = len(P)
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n], F[:n, n:], F[n:, n:] = -A, Q, A.T
    E = scipy.linalg.expm(F * dt)
    Phi = E[n:, n:].T
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, b
    return Phi @ P @ Phi.T + Phi @ E[:n, n:], Phi @ mean + scipy.linalg.expm(aug * dt)[:n, n] * accel


def test_reused_step_matrices_follow_every_change(quarter_car):
    # runs of equal steps (the propagator reuses their matrices) broken by a new speed, a new pose, a new dt
    # and an acceleration, against a recursion built here from scipy's expm of the Van Loan block
    schedule = ([(0.01, [0.3, 0.5], 2.0, 0.0)] * 8 + [(0.01, [0.3, 0.5], 2.5, 0.0)] * 6
                + [(0.01, [0.6, -0.2], 2.5, 0.0)] * 6 + [(0.004, [0.6, -0.2], 2.5, 0.0)] * 6
                + [(0.004, [0.6, -0.2], 2.5, 1.5)] * 4 + [(0.01, [0.3, 0.5], 2.0, 0.0)] * 4)
    prop = TransientPropagator(quarter_car)
    prop.initialize([0.3, 0.5], speed=2.0)
    P = prop.result().state_covariance[0].copy()
    mean = np.zeros(P.shape[0])
    for dt, theta, speed, accel in schedule:
        prop.step(dt, theta, speed, accel)
        P, mean = scipy_step(quarter_car, P, mean, dt, theta, speed, accel)
    np.testing.assert_allclose(prop.result().state_covariance[0], P, rtol=1e-9, atol=1e-12 * np.abs(P).max())
    np.testing.assert_allclose(prop.mean_state(), mean, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("which", ["quarter_car", "half_car"])
def test_step_moments_against_numpy(which, request):
    # the estimator's one-call step and tip summary against the plain step and numpy on the state covariance
    spec = request.getfixturevalue(which)
    theta = [0.3, -0.4]
    model = build_linear_model(spec, theta)
    fused, plain = TransientPropagator(spec), TransientPropagator(spec)
    for prop in (fused, plain):
        prop.initialize(theta, 0.0, model=model)
    for k in range(30):
        speed, accel = 0.05 * k, 0.5
        moments = fused.step_moments(0.02, theta, speed, accel, model=model)
        plain.step(0.02, theta, speed, accel, model=model)
    np.testing.assert_allclose(fused.P, plain.P, rtol=1e-12, atol=1e-20)
    f = model.n_free
    J = model.tip_jacobian[0]
    tip = J @ plain.P[:f, :f] @ J.T
    np.testing.assert_allclose(moments.covariance, tip, rtol=1e-10, atol=1e-22)
    np.testing.assert_allclose(moments.velocity_covariance, J @ plain.P[f:2 * f, f:2 * f] @ J.T, rtol=1e-10,
                               atol=1e-22)
    np.testing.assert_allclose(moments.mean, J @ plain.mean[:f], rtol=1e-10, atol=1e-22)
    values, vectors = np.linalg.eigh(tip[:2, :2])
    np.testing.assert_allclose(moments.principal_variances, values[::-1], rtol=1e-9)
    major = vectors[:, -1]
    assert abs(abs(np.cos(moments.major_axis_angle) * major[0] + np.sin(moments.major_axis_angle) * major[1]) - 1) < 1e-9
    assert -np.pi / 2 < moments.major_axis_angle <= np.pi / 2
    again = fused.tip_moments()
    np.testing.assert_array_equal(again.covariance, moments.covariance)


def test_repeated_steps_reuse_only_matching_matrices(quarter_car):
    # with the caller's model given (the estimator's way), a step that repeats pose, speed and dt reuses the last
    # step's matrices: plain steps and fused ones mixed, a new dt, a new speed, a new pose must each get their own,
    # against the scipy recursion; non-finite inputs are still refused
    theta, other = [0.3, -0.4], [0.1, 0.2]
    models = {tuple(theta): build_linear_model(quarter_car, theta), tuple(other): build_linear_model(quarter_car, other)}
    prop = TransientPropagator(quarter_car)
    prop.initialize(theta, 1.0, model=models[tuple(theta)])
    P, mean = prop.P.copy(), prop.mean.copy()
    schedule = [(0.01, 1.0, theta)] * 3 + [("step", 0.03, 1.0, theta)] + [(0.01, 1.0, theta)] * 2 + [
        (0.01, 1.5, theta), (0.01, 1.5, theta), (0.02, 1.5, theta), (0.01, 1.5, theta), (0.01, 1.5, other),
        (0.01, 1.5, other),
        ("step", 0.01, 1.5, other), (0.01, 1.0, other)]
    for item in schedule:
        substep = item[0] == "step"
        dt, speed, pose = item[1:] if substep else item
        model = models[tuple(pose)]
        if substep:
            prop.step(dt, pose, speed, 0.2, model=model)
        else:
            prop.step_moments(dt, pose, speed, 0.2, model=model)
        P, mean = scipy_step(quarter_car, P, mean, dt, pose, speed, 0.2)
        np.testing.assert_allclose(prop.P, P, rtol=1e-9, atol=1e-12 * np.abs(P).max())
        np.testing.assert_allclose(prop.mean, mean, rtol=1e-9, atol=1e-15)
    with pytest.raises(ModelSpecError, match="dt"):
        prop.step_moments(float("nan"), other, 1.0, 0.2, model=models[tuple(other)])
    with pytest.raises(ModelSpecError, match="speed"):
        prop.step_moments(0.01, other, 1.0, float("inf"), model=models[tuple(other)])


def test_accelerating_half_car_steps_as_finely_as_the_delay_turns(half_car):
    """Driving at 0.5 m/s, then 3 m/s^2 for a second in 16.7 ms steps: the delay term X turns at |1 - v/v_T| of
    the modes while the speed changes, and the steps are cut for it (DelayLine.turn_factor). Against 0.1 ms
    steps (converged: 5e-8 from 0.05 ms): 7.2e-4 of sqrt(P_ii P_jj) (the speed held over each step); uncut in
    driving 2.1e-3."""
    theta = [0.0, 0.6]

    def drive(dt: float) -> np.ndarray:
        prop = TransientPropagator(half_car)
        prop.initialize(theta, 0.5)
        for k in range(int(round(1.0 / dt))):
            prop.step(dt, theta, 0.5 + 3.0 * (k + 0.5) * dt, 3.0)
        return prop.P

    ref = drive(1e-4)
    d = np.sqrt(np.diag(ref))
    assert np.abs((drive(1 / 60) - ref) / np.outer(d, d)).max() < 1e-3


def test_the_delay_lines_product_queue_against_the_plain_product():
    """First in, first out, and its product newest @ ... @ oldest applied to columns equal to multiplying the held
    steps out, through pushes and pops in runs of every length across its blocks (a steady window, a shrinking, a
    growing one)."""
    from mobman_ros.core.dynamics.delay import _ProductQueue, _Step

    rng = np.random.default_rng(4)
    queue, held = _ProductQueue(3), []
    runs = [(1, 1)] * 40 + [(3, 0), (0, 2)] * 30 + [(70, 0), (0, 65), (100, 100), (0, 35)] + [(2, 1)] * 50
    for pushes, pops in runs:
        for _ in range(pushes):
            step = _Step(0.0, 0.0, None, 1.0, np.eye(3) + 0.3 * rng.normal(size=(3, 3)))
            queue.push(step)
            held.append(step)
        for _ in range(pops):
            assert queue.pop() is held.pop(0)
        assert len(queue) == len(held)
        x = rng.normal(size=(3, 2))
        want = x
        for step in held:
            want = step.Phi @ want
        np.testing.assert_allclose(queue.apply(x), want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_a_delay_line_carries_the_inputs_of_when_the_leading_corner_met_the_road():
    """Past the start-up, X(t) = Phi(t, T) B(T), T when the leading corner stood where the trailing one stands now:
    against the steps' transitions multiplied out (scipy's expm) from the step that holds T, while the state
    matrix, the leading inputs and the speed change every step (an arm moving, a base accelerating). The
    innovation met at T entered through the inputs of then, not of now."""
    from scipy.linalg import expm

    from mobman_ros.core.dynamics.modes import DenseDynamics
    from mobman_ros.core.dynamics.delay import DelayLine

    rng = np.random.default_rng(7)
    n, L, h = 4, 0.3, 0.01
    line = DelayLine(L, 0.5, n)
    line.restart(np.zeros((n, 2)), 1.0)
    steps = []  # (s at its start, s at its end, speed, A, B)
    checked = 0
    for k in range(160):
        A = -2.0 * np.eye(n) + 0.5 * rng.normal(size=(n, n))
        B = rng.normal(size=(n, 2))
        v = 1.0 + 0.4 * np.sin(k / 5.0)
        s0 = steps[-1][1] if steps else 0.0
        steps.append((s0, s0 + v * h, v, A, B))
        line.advance(DenseDynamics(A), expm(A * h), v, h, B)
        goal = steps[-1][1] - L
        if goal < 0.0 or k % 10:
            continue
        i = next(i for i, step in enumerate(steps) if step[1] > goal)  # the step in which the leading corner was there
        s1, v_T, A_T, B_T = steps[i][1:]
        want = expm(A_T * (s1 - goal) / v_T) @ B_T
        for _, _, _, A_j, _ in steps[i + 1:]:
            want = expm(A_j * h) @ want
        np.testing.assert_allclose(line.X, want, rtol=0, atol=1e-14 * np.abs(want).max())  # reached: 1.3e-15
        checked += 1
    assert checked == 13
