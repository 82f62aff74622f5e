"""Excitation from a base IMU: the model's spectra against the Lyapunov solution and an exact discretisation,
and the estimates against Monte Carlo drives (the simulator's own road and RK4) and their stated confidence."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from conftest import CONFIG, holds
from mobman_ros.core.analysis.excitation_estimate import (EstimateSettings, ExcitationError, Stretch, estimate_base,
                                                 estimate_road, imu_velocity_spectrum, iso8608_class,
                                                 road_response)
from mobman_ros.core.dynamics.linalg import van_loan
from mobman_ros.core.simulation import DriveSchedule, simulate_road_drive
from mobman_ros.core.dynamics.spatial import (build_spatial_model, spatial_state_space, spatial_stationary_covariance,
                                              undelayed_intensity)
from mobman_ros.core.model.robot import load_any_model as load_model
from mobman_ros.core.model.spec import ImuMount
from mobman_ros.sim.drive import imu_samples

THETA = [0.3, 0.5]


def imu_velocity_variance(model, speed: float, W: float = 1e5) -> float:
    """int S_v dw over all w, per unit road variance: a fine trapezoid (0.05 rad/s) to W rad/s (the delays make
    S_v oscillate with a period of 5-10 rad/s) and the tail beyond, where S_v falls as A / w^2, in closed form
    from its incoherent level; what the tail leaves falls as 1 / W^2."""
    w = np.linspace(0.0, W, int(round(W / 0.05)) + 1)
    level = imu_velocity_spectrum(model, speed, np.array([W]), coherent=False)[0]
    step = 200_000  # the spectrum a chunk at a time (sharing their ends): its arrays stay in the caches
    body = sum(integrate.trapezoid(imu_velocity_spectrum(model, speed, w[i:i + step + 1]), w[i:i + step + 1])
               for i in range(0, len(w) - 1, step))
    return 2.0 * (body + level * W)


@pytest.mark.parametrize("name", ["quarter_car_two_link.yaml", "half_car_two_link.yaml"])
def test_the_imu_velocity_spectrum_integrates_to_the_lyapunov_variance(name):
    spec = load_model(CONFIG / name)
    model = build_spatial_model(spec, THETA)
    P = spatial_stationary_covariance(spec, THETA, 2.0).state_covariance
    f, h = model.n_free, list(model.coordinates).index("heave")
    total = imu_velocity_variance(model, 2.0, W=1e4) * spec.road.variance
    assert total == pytest.approx(P[f + h, f + h], rel=1e-8)  # (reached 1.3e-9 and 4.7e-10)


def test_the_full_car_spectrum_integrates_to_the_lyapunov_variance(tmp_path):
    """Four corners on two tracks, their delays and the cross-track correlation (reached 4.3e-8)."""
    from core.test_spatial import SPATIAL_THETA, full_car
    from mobman_ros.core.dynamics.spatial import build_spatial_model, spatial_stationary_covariance

    spec = full_car(tmp_path, rho=0.55)
    model = build_spatial_model(spec, SPATIAL_THETA)
    P = spatial_stationary_covariance(spec, SPATIAL_THETA, 1.5).state_covariance
    f, h = model.n_free, list(model.coordinates).index("heave")
    assert imu_velocity_variance(model, 1.5) * spec.vehicle.road.variance == pytest.approx(P[f + h, f + h],
                                                                                            rel=1e-7)


def test_the_sampled_imu_spectrum_integrates_to_the_exact_discrete_variance():
    """The IMU's samples (v(t + T) - v(t)) / T of the quarter car, its aliases folded: the variance of the exact
    discretisation, C [(Phi - I) P (Phi - I)^T + Qd] C^T / T^2 (reached 3.5e-7)."""
    spec = load_model(CONFIG / "quarter_car_two_link.yaml")
    model = build_spatial_model(spec, THETA)
    fs, v = 100.0, 2.0
    ss = spatial_state_space(model, v)
    A = ss.A
    Phi, Qd = van_loan(A, undelayed_intensity(spec, ss, v), 1.0 / fs)  # (one corner: no delay)
    P = spatial_stationary_covariance(spec, THETA, v).state_covariance
    c = np.zeros(A.shape[0])
    c[model.n_free + list(model.coordinates).index("heave")] = 1.0
    D = Phi - np.eye(A.shape[0])
    exact = (c @ D @ P @ D.T @ c + c @ Qd @ c) * fs ** 2
    total = integrate.quad(lambda f: road_response(model, v, np.array([f]), fs)[0], 0.0, fs / 2, limit=500,
                           epsrel=1e-10)[0]
    assert total * spec.road.variance == pytest.approx(exact, rel=2e-6)


def _drive_imu(spec, speed, seconds, n, seed, fs=100.0):
    """n Monte Carlo drives at a steady speed (the simulator's own road and RK4): the IMU's z samples where the
    model puts it (the simulator's rigid-body IMU: the mean specific force over each sample), gravity included."""
    dt = 1.0 / fs
    if spec.model == "half_car":  # a whole number of road cells between the axles
        wheelbase = spec.vehicle.corners[0].x - spec.vehicle.corners[1].x
        speed = wheelbase / (max(1, round(wheelbase / (speed * dt))) * dt)
    burn, steps = int(20 * fs), int(seconds * fs)
    _, states = simulate_road_drive(spec, THETA, DriveSchedule(np.full(burn + steps, dt), np.full(burn + steps, speed)),
                                    n, np.random.default_rng(seed))
    model = build_spatial_model(spec, THETA)
    times = dt * np.arange(steps + 1)
    imu = np.stack([imu_samples(model, times, states[burn:, s, :])[0][1:, 2] for s in range(n)], axis=1)
    return model, speed, imu


@pytest.mark.parametrize("name", ["quarter_car_two_link.yaml", "half_car_two_link.yaml"])
def test_the_road_variance_is_recovered_within_its_stated_confidence(name):
    """16 drives of 200 s at 2 m/s: each drive's 95 % interval holds the truth (at least 13 of 16: the chance of
    fewer, were the interval honest, is 0.7 %), and the mean of the estimates is the truth within 3 standard
    errors (reached: 16/16 and 15/16, means 1.000 and 0.997 of the truth)."""
    spec = load_model(CONFIG / name)
    model, speed, imu = _drive_imu(spec, 2.0, 200.0, 16, 7)
    truth = spec.road.variance
    estimates = [estimate_road(model, Stretch(imu[:, s], speed), 100.0) for s in range(imu.shape[1])]
    held = sum(e.variance.low <= truth <= e.variance.high for e in estimates)
    values = np.array([e.variance.value for e in estimates])
    assert held >= 13, [(e.variance.low / truth, e.variance.high / truth) for e in estimates]
    assert abs(values.mean() - truth) < 3 * values.std(ddof=1) / math.sqrt(values.size)
    assert estimates[0].segments >= 30 and estimates[0].iso8608_class == iso8608_class(truth, spec.road.alpha)


#: an IMU ahead of the CG, above it and tilted 0.15 rad nose down (it feels the body's pitch, its surge at the
#: IMU's height and gravity tilting with the body)
MOUNT = ImuMount(xyz=(0.6, 0.0, 0.3), rpy=(0.0, 0.15, 0.0))


def test_an_imu_off_the_cg_sees_the_lyapunov_variance_of_its_point():
    """Placed off the CG and not tilted, the IMU's "velocity" is its point's vertical velocity: the spectrum
    integrates to the Lyapunov variance of that (reached 1.0e-9)."""
    spec = replace(load_model(CONFIG / "half_car_two_link.yaml"), imu=ImuMount(xyz=(0.6, 0.0, 0.3)))
    model = build_spatial_model(spec, THETA)
    P = spatial_stationary_covariance(spec, THETA, 2.0).state_covariance
    f, coordinates = model.n_free, list(model.coordinates)
    d = np.zeros(f)
    d[coordinates.index("heave")], d[coordinates.index("pitch")] = 1.0, -0.6  # z - x pitch (pitch about +y)
    truth = d @ P[f:2 * f, f:2 * f] @ d
    assert imu_velocity_variance(model, 2.0) * spec.road.variance == pytest.approx(truth, rel=3e-9)


def test_a_placed_and_tilted_imu_recovers_the_road_and_the_cg_assumption_does_not():
    """16 drives of 200 s of the half car, its IMU at MOUNT: the estimate through the mount holds the truth in
    at least 13 of 16 intervals, its mean within 3 standard errors; read as if at the CG, level, the same
    samples put the road at 2.4 times the truth (reached: 16/16, mean 1.005 of the truth, 2.5 standard errors;
    seeds 6 and 7: 1.005 and 0.996, 1.8 and -1.7; read at the CG: 2.44)."""
    spec = replace(load_model(CONFIG / "half_car_two_link.yaml"), imu=MOUNT)
    model, speed, imu = _drive_imu(spec, 2.0, 200.0, 16, 5)
    truth = spec.road.variance
    estimates = [estimate_road(model, Stretch(imu[:, s], speed), 100.0) for s in range(imu.shape[1])]
    values = np.array([e.variance.value for e in estimates])
    assert sum(e.variance.low <= truth <= e.variance.high for e in estimates) >= 13
    assert abs(values.mean() - truth) < 3 * values.std(ddof=1) / math.sqrt(values.size)
    at_cg = build_spatial_model(replace(spec, imu=ImuMount()), THETA)
    naive = np.mean([estimate_road(at_cg, Stretch(imu[:, s], speed), 100.0).variance.value for s in range(16)])
    assert naive / truth > 2.0


def test_the_full_car_road_is_recovered_through_a_placed_imu(tmp_path):
    """8 Monte Carlo drives of 60 s of the full car at 1.5 m/s (the test simulator of its own: two correlated
    tracks on a 0.5 mm grid, RK4), its IMU 0.3 m ahead, 0.2 m left and 0.25 m above the CG (it feels heave,
    roll and pitch): every interval holds the truth in at least 6 of 8 (fewer has a chance of 0.6 % were they
    honest), the mean within 3 standard errors (reached: 8 of 8, mean 1.003 of the truth, 0.3 standard errors;
    on a 2 mm grid the simulated road lacks the 60-150 Hz the samples fold into the band: 0.956). With the roll
    rate too, a model that takes the tracks as uncorrelated finds their correlation of 0.6: every interval holds
    it and the variance (reached: 8 of 8 each; means 0.580, -1.0 standard errors, and 1.000)."""
    from core.test_spatial import ARM_JOINTS, CORNERS, FULL_BODY, SPATIAL_ARM, SPATIAL_THETA, wheeled_model_file
    from core.test_spatial_montecarlo import simulate_full_car
    from mobman_ros.core.dynamics.spatial import build_spatial_model
    from mobman_ros.core.model.robot import parse_spatial_model

    road = {"type": "exponential", "variance": 4e-5, "alpha": 2.0, "track_correlation": 0.6}
    spec = parse_spatial_model(wheeled_model_file(tmp_path, SPATIAL_ARM, dict(ARM_JOINTS, j4={"rigid": True}),
                                                  "base", "tool", "full_car", FULL_BODY, CORNERS, road), tmp_path)
    spec = replace(spec, imu=ImuMount(xyz=(0.3, 0.2, 0.25)))
    fs, n, burn = 100.0, 8, 5.0
    times = burn + np.arange(int(60 * fs) + 1) / fs
    paths = simulate_full_car(spec, SPATIAL_THETA, 0.0, times[-1], 1e-3, n, np.random.default_rng(2),
                              tuple(times.tolist()), dx=5e-4, speed=1.5)
    states = np.stack([paths[t] for t in times.tolist()])  # (K, n, 2f)
    model = build_spatial_model(spec, SPATIAL_THETA)
    truth = spec.vehicle.road.variance
    imu = [imu_samples(model, times, states[:, s, :]) for s in range(n)]
    estimates = [estimate_road(model, Stretch(accel[1:, 2], 1.5), fs) for accel, _ in imu]
    values = np.array([e.variance.value for e in estimates])
    assert sum(e.variance.low <= truth <= e.variance.high for e in estimates) >= 6
    assert abs(values.mean() - truth) < 3 * values.std(ddof=1) / math.sqrt(n)
    uncorrelated = replace(spec, vehicle=replace(spec.vehicle, track_correlation=0.0))
    believed = build_spatial_model(uncorrelated, SPATIAL_THETA)
    fits = [estimate_road(believed, Stretch(accel[1:, 2], 1.5, gyro[1:, 0]), fs,
                          EstimateSettings(fit_track_correlation=True)) for accel, gyro in imu]
    rho = np.array([e.track_correlation for e in fits])
    assert sum(e.track_correlation_ci95[0] <= 0.6 <= e.track_correlation_ci95[1] for e in fits) >= 6
    assert sum(e.variance.low <= truth <= e.variance.high for e in fits) >= 6
    assert abs(rho.mean() - 0.6) < 3 * rho.std(ddof=1) / math.sqrt(n)
    with pytest.raises(ExcitationError, match="needs the IMU's roll rate"):
        estimate_road(believed, Stretch(imu[0][0][1:, 2], 1.5), fs, EstimateSettings(fit_track_correlation=True))
    half = build_spatial_model(load_model(CONFIG / "half_car_two_link.yaml"), THETA)
    with pytest.raises(ExcitationError, match="a half_car runs on one track"):
        estimate_road(half, Stretch(imu[0][0][1:, 2], 1.5), fs, EstimateSettings(fit_track_correlation=True))


def test_stretches_at_other_speeds_pool_and_rest_is_refused():
    spec = load_model(CONFIG / "quarter_car_two_link.yaml")
    model, _, slow = _drive_imu(spec, 1.0, 100.0, 1, 3)
    _, _, fast = _drive_imu(spec, 3.0, 100.0, 1, 4)
    pooled = estimate_road(model, [Stretch(slow[:, 0], 1.0), Stretch(fast[:, 0], 3.0),
                                   Stretch(np.full(2000, 9.81), 0.0)], 100.0)
    assert holds(pooled.variance.low, pooled.variance.value, pooled.variance.high, spec.road.variance)
    assert pooled.segments == 2 * 19 and pooled.speed == pytest.approx(2.0)
    with pytest.raises(ExcitationError, match="1 stretch\\(es\\) at rest, where the road does not move the vehicle"):
        estimate_road(model, Stretch(np.full(5000, 9.81), 0.0), 100.0)
    with pytest.raises(ExcitationError, match="non-finite"):
        estimate_road(model, Stretch(np.r_[slow[:1000, 0], np.nan, slow[1000:, 0]], 1.0), 100.0)
    with pytest.raises(ExcitationError, match="1 stretch\\(es\\) at a steady speed shorter than a window"):
        estimate_road(model, Stretch(slow[:500, 0], 1.0), 100.0)


@pytest.mark.parametrize("mount", [None, ImuMount(xyz=(0.4, -0.3, 0.5), rpy=(0.3, -0.2, 0.6))])
def test_base_intensities_are_recovered_within_their_stated_confidence(mount):
    """A base IMU under white accelerations: each sample the mean over its period (drawn on a 20x finer grid),
    the angular ones seen through the mean rates; 12 records of 300 s, each interval holding the truth in at
    least 10 of 12 per axis. Placed off the root and turned, it reads the turned acceleration of its point
    (a + alpha x p, the rates turned likewise), from which the root's six are recovered as well."""
    from mobman_ros.core.model.chain import rotation_rpy

    fs, sub, seconds = 100.0, 20, 300.0
    q = {"x": 0.2, "y": 0.1, "z": 1.0, "roll": 0.01, "pitch": 0.03, "yaw": 0.005}
    G = rotation_rpy(mount.rpy).T if mount else np.eye(3)  # the root's axes to the IMU's
    p = np.array(mount.xyz) if mount else np.zeros(3)
    rng = np.random.default_rng(11)
    held = dict.fromkeys(q, 0)
    for _ in range(12):
        h = 1.0 / (fs * sub)
        fine = rng.standard_normal((int(seconds * fs) * sub, 6)) * np.sqrt(np.array(list(q.values())) / h)
        at_point = (fine[:, :3] + np.cross(fine[:, 3:], p)) @ G.T + G @ np.array([0.0, 0.0, 9.81])
        accel = at_point.reshape(-1, sub, 3).mean(axis=1)
        rate = (np.cumsum(fine[:, 3:], axis=0) * h) @ G.T
        gyro = rate.reshape(-1, sub, 3).mean(axis=1)
        est = estimate_base(accel, gyro, fs, EstimateSettings(window=10.0, band=(0.5, 40.0)), mount=mount)
        for axis, truth in q.items():
            held[axis] += est.intensity[axis].low <= truth <= est.intensity[axis].high
    assert all(n >= 10 for n in held.values()), held


def test_imu_axes_that_cannot_be_told_apart_are_refused():
    with pytest.raises(ExcitationError, match="cannot be told apart"):
        estimate_base(np.zeros((6000, 3)), None, 100.0, mount=ImuMount(rpy=(0.0, 0.0, math.pi / 4)))


def test_a_step_in_the_road_class_is_tracked_within_a_window():
    """100 s on a class-C road, then 100 s on one 16 times as rough (class E): each 40 s window wholly on one
    road holds that road's variance in its interval (widened to 99.9 %: six windows that must all hold), so the
    estimate follows the change within one window."""
    from dataclasses import replace

    spec = load_model(CONFIG / "quarter_car_two_link.yaml")
    rough = replace(spec, vehicle=replace(spec.vehicle, road=replace(spec.road, variance=16.0 * spec.road.variance)))
    model, speed, smooth_imu = _drive_imu(spec, 2.0, 100.0, 1, 21)
    _, _, rough_imu = _drive_imu(rough, 2.0, 100.0, 1, 22)
    imu = np.concatenate([smooth_imu[:, 0], rough_imu[:, 0]])
    fs, window = 100.0, 40.0
    n = int(window * fs)
    for start in range(0, imu.size - n + 1, n // 2):
        end = start + n
        if start < 10000 < end:
            continue  # a window across the step: a mix of the two
        truth = spec.road.variance if end <= 10000 else rough.road.variance
        est = estimate_road(model, Stretch(imu[start:end], speed), fs, EstimateSettings(window=5.0))
        assert holds(est.variance.low, est.variance.value, est.variance.high, truth), (start / fs, est.variance, truth)
        assert est.iso8608_class == ("C" if end <= 10000 else "E")
