"""Decisions for the robot stack: how fast may the base drive with the arm where it is (issue "Decisions").

* :func:`speed_limit`: the largest forward speed v_max such that every steady speed in (0, v_max] keeps
  k sigma_major within a tolerance, sigma_major the square root of the major principal variance of the
  chosen measure (``body``: the tip's deflection relative to the vehicle; ``level``: the thesis's measure;
  ``velocity``: the tip velocity, m/s). The variance need not grow with speed (road wavelengths sweep
  through the modes, the wheelbase filters them): the speeds are scanned on a grid, both geometric (low
  speeds) and even (ripples), and the first crossing is bisected.
* :func:`acceleration_limit`: the largest |a_x| whose mean tip deflection stays within the tolerance,
  quasi-statically and with the overshoot of a step in acceleration.

Every model is a chain (a planar model file's too: :func:`~mobman_ros.core.model.robot.as_chain`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dynamics.linalg import expm
from ..dynamics.spatial import build_spatial_model, spatial_state_space, spatial_stationary_covariance
from ..errors import ModelSpecError
from ..model.robot import as_chain

MEASURES = ("body", "level", "velocity")
#: m/s: the highest speed considered when neither the caller nor the model file says
DEFAULT_MAX_SPEED = 30.0


def _checked(spec, tolerance: float, sigma_level: float, measure: str) -> None:
    if not spec.wheeled:
        raise ModelSpecError("model", f"a {spec.model} model has no forward speed to limit")
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ModelSpecError("tolerance", f"must be a positive number of metres (m/s for velocity), got {tolerance}")
    if not (math.isfinite(sigma_level) and sigma_level > 0):
        raise ModelSpecError("sigma_level", f"must be positive, got {sigma_level}")
    if measure not in MEASURES:
        raise ModelSpecError("measure", f"must be one of {', '.join(MEASURES)}, got {measure!r}")


def linear_model(spec, theta):
    """The model linearised at ``theta``: built once for the many speeds of a scan."""
    return build_spatial_model(as_chain(spec), theta)


def major_sigma(spec, theta, speed: float, measure: str = "body", *, model=None) -> float:
    """sqrt of the major principal variance of the stationary tip motion at ``speed`` (m, or m/s for velocity).

    ``model``: :func:`linear_model` at ``theta``, if the caller has it.
    """
    spec = as_chain(spec)
    model = linear_model(spec, theta) if model is None else model
    cov = spatial_stationary_covariance(spec, theta, speed, model=model)
    block = {"body": cov.tip_covariance_body, "level": cov.tip_covariance,
             "velocity": cov.tip_velocity_covariance}[measure]
    return math.sqrt(max(float(np.linalg.eigvalsh(block)[-1]), 0.0))


@dataclass(frozen=True)
class SpeedLimit:
    """The answer of :func:`speed_limit` (SI units).

    Attributes
    ----------
    speed_limit : m/s; 0 when even the lowest speed considered exceeds the tolerance.
    limited : False when nothing up to ``max_speed`` exceeds it (then speed_limit = max_speed).
    sigma_major_at_limit : sigma_major at speed_limit (m, m/s for velocity).
    tolerance, sigma_level, measure, max_speed : as asked.
    lowest_speed : m/s, the lowest speed considered.
    """

    speed_limit: float
    limited: bool
    sigma_major_at_limit: float
    tolerance: float
    sigma_level: float
    measure: str
    max_speed: float
    lowest_speed: float


def speed_limit(spec, theta, tolerance: float, *, sigma_level: float = 2.0, max_speed: float | None = None,
                measure: str = "body", points: int = 48) -> SpeedLimit:
    """The largest steady forward speed whose every speed below keeps k sigma_major <= tolerance.

    Parameters
    ----------
    spec, theta : the model and the pose (joint positions, rad).
    tolerance : m (m/s for the velocity measure).
    sigma_level : k.
    max_speed : m/s, the highest speed considered (default: the model's ``limits.max_speed``, else 30).
    measure : "body", "level" or "velocity".
    points : speeds of each of the two grids (geometric from max_speed / 1000, and even).

    Raises
    ------
    ModelSpecError
        On a non-wheeled model, a non-positive tolerance or sigma level, an unknown measure.
    """
    spec = as_chain(spec)
    _checked(spec, tolerance, sigma_level, measure)
    top = float(max_speed or spec.limits.max_speed or DEFAULT_MAX_SPEED)
    if not (math.isfinite(top) and top > 0):
        raise ModelSpecError("max_speed", f"must be positive, got {max_speed}")
    low = top * 1e-3
    grid = np.unique(np.concatenate([np.geomspace(low, top, points), np.linspace(low, top, points)]))
    model = linear_model(spec, theta)  # the pose is the same at every speed

    def sigma(v: float) -> float:
        return major_sigma(spec, theta, v, measure, model=model)

    def excess(v: float) -> float:
        return sigma_level * sigma(v) - tolerance

    previous = None
    for v in grid.tolist():
        if excess(v) > 0.0:
            if previous is None:
                return SpeedLimit(0.0, True, sigma(v), tolerance, sigma_level, measure, top, low)
            lo, hi = previous, v
            while hi - lo > 1e-6 * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if excess(mid) > 0.0 else (mid, hi)
            return SpeedLimit(lo, True, sigma(lo), tolerance, sigma_level, measure, top, low)
        previous = v
    return SpeedLimit(top, False, sigma(top), tolerance, sigma_level, measure, top, low)


@dataclass(frozen=True)
class AccelerationLimit:
    """The answer of :func:`acceleration_limit`: m/s^2, with the step's overshoot and quasi-statically."""

    acceleration_limit: float
    quasi_static: float
    overshoot: float  # peak over static mean deflection of a step in acceleration


def acceleration_limit(spec, theta, tolerance: float, *, measure: str = "body") -> AccelerationLimit:
    """The largest |a_x| whose mean tip deflection (the body or level measure) stays within ``tolerance`` m.

    Quasi-statically the mean deflection is J K^-1 f_ax a_x; a step in acceleration from rest overshoots it
    (up to twice for an undamped mode): the step response is followed, exactly (matrix exponential), until
    it has settled. The velocity measure takes the body measure's deflection.
    """
    spec = as_chain(spec)
    _checked(spec, tolerance, 1.0, measure)
    model = build_spatial_model(spec, theta)
    ss = spatial_state_space(model, 0.0)
    A, b, K, f_ax = ss.A, ss.accel_input, model.stiffness, model.forward_accel_input
    J = (model.tip_jacobian if measure == "level" else model.tip_jacobian_body)[:3]
    f = K.shape[0]
    static = float(np.linalg.norm(J @ np.linalg.solve(K, f_ax)))
    if static == 0.0:
        return AccelerationLimit(math.inf, math.inf, 1.0)
    rates = np.linalg.eigvals(A)
    moving = rates[np.abs(rates) > 1e-9]
    dt = 0.1 / float(np.abs(moving).max())
    settle = 10.0 / float(-moving.real.max()) if moving.size and moving.real.max() < 0 else 60.0
    n = int(min(math.ceil(settle / dt), 200_000))
    E = expm(np.block([[A, b[:, None]], [np.zeros((1, A.shape[0] + 1))]]) * dt)
    Phi, gamma = E[:-1, :-1], E[:-1, -1]
    x = np.zeros(A.shape[0])
    peak = 0.0
    for _ in range(n):
        x = Phi @ x + gamma
        peak = max(peak, float(np.linalg.norm(J @ x[:f])))
    return AccelerationLimit(tolerance / peak, tolerance / static, peak / static)


@dataclass
class SettledGate:
    """Whether the tip has settled: k sigma_major and the mean deflection both within the tolerance.

    Hysteresis and a dwell time keep the answer from chattering: the gate opens (settled) once both stay at
    or below ``(1 - hysteresis) * tolerance`` for ``dwell`` seconds without a break, and closes as soon as
    either exceeds ``tolerance``.

    Attributes
    ----------
    tolerance : m (m/s for the velocity measure), > 0.
    sigma_level : k, > 0.
    hysteresis : fraction of the tolerance, in [0, 1).
    dwell : s, >= 0.
    settled : the answer now.
    """

    tolerance: float
    sigma_level: float = 2.0
    hysteresis: float = 0.1
    dwell: float = 0.5
    settled: bool = False
    _below_since: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ModelSpecError("tolerance", f"must be a positive number, got {self.tolerance}")
        if not (math.isfinite(self.sigma_level) and self.sigma_level > 0):
            raise ModelSpecError("sigma_level", f"must be positive, got {self.sigma_level}")
        if not (math.isfinite(self.hysteresis) and 0.0 <= self.hysteresis < 1.0):
            raise ModelSpecError("settled_hysteresis", f"must be in [0, 1), got {self.hysteresis}")
        if not (math.isfinite(self.dwell) and self.dwell >= 0.0):
            raise ModelSpecError("settled_dwell", f"must be >= 0 s, got {self.dwell}")

    def worst(self, sigma_major: float, mean: float) -> float:
        """max(k sigma_major, |mean|): what is held against the tolerance."""
        return max(self.sigma_level * sigma_major, abs(mean))

    def update(self, stamp: float, sigma_major: float, mean: float) -> bool:
        """The answer after an estimate at ``stamp`` (s) with ``sigma_major`` and ``mean`` deflection (m)."""
        worst = self.worst(sigma_major, mean)
        if not math.isfinite(worst) or worst > self.tolerance:
            self.settled, self._below_since = False, None
        elif worst <= (1.0 - self.hysteresis) * self.tolerance:
            if self._below_since is None or stamp < self._below_since:
                self._below_since = stamp
            if stamp - self._below_since >= self.dwell:
                self.settled = True
        elif not self.settled:
            self._below_since = None  # in the hysteresis band, not yet settled: the dwell starts again below it
        return self.settled
