"""The delay lines of wheels that roll over the road a wheel ahead of them met (MODEL.md 5.2, 5.3, 8), and the
pieces a propagator cuts its steps into around them.

A trailing wheel's innovation is the road the leading wheel met earlier: the state's correlation with it is
X(t) = Phi(t, T) B_lead(T) (T the time the leading wheel stood where the trailing one stands now, B_lead(T) its
inputs at the pose of then), or, during start-up before the trailing wheel reaches the leading wheel's start point,
X(t) = Phi(t, 0) c0 e^{-alpha (x0 - x_r(t))} (MODEL.md 5.3). Phi(t, T) is a product over a sliding window of past
steps, kept by a two-stack queue (amortised O(1) matrix products per step, no inverses, no drift). X varies within a
step; it enters by the trapezoid rule (second order in the step, exact at constant speed, so the steady state
equals the stationary solution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..errors import ModelSpecError


@dataclass
class _Step:
    s0: float  # m travelled at the step start (since the last restart)
    s1: float  # m at the step end
    dynamics: object  # the step's state dynamics (core.dynamics.modes: transition, response)
    speed: float  # |v|, m/s
    Phi: np.ndarray
    B_lead: np.ndarray | None = None  # the leading corners' innovation inputs during the step (pose-dependent)


class _ProductQueue:
    """FIFO of transition matrices and the ordered product newest @ ... @ oldest applied to columns.

    Steps are grouped into blocks of BLOCK: a two-stack queue over the blocks' products (amortised O(1)) and,
    within the oldest block, its suffix products. A pop then costs at most BLOCK + len / BLOCK matrix products,
    not len: reversing a whole stack of steps at once (the line's window holds L / (v dt) steps) stalled a
    node's update every few hundred steps, which dropped the joint states that queued meanwhile.

    The products are compiled (kernels.product, kernels.chain_apply): numpy's matmul costs more per call at these
    sizes (the gain: docs/fast-paths.md).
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

    def holds_only(self, dynamics, speed: float) -> bool:
        """Whether X is its steady value expm(A L / v) B_lead for ``dynamics`` at ``speed`` (|v|): past the start-up,
        with the window's oldest step driven so (the steps after it are then too, as a state's steps follow one
        another: a new pose or speed is a new state)."""
        t = self.target
        return self.s >= self.L and t is not None and t.dynamics is dynamics and t.speed == speed

    def start_steady(self, dynamics, B_lead: np.ndarray, speed: float, direction: float) -> None:
        """History of steady driving at ``speed``: X = expm(A tau) B1 as in the stationary Q."""
        self.restart(np.zeros(self.n), direction)
        tau = self.L / speed
        Phi = dynamics.transition(tau)
        self.target = _Step(0.0, self.L, dynamics, speed, Phi, B_lead)
        self.s = self.L
        self.X = Phi @ B_lead

    def advance(self, dynamics, Phi: np.ndarray, speed: float, dt: float, B_lead: np.ndarray) -> np.ndarray:
        """Push one step (``dynamics``: its state's, see :mod:`~mobman_ros.core.dynamics.modes`; ``Phi`` its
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
    if not inside:  # the step whole, as nearly every step is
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
#: with the interval put it further behind (docs/fast-paths.md); beyond it the trapezoid carries X through longer
#: parts, accuracy traded for staying current
MAX_DELAY_PARTS = 4


def delay_pieces(lengths: list[float], rate: float) -> list[float]:
    """Each piece cut into equal parts short enough that ``rate`` (1/s) turns at most DELAY_RESOLUTION, at most
    MAX_DELAY_PARTS of them."""
    out = []
    for h in lengths:
        n = min(max(1, math.ceil(h * rate / DELAY_RESOLUTION - 1e-9)), MAX_DELAY_PARTS)
        out.extend([h / n] * n)
    return out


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
