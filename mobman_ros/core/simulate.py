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

import numpy as np
import scipy.linalg

from .builder import build_linear_model
from .errors import ModelSpecError
from .excitation import modulation_envelope
from .linalg import van_loan, van_loan_cross
from .spec import ModelSpec
from .statespace import build_state_space, rest_state_map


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
    A, B = ss.A[0], ss.noise_inputs[0]
    Q = B @ np.diag(spec.base_excitation.intensities) @ B.T
    Phi, Qd = van_loan(A, Q, dt)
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
        Forward motion, every step covering one road cell of equal length dx
        (see :func:`cell_schedule_constant_accel`); for the half car the
        wheelbase must be a whole number of cells.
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
    extents = speeds * dts
    if np.any(speeds <= 0):
        raise ModelSpecError("schedule", "every step must move (one road cell per step)")
    dx = float(extents[0])
    if not np.allclose(extents, dx, rtol=1e-9, atol=0.0):
        raise ModelSpecError("schedule", "every step must cover the same road cell length")
    road = spec.road
    q_space = 2.0 * road.alpha * road.variance  # spatial innovation intensity, m^2/m
    model = build_linear_model(spec, theta)
    C0 = rest_state_map(model)
    K = dts.size

    # per-step state-space matrices (equal speeds share them)
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    steps = []
    for k in range(K):
        v = float(speeds[k])
        if v not in cache:
            ss = build_state_space(model, v)
            cache[v] = (ss.A[0], ss.noise_inputs[0])
        steps.append(cache[v] + (v,))
    N = steps[0][0].shape[0]
    phis = [scipy.linalg.expm(A * dt) for (A, _, _), dt in zip(steps, dts)]

    if spec.model == "quarter_car":
        y0 = rng.standard_normal(n_samples) * np.sqrt(road.variance)
        x = np.outer(y0, C0[:, 0])
        keep_t, keep_x = [0.0], [x.copy()]
        t = 0.0
        for k in range(K):
            A, B, v = steps[k]
            b = B[:, 0]
            _, Qd = van_loan(A / v, q_space * np.outer(b, b), dx)
            x = x @ phis[k].T + rng.standard_normal((n_samples, N)) @ _psd_factor(Qd).T
            t += dts[k]
            if (k + 1) % record_every == 0:
                keep_t.append(t)
                keep_x.append(x.copy())
        return np.array(keep_t), np.stack(keep_x)

    # half car: cells between the wheels at the start, then the drive
    n_gap = spec.wheelbase / dx
    if abs(n_gap - round(n_gap)) > 1e-6:
        raise ModelSpecError("schedule", f"the wheelbase {spec.wheelbase} m is not a whole number of cells of {dx} m")
    n_gap = int(round(n_gap))
    a = road.alpha
    one = np.array([[-a]])
    pending: deque[np.ndarray] = deque()  # trailing-wheel draws for the cells ahead of it
    # initial stretch: h_j feeds y_f(0); the trailing wheel crosses cell j at step j
    y_r0 = rng.standard_normal(n_samples) * np.sqrt(road.variance)
    y_f0 = np.exp(-a * spec.wheelbase) * y_r0
    for j in range(n_gap):
        k_rear = j
        if k_rear < K:
            A_r, B_r, v_r = steps[k_rear]
            b2 = B_r[:, 1]
            var_h = road.variance * (1.0 - np.exp(-2.0 * a * dx))
            Q_rr = van_loan(A_r / v_r, q_space * np.outer(b2, b2), dx)[1]
            cross = van_loan_cross(one, A_r / v_r, q_space * b2[None, :], dx)  # (1, N)
            joint = np.block([[np.array([[var_h]]), cross], [cross.T, Q_rr]])
            draw = rng.standard_normal((n_samples, N + 1)) @ _psd_factor(joint).T
            h, g_r = draw[:, 0], draw[:, 1:]
            pending.append(g_r)
        else:
            h = rng.standard_normal(n_samples) * np.sqrt(road.variance * (1.0 - np.exp(-2.0 * a * dx)))
        y_f0 = y_f0 + np.exp(-a * (n_gap - 1 - j) * dx) * h
    x = np.outer(y_f0, C0[:, 0]) + np.outer(y_r0, C0[:, 1])
    keep_t, keep_x = [0.0], [x.copy()]
    t = 0.0
    for k in range(K):
        A_f, B_f, v_f = steps[k]
        b1 = B_f[:, 0]
        Q_ff = van_loan(A_f / v_f, q_space * np.outer(b1, b1), dx)[1]
        k_rear = k + n_gap
        if k_rear < K:
            A_r, B_r, v_r = steps[k_rear]
            b2 = B_r[:, 1]
            Q_rr = van_loan(A_r / v_r, q_space * np.outer(b2, b2), dx)[1]
            cross = van_loan_cross(A_f / v_f, A_r / v_r, q_space * np.outer(b1, b2), dx)
            joint = np.block([[Q_ff, cross], [cross.T, Q_rr]])
            draw = rng.standard_normal((n_samples, 2 * N)) @ _psd_factor(joint).T
            g_f = draw[:, :N]
            pending.append(draw[:, N:])
        else:
            g_f = rng.standard_normal((n_samples, N)) @ _psd_factor(Q_ff).T
        g_r = pending.popleft()
        x = x @ phis[k].T + g_f + g_r
        t += dts[k]
        if (k + 1) % record_every == 0:
            keep_t.append(t)
            keep_x.append(x.copy())
    return np.array(keep_t), np.stack(keep_x)
