"""Nonstationary covariance of spatial models: the exact step propagator on any base (MODEL.md 5.2, 5.3, 8).

The same scheme as :mod:`~mobman_ros.core.planar.transient` (Van Loan steps with
pose, speed and acceleration held over each step; the mean stepped with
the same transition), over the spatial builder's state [q, qd, road
heights under every corner].

Road delays: corner j's innovation is the road that every corner k ahead
of it on either track met before, at L = |x_k - x_j| behind it, with
correlation rho_kj (1 on the same track). One delay line per leading
corner and distance keeps X = Phi(t, T) B_k(T) (T: when corner k stood where
corner j stands now; B_k(T) its innovation's inputs at the pose of then). In the start-up from rest, before corner k has been
there, the road corner j meets is correlated with the initial heights of
every corner ahead of it: with corner k's at rho_kj q e^{-alpha (L - s)},
which enters through the state's regression on k's initial height
(``gain[:, k]``); the initial state depends on all the corners' heights.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import kernels
from .excitation import REST_SPEED, modulation_squared_terms
from .spatial import (SpatialCovariance, SpatialLinearModel, StateAtSpeed, build_spatial_model, delay_columns,
                      delayed_road_noise, delayed_road_step, rest_state_covariance, spatial_covariance_from_state,
                      spatial_mean_deflection, state_at_pose, state_at_speed, stationary_state_covariance,
                      undelayed_intensity)
from .delay import DelayLine, checked_step, delay_pieces, split_step


class _KeptSteps(NamedTuple):
    """The steps (Phi, Qd, gamma) of a state whose noise intensity stays constant, by their length to 1 us: a
    driver's stamps jitter, so the steps of a held arm come in a few lengths (at most KEPT_STEPS of them)."""

    state: StateAtSpeed
    steps: dict


#: step lengths kept per state: a jitter of up to +-128 us in the stamps, at most ~3 MB at the bundled full cars' sizes
KEPT_STEPS = 256


class _SteadyLines(NamedTuple):
    """Delay lines whose windows hold only driving at one held pose and steady speed: X is then constant
    (expm(A L / v) B_lead for each), and so is the noise of every step of one length. While the state stays, the
    lines are not advanced; when it changes they restart from this steady history (:meth:`DelayLine.start_steady`),
    which is what their windows held."""

    state: StateAtSpeed
    speed: float  # |v|, m/s
    direction: float
    responses: np.ndarray  # (N, C) the lines' X side by side


class _StationaryStart(NamedTuple):
    """The stationary solution the propagator started from: its model (pose), speed, the forward acceleration whose
    static deflection the mean started at, and its P and mean (the arrays: ones set from outside are not it). While
    the steps keep to it, the state's dynamics and the delay lines wait: ``stepping`` True once a step has needed
    them."""

    model: SpatialLinearModel
    speed: float  # m/s, signed
    forward_accel: float
    P: np.ndarray
    mean: np.ndarray
    stepping: bool = False


