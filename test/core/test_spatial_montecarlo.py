"""The full car against pinocchio (whole vehicle) and against a Monte Carlo simulation of its own.

The simulation shares nothing with the propagator but the mass matrix (checked against pinocchio here):
two road tracks drawn on a spatial grid (exact AR(1) per cell, the tracks' innovations correlated), the
heights under each wheel interpolated along its path, and the equations of motion integrated by RK4 in
the momentum form p = D qd - E_c r, which needs the road heights only (never their rough derivative).
"""

import math

import numpy as np

from core.test_montecarlo import Z_MAX
from core.test_spatial import ARM_JOINTS, FULL_BODY, SPATIAL_ARM, SPATIAL_THETA, full_car, link_xml, pinocchio_terms
from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_stationary_covariance
from mobman_ros.core.dynamics.spatial_transient import SpatialTransientPropagator


def test_the_whole_vehicle_equals_pinocchio(tmp_path):
    """The arm mounted on the body (its mass and inertia at the CG): D, the forward-acceleration input and the
    level tip Jacobian over heave, roll, pitch and the joints, from pinocchio's free-flyer at the CG."""
    spec = full_car(tmp_path)
    model = build_spatial_model(spec, SPATIAL_THETA)
    b = spec.vehicle
    mount = FULL_BODY["mount"]
    body = link_xml("body", b.mass, inertia=(b.roll_inertia, b.pitch_inertia, 1.0, 0, 0, 0))
    fixed = (f'<joint name="mount" type="fixed"><parent link="body"/><child link="base"/><origin '
             f'xyz="{" ".join(map(str, mount["xyz"]))}" rpy="{" ".join(map(str, mount["rpy"]))}"/></joint>')
    xml = SPATIAL_ARM.replace('<robot name="test">', '<robot name="test">' + body + fixed)
    M, J, tip = pinocchio_terms(xml, SPATIAL_THETA, "tool", skip=("camera_tilt",))
    free = [2, 3, 4, 6, 7, 9]  # heave, roll, pitch; j1, j2, j4 (j3 rigid) after the base's six
    np.testing.assert_allclose(model.mass, M[np.ix_(free, free)], rtol=0, atol=1e-12 * np.abs(M).max())
    np.testing.assert_allclose(model.forward_accel_input, -M[free, 0], rtol=0, atol=1e-12 * np.abs(M).max())
    np.testing.assert_allclose(model.tip_jacobian, J[:, free], rtol=0, atol=1e-13)
    np.testing.assert_allclose(model.tip_pose, tip, rtol=0, atol=1e-13)


def simulate_full_car(spec, theta, accel, duration, h, n, rng, record, dx=2e-3, speed=0.0):
    """Sample paths of [q, qd] from rest on the road, at ``speed`` + ``accel`` t; {time: (n, 2f) samples}."""
    model = build_spatial_model(spec, theta)  # D and the tip Jacobian: checked against pinocchio above
    D, f_ax = model.mass, model.forward_accel_input
    f = D.shape[0]
    v = spec.vehicle
    corners = v.corners
    E = np.zeros((len(corners), f))
    for i, c in enumerate(corners):
        E[i, :3] = 1.0, c.y, -c.x
    k = np.array([c.stiffness for c in corners])
    c = np.array([c.damping for c in corners])
    joints = spec.flexible_joints
    K = E.T @ np.diag(k) @ E + np.diag([0.0] * 3 + [j.stiffness for j in joints])
    C = E.T @ np.diag(c) @ E + np.diag([0.0] * 3 + [j.damping for j in joints])
    Ek, Ec = E.T * k, E.T * c  # (f, corners)
    Dinv = np.linalg.inv(D)
    # the road: both tracks on one grid, from behind the rear wheels to beyond the front ones at the end
    x = np.array([corner.x for corner in corners])
    track = np.array([0 if corner.y > 0 else 1 for corner in corners])
    start = x.min() - 0.01
    def travelled(t):
        return speed * t + 0.5 * accel * t * t

    cells = int(math.ceil((travelled(duration) + x.max() - start + 0.02) / dx)) + 2
    a = math.exp(-v.road.alpha * dx)
    rho = v.track_correlation
    heights = np.empty((2, cells, n))

    def pair(size):
        z1 = rng.standard_normal(size)
        return z1, rho * z1 + math.sqrt(1.0 - rho * rho) * rng.standard_normal(size)

    heights[:, 0] = np.array(pair(n)) * math.sqrt(v.road.variance)
    step_sd = math.sqrt(v.road.variance * (1.0 - a * a))
    for m in range(1, cells):
        heights[:, m] = a * heights[:, m - 1] + step_sd * np.array(pair(n))

    def road(t):  # (corners, n) heights under the wheels at time t
        pos = (travelled(t) + x - start) / dx
        i = np.floor(pos).astype(int)
        w = (pos - i)[:, None]
        return (1.0 - w) * heights[track, i] + w * heights[track, i + 1]

    def rate(t, q, p):
        r = road(t)
        qd = Dinv @ (p + Ec @ r)
        return qd, -C @ qd - K @ q + Ek @ r + (f_ax * accel)[:, None]

    r0 = road(0.0)
    q = np.linalg.solve(K, Ek @ r0)  # resting on the springs, nothing moving
    p = -Ec @ r0
    out = {}
    steps = int(round(duration / h))
    marks = {int(round(t / h)): t for t in record}
    for s in range(1, steps + 1):
        t = (s - 1) * h
        k1 = rate(t, q, p)
        k2 = rate(t + h / 2, q + h / 2 * k1[0], p + h / 2 * k1[1])
        k3 = rate(t + h / 2, q + h / 2 * k2[0], p + h / 2 * k2[1])
        k4 = rate(t + h, q + h * k3[0], p + h * k3[1])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        p = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if s in marks:
            qd = Dinv @ (p + Ec @ road(s * h))
            out[marks[s]] = np.vstack([q, qd]).T.copy()
    return out


