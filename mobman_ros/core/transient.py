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

import math
from dataclasses import dataclass

import numpy as np

from . import kernels
from .builder import LinearModel, build_linear_model, normalize_theta
from .covariance import (REST_SPEED, CovarianceResult, TipMoments, rest_state_covariance,
                         result_from_state_covariance, stationary_covariance, tip_moments)
from .errors import ModelSpecError
from .excitation import modulation_squared_terms
from .dynamics import DenseDynamics, mechanical_rate
from .linalg import discretize_input, van_loan, van_loan_with_input
from .spec import ModelSpec
from .statespace import StateSpace, build_state_space, leading_order, noise_intensity


@dataclass
class _Step:
    s0: float  # m travelled at the step start (since the last restart)
    s1: float  # m at the step end
    dynamics: object  # the step's state dynamics (core.dynamics: transition, response)
    speed: float  # |v|, m/s
    Phi: np.ndarray
    B_lead: np.ndarray | None = None  # the leading corners' innovation inputs during the step (pose-dependent)


class _ProductQueue:
    """FIFO of transition matrices and the ordered product newest @ ... @ oldest applied to columns.

    Steps are grouped into blocks of BLOCK: a two-stack queue over the blocks' products (amortised O(1)) and,
    within the oldest block, its suffix products. A pop then costs at most BLOCK + len / BLOCK matrix products,
    not len: reversing a whole stack of steps at once held a UR5e node's update up to 4 ms every few hundred
    steps (the line's window holds L / (v dt) steps), which dropped the joint states that queued meanwhile.

    The products are compiled (kernels.product, kernels.chain_apply): numpy's matmul costs more per call at these
    sizes (a UR5e full car's transient step 0.94x).
    """

    BLOCK = 32

    def __init__(self, n: int) -> None:
        self._eye = np.eye(n)
        self._open: list[_Step] = []  # the newest steps, not yet a block
        self._open_agg = self._eye
        self._back: list[tuple[list[_Step], np.ndarray]] = []  # closed blocks, newest last, with their products
        self._back_agg = self._eye
        self._front: list[tuple[list[_Step], np.ndarray]] = []  # top = oldest; agg of itself and newer in front
        self._head: list[_Step] = []  # the oldest block's remaining steps, newest first (popped from the end)
        self._head_aggs: list[np.ndarray] = []  # product of each step and those newer in the head block
        self._length = 0

    def __len__(self) -> int:
        return self._length

    def push(self, step: _Step) -> None:
        self._open.append(step)
        self._open_agg = kernels.product(step.Phi, self._open_agg)
        self._length += 1
        if len(self._open) == self.BLOCK:
            self._back.append((self._open, self._open_agg))
            self._back_agg = kernels.product(self._open_agg, self._back_agg)
            self._open, self._open_agg = [], self._eye

    def pop(self) -> _Step:
        if not self._head:
            self._next_head()
        self._head_aggs.pop()
        self._length -= 1
        return self._head.pop()

    def _next_head(self) -> None:
        if not self._front and self._back:
            agg = self._eye
            for block, block_agg in reversed(self._back):  # newest first
                agg = kernels.product(agg, block_agg)
                self._front.append((block, agg))
            self._back, self._back_agg = [], self._eye
        if self._front:
            block = self._front.pop()[0]
        else:  # only the open steps are left
            block, self._open, self._open_agg = self._open, [], self._eye
        self._head = block[::-1]
        agg, self._head_aggs = self._eye, []
        for step in block[::-1]:  # newest first: the suffix products
            agg = kernels.product(agg, step.Phi)
            self._head_aggs.append(agg)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(newest @ ... @ oldest) @ x, right to left: products with x's few columns, not of the matrices."""
        head = self._head_aggs[-1] if self._head_aggs else self._eye
        front = self._front[-1][1] if self._front else self._eye
        return kernels.chain_apply(self._open_agg, self._back_agg, front, head, x)


