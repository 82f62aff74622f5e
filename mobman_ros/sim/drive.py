"""Simulated drives: inputs a robot stack would publish, and the true tip motion, for any chain model.

A drive holds the arm still in one pose while the base moves (wheeled: a
speed profile over a simulated road, one or two tracks; non-wheeled: white
base acceleration). The tip motion comes from Monte Carlo sample paths of
the linear model (:mod:`mobman_ros.core.simulation`, its own discretisation)
plus the deterministic mean caused by the forward acceleration. One
realisation is the recorded "truth"; many give the sample covariance of the
truth envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.dynamics.linalg import discretize_input
from ..core.dynamics.spatial import build_spatial_model, spatial_state_space
from ..core.errors import ModelSpecError
from ..core.model.robot import SpatialModelSpec, as_chain
from ..core.simulation import DriveSchedule, simulate_road_drive, simulate_white_base


@dataclass(frozen=True)
class SpeedProfile:
    """Rest, accelerate, cruise, brake, rest (m/s, m/s^2, s)."""

    accel: float = 1.0
    cruise_speed: float = 4.0
    cruise_time: float = 6.0
    rest_before: float = 1.0
    rest_after: float = 2.0

    @property
    def phase_ends(self) -> tuple[float, float, float, float]:
        """End times (s) of the rest, acceleration, cruise and braking phases."""
        ramp = self.cruise_speed / self.accel
        t1 = self.rest_before
        return t1, t1 + ramp, t1 + ramp + self.cruise_time, t1 + 2 * ramp + self.cruise_time

    @property
    def duration(self) -> float:
        return self.phase_ends[3] + self.rest_after

    def _phase(self, t: np.ndarray) -> list[np.ndarray]:
        return [t < end for end in self.phase_ends]

    def speed(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        t1, _, t3, _ = self.phase_ends
        return np.select(self._phase(t), [0.0, self.accel * (t - t1), self.cruise_speed,
                                          self.cruise_speed - self.accel * (t - t3)], 0.0)

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.select(self._phase(t), [0.0, self.accel, 0.0, -self.accel], 0.0)


@dataclass(frozen=True)
class Drive:
    """A simulated recording.

    Attributes
    ----------
    spec : the chain model simulated.
    times : (K + 1,) s from the start.
    theta : (n,) joint positions (the chain's, in its order), rad.
    speed, accel : (K + 1,) forward speed m/s and acceleration m/s^2 at ``times``.
    truth_tip : (K + 1, 6) one realisation's tip deflection (x, y, z m; small rotation rx, ry, rz rad; the vehicle
        frame, or the chain root's for a shaken base), mean included.
    truth_covariance : (K + 1, 6, 6) sample covariance of the tip deflection over the realisations (the same order:
        the ROS pose covariance's).
    n_realisations : how many realisations the covariance uses.
    imu_accel : (K + 1, 3) what the base IMU (where the model file's ``imu`` puts it) reads on the recorded
        realisation, in its own axes: the specific force, gravity included, m/s^2, each sample the mean over the
        sample period ending at ``times`` (the first sample repeats the second); a shaken base's IMU reads
        gravity only.
    imu_gyro : (K + 1, 3) its mean angular rate over each period, rad/s, in its axes.
    """

    spec: SpatialModelSpec
    times: np.ndarray
    theta: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    truth_tip: np.ndarray
    truth_covariance: np.ndarray
    n_realisations: int
    imu_accel: np.ndarray
    imu_gyro: np.ndarray


#: s simulated and dropped before a recording that starts in the stationary state (a base already moving)
STATIONARY_BURN_IN = {"nonwheeled": 10.0, "half_car": 5.0, "full_car": 5.0}


def _cruise_speed(spec: SpatialModelSpec, speed: float, dt: float) -> float:
    """The speed nearest ``speed`` at which a front wheel's road reaches its rear wheel in a whole number of samples
    (the samples then meet the same road points)."""
    x = [c.x for c in spec.vehicle.corners]
    wheelbase = max(x) - min(x)
    if wheelbase <= 0.0:
        return speed
    cells = max(1, int(round(wheelbase / (speed * dt))))
    return wheelbase / (cells * dt)


def simulate_drive(spec, theta, *, rate: float = 100.0, duration: float | None = None,
                   profile: SpeedProfile | None = None, speed: float | None = None, cruise_speed: float = 2.5,
                   n_realisations: int = 400, seed: int = 0, burn_in: float | None = None) -> Drive:
    """Simulate a drive of ``spec`` (any chain model, or a planar model) with the arm held at ``theta``.

    * ``speed`` given (wheeled): that constant speed from a standing start (the vehicle at rest on the road at
      t = 0), ``duration`` s (default 10);
    * else a quarter car: ``profile`` (default :class:`SpeedProfile`: rest, accelerate, cruise, brake), from rest;
    * else a half or full car: already driving at a constant speed near ``cruise_speed``, ``duration`` s
      (default 8);
    * non-wheeled: ``duration`` s (default 10) of base excitation, already shaking.

    "Already" means ``burn_in`` seconds (default ``STATIONARY_BURN_IN``) are simulated first and dropped, so the
    recording starts in the stationary state a node assumes for a base that is moving when it starts. A half or
    full car's constant speed is adjusted so that a front wheel's road reaches its rear wheel in a whole number of
    samples.
    """
    spec = as_chain(spec)
    if not (math.isfinite(rate) and rate > 0):
        raise ModelSpecError("rate", f"must be positive, got {rate}")
    if speed is not None and not spec.wheeled:
        raise ModelSpecError("speed", "a shaken base (nonwheeled) has no forward speed")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise ModelSpecError("speed", f"must be positive, got {speed}")
    standing = spec.model == "quarter_car" or speed is not None
    if burn_in is None:
        burn_in = 0.0 if standing else STATIONARY_BURN_IN[spec.model]
    elif burn_in and standing:
        raise ModelSpecError("burn_in", "a drive from a standing start takes no burn-in")
    burn = int(round(burn_in * rate))
    theta = np.asarray(theta, dtype=float)
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    if not spec.wheeled:
        steps = int(round((duration or 10.0) * rate))
        states = simulate_white_base(spec, theta, dt, steps + burn, n_realisations, rng)[burn:]
        times = np.arange(steps + 1) * dt
        speeds = accel = np.zeros(steps + 1)
    elif spec.model == "quarter_car" and speed is None:
        profile = profile or SpeedProfile()
        steps = int(round((duration or profile.duration) * rate))
        times = np.arange(steps + 1) * dt
        speeds, accel = profile.speed(times), profile.acceleration(times)
        mid = profile.speed(times[:-1] + dt / 2)
        _, states = simulate_road_drive(spec, theta, DriveSchedule(np.full(steps, dt), mid), n_realisations, rng)
    else:
        v = speed if speed is not None else _cruise_speed(spec, cruise_speed, dt)
        steps = int(round((duration or (10.0 if speed is not None else 8.0)) * rate))
        times = np.arange(steps + 1) * dt
        speeds, accel = np.full(steps + 1, v), np.zeros(steps + 1)
        total = steps + burn
        _, states = simulate_road_drive(spec, theta, DriveSchedule(np.full(total, dt), np.full(total, v)),
                                        n_realisations, rng)
        states = states[burn:]
    model = build_spatial_model(spec, theta)
    tips = states[..., :model.n_free] @ model.tip_jacobian.T  # (K + 1, S, 6)
    mean = _mean_tip(model, times, speeds, accel)
    centred = tips - tips.mean(axis=1, keepdims=True)
    cov = np.einsum("ksi,ksj->kij", centred, centred) / (tips.shape[1] - 1)
    imu_accel, imu_gyro = imu_samples(model, times, states[:, 0, :], accel)
    return Drive(spec, times, theta, speeds, accel, tips[:, 0, :] + mean, cov, tips.shape[1], imu_accel, imu_gyro)


def imu_samples(model, times: np.ndarray, states: np.ndarray, forward_accel: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """What the base IMU samples on one realisation (``states`` (K + 1, N) at ``times``): (K + 1, 3) its mean
    specific force over each sample period, gravity included, and (K + 1, 3) its mean angular rate, both in its
    own axes (see :class:`Drive`).

    The body moves as a rigid body (heave, and roll and pitch as rotation matrices); the IMU's point moves with
    it, and gravity is seen in the body's turning axes, its mean over a period by Simpson's rule with the
    midpoint attitude from the cubic through the period's ends. ``forward_accel``: the vehicle's, m/s^2.
    """
    from scipy.spatial.transform import Rotation

    from ..core.dynamics.excitation import GRAVITY

    mount = model.spec.imu
    R_imu = mount.rotation
    K1 = times.size
    if not model.spec.wheeled:
        return np.tile(R_imu.T @ np.array([0.0, 0.0, GRAVITY]), (K1, 1)), np.zeros((K1, 3))
    coordinates = list(model.coordinates)
    f = model.n_free

    def series(name: str, rate: bool) -> np.ndarray:
        if name not in coordinates:
            return np.zeros(K1)
        return states[:, coordinates.index(name) + (f if rate else 0)]

    rotvec = np.stack([series("roll", False), series("pitch", False), np.zeros(K1)], axis=1)
    rates = np.stack([series("roll", True), series("pitch", True), np.zeros(K1)], axis=1)

    def attitude(rv: np.ndarray) -> np.ndarray:
        return Rotation.from_rotvec(rv).as_matrix()

    R_body = attitude(rotvec)
    velocity = np.cross(rates, R_body @ np.asarray(mount.xyz))  # the IMU point's, world axes
    velocity[:, 2] += series("heave", True)
    dt = np.diff(times)[:, None]
    mean_accel = np.diff(velocity, axis=0) / dt
    if forward_accel is not None:
        mean_accel[:, 0] += np.asarray(forward_accel, dtype=float)[1:]
    mid = 0.5 * (rotvec[1:] + rotvec[:-1]) + dt * (rates[:-1] - rates[1:]) / 8.0
    R_mid = attitude(mid)

    def gravity(R: np.ndarray) -> np.ndarray:  # R^T [0, 0, g]: the up axis in the body's axes
        return GRAVITY * R[:, 2, :]

    g_mean = (gravity(R_body[:-1]) + 4.0 * gravity(R_mid) + gravity(R_body[1:])) / 6.0
    specific = np.einsum("kji,kj->ki", R_mid, mean_accel) + g_mean  # body axes
    mean_rate = np.diff(rotvec, axis=0) / dt  # (small angles: the body rate)
    accel_out, gyro_out = specific @ R_imu, mean_rate @ R_imu  # the IMU's axes: R_imu^T x, row by row
    return np.concatenate([accel_out[:1], accel_out]), np.concatenate([gyro_out[:1], gyro_out])


def _mean_tip(model, times: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Deterministic tip deflection from the forward acceleration (ZOH of a at the step start)."""
    out = np.zeros((times.size, 6))
    if not model.spec.wheeled or not np.any(accel):
        return out
    m = None
    for k in range(times.size - 1):
        ss = spatial_state_space(model, speed[k])
        Phi, gamma = discretize_input(ss.A, ss.accel_input, times[k + 1] - times[k])
        m = np.zeros(ss.A.shape[0]) if m is None else m
        m = Phi @ m + gamma * accel[k]
        out[k + 1] = model.tip_jacobian @ m[:model.n_free]
    return out