class SpatialTransientPropagator:
    """Step-by-step covariance and mean of a spatial model at a changing pose and speed.

    Examples
    --------
    >>> prop = SpatialTransientPropagator(spec)                 # doctest: +SKIP
    >>> prop.initialize(theta, speed=0.0)                       # at rest  # doctest: +SKIP
    >>> prop.step(0.01, theta, speed=0.01, forward_accel=1.0)   # doctest: +SKIP
    >>> prop.result().principal.variances                       # doctest: +SKIP
    """

    def __init__(self, spec, *, hold: bool = True) -> None:
        """``hold`` False: advance the delay lines and the covariance through every step, never holding the lines
        steady (:class:`_SteadyLines`) nor a stationary start where it is (the same covariance to rounding, as the
        tests check)."""
        self.spec = spec
        self._hold = hold
        self.time = 0.0
        self.P: np.ndarray | None = None
        self.mean: np.ndarray | None = None
        self.model: SpatialLinearModel | None = None
        self._state_key: float | None = None  # |v| of _state
        self._state: StateAtSpeed | None = None
        self._lines: list[DelayLine] = []  # one per DelayGroup of the direction of travel, in their order
        self._groups: tuple = ()  # the direction's DelayGroups (core.dynamics.spatial.delay_columns)
        self._direction = 1.0
        self._kept: _KeptSteps | None = None  # the steps of the last state of a constant intensity
        self._steady: _SteadyLines | None = None  # the lines while they hold only steady driving
        self._stationary: _StationaryStart | None = None  # what P and mean are the stationary solution of
        if spec.wheeled:
            self._n_corners = len(spec.vehicle.corners)

    def _prepare(self, theta, speed: float, model: SpatialLinearModel | None = None) -> StateAtSpeed:
        if model is None and not _at_pose(self.model, theta):
            # (a copy of theta: the model keeps it)
            self.model, self._state = state_at_pose(self.spec, np.array(theta, dtype=float), speed, self.model)
            self._state_key = abs(speed)
        elif model is not None and model is not self.model:
            self.model, self._state_key = model, None
        if self._state_key != abs(speed):
            self._state = state_at_speed(self.model, speed)
            self._state_key = abs(speed)
        return self._state

    def initialize(self, theta, speed: float = 0.0, *, forward_accel: float = 0.0,
                   model: SpatialLinearModel | None = None) -> None:
        """Start at rest on the road (wheeled, |v| ~ 0) or from the stationary solution at ``speed``.

        The mean starts at the static deflection under ``forward_accel`` (m/s^2). ``model``, if given, is the
        linear model at ``theta`` (saves a rebuild).
        """
        speed = float(speed)
        self.time = 0.0
        held = self._hold and self.spec.modulation is None and not (self.spec.wheeled and abs(speed) <= REST_SPEED)
        if held:  # the state's dynamics and the delay lines wait for a step that needs them (_start_stepping)
            self._model_at(theta, model)
            self.P = stationary_state_covariance(self.model, speed).copy()
        else:
            state = self._prepare(theta, speed, model)
            if self.spec.wheeled and abs(speed) <= REST_SPEED:
                self.P = rest_state_covariance(self.model)
            elif self.spec.modulation is not None:  # a modulated shaking starts from rest, its envelope at 0
                self.P = np.zeros(state.state_space.A.shape)
            else:
                self.P = stationary_state_covariance(self.model, speed, state_space=state.state_space).copy()
        self.mean = np.zeros(self.P.shape[0])
        f = self.model.n_free
        if forward_accel:
            self.mean[:f] = spatial_mean_deflection(self.model, forward_accel)
        if self.spec.wheeled:
            self._direction = 1.0 if speed >= 0.0 else -1.0
        self._lines, self._steady, self._kept = [], None, None
        self._stationary = _StationaryStart(self.model, speed, forward_accel, self.P, self.mean) if held else None
        if self.spec.wheeled and not held:
            self._restart_lines(state, speed, steady=abs(speed) > REST_SPEED)

    def _model_at(self, theta, model: SpatialLinearModel | None) -> None:
        """Keep ``model`` (or the model built at ``theta``, refined from the last) if it is not the one in use."""
        if model is None and not _at_pose(self.model, theta):
            model = build_spatial_model(self.spec, np.array(theta, dtype=float), self.model)
        if model is not None and model is not self.model:
            self.model, self._state_key = model, None

    def _keeps_to(self, start: _StationaryStart, theta, speed: float, model: SpatialLinearModel | None) -> bool:
        """Whether a step at ``theta`` (``model``) and ``speed`` is one of the stationary start's."""
        # (the signed speed: |v| and direction; a held start of a wheeled model is never at rest, so never at -0.0)
        if start.P is not self.P or speed != start.speed:
            return False
        return model is start.model if model is not None else _at_pose(start.model, theta)

    def _start_stepping(self, start: _StationaryStart) -> StateAtSpeed:
        """The stationary start's state, and its delay lines as a start of the lines would have made them (once)."""
        state = self._prepare(start.model.theta, start.speed, start.model)
        if not start.stepping:
            self._stationary = start._replace(stepping=True)
            if self.spec.wheeled:
                self._restart_lines(state, start.speed, steady=True)
        return state

    def _restart_lines(self, state: StateAtSpeed, speed: float, steady: bool) -> None:
        """One delay line per leading corner and distance, for the direction of travel."""
        vehicle = self.spec.vehicle
        self._steady, self._kept = None, None
        f2 = 2 * self.model.n_free
        if not steady:
            road = slice(f2, f2 + self._n_corners)
            # regression of the state on the corners' heights: d y / d r_k with the other heights held
            gain = np.linalg.lstsq(self.P[road, road], self.P[road, :], rcond=None)[0].T
        self._groups = delay_columns(vehicle, self._direction).groups
        self._lines = []
        for group in self._groups:  # one line for the corners that lead by each distance
            line = DelayLine(group.distance, vehicle.road.alpha, self.P.shape[0])
            if steady:
                line.start_steady(state.dynamics, state.state_space.noise_inputs[:, group.corners], abs(speed),
                                  self._direction)
            else:
                line.restart(gain[:, group.corners], self._direction)
            self._lines.append(line)
        if steady and self._lines and self._hold:
            self._hold_lines(state, abs(speed))

    def step(self, dt: float, theta, speed: float = 0.0, forward_accel: float = 0.0, *,
             model: SpatialLinearModel | None = None) -> None:
        """Advance by ``dt`` seconds with pose, speed and acceleration held constant (``model``: as initialize).

        Raises
        ------
        ModelSpecError
            On a non-positive or non-finite ``dt`` or a non-finite input.
        RuntimeError
            If called before :meth:`initialize`.
        """
        dt, speed, forward_accel = checked_step(self.P, dt, speed, forward_accel)
        start = self._stationary
        if start is not None:
            if self._keeps_to(start, theta, speed, model):
                # a stationary process's covariance stays where it is (a step of its state gives P back, to
                # rounding); the mean too while the acceleration is the one whose static deflection it started at
                if forward_accel != start.forward_accel or self.mean is not start.mean:
                    Phi, _, gamma = self._constant_step(self._start_stepping(start), dt, speed)
                    self.mean = Phi @ self.mean + gamma * forward_accel
                self.time += dt
                return
            self._start_stepping(start)
            self._stationary = None
        state = self._prepare(theta, speed, model)
        ss, dynamics = state.state_space, state.dynamics
        if self.spec.modulation is not None:
            Phi, gamma = dynamics.discretize(dt, ss.accel_input)
            Q = undelayed_intensity(self.spec, ss, speed)
            # Omega(t)^2 = sum w e^{-r t}: each term is the noise integral of A + r/2 I, weighted at the step's end
            Qd = sum(weight * math.exp(-rate * (self.time + dt)) * dynamics.shifted(0.5 * rate).noise(Q, dt)
                     for weight, rate in modulation_squared_terms(self.spec.modulation))
            self.P, self.mean = kernels.propagate(self.P, self.mean, Phi, Qd, gamma, forward_accel)
        elif not self._lines:  # a constant intensity over the step: a shaken base, or no corner behind another
            Phi, Qd, gamma = self._constant_step(state, dt, speed)
            self.P, self.mean = kernels.propagate(self.P, self.mean, Phi, Qd, gamma, forward_accel)
        else:
            steady = self._steady
            if steady is not None and (state is not steady.state or math.copysign(1.0, speed) != steady.direction):
                self._release_lines()
            if self._steady is not None:
                Phi, Qd, gamma = self._constant_step(state, dt, speed)
                self.P, self.mean = kernels.propagate(self.P, self.mean, Phi, Qd, gamma, forward_accel)
            else:
                self._line_step(state, dt, speed, forward_accel)
        self.time += dt

    def _line_step(self, state: StateAtSpeed, dt: float, speed: float, forward_accel: float) -> None:
        """A step with the delay lines advanced through it; then, if their windows hold only this state's driving,
        hold them (:class:`_SteadyLines`)."""
        ss, dynamics = state.state_space, state.dynamics
        if abs(speed) > REST_SPEED and math.copysign(1.0, speed) != self._direction:
            self._direction = math.copysign(1.0, speed)
            self._restart_lines(state, speed, steady=False)
        v = abs(speed)
        turn, crossings = 0.0, []
        for line in self._lines:
            turn = max(turn, line.turn_factor(v))
            crossings.append(line.crossing(v, dt))
        # 1/s, how fast X turns: the felt modes' bound, and the road's decay (DelayLine.turn_factor)
        rate = (state.felt_rate + self.spec.vehicle.road.alpha * v) * turn
        noise_speed = speed if v > REST_SPEED else 0.0  # at rest the road brings nothing new
        cuts = split_step(dt, crossings)
        discretized = {}  # the parts of a piece are of one length
        for h in delay_pieces(cuts, rate):
            if h not in discretized:
                discretized[h] = dynamics.discretize(h, ss.accel_input)
            Phi_h, gamma_h = discretized[h]
            mid = self._advance_lines(ss, dynamics, Phi_h, speed, h)
            self.P, self.mean = delayed_road_step(dynamics, self.spec.vehicle, ss.noise_inputs, noise_speed, mid,
                                                  h, P=self.P, mean=self.mean, Phi=Phi_h, gamma=gamma_h,
                                                  accel=forward_accel)
        if self._hold and v > REST_SPEED and all(line.holds_only(dynamics, v) for line in self._lines):
            self._hold_lines(state, v)

    def _hold_lines(self, state: StateAtSpeed, v: float) -> None:
        X = np.concatenate([np.reshape(line.X, (line.n, -1)) for line in self._lines], axis=1)
        self._steady = _SteadyLines(state, v, self._direction, X)

    def _release_lines(self) -> None:
        """The held lines restarted from their steady history, to be advanced again."""
        steady, B = self._steady, self._steady.state.state_space.noise_inputs
        for line, group in zip(self._lines, self._groups):
            line.start_steady(steady.state.dynamics, B[:, group.corners], steady.speed, steady.direction)
        self._steady, self._kept = None, None

    def _constant_step(self, state: StateAtSpeed, dt: float, speed: float) -> tuple:
        """(Phi, Qd, gamma) of a step at ``state`` whose noise intensity is constant: no delay lines (a shaken base,
        or no corner behind another), or held ones."""
        if self._lines:
            return self._kept_step(state, dt, None)
        return self._kept_step(state, dt, lambda: undelayed_intensity(self.spec, state.state_space, speed))

    def _kept_step(self, state: StateAtSpeed, dt: float, intensity) -> tuple:
        """(Phi, Qd, gamma) of a step of ``dt`` s whose noise intensity is constant (``intensity()`` its Q; None:
        the held lines' delayed road noise), kept while the state (pose and speed) stays, for each step length, as
        they repeat for an arm held at a steady speed (its gain on the held arm's update: docs/fast-paths.md). dt
        is keyed to 1 us: epoch stamps in float seconds carry 0.24 us of rounding, so equal steps differ there (a
        step shorter than that keys itself)."""
        key = round(dt, 6) or dt
        kept = self._kept
        if kept is None or kept.state is not state or len(kept.steps) >= KEPT_STEPS:
            kept = self._kept = _KeptSteps(state, {})
        step = kept.steps.get(key)
        if step is not None:
            return step
        ss, dynamics = state.state_space, state.dynamics
        if intensity is not None:
            step = dynamics.step(dt, intensity(), ss.accel_input)
        else:
            steady = self._steady
            Phi, gamma = dynamics.discretize(dt, ss.accel_input)
            step = Phi, delayed_road_noise(dynamics, self.spec.vehicle, ss.noise_inputs,
                                           steady.direction * steady.speed, steady.responses, dt), gamma
        kept.steps[key] = step
        return step

    def _advance_lines(self, ss, dynamics, Phi: np.ndarray, speed: float, dt: float) -> np.ndarray:
        """Every delay line over one piece of a step; X over it (:meth:`DelayLine.advance`), the lines' columns
        side by side."""
        B = ss.noise_inputs
        mids = [line.advance(dynamics, Phi, abs(speed), dt, B.take(group.corners, axis=1))
                for line, group in zip(self._lines, self._groups)]
        return mids[0] if len(mids) == 1 else np.concatenate(mids or [np.empty((B.shape[0], 0))], axis=1)

    def result(self) -> SpatialCovariance:
        """Covariances now."""
        if self.P is None:
            raise RuntimeError("initialize() must be called first")
        return spatial_covariance_from_state(self.model, self.P)

    def mean_tip(self) -> np.ndarray:
        """(6,) mean tip [displacement; rotation] deflection, level measure (root frame for a shaken base)."""
        return self.model.tip_jacobian @ self.mean[:self.model.n_free]


def _at_pose(model: SpatialLinearModel | None, theta) -> bool:
    """Whether ``model`` (None: none yet) is the linear model at joint positions ``theta``."""
    return model is not None and model.theta.tolist() == np.asarray(theta, dtype=float).ravel().tolist()
