"""Simulated drives: inputs a robot stack would publish, and the true tip motion.

A drive holds the arm still in one pose while the base moves (wheeled: a
speed profile over a simulated road; non-wheeled: white base acceleration).
The tip motion comes from Monte Carlo sample paths of the linear model
(exact discretisation) plus the deterministic mean caused by the forward
acceleration. One realisation is the recorded "truth"; many give the
sample covariance of the truth envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.builder import build_linear_model, normalize_theta
from ..core.errors import ModelSpecError
from ..core.linalg import discretize_input
from ..core.simulate import DriveSchedule, simulate_road_drive, simulate_white_base
from ..core.spec import ModelSpec
from ..core.statespace import build_state_space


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
    times : (K + 1,) s from the start.
    theta : (n,) model joint angles, rad.
    speed, accel : (K + 1,) forward speed m/s and acceleration m/s^2 at ``times``.
    truth_tip : (K + 1, 3) one realisation's tip deflection (x, z, angle), mean included.
    truth_covariance : (K + 1, 3, 3) sample covariance of the tip deflection over the realisations.
    n_realisations : how many realisations the covariance uses.
    imu_vertical : (K + 1,) the recorded realisation's body heave acceleration at the CG as an IMU samples it,
        the mean over each sample period ending at ``times`` (the velocity's difference over the period; the
        first sample repeats the second), m/s^2, without gravity; zeros for a non-wheeled base.
    imu_pitch_rate : (K + 1,) its mean pitch rate over each period (REP-103: positive nose down), rad/s.
    """

    times: np.ndarray
    theta: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    truth_tip: np.ndarray
    truth_covariance: np.ndarray
    n_realisations: int
    imu_vertical: np.ndarray
    imu_pitch_rate: np.ndarray


def _tip(model, states: np.ndarray) -> np.ndarray:
    f = model.n_free
    return states[..., :f] @ model.tip_jacobian[0].T


def simulate_drive(spec: ModelSpec, theta, *, rate: float = 100.0, duration: float | None = None,
                   profile: SpeedProfile | None = None, half_car_speed: float = 2.5,
                   n_realisations: int = 400, seed: int = 0, burn_in: float | None = None) -> Drive:
    """Simulate a drive of ``spec`` with the arm held at ``theta``.

    Quarter car: ``profile`` (default :class:`SpeedProfile`), from rest.
    Half car: a constant speed near ``half_car_speed`` (adjusted so the
    wheelbase is a whole number of road cells per sample), already driving.
    Non-wheeled: ``duration`` seconds of base excitation, already shaking.
    "Already" means ``burn_in`` seconds (default 5 s half car, 10 s
    non-wheeled, 0 quarter car) are simulated first and dropped, so the
    recording starts in the stationary state a node assumes for a base that
    is moving when it starts.
    """
    if burn_in is None:
        burn_in = {"quarter_car": 0.0, "half_car": 5.0, "nonwheeled": 10.0}[spec.model]
    burn = int(round(burn_in * rate))
    if not (math.isfinite(rate) and rate > 0):
        raise ModelSpecError("rate", f"must be positive, got {rate}")
    theta = normalize_theta(spec, theta)[0]
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    model = build_linear_model(spec, theta)
    if spec.model == "nonwheeled":
        steps = int(round((duration or 10.0) * rate))
        states = simulate_white_base(spec, theta, dt, steps + burn, n_realisations, rng)[burn:]
        times = np.arange(steps + 1) * dt
        speed = accel = np.zeros(steps + 1)
    elif spec.model == "quarter_car":
        profile = profile or SpeedProfile()
        if burn:
            raise ModelSpecError("burn_in", "the quarter-car drive starts from rest; it takes no burn-in")
        steps = int(round((duration or profile.duration) * rate))
        times = np.arange(steps + 1) * dt
        speed, accel = profile.speed(times), profile.acceleration(times)
        mid = profile.speed(times[:-1] + dt / 2)
        _, states = simulate_road_drive(spec, theta, DriveSchedule(np.full(steps, dt), mid), n_realisations, rng)
    else:
        cells = max(1, int(round(spec.wheelbase / (half_car_speed * dt))))
        v = spec.wheelbase / (cells * dt)
        steps = int(round((duration or 8.0) * rate))
        times = np.arange(steps + 1) * dt
        speed, accel = np.full(steps + 1, v), np.zeros(steps + 1)
        total = steps + burn
        _, states = simulate_road_drive(spec, theta, DriveSchedule(np.full(total, dt), np.full(total, v)),
                                        n_realisations, rng)
        states = states[burn:]
    tips = _tip(model, states)  # (K + 1, S, 3)
    mean = _mean_tip(model, times, speed, accel)
    centred = tips - tips.mean(axis=1, keepdims=True)
    cov = np.einsum("ksi,ksj->kij", centred, centred) / (tips.shape[1] - 1)
    vertical, pitch_rate = _imu(model, times, states[:, 0, :])
    return Drive(times, theta, speed, accel, tips[:, 0, :] + mean, cov, tips.shape[1], vertical, pitch_rate)


def _imu(model, times: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a body IMU at the CG samples: mean heave acceleration and pitch rate over each sample period."""
    if not model.spec.wheeled:
        return np.zeros(times.size), np.zeros(times.size)
    coordinates = list(model.coordinates)
    f = model.n_free

    def mean_rate(series: np.ndarray) -> np.ndarray:
        out = np.diff(series) / np.diff(times)
        return np.concatenate([out[:1], out])

    vertical = mean_rate(states[:, f + coordinates.index("heave")])
    if "pitch" not in coordinates:
        return vertical, np.zeros(times.size)
    return vertical, -mean_rate(states[:, coordinates.index("pitch")])  # the planar pitch is minus REP-103's


def _mean_tip(model, times: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Deterministic tip deflection from the forward acceleration (ZOH of a at the step start)."""
    out = np.zeros((times.size, 3))
    if not model.spec.wheeled:
        return out
    m = None
    for k in range(times.size - 1):
        ss = build_state_space(model, speed[k])
        Phi, gamma = discretize_input(ss.A[0], ss.accel_input[0], times[k + 1] - times[k])
        m = np.zeros(ss.n_state) if m is None else m
        m = Phi @ m + gamma * accel[k]
        out[k + 1] = model.tip_jacobian[0] @ m[:model.n_free]
    return out
