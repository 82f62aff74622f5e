"""Nonstationary covariance: an exact step propagator (MODEL.md 5.2, 5.3).

Over each step the pose, the speed and the forward acceleration are held
constant and dP/dt = A P + P A^T + Q is integrated exactly (Van Loan):
P <- Phi P Phi^T + Qd. The modulated white-noise envelope is integrated
exactly too (Omega^2 is a sum of exponentials, so each term is a Van Loan
integral of a shifted A). The deterministic mean obeys
D qdd + C qd + K q = f_ax a_x and is stepped with the same transition.

Half car: the trailing wheel rolls over the road the leading wheel met
earlier, which adds q [X B2^T + B2 X^T] to Q with X(t) = Phi(t, T) B1(T) (T
the time the leading wheel stood where the trailing one stands now, B1(T) its
inputs at the pose of then), or, during
start-up before the trailing wheel reaches the leading wheel's start point,
X(t) = Phi(t, 0) c0 e^{-alpha (x0 - x_r(t))} (MODEL.md 5.3). Phi(t, T) is a
product over a sliding window of past steps, kept by a two-stack queue
(amortised O(1) matrix products per step, no inverses, no drift). X varies
within a step; it enters by the trapezoid rule (second order in the step,
exact at constant speed, so the steady state equals the stationary
solution).
"""

from __future__ import annotations


import numpy as np

from . import kernels
from .builder import LinearModel, build_linear_model, normalize_theta
from .covariance import (CovarianceResult, TipMoments, rest_state_covariance,
                         result_from_state_covariance, stationary_covariance, tip_moments)
from mobman_ros.core.dynamics.delay import DelayLine, checked_step, delay_pieces, split_step
from mobman_ros.core.dynamics.excitation import REST_SPEED, modulation_squared_terms
from mobman_ros.core.dynamics.modes import DenseDynamics, mechanical_rate
from mobman_ros.core.dynamics.linalg import discretize_input, van_loan, van_loan_with_input
from mobman_ros.core.model.spec import ModelSpec
from .statespace import StateSpace, build_state_space, leading_order, noise_intensity