class DelayLine:
    """Cross-correlation X(t) of the state with the trailing wheel's road innovation.

    X is (n,), or (n, m) for m leading corners at the same distance (their columns share the line's transitions:
    ``c0`` and ``B_lead`` then carry one column each).
    """

    def __init__(self, wheelbase: float, alpha: float, n: int) -> None:
        self.L = wheelbase
        self.alpha = alpha
        self.n = n
        self.restart(np.zeros(n), direction=1.0)

    def restart(self, c0: np.ndarray, direction: float) -> None:
        """Start afresh: nothing of the road between the wheels has been driven over."""
        self.direction = direction
        self.s = 0.0
        self.c0 = c0
        self.phi_since_start = np.eye(self.n)
        self.queue = _ProductQueue(self.n)
        self.target: _Step | None = None
        self.X = c0 * np.exp(-self.alpha * self.L)

    def crossing(self, speed: float, dt: float) -> float | None:
        """Time into a step (``dt`` s at ``speed`` m/s) when the trailing wheel reaches the leading wheel's start.

        There X jumps, from the start-up form to Phi B1 (the state's correlation with the initial height is not
        its response to the innovation there), so a step that straddles it is cut there: the trapezoid rule is
        exact only for an X that changes smoothly.
        """
        if speed > 0.0 and self.s < self.L < self.s + speed * dt:
            return (self.L - self.s) / speed
        return None

    def turn_factor(self, speed: float) -> float:
        """How fast X turns now, as a fraction of the state's modes: 1 before the trailing wheel has reached the
        leading wheel's start (X = Phi(t, 0) c0 ...), |1 - v / v_T| after (``speed``: |v| now)."""
        if self.s < self.L or self.target is None or self.target.speed <= 0.0:
            return 1.0
        return abs(1.0 - speed / self.target.speed)

    def start_steady(self, dynamics, B_lead: np.ndarray, speed: float, direction: float) -> None:
        """History of steady driving at ``speed``: X = expm(A tau) B1 as in the stationary Q."""
        self.restart(np.zeros(self.n), direction)
        tau = self.L / speed
        Phi = dynamics.transition(tau)
        self.target = _Step(0.0, self.L, dynamics, speed, Phi, B_lead)
        self.s = self.L
        self.X = Phi @ B_lead

    def advance(self, dynamics, Phi: np.ndarray, speed: float, dt: float, B_lead: np.ndarray) -> np.ndarray:
        """Push one step (``dynamics``: its state's, see :mod:`~mobman_ros.core.dynamics`; ``Phi`` its
        transition; ``B_lead`` the leading corners' inputs during it); return X over it by the trapezoid rule, the
        mean of X at its start and at its end (X varies within the step, smoothly: a step is cut where X jumps,
        see :meth:`crossing`).

        X = Phi(t, T) B_lead(T): the innovation met at T entered through the inputs of then (the arm's pose then).
        """
        x_start = self.X
        step = _Step(self.s, self.s + speed * dt, dynamics, speed, Phi, B_lead)
        self.s = step.s1
        goal = self.s - self.L  # where the leading wheel was when it stood at today's trailing wheel
        self.queue.push(step)
        if goal < 0.0:
            self.phi_since_start = kernels.product(Phi, self.phi_since_start)
            self.X = self.phi_since_start @ self.c0 * np.exp(self.alpha * goal)
        else:
            if self.target is None:
                self.target = self.queue.pop()
            while goal >= self.target.s1 and len(self.queue):
                self.target = self.queue.pop()
            t = self.target
            partial = (t.s1 - goal) / t.speed if t.speed > 0.0 else 0.0
            self.X = self.queue.apply(t.dynamics.response(partial, t.B_lead))
        return 0.5 * (x_start + self.X)


def split_step(dt: float, cuts) -> list[float]:
    """Lengths of the pieces of a step of ``dt`` s cut at the times in ``cuts`` (None, or outside (0, dt): ignored)."""
    inside = sorted({c for c in cuts if c is not None and 1e-12 * dt < c < dt * (1.0 - 1e-12)})
    if not inside:  # the step whole, as nearly every step is: a UR5e full car's transient step 0.987x
        return [dt]
    edges = [0.0] + inside + [dt]
    return [b - a for a, b in zip(edges[:-1], edges[1:])]


#: rad: the most X, the state's correlation with a trailing wheel's innovation, turns within one piece of a step
#: with delay terms (the trapezoid rule carries it through a piece). X turns with the modes after a start from
#: rest, and in driving at the rate |1 - v / v_T| of them (X = Phi(t, T) B_lead with dT/dt = v / v_T, v_T the
#: speed when the leading wheel stood where the trailing one is now): not at all at a steady speed (see
#: :meth:`DelayLine.turn_factor`). The bundled half car (80 rad/s) driving off at 3 m/s in 16.7 ms steps
#: (1.3 rad): 4.1 % of sqrt(var_i var_j) off the converged covariance in one step (a Monte Carlo of its own saw
#: it, z = 4.8); at 0.08 0.59 %
DELAY_RESOLUTION = 0.08


#: at most this many parts per piece: a node that falls behind steps over longer intervals, and a cost that grew
#: with the interval put it further behind (the UR5e fed at 500 Hz answered 3 % of the joint states, latency
#: median 44 ms; capped, 49 %, 5.5 ms); beyond it the trapezoid carries X through longer parts, accuracy traded
#: for staying current
MAX_DELAY_PARTS = 4


def delay_pieces(lengths: list[float], rate: float) -> list[float]:
    """Each piece cut into equal parts short enough that ``rate`` (1/s) turns at most DELAY_RESOLUTION, at most
    MAX_DELAY_PARTS of them."""
    out = []
    for h in lengths:
        n = min(max(1, math.ceil(h * rate / DELAY_RESOLUTION - 1e-9)), MAX_DELAY_PARTS)
        out.extend([h / n] * n)
    return out


def compose_steps(pieces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Qd, Gamma) of consecutive pieces (each its own (Phi, Qd, Gamma)) as one step, exactly."""
    Phi, Qd, gamma = pieces[0]
    for Phi_h, Qd_h, gamma_h in pieces[1:]:
        Phi, Qd, gamma = Phi_h @ Phi, Phi_h @ Qd @ Phi_h.T + Qd_h, Phi_h @ gamma + gamma_h
    return Phi, Qd, gamma


def checked_step(P, dt, speed, forward_accel) -> tuple[float, float, float]:
    """A step's dt, speed and acceleration as floats, checked; ``P`` the propagator's state (None: not started).

    Raises
    ------
    ModelSpecError
        On a non-positive or non-finite ``dt`` or a non-finite speed or acceleration.
    RuntimeError
        If the propagator was not initialised.
    """
    if P is None:
        raise RuntimeError("initialize() must be called before step()")
    dt, speed, forward_accel = float(dt), float(speed), float(forward_accel)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ModelSpecError("dt", f"must be a positive finite step, got {dt}")
    if not (math.isfinite(speed) and math.isfinite(forward_accel)):
        raise ModelSpecError("speed", "speed and acceleration must be finite")
    return dt, speed, forward_accel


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
        if key != self._step_key:  # kept: an arm at rest at a steady speed, an update 31 -> 9 us (quarter car)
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
