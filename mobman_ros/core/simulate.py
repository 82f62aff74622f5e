"""Monte Carlo sample paths of the linearised models (exact discretisation).

Used to check the analytic covariances independently (sample paths, not
moment equations) and, later, to make sample bags with ground-truth tip
motion.

* White base excitation: x_{k+1} = Phi x_k + g_k, g_k ~ N(0, Qd) from the
  exact Van Loan discretisation (optionally scaled by a modulation envelope
  evaluated per step, which is then an approximation of the envelope only).
* Road excitation: the road is simulated in space, cell by cell. Each moving
  step covers one cell of length dx; the white spatial innovation of a cell
  drives the leading wheel when it crosses the cell and, for the half car,
  the trailing wheel L / dx cells later: both contributions are drawn as one
  joint Gaussian vector, so the delay correlation is exact. The start from
  rest draws the road between the wheels too (MODEL.md 5.3).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg

from .builder import build_linear_model
from .errors import ModelSpecError
from .excitation import modulation_envelope
from .linalg import van_loan, van_loan_cross
from .spec import ModelSpec
from .statespace import build_state_space, noise_intensity, rest_state_map


@dataclass(frozen=True)
class DriveSchedule:
    """Piecewise-constant forward motion: step k lasts ``dt[k]`` s at ``speed[k]`` m/s."""

    dt: np.ndarray
    speed: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """(K + 1,) times of the step boundaries, s."""
        return np.concatenate([[0.0], np.cumsum(self.dt)])


def cell_schedule_constant_accel(accel: float, dx: float, n_cells: int) -> DriveSchedule:
    """Start from rest at constant acceleration; step k crosses road cell k.

    The speed of a step is its mean speed dx / dt_k, so every step covers
    exactly one cell.
    """
    s = dx * np.arange(n_cells + 1)
    t = np.sqrt(2.0 * s / accel)
    dt = np.diff(t)
    return DriveSchedule(dt, dx / dt)


def cell_schedule_constant_speed(speed: float, dx: float, n_cells: int) -> DriveSchedule:
    """Constant speed; step k crosses road cell k."""
    dt = np.full(n_cells, dx / speed)
    return DriveSchedule(dt, np.full(n_cells, float(speed)))


def simulate_white_base(spec: ModelSpec, theta, dt: float, n_steps: int, n_samples: int,
                        rng: np.random.Generator, *, steady_start: np.ndarray | None = None) -> np.ndarray:
    """Sample paths of a non-wheeled model under white base acceleration.

    Returns
    -------
    states : (n_steps + 1, n_samples, N) sampled [q, qd] at t = k dt.
    """
    if spec.wheeled:
        raise ModelSpecError("model", "simulate_white_base needs a nonwheeled model")
    model = build_linear_model(spec, theta)
    ss = build_state_space(model)
    A = ss.A[0]
    Phi, Qd = van_loan(A, noise_intensity(model, ss, 0.0)[0], dt)
    chol = _psd_factor(Qd)
    N = A.shape[0]
    out = np.empty((n_steps + 1, n_samples, N))
    x = np.zeros((n_samples, N)) if steady_start is None else rng.standard_normal((n_samples, N)) @ _psd_factor(steady_start).T
    out[0] = x
    mod = spec.base_excitation.modulation
    for k in range(n_steps):
        noise = rng.standard_normal((n_samples, N)) @ chol.T
        if mod is not None:  # envelope at the step midpoint (approximation)
            noise *= float(modulation_envelope(mod, (k + 0.5) * dt))
        x = x @ Phi.T + noise
        out[k + 1] = x
    return out


def _psd_factor(S: np.ndarray) -> np.ndarray:
    """F with F F^T = S for a symmetric PSD S (eigen route: S may be singular)."""
    S = 0.5 * (S + S.T)
    w, V = np.linalg.eigh(S)
    return V * np.sqrt(np.clip(w, 0.0, None))


def _quarter_car_drive(spec: ModelSpec, theta, schedule: DriveSchedule, n_samples: int,
                       rng: np.random.Generator, record_every: int) -> tuple[np.ndarray, np.ndarray]:
    """One wheel: each step's innovation is its own, so any schedule (standstill too) is exact."""
    model = build_linear_model(spec, theta)
    C0 = rest_state_map(model)

    @lru_cache(maxsize=None)
    def step(v: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        ss = build_state_space(model, v)
        Phi, Qd = van_loan(ss.A[0], noise_intensity(model, ss, v)[0], dt)
        return Phi, _psd_factor(Qd)

    x = np.outer(rng.standard_normal(n_samples) * np.sqrt(spec.road.variance), C0[:, 0])
    N = x.shape[1]
    boundaries = schedule.time
    keep_t, keep_x = [0.0], [x.copy()]
    for k, (dt, v) in enumerate(zip(schedule.dt, schedule.speed)):
        Phi, factor = step(abs(float(v)), float(dt))
        x = x @ Phi.T + rng.standard_normal((n_samples, N)) @ factor.T
        if (k + 1) % record_every == 0:
            keep_t.append(float(boundaries[k + 1]))
            keep_x.append(x.copy())
    return np.array(keep_t), np.stack(keep_x)


def simulate_road_drive(spec: ModelSpec, theta, schedule: DriveSchedule, n_samples: int,
                        rng: np.random.Generator, *, record_every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Sample paths of a wheeled model driving from rest over a simulated road.

    Parameters
    ----------
    spec
        Quarter or half car.
    theta
        Arm pose, rad (held fixed).
    schedule
        Piecewise-constant forward motion. Quarter car: any schedule,
        standstill included. Half car: every step covers one road cell of
        equal length dx (see :func:`cell_schedule_constant_accel`) and the
        wheelbase is a whole number of cells.
    n_samples
        Number of independent realisations.
    record_every
        Keep every k-th step boundary.

    Returns
    -------
    times : (R,) s
    states : (R, n_samples, N) sampled [q, qd, road heights]
    """
    if not spec.wheeled:
        raise ModelSpecError("model", "simulate_road_drive needs a wheeled model")
    speeds = np.abs(np.asarray(schedule.speed, dtype=float))
    dts = np.asarray(schedule.dt, dtype=float)
    if spec.model == "quarter_car":
        return _quarter_car_drive(spec, theta, schedule, n_samples, rng, record_every)
    extents = speeds * dts
    if np.any(speeds <= 0):
        raise ModelSpecError("schedule", "every half-car step must move (one road cell per step)")
    dx = float(extents[0])
    if not np.allclose(extents, dx, rtol=1e-9, atol=0.0):
        raise ModelSpecError("schedule", "every half-car step must cover the same road cell length")
    road = spec.road
    a = road.alpha
    q_space = 2.0 * a * road.variance  # spatial innovation intensity, m^2/m
    model = build_linear_model(spec, theta)
    C0 = rest_state_map(model)
    K = dts.size

    # Everything below depends on the step speeds only: compute each distinct
    # matrix once (a constant-speed drive has one of each).
    @lru_cache(maxsize=None)
    def system(v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A / v (state matrix per metre), noise inputs, cell transition Phi."""
        ss = build_state_space(model, v)
        A_x = ss.A[0] / v
        return A_x, ss.noise_inputs[0], scipy.linalg.expm(A_x * dx)

    @lru_cache(maxsize=None)
    def alone(v: float, wheel: int) -> np.ndarray:
        """Factor of one wheel's contribution over a cell no other wheel shares."""
        A_x, B, _ = system(v)
        b = B[:, wheel]
        return _psd_factor(van_loan(A_x, q_space * np.outer(b, b), dx)[1])

    @lru_cache(maxsize=None)
    def shared(v_lead: float | None, v_trail: float) -> np.ndarray:
        """Joint factor of the leading and trailing wheels' contributions over one cell.

        ``v_lead`` None: the cell lay between the wheels at the start, and the
        leading kernel is the road-height filter e^{-alpha u} alone.
        """
        A_r, B_r, _ = system(v_trail)
        b2 = B_r[:, 1]
        Q_rr = van_loan(A_r, q_space * np.outer(b2, b2), dx)[1]
        if v_lead is None:
            A_f, G = np.array([[-a]]), q_space * b2[None, :]
            Q_ff = np.array([[road.variance * (1.0 - np.exp(-2.0 * a * dx))]])
        else:
            A_f, B_f, _ = system(v_lead)
            b1 = B_f[:, 0]
            G = q_space * np.outer(b1, b2)
            Q_ff = van_loan(A_f, q_space * np.outer(b1, b1), dx)[1]
        cross = van_loan_cross(A_f, A_r, G, dx)
        return _psd_factor(np.block([[Q_ff, cross], [cross.T, Q_rr]]))

    v_steps = [float(v) for v in speeds]
    N = system(v_steps[0])[0].shape[0]
    boundaries = schedule.time
    keep_t, keep_x = [0.0], []

    def record(k: int, x: np.ndarray) -> None:
        if (k + 1) % record_every == 0:
            keep_t.append(float(boundaries[k + 1]))
            keep_x.append(x.copy())

    # half car: the cells between the wheels at the start, then the drive
    n_gap = spec.wheelbase / dx
    if abs(n_gap - round(n_gap)) > 1e-6:
        raise ModelSpecError("schedule", f"the wheelbase {spec.wheelbase} m is not a whole number of cells of {dx} m")
    n_gap = int(round(n_gap))
    pending: deque[np.ndarray] = deque()  # trailing-wheel draws for the cells ahead of it
    y_r0 = rng.standard_normal(n_samples) * np.sqrt(road.variance)
    y_f0 = np.exp(-a * spec.wheelbase) * y_r0
    var_h = road.variance * (1.0 - np.exp(-2.0 * a * dx))
    for j in range(n_gap):  # the trailing wheel crosses start cell j at step j
        if j < K:
            draw = rng.standard_normal((n_samples, N + 1)) @ shared(None, v_steps[j]).T
            h = draw[:, 0]
            pending.append(draw[:, 1:])
        else:
            h = rng.standard_normal(n_samples) * np.sqrt(var_h)
        y_f0 = y_f0 + np.exp(-a * (n_gap - 1 - j) * dx) * h
    x = np.outer(y_f0, C0[:, 0]) + np.outer(y_r0, C0[:, 1])
    keep_x.append(x.copy())
    for k, v in enumerate(v_steps):
        if k + n_gap < K:  # the trailing wheel will cross this cell at step k + n_gap
            draw = rng.standard_normal((n_samples, 2 * N)) @ shared(v, v_steps[k + n_gap]).T
            g_f = draw[:, :N]
            pending.append(draw[:, N:])
        else:
            g_f = rng.standard_normal((n_samples, N)) @ alone(v, 0).T
        x = x @ system(v)[2].T + g_f + pending.popleft()
        record(k, x)
    return np.array(keep_t), np.stack(keep_x)