class TransientPropagator:
    """Step-by-step covariance and mean of one model at a changing pose and speed.

    Parameters
    ----------
    spec
        The model description.

    Examples
    --------
    >>> prop = TransientPropagator(spec)                      # doctest: +SKIP
    >>> prop.initialize(theta, speed=0.0)                     # at rest  # doctest: +SKIP
    >>> prop.step(0.01, theta, speed=0.01, forward_accel=1.0)  # doctest: +SKIP
    >>> prop.result().principal.variances                     # doctest: +SKIP
    """

    def __init__(self, spec: ModelSpec) -> None:
        self.spec = spec
        self.time = 0.0
        self.P: np.ndarray | None = None
        self.mean: np.ndarray | None = None
        self.model: LinearModel | None = None
        self._cache_key: tuple | None = None
        self._ss: StateSpace | None = None
        self._step_key: tuple | None = None
        self._step: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._delay: DelayLine | None = None
        self._fastest: tuple = (None, 0.0)  # (model, its mechanical rate)
        # quarter car, or non-wheeled without modulation: Q is constant while pose and speed are
        self._steady_kind = spec.model != "half_car" and (spec.wheeled or spec.base_excitation.modulation is None)

    # -- helpers -----------------------------------------------------------
    def _prepare(self, theta: np.ndarray, speed: float, model: LinearModel | None = None) -> StateSpace:
        key = (tuple(theta.ravel()), abs(speed))
        if key != self._cache_key:
            if self.model is None or tuple(self.model.theta.ravel()) != key[0]:
                self.model = model if model is not None else build_linear_model(self.spec, theta)
            self._ss = build_state_space(self.model, speed)
            self._cache_key = key
        return self._ss

    def _fastest_rate(self, ss: StateSpace, speed: float) -> float:
        """1/s, a bound on the fastest rate of the state matrix: its mechanical block's largest |eigenvalue| (once
        per pose: the speed changes with every odometry sample) plus the road's alpha |v|."""
        if self._fastest[0] is not self.model:
            self._fastest = (self.model, mechanical_rate(ss.A[0], ss.noise_inputs[0], self.model.tip_jacobian[0][:2]))
        return self._fastest[1] + self.spec.road.alpha * abs(speed)

    def _lead_inputs(self, ss: StateSpace, speed: float) -> tuple[np.ndarray, np.ndarray]:
        lead, trail = leading_order(speed, 2)
        return ss.noise_inputs[0, :, lead], ss.noise_inputs[0, :, trail]

    # -- public API --------------------------------------------------------
    def initialize(self, theta, speed: float = 0.0, *, forward_accel: float = 0.0,
                   steady: bool | None = None, model: LinearModel | None = None) -> None:
        """Set the initial covariance and mean.

        Parameters
        ----------
        theta
            Model joint angles, rad.
        speed
            Forward speed, m/s. Wheeled: at rest (|v| ~ 0) the vehicle rests on
            the road (MODEL.md 5.2); already moving, the stationary solution.
        forward_accel
            m/s^2; the initial mean is the static deflection under it.
        steady
            Non-wheeled only: start from the stationary covariance (default
            when the base excitation is not modulated) or from rest (zero).
        model
            The linear model at ``theta`` if the caller has it (saves a rebuild).
        """
        theta = normalize_theta(self.spec, theta)
        speed = float(speed)
        ss = self._prepare(theta, speed, model)
        self.time = 0.0
        N = ss.n_state
        spec = self.spec
        if spec.wheeled and abs(speed) <= REST_SPEED:
            P = rest_state_covariance(self.model)[0]
        elif spec.wheeled:
            P = stationary_covariance(self.model, speed).state_covariance[0]
        else:
            if steady is None:
                steady = spec.base_excitation.modulation is None
            P = stationary_covariance(self.model).state_covariance[0] if steady else np.zeros((N, N))
        self.P = np.array(P, dtype=float, order="C")  # our own copy: step_moments updates it in place
        self.mean = np.zeros(N)
        if forward_accel:
            f = ss.n_free
            self.mean[:f] = np.linalg.solve(self.model.stiffness, self.model.forward_accel_input[0] * forward_accel)
        if spec.model == "half_car":
            self._delay = DelayLine(spec.wheelbase, spec.road.alpha, N)
            direction = 1.0 if speed >= 0.0 else -1.0
            if abs(speed) <= REST_SPEED:
                self._delay.restart(self._restart_gain(speed), direction)
            else:
                b_lead, _ = self._lead_inputs(ss, speed)
                self._delay.start_steady(DenseDynamics(ss.A[0]), b_lead, abs(speed), direction)

    def _restart_gain(self, speed: float) -> np.ndarray:
        """c0 = d y / d y_lead at fixed y_trail: regression of the state on both road heights."""
        f2 = 2 * self.model.n_free
        lead, trail = leading_order(speed, 2)
        idx = [f2 + lead, f2 + trail]
        Pyy = self.P[np.ix_(idx, idx)]
        gain = np.linalg.lstsq(Pyy.T, self.P[:, idx].T, rcond=None)[0].T
        return gain[:, 0]

    def step(self, dt: float, theta, speed: float = 0.0, forward_accel: float = 0.0, *,
             model: LinearModel | None = None) -> None:
        """Advance by ``dt`` seconds with pose, speed and acceleration held constant.

        ``model``, if given, is the linear model at ``theta`` (saves a rebuild).

        Raises
        ------
        ModelSpecError
            On a non-positive or non-finite ``dt`` or a non-finite input.
        RuntimeError
            If called before :meth:`initialize`.
        """
        Phi, Qd, gamma, forward_accel = self._step_matrices(dt, theta, speed, forward_accel, model)
        self.P, self.mean = kernels.propagate(self.P, self.mean, Phi, Qd, gamma, forward_accel)
        self.time += float(dt)

    def step_moments(self, dt: float, theta, speed: float = 0.0, forward_accel: float = 0.0, *,
                     model: LinearModel | None = None) -> TipMoments:
        """:meth:`step`, then :meth:`tip_moments`, in one compiled call (the estimator's per-update path).

        Raises
        ------
        ModelSpecError, RuntimeError
            As :meth:`step`.
        ValueError
            If the covariance is not finite.
        """
        Phi, Qd, gamma, forward_accel = self._step_matrices(dt, theta, speed, forward_accel, model)
        flat = np.empty(kernels.TIP_MOMENTS_SIZE)
        # P and mean are this propagator's own arrays (see initialize and step): updated in place
        kernels.step_moments(self.P, self.mean, Phi, Qd, gamma, forward_accel, self.model.tip_jacobian[0], flat)
        self.time += float(dt)
        return TipMoments.from_flat(flat)

    def _step_matrices(self, dt, theta, speed, forward_accel, model) -> tuple:
        """Phi, Qd, Gamma of a step (checked inputs), and the acceleration as a float."""
        dt, speed, forward_accel = checked_step(self.P, dt, speed, forward_accel)
        if model is not None and model is self.model and self._cache_key[1] == abs(speed):
            ss = self._ss  # the caller's model is the one in use (an arm at rest): nothing to check or rebuild
        else:
            ss = self._prepare(normalize_theta(self.spec, theta), speed, model)
        if self._steady_kind:
            Phi, Qd, gamma = self._steady_step(ss, speed, dt)
        elif self.spec.model == "half_car":
            delay = self._delay
            if abs(speed) > REST_SPEED and np.sign(speed) != delay.direction:
                delay.restart(self._restart_gain(speed), float(np.sign(speed)))
            rate = self._fastest_rate(ss, speed) * delay.turn_factor(abs(speed))
            pieces = []
            for h in delay_pieces(split_step(dt, [delay.crossing(abs(speed), dt)]), rate):
                Phi_h, gamma_h = discretize_input(ss.A[0], ss.accel_input[0], h)
                pieces.append((Phi_h, self._half_car_noise(ss, Phi_h, speed, h), gamma_h))
            Phi, Qd, gamma = compose_steps(pieces)
        else:  # a modulated base excitation
            A = ss.A[0]
            Phi, gamma = discretize_input(A, ss.accel_input[0], dt)
            # Omega^2 = sum w e^{-r t}: each term is a Van Loan integral of A + r/2 I
            Q0 = noise_intensity(self.model, ss, speed)[0]
            eye = np.eye(A.shape[0])
            Qd = np.zeros_like(A)
            for weight, rate in modulation_squared_terms(self.spec.base_excitation.modulation):
                _, part = van_loan(A + 0.5 * rate * eye, Q0, dt)
                Qd += weight * np.exp(-rate * (self.time + dt)) * part
        return Phi, Qd, gamma, forward_accel

    def _steady_step(self, ss: StateSpace, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phi, Qd, Gamma of a step with constant noise intensity, kept while pose, speed and dt repeat.

        dt is keyed to 1 us: epoch stamps in float seconds carry 0.24 us of
        rounding, so equal steps differ there.
        """
        key = (self._cache_key, round(dt * 1e6))
        if key != self._step_key:  # kept: an arm at rest at a steady speed (docs/performance.md)
            self._step = van_loan_with_input(ss.A[0], noise_intensity(self.model, ss, speed)[0], ss.accel_input[0], dt)
            self._step_key = key
        return self._step

    def _half_car_noise(self, ss: StateSpace, Phi: np.ndarray, speed: float, dt: float) -> np.ndarray:
        """Qd of one half-car step, the delayed cross term by the trapezoid rule."""
        delay = self._delay
        b_lead, _ = self._lead_inputs(ss, speed)
        x_mid = delay.advance(DenseDynamics(ss.A[0]), Phi, abs(speed), dt, b_lead)
        if abs(speed) <= REST_SPEED:
            return np.zeros_like(Phi)
        Q = noise_intensity(self.model, ss, speed, x_mid[None])[0]
        return van_loan(ss.A[0], Q, dt)[1]

    def result(self) -> CovarianceResult:
        """Covariances at the current time, as a batch of one pose."""
        if self.P is None:
            raise RuntimeError("initialize() must be called first")
        return result_from_state_covariance(self.model, self.P[None])

    def tip_moments(self) -> TipMoments:
        """Tip mean, covariances and principal axes now (the cheap per-update summary of :meth:`result`)."""
        if self.P is None:
            raise RuntimeError("initialize() must be called first")
        return tip_moments(self.model, self.P, self.mean)

    def mean_state(self) -> np.ndarray:
        """(N,) deterministic mean of [q, qd, road]."""
        return self.mean.copy()

    def mean_tip(self) -> np.ndarray:
        """(3,) mean tip (x, z, angle) deflection, level measure."""
        f = self.model.n_free
        return self.model.tip_jacobian[0] @ self.mean[:f]


def compose_steps(pieces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Qd, Gamma) of consecutive pieces (each its own (Phi, Qd, Gamma)) as one step, exactly."""
    Phi, Qd, gamma = pieces[0]
    for Phi_h, Qd_h, gamma_h in pieces[1:]:
        Phi, Qd, gamma = Phi_h @ Phi, Phi_h @ Qd @ Phi_h.T + Qd_h, Phi_h @ gamma + gamma_h
    return Phi, Qd, gamma
