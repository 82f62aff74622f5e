"""The spatial step propagator: steady driving, the planar propagator, the half car inside a full car."""

import numpy as np
import pytest

from planar_reference.builder import build_linear_model
from mobman_ros.core.model.robot import as_chain
from mobman_ros.core.dynamics.spatial import spatial_stationary_covariance
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator
from planar_reference.transient import TransientPropagator

from core.test_spatial import (SPATIAL_ARM, SPATIAL_THETA, full_car, planar_as_spatial, spatial_model_file,
                               symmetric_full_car)


def test_steady_driving_keeps_the_stationary_covariance(tmp_path):
    """Started stationary at a constant speed, steps of any length, each stepped through, keep it: the delay lines'
    steady state."""
    spec = full_car(tmp_path)
    for speed in (1.3, -0.8):
        ref = spatial_stationary_covariance(spec, SPATIAL_THETA, speed).state_covariance
        prop = SpatialTransientPropagator(spec, hold=False)
        prop.initialize(SPATIAL_THETA, speed)
        for dt in (0.01, 0.003, 0.05, 0.02, 0.3, 1.0):
            prop.step(dt, SPATIAL_THETA, speed)
        np.testing.assert_allclose(prop.P, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("kind", ["full_car", "full_car_unforced", "shaken_base"])
def test_a_stationary_start_is_held_where_every_step_would_leave_it(tmp_path, nonwheeled, kind):
    """Started from the stationary solution, the steps of its pose and speed leave P as it is (the same array), where
    a propagator stepping through each of them (hold False) keeps it to rounding, with a driver's stamp jitter. The
    mean stays at the static deflection of a constant acceleration and follows a changing one as the stepping
    propagator's does (its delay lines started then; unforced, only when the hold ends). A new speed (unforced: a
    reversal at the same |v|), then a new pose, end the hold, and the two go on together."""
    if kind.startswith("full_car"):
        spec, theta, v, accel = full_car(tmp_path), SPATIAL_THETA, 1.3, (0.4 if kind == "full_car" else 0.0)
    else:
        spec, theta, v, accel = as_chain(nonwheeled), [0.2, 0.9], 0.0, 0.0
    other = [a + 0.2 for a in theta]
    jittered = 0.01 + 1e-4 * np.random.default_rng(5).uniform(-1.0, 1.0, 200)
    changing = accel + 0.3 * np.sin(0.1 * np.arange(1, 201)) if accel else np.zeros(200)
    then = -v if kind == "full_car_unforced" else 1.1 * v  # a reversal at the same |v|, or a new speed
    schedule = ([(theta, dt, v, accel) for dt in jittered] + [(theta, 0.01, v, a) for a in changing]
                + [(theta, 0.01, then, 0.0)] * 100 + [(other, 0.01, then, 0.0)] * 100)
    held, stepped = SpatialTransientPropagator(spec), SpatialTransientPropagator(spec, hold=False)
    for prop in (held, stepped):
        prop.initialize(theta, v, forward_accel=accel)
    start, start_mean = held.P, held.mean
    if accel:
        assert np.abs(start_mean).max() > 0.0  # the static deflection
    mean_scale = max(np.abs(start_mean).max(), 1e-300)
    for k, (pose, dt, speed, a) in enumerate(schedule):
        for prop in (held, stepped):
            prop.step(dt, pose, speed, a)
        if k < 300:
            assert held.P is start, f"step {k}"
            assert bool(held._lines) == (kind == "full_car" and k >= 200), f"step {k}"  # started when needed
            assert (held.mean is start_mean) == (k < 200 or not accel), f"step {k}"
        np.testing.assert_allclose(held.P, stepped.P, rtol=0, atol=5e-13 * np.abs(stepped.P).max(),
                                   err_msg=f"step {k}")
        np.testing.assert_allclose(held.mean, stepped.mean, rtol=0, atol=5e-13 * mean_scale, err_msg=f"step {k}")
    assert held.P is not start  # the new speed or the reversal (the shaken base: the new pose) ended the hold


def test_held_delay_lines_give_the_covariance_of_lines_advanced_every_step(tmp_path):
    """A full car (five delay lines) driving off, holding its speed with the arm still (the lines are held once
    their windows hold only that: the step of each length kept, with the jitter of a driver's stamps too), the arm
    moving at that speed, a new speed, a
    reversal at the same |v|, and stepped by steps of another length while held: the covariance and mean of lines
    advanced through every step, to rounding (a kept step stands for lengths within 1 us of its own: the mean's
    decayed tail differs there, 1e-4 of itself, 1e-27 of the deflection it decays from). The held stretch ends at
    the stationary solution (an independent Lyapunov solve). (No delay L / v is a whole number of steps: where the window's end falls on a step's end, as
    the pose's change passes, rounding decides on which side of X's jump a step takes, in either way of
    stepping.)"""
    spec = full_car(tmp_path)
    other = [a + 0.2 for a in SPATIAL_THETA]
    jittered = 0.01 + 1e-4 * np.random.default_rng(3).uniform(-1.0, 1.0, 100)  # a driver's stamps
    schedule = ([(SPATIAL_THETA, 0.01, 0.01 * k + 0.005, 1.0) for k in range(140)]  # to 1.4 m/s
                + [(SPATIAL_THETA, 0.01, 1.4, 0.0)] * 560 + [(SPATIAL_THETA, 0.02, 1.4, 0.0)] * 50
                + [(SPATIAL_THETA, dt, 1.4, 0.0) for dt in jittered] + [(other, 0.01, 1.4, 0.0)] * 400 + [(other, 0.01, 1.2, 0.0)] * 400 + [(other, 0.01, -1.2, 0.0)] * 300)
    held, advanced = SpatialTransientPropagator(spec), SpatialTransientPropagator(spec, hold=False)
    for prop in (held, advanced):
        prop.initialize(SPATIAL_THETA, 0.0)
    was_held, mean_scale = [], 0.0
    for k, (theta, dt, v, a) in enumerate(schedule):
        for prop in (held, advanced):
            prop.step(dt, theta, v, a)
        was_held.append(held._steady is not None)
        if k == 849:  # the end of the held stretch
            ref = spatial_stationary_covariance(spec, SPATIAL_THETA, 1.4).state_covariance
            np.testing.assert_allclose(held.P, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
        np.testing.assert_allclose(held.P, advanced.P, rtol=0, atol=1e-13 * np.abs(advanced.P).max(),
                                   err_msg=f"step {k}")
        mean_scale = max(mean_scale, np.abs(advanced.mean).max())  # the deflection the acceleration made
        np.testing.assert_allclose(held.mean, advanced.mean, rtol=0, atol=1e-13 * mean_scale)
    # held in each steady stretch (after its window), released at each change
    stretches = [(140, 850), (850, 1250), (1250, 1650), (1650, 1950)]
    assert all(any(was_held[a:b]) and not was_held[a] for a, b in stretches), [
        (a, b, sum(was_held[a:b])) for a, b in stretches]
    assert not any(was_held[:140])


def test_driving_off_from_rest_tends_to_the_stationary_covariance(tmp_path):
    spec = full_car(tmp_path)
    prop = SpatialTransientPropagator(spec)
    prop.initialize(SPATIAL_THETA, 0.0, forward_accel=0.5)
    v = 0.0
    while v < 1.5:  # 0.5 m/s^2 to 1.5 m/s, then hold it for 30 s
        prop.step(0.01, SPATIAL_THETA, v + 0.0025, 0.5)
        v += 0.005
    for _ in range(3000):
        prop.step(0.01, SPATIAL_THETA, 1.5, 0.0)
    ref = spatial_stationary_covariance(spec, SPATIAL_THETA, 1.5)
    np.testing.assert_allclose(prop.result().tip_pose_covariance, ref.tip_pose_covariance, rtol=0,
                               atol=1e-6 * np.abs(ref.tip_pose_covariance).max())
    assert np.abs(prop.mean_tip()).max() < 1e-9  # the mean deflection of the acceleration has died out


def drive(prop, theta, schedule):
    """(speed, accel) per 10 ms step; the state covariance after each."""
    out = []
    for v, a in schedule:
        prop.step(0.01, theta, v, a)
        out.append(prop.P.copy())
    return out


#: from rest at 1 m/s^2 for 2 s, steady for 1 s, braking to a stop and reversing
SCHEDULE = ([(0.01 * k + 0.005, 1.0) for k in range(200)] + [(2.0, 0.0)] * 100
            + [(2.0 - 0.02 * k - 0.01, -2.0) for k in range(160)])


@pytest.mark.parametrize("kind", ["quarter_car", "half_car"])
def test_a_planar_car_through_the_spatial_propagator_equals_the_planar_one(tmp_path, request, kind):
    """From rest, accelerating, braking and reversing: the spatial propagator on the planar chain gives the planar
    propagator's covariance (whose start-up term is checked by Monte Carlo)."""
    spec = request.getfixturevalue(kind)
    spatial = planar_as_spatial(tmp_path, spec)
    theta = [0.4, -0.9]
    planar = TransientPropagator(spec)
    planar.initialize(theta, 0.0)
    model = build_linear_model(spec, theta)
    prop = SpatialTransientPropagator(spatial)
    prop.initialize(theta, 0.0)
    f = model.n_free
    flip = np.ones(2 * f + len(spec.suspensions))
    if kind == "half_car":
        flip[[1, f + 1]] = -1.0  # planar pitch is minus the REP-103 pitch
    for k, (v, a) in enumerate(SCHEDULE):
        planar.step(0.01, theta, v, a)
        prop.step(0.01, theta, v, a)
        if k % 40 == 0 or k == len(SCHEDULE) - 1:
            ref = planar.P * np.outer(flip, flip)
            np.testing.assert_allclose(prop.P, ref, rtol=0, atol=1e-10 * np.abs(ref).max(), err_msg=f"step {k}")
            np.testing.assert_allclose(prop.mean, planar.mean * flip, rtol=0,
                                       atol=1e-10 * max(np.abs(planar.mean).max(), 1e-300))


def test_a_symmetric_full_car_on_one_road_drives_as_the_half_car(tmp_path, half_car):
    full, half = symmetric_full_car(tmp_path, half_car)
    theta = [0.4, -0.9]
    a, b = SpatialTransientPropagator(full), SpatialTransientPropagator(half)
    a.initialize(theta, 0.0)
    b.initialize(theta, 0.0)
    for v, acc in SCHEDULE[::4]:
        a.step(0.04, theta, v, acc)
        b.step(0.04, theta, v, acc)
        ra, rb = a.result(), b.result()
        np.testing.assert_allclose(ra.tip_pose_covariance, rb.tip_pose_covariance, rtol=0,
                                   atol=1e-10 * np.abs(rb.tip_pose_covariance).max())


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf")])
def test_bad_steps_are_refused(tmp_path, bad):
    from mobman_ros.core.errors import ModelSpecError

    prop = SpatialTransientPropagator(full_car(tmp_path))
    prop.initialize(SPATIAL_THETA, 1.0)
    with pytest.raises(ModelSpecError):
        prop.step(bad, SPATIAL_THETA, 1.0)


def panning(n):
    """(n, 4) poses of the test arm, every joint moving at up to 1 rad/s, 2 ms apart."""
    return np.asarray(SPATIAL_THETA) + 0.5 * np.sin(2.0 * 0.002 * np.arange(n)[:, None] + np.arange(4))


def refined_and_fresh(spec, theta):
    """Two propagators started at ``theta`` at 1.3 m/s: one to build its own models (refining each pose's modes from
    the last one's), one to be fed models built afresh (:func:`step_both`)."""
    props = SpatialTransientPropagator(spec), SpatialTransientPropagator(spec)
    for prop in props:
        prop.initialize(theta, 1.3)
    return props


def step_both(spec, refined, fresh, k, theta):
    """The k-th 2 ms step of both at ``theta``, accelerating at 1 m/s^2; returns the speed and the fresh model."""
    from mobman_ros.core.dynamics.spatial import build_spatial_model

    v = 1.3 + 0.002 * k
    refined.step(0.002, theta, v, 1.0)
    model = build_spatial_model(spec, theta)
    fresh.step(0.002, theta, v, 1.0, model=model)
    return v, model


def test_modes_refined_along_a_moving_arm_give_the_covariances_of_fresh_ones(tmp_path):
    """A full car accelerating while every joint moves at up to 1 rad/s, stepped at 500 Hz: the propagator that
    refines each pose's modes from the last one's gives the covariance of one fed freshly decomposed models, and
    so does the stationary solution at every pose."""
    spec = full_car(tmp_path)
    poses = panning(300)
    refined, fresh = refined_and_fresh(spec, poses[0])
    for k, theta in enumerate(poses[1:]):
        v, model = step_both(spec, refined, fresh, k, theta)
        assert refined.model.modes_near is not None  # refined from the last pose's modes, not decomposed afresh
        if k % 50 == 0:
            want = spatial_stationary_covariance(spec, theta, v, model=model).state_covariance
            got = spatial_stationary_covariance(spec, theta, v, model=refined.model).state_covariance
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * np.abs(want).max())  # reached: 6e-13
    np.testing.assert_allclose(refined.P, fresh.P, rtol=0, atol=1e-12 * np.abs(fresh.P).max())  # reached: 2e-14



@pytest.mark.parametrize("mechanical_usable", [True, False])
def test_modes_too_ill_conditioned_for_the_state_step_densely(tmp_path, monkeypatch, mechanical_usable):
    """With the condition limit between the mechanical modes' and the state's (cond(V) >= cond(V_m): the road's
    columns are added to V_m's), a step at the next pose of a moving arm keeps the refined mechanical modes, usable,
    and steps densely; with the limit below both, the mechanical modes are not usable either (nothing is refined
    from them). Either way the covariance equals that of a propagator fed freshly decomposed models."""
    from mobman_ros.core.dynamics import modes as dynamics
    from mobman_ros.core.dynamics.spatial import build_spatial_model, state_at_speed

    spec = full_car(tmp_path)
    poses = panning(40)
    model = build_spatial_model(spec, poses[0])

    def condition(modes):  # the kernels' 1-norm condition number of the eigenvectors
        return np.abs(modes.V).sum(axis=0).max() * np.abs(modes.W).sum(axis=0).max()

    mechanical, state = condition(model.mechanical_modes[0]), condition(state_at_speed(model, 1.3).dynamics)
    limit = np.sqrt(mechanical * state) if mechanical_usable else 0.5 * mechanical
    assert mechanical < state and (limit > mechanical) == mechanical_usable and limit < state
    monkeypatch.setattr(dynamics, "COND_LIMIT", limit)
    refined, fresh = refined_and_fresh(spec, poses[0])
    for k, theta in enumerate(poses[1:]):
        v, _ = step_both(spec, refined, fresh, k, theta)
        usable = refined.model.mechanical_modes[1]  # refined from the last pose's where they are usable
        assert bool(usable) == mechanical_usable and (refined.model.modes_near is not None) == mechanical_usable
        assert isinstance(state_at_speed(refined.model, v).dynamics, dynamics.DenseDynamics)
    np.testing.assert_array_equal(refined.P, fresh.P)  # the same state matrices stepped densely: the same bits

@pytest.mark.parametrize("kind", ["full car", "shaken base"])
def test_the_state_at_a_speed_equals_its_parts(tmp_path, kind, monkeypatch):
    """One compiled pass (state_at_speed): the state space equals spatial_state_space's; the modes it refines from
    the last pose's reconstruct the state matrix and have numpy's eigenvalues; the felt rate is the one from
    numpy's modes (core.dynamics.modes.mechanical_rate); where the refinement cannot converge (a seed from a pose far
    away), the model's modes are LAPACK's afresh. The model built in the same pass (state_at_pose) is the same;
    a batch and a pose that is not finite are refused. (The shaken base's six states would be stepped by one
    exponential, test_small_states: here its modes are asked for.)"""
    from mobman_ros.core.dynamics import spatial as spatial_module
    from mobman_ros.core.dynamics.modes import ModalDynamics, mechanical_modes, mechanical_rate
    from mobman_ros.core.errors import ModelSpecError
    from mobman_ros.core.dynamics.spatial import (build_spatial_model, spatial_state_space, state_at_pose,
                                                  state_at_speed, stationary_state_covariance)
    from mobman_ros.core.model.robot import parse_spatial_model

    monkeypatch.setattr(spatial_module, "DIRECT_STATES", 0)

    if kind == "full car":
        spec, theta, speed = full_car(tmp_path), np.asarray(SPATIAL_THETA), 1.3
    else:
        joints = {"j1": {"stiffness": 4.0e4, "damping": 30.0}, "j2": {"stiffness": 2.5e4, "damping": 20.0},
                  "j3": {"rigid": True}, "j4": {"stiffness": 3.0e3, "damping": 4.0}}
        data = spatial_model_file(tmp_path, SPATIAL_ARM, joints, {"z": 1.0, "pitch": 0.03}, "base", "tool")
        spec, theta, speed = parse_spatial_model(data, tmp_path), np.asarray(SPATIAL_THETA), 0.0
    for seed_theta, refined in ((theta - 0.004, True), (theta + 2.5, False)):
        last = build_spatial_model(spec, seed_theta)
        assert last.mechanical_modes[1]
        model = build_spatial_model(spec, theta, near=last)
        ss, dynamics, felt = state_at_speed(model, speed)
        want = spatial_state_space(model, speed)
        for got, exact in zip((ss.A, ss.noise_inputs, ss.accel_input), (want.A, want.noise_inputs, want.accel_input)):
            np.testing.assert_array_equal(got, exact)
        np.testing.assert_array_equal(stationary_state_covariance(model, speed, state_space=ss),
                                      stationary_state_covariance(model, speed))  # as the propagator starts
        assert isinstance(dynamics, ModalDynamics)
        A = want.A
        np.testing.assert_allclose((dynamics.V * dynamics.lam) @ dynamics.W, A, rtol=0,
                                   atol=1e-14 * np.abs(A).max())  # reached: 1.3e-15
        eig = np.linalg.eigvals(A)
        assert np.abs(eig[:, None] - dynamics.lam[None, :]).min(axis=0).max() < 1e-14 * np.abs(eig).max()  # 4.5e-16
        f = model.n_free
        if spec.wheeled:
            assert felt == pytest.approx(mechanical_rate(A, want.noise_inputs, model.tip_jacobian[:3]),
                                         rel=1e-12)  # reached: 3e-14
            # written out with numpy's modes: max_k |lam_k| sqrt(s_k), s_k mode k's tip amplitude over the largest
            lam_e, V_e = np.linalg.eig(A[:2 * f, :2 * f])
            amplitude = (np.abs(np.linalg.inv(V_e) @ want.noise_inputs[:2 * f]).max(axis=1)
                         * np.linalg.norm(model.tip_jacobian[:3] @ V_e[:f], axis=0))
            assert felt == pytest.approx(np.max(np.abs(lam_e) * np.sqrt(amplitude / amplitude.max())), rel=1e-12)
        afresh = mechanical_modes(model.mechanical_matrix)[0]
        modes = model.mechanical_modes[0]
        if refined:
            nearest = afresh.lam[np.abs(afresh.lam[None, :] - modes.lam[:, None]).argmin(1)]
            np.testing.assert_allclose(modes.lam, nearest, rtol=0, atol=1e-14 * np.abs(nearest).max())  # 4.5e-16
        else:  # what dgeev gives, exactly
            np.testing.assert_array_equal(modes.lam, afresh.lam)
            np.testing.assert_array_equal(modes.V, afresh.V)
        assert modes.lam.size == 2 * f
        # the model and its state in one pass (state_at_pose): the same arrays as the two apart
        fused, (fused_ss, fused_dynamics, fused_felt) = state_at_pose(spec, theta, speed, last)
        for name in ("mass", "mechanical_matrix", "forward_accel_input", "tip_jacobian", "tip_pose"):
            np.testing.assert_array_equal(getattr(fused, name), getattr(model, name))
        np.testing.assert_array_equal(fused_ss.A, ss.A)
        np.testing.assert_array_equal(fused.mechanical_modes[0].V, modes.V)
        np.testing.assert_array_equal(fused_dynamics.W, dynamics.W)
        assert fused_felt == felt
    with pytest.raises(ValueError, match="one pose"):
        state_at_speed(build_spatial_model(spec, np.stack([theta, theta])), speed)
    with pytest.raises(ModelSpecError, match="finite"):
        state_at_pose(spec, np.full(theta.shape, np.nan), speed, model)


@pytest.mark.parametrize("speed", [1.3, -0.8])
def test_the_road_noise_from_the_modes_equals_van_loans_integral_of_the_written_out_intensity(tmp_path, speed):
    """A step of the covariance, Phi P Phi^T + Qd (arbitrary P and Phi), whose Qd of the road with its delays comes
    from the modes in one pass without forming Q: Qd equals Van Loan's integral (scipy's expm) of Q written out
    from MODEL.md section 8 for arbitrary delay responses R:
    X_j = q (sum of rho_kj R(k, L) over the corners k ahead of j + 1/2 sum of rho_kj B_k over those beside it),
    Q = sum_j X_j B_j^T + B_j X_j^T."""
    from scipy.linalg import expm

    from mobman_ros.core.dynamics.modes import ModalDynamics
    from mobman_ros.core.dynamics.excitation import road_noise_intensity
    from mobman_ros.core.dynamics.spatial import build_spatial_model, delay_columns, delayed_road_step, state_at_speed

    spec = full_car(tmp_path)
    ss, dynamics, _ = state_at_speed(build_spatial_model(spec, SPATIAL_THETA), speed)
    assert isinstance(dynamics, ModalDynamics)
    delays = delay_columns(spec.vehicle, speed)
    B, (N, c) = ss.noise_inputs, ss.noise_inputs.shape
    rng = np.random.default_rng(3)
    R = rng.normal(size=(N, delays.corner.size)) * np.abs(B).max()
    h = 0.004
    P0 = rng.normal(size=(N, N))
    P0 = P0 @ P0.T / N  # of the order of Qd
    Phi = np.eye(N) + 0.1 * rng.normal(size=(N, N))
    gamma, mean = rng.normal(size=N), rng.normal(size=N)
    got, got_mean = delayed_road_step(dynamics, spec.vehicle, B, speed, R, h, P=P0, mean=mean, Phi=Phi, gamma=gamma,
                                      accel=0.7)
    np.testing.assert_allclose(got_mean, Phi @ mean + 0.7 * gamma, rtol=1e-14)

    x = np.array([corner.x for corner in spec.vehicle.corners])
    track = np.array([corner.track for corner in spec.vehicle.corners])
    q = road_noise_intensity(spec.vehicle.road, speed)
    X = np.zeros((N, c))
    for j in range(c):
        for k in range(c):
            rho = 1.0 if track[k] == track[j] else spec.vehicle.track_correlation
            lead = np.sign(speed) * (x[k] - x[j])
            if lead == 0.0:
                X[:, j] += 0.5 * q * rho * B[:, k]
            elif lead > 0.0:
                column, = np.flatnonzero((delays.corner == k) & np.isclose(delays.distance, lead))
                X[:, j] += q * rho * R[:, column]
    Q = X @ B.T + B @ X.T
    E = expm(np.block([[-ss.A, Q], [np.zeros((N, N)), ss.A.T]]) * h)
    want = Phi @ P0 @ Phi.T + E[N:, N:].T @ E[:N, N:]
    np.testing.assert_allclose(got, want, rtol=0, atol=5e-14 * np.abs(want).max())  # reached: 7e-15