def propagate_full_car(spec, theta, accel, record, dt=0.005, drop_start_up=None):
    """The propagator's (P, mean) of [q, qd] at the ``record`` times; ``drop_start_up`` "all" zeroes the start-up
    term (the thesis's zero: no correlation of the initial state with the road between the wheels), "cross" only
    its cross-track part (the delay lines whose every pair of corners is on two tracks)."""
    prop = SpatialTransientPropagator(spec)
    prop.initialize(theta, 0.0)
    x = np.array([c.x for c in spec.vehicle.corners])
    track = np.array([c.track for c in spec.vehicle.corners])
    for group, line in zip(prop._groups, prop._lines):  # one column of c0 per corner leading by this distance
        c0 = line.c0.copy()
        for i, k in enumerate(group.corners.tolist()):
            followers = [j for j in range(x.size) if abs(x[k] - x[j] - group.distance) < 1e-12]
            if drop_start_up == "all" or (drop_start_up == "cross" and all(track[j] != track[k] for j in followers)):
                c0[:, i] = 0.0
        line.restart(c0, line.direction)
    out, t = {}, 0.0
    marks = sorted(record)
    while marks:
        prop.step(dt, theta, accel * (t + dt / 2), accel)
        t += dt
        if abs(t - marks[0]) < dt / 2:
            f = prop.model.n_free
            out[marks.pop(0)] = (prop.P[:2 * f, :2 * f].copy(), prop.mean[:2 * f].copy())
    return out


def z_scores(samples, R, mean):
    n = samples.shape[0]
    S = np.cov(samples, rowvar=False)
    d = np.sqrt(np.diag(R))
    se = np.sqrt((np.outer(d, d) ** 2 + R ** 2) / n)
    keep = np.diag(R) > 1e-14 * np.diag(R).max()
    z_cov = (np.abs(S - R) / se)[np.ix_(keep, keep)].max()
    z_mean = (np.abs(samples.mean(axis=0) - mean) / np.sqrt(np.diag(R) / n))[keep].max()
    return z_cov, z_mean


def test_a_full_car_driving_off_from_rest_equals_monte_carlo(tmp_path):
    """Two tracks, corners staggered: the start-up from rest (MODEL.md 5.3 per track, with the cross-track part)
    and the accelerating drive, against 6000 sample paths; without the start-up term, or without only its
    cross-track part, the samples reject it."""
    # j4 rigid: the arm's fastest mode at 21 Hz, which the simulation's 1 mm road cells resolve at these speeds
    spec = full_car(tmp_path, rho=0.3, joints=dict(ARM_JOINTS, j4={"rigid": True}))
    accel = 2.0
    record = (0.3, 0.6, 0.98, 1.3)  # the rear wheels reach the front ones' start at about 0.98 s
    n = 6000
    samples = simulate_full_car(spec, SPATIAL_THETA, accel, 1.3, 2.5e-4, n, np.random.default_rng(11), record,
                                dx=1e-3)
    right = propagate_full_car(spec, SPATIAL_THETA, accel, record)
    without = {part: propagate_full_car(spec, SPATIAL_THETA, accel, record, drop_start_up=part)
               for part in ("all", "cross")}
    for t in record:
        z_cov, z_mean = z_scores(samples[t], *right[t])
        assert z_cov < Z_MAX and z_mean < Z_MAX, f"t = {t}: z {z_cov:.2f} (covariance), {z_mean:.2f} (mean)"
    # (reached: right 2.8 at most; without the start-up term 29, without its cross-track part 11)
    for part, wrong in without.items():
        assert max(z_scores(samples[t], *wrong[t])[0] for t in record) > 2 * Z_MAX, part


def test_a_full_car_at_steady_speed_equals_monte_carlo(tmp_path):
    """Driven long enough at 1.5 m/s that the start is forgotten (a short road correlation, 0.5 m, over 6 m):
    the sample covariance is the stationary solution, the delays between the four corners included."""
    from core.test_spatial import CORNERS, wheeled_model_file
    from mobman_ros.core.model.robot import parse_spatial_model

    road = {"type": "exponential", "variance": 4e-5, "alpha": 2.0, "track_correlation": 0.6}
    spec = parse_spatial_model(wheeled_model_file(tmp_path, SPATIAL_ARM, dict(ARM_JOINTS, j4={"rigid": True}), "base",
                                                  "tool", "full_car", FULL_BODY, CORNERS, road), tmp_path)
    n = 4000
    samples = simulate_full_car(spec, SPATIAL_THETA, 0.0, 4.0, 2.5e-4, n, np.random.default_rng(5), (4.0,),
                                dx=2e-3, speed=1.5)[4.0]
    ref = spatial_stationary_covariance(spec, SPATIAL_THETA, 1.5).state_covariance
    f = len(spec.coordinates)
    z_cov, z_mean = z_scores(samples, ref[:2 * f, :2 * f], np.zeros(2 * f))
    assert z_cov < Z_MAX and z_mean < Z_MAX, (z_cov, z_mean)  # (reached: 2.2 and 1.7; without the delay terms 36)
