"""The online estimator behind the ``tip_variance`` node and ``mobman-process``.

Inputs are plain values: a joint-state sample (stamp, names, positions), a
forward speed sample from odometry, optionally a forward acceleration
sample. Each accepted joint state yields one :class:`Estimate`: the tip's
nominal position plus mean deflection, the covariance of the tip
displacement and velocity, and the principal variances and direction.

Modes
-----
``transient`` (default): the covariance ODE is propagated exactly from one
joint-state stamp to the next with the pose it reports, the mean of the
speeds at the two stamps (the latest odometry each time) and the latest
acceleration (MODEL.md 5.2), so at steady speed it settles on the
stationary solution. ``stationary``: the steady state at the current pose
and speed.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..core.planar.builder import LinearModel, build_linear_model
from ..core.dynamics.excitation import REST_SPEED
from ..core.planar.covariance import TipMoments, stationary_covariance, static_mean_deflection
from ..core.errors import CoreError
from ..core.kernels.moments import COVARIANCE, MAJOR, MINOR, VELOCITY_COVARIANCE
from ..core.dynamics.principal import principal_axes
from ..core.model.spec import ModelSpec
from ..core.planar.transient import TransientPropagator
from .pose import major_and_mean, pose_moved
from .spatial import SpatialCore

#: m/s and m/s^2: the input limits when neither the model file nor the settings give them
DEFAULT_MAX_SPEED = 30.0
DEFAULT_MAX_ACCEL = 20.0
#: rad: a joint position beyond this is no pose (an unset or corrupted value)
MAX_JOINT_POSITION = 1.0e4
#: consecutive stamps, each after the one before, that confirm an input's clock jumped back (simulated
#: time restarted, a bag looped): one stray stamp far ahead must not lock the input out for good
CLOCK_JUMP_CONFIRM = 5


class _StampOrder:
    """Which stamps of one input to accept: each after the last accepted one, or a confirmed new timeline."""

    __slots__ = ("last", "_run", "_run_last")

    def __init__(self) -> None:
        self.last: float | None = None
        self._run = 0
        self._run_last = -math.inf

    def check(self, stamp: float) -> str:
        """"forward", "restart" (the clock jumped back, confirmed) or "behind" (reject)."""
        if self.last is None or stamp > self.last:
            self._run = 0
            return "forward"
        self._run = self._run + 1 if self._run and stamp > self._run_last else 1
        self._run_last = stamp
        if self._run >= CLOCK_JUMP_CONFIRM:
            self._run = 0
            return "restart"
        return "behind"


class EstimatorError(ValueError):
    """A configuration value of the estimator is invalid (names the parameter)."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator (the node's parameters map onto these).

    Attributes
    ----------
    mode : "transient" or "stationary".
    joint_timeout : s; a gap between joint states longer than this re-initialises.
    odom_timeout : s; odometry older than this (relative to a joint state) is stale.
    accel_time_constant : s; low-pass time constant of the speed differentiation.
    rest_speed : m/s; below it (and with |a| below ``accel_threshold``) the base is at rest.
    accel_threshold : m/s^2; above it the regime is "accelerating".
    origin : (x, z) m of the model origin (vehicle CG, or mount point for the
        non-wheeled model) in the output frame.
    max_step : s; longer joint-state intervals are split into steps of at most this.
    pose_tolerance : rad; the model is rebuilt only when a joint moved more than
        this since the pose in use (encoder jitter would otherwise rebuild it on
        every message); 0 rebuilds on any change.
    max_speed : m/s; odometry beyond +-this is rejected (a driver's unit bug,
        a glitch), as the model's linearisation and road model mean nothing there.
        None: the model file's ``limits.max_speed``, else ``DEFAULT_MAX_SPEED``.
    max_accel : m/s^2; an acceleration sample, or a speed change implying one,
        beyond +-this is rejected. None: ``limits.max_accel``, else ``DEFAULT_MAX_ACCEL``.
    body_moments : planar models: also project each estimate on the body measure (what
        :meth:`Estimate.deflection` needs for ``measure="body"``); spatial estimates always carry it.
    """

    mode: str = "transient"
    joint_timeout: float = 0.5
    odom_timeout: float = 0.5
    accel_time_constant: float = 0.1
    rest_speed: float = 0.01
    accel_threshold: float = 0.05
    origin: tuple[float, float] = (0.0, 0.0)
    max_step: float = 0.05
    pose_tolerance: float = 1e-4
    max_speed: float | None = None
    max_accel: float | None = None
    body_moments: bool = False

    def validate(self) -> None:
        """Raise :class:`EstimatorError` naming the first invalid setting."""
        if self.mode not in ("transient", "stationary"):
            raise EstimatorError(f"mode: must be 'transient' or 'stationary', got {self.mode!r}")
        for name in ("joint_timeout", "odom_timeout", "max_step", "max_speed", "max_accel"):
            value = getattr(self, name)
            if value is None and name.startswith("max_"):
                continue
            if not (math.isfinite(value) and value > 0):
                raise EstimatorError(f"{name}: must be a positive finite number, got {value}")
        for name in ("accel_time_constant", "rest_speed", "accel_threshold", "pose_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise EstimatorError(f"{name}: must be >= 0, got {value}")
        if len(self.origin) != 2 or not all(math.isfinite(v) for v in self.origin):
            raise EstimatorError(f"origin: must be two finite numbers [x, z], got {self.origin}")


@dataclass(frozen=True)
class Rejection:
    """A dropped input and why."""

    source: str  # "joint_states", "odometry", "accel"
    reason: str


@dataclass(slots=True)
class Estimate:
    """One output of the estimator, for the joint state stamped ``stamp``; read-only by convention.

    (Not a frozen dataclass: one is built per joint state, and a frozen
    one's constructor costs several times more. The tip's moments stay in
    the one flat vector the compiled step writes; the fields below read it.)

    Attributes
    ----------
    stamp : s, the input stamp it answers.
    theta : (n,) model joint angles, rad.
    speed, accel : forward speed m/s and acceleration m/s^2 used.
    regime : "at rest", "stationary" or "accelerating" (non-wheeled: "stationary" / "modulated").
    nominal_tip : (3,) x, z, planar angle of the undeflected tip in the output frame.
    moments : the tip's mean deflection, covariances and principal axes (:class:`TipMoments`).
    joint_positions : (n + 1, 2) nominal joint and tip positions in the output frame.
    update_seconds : wall time of the update.
    body_covariance, body_mean : (2, 2) and (2,) of the tip's (x, z) relative to the vehicle body (with
        ``EstimatorConfig.body_moments``; else None).
    tip_position : (3,) x, z, planar angle: nominal plus mean deflection, in the output frame.
    tip_covariance : (3, 3) covariance of (x, z, angle), m^2 / m rad / rad^2.
    tip_velocity_covariance : (3, 3).
    principal_variances : (2,) [major, minor] m^2.
    major_axis_angle : rad from +x toward +z.
    mean_deflection : (3,) mean tip deflection (x, z, angle).
    """

    stamp: float
    theta: np.ndarray
    speed: float
    accel: float
    regime: str
    nominal_tip: np.ndarray
    moments: TipMoments
    joint_positions: np.ndarray
    update_seconds: float
    body_covariance: np.ndarray | None = None
    body_mean: np.ndarray | None = None

    spatial = False

    def scaled(self, ratio: float) -> "Estimate":
        """This estimate for an excitation ``ratio`` times the model's: every covariance scales with it (they are
        linear in the excitation's intensity), the mean deflection does not."""
        flat = self.moments.flat.copy()
        for start, size in ((COVARIANCE, 9), (VELOCITY_COVARIANCE, 9), (MAJOR, 1), (MINOR, 1)):
            flat[start:start + size] *= ratio
        return replace(self, moments=TipMoments(flat),
                       body_covariance=None if self.body_covariance is None else self.body_covariance * ratio)

    def deflection(self, measure: str) -> tuple[float, float]:
        """(sigma_major, |mean|) of the tip's (x, z) motion in ``measure`` (core.analysis.decisions.MEASURES): m, or
        m/s and 0 for the velocity (whose mean is 0 in the quasi-static deflection)."""
        if measure == "level":
            return major_and_mean(self.moments.covariance[:2, :2], self.moments.mean[:2])
        if measure == "velocity":
            return major_and_mean(self.moments.velocity_covariance[:2, :2], None)
        if self.body_covariance is None:
            raise EstimatorError("measure body: the estimator was not asked for body moments (body_moments)")
        return major_and_mean(self.body_covariance, self.body_mean)

    @property
    def tip_position(self) -> np.ndarray:
        return self.nominal_tip + self.moments.mean

    @property
    def tip_covariance(self) -> np.ndarray:
        return self.moments.covariance

    @property
    def tip_velocity_covariance(self) -> np.ndarray:
        return self.moments.velocity_covariance

    @property
    def principal_variances(self) -> np.ndarray:
        return self.moments.principal_variances

    @property
    def major_axis_angle(self) -> float:
        return self.moments.major_axis_angle

    @property
    def mean_deflection(self) -> np.ndarray:
        return self.moments.mean



@dataclass
class _Speed:
    stamp: float = math.nan
    speed: float = 0.0
    accel: float = 0.0
    accel_stamp: float = math.nan  # of an explicit acceleration sample


@dataclass(frozen=True)
class _Pose:
    """The pose in use and what depends only on it."""

    angles: list[float]  # rad
    array: np.ndarray  # the same, (n,)
    model: LinearModel
    nominal_tip: np.ndarray  # (3,) x, z (output frame) and planar angle of the undeflected tip
    joint_positions: np.ndarray  # (n + 1, 2) in the output frame


@dataclass
class Counters:
    """Accounting of every input: received, used, and rejected by reason."""

    received: Counter = field(default_factory=Counter)
    used: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)  # (source, reason) -> count
    published: int = 0
    reinitialisations: int = 0


class TipVarianceEstimator:
    """Turns joint states and odometry into tip-variance estimates.

    Parameters
    ----------
    spec
        The model.
    config
        Settings; validated here.

    Raises
    ------
    EstimatorError
        On an invalid setting.
    """

    def __init__(self, spec: ModelSpec, config: EstimatorConfig | None = None) -> None:
        self.spec = spec
        self.config = config or EstimatorConfig()
        self.config.validate()
        self.counters = Counters()
        self._speed = _Speed()
        self._prop: TransientPropagator | None = None
        # a spatial (URDF) model takes the URDF positions as they are; its computation is SpatialCore's
        self._spatial = spec.spatial
        links = () if self._spatial else spec.links
        self._signs = [float(l.sign) for l in links] or [1.0] * spec.n_links
        self._offsets = [float(l.offset) for l in links] or [0.0] * spec.n_links
        self._core = None
        if self._spatial:
            ox, oz = self.config.origin
            self._core = SpatialCore(spec, (ox, 0.0, oz), self.config.pose_tolerance, self.config.mode == "stationary")
        self.last_estimate: Estimate | None = None
        self._pose: _Pose | None = None
        self._speed_at_last_estimate: float | None = None
        # (model, speed, moments' flat vector with a zero mean, mean per m/s^2) of the last stationary solve
        self._stationary: _StationaryMemo | None = None
        self._names: list[str] | None = None  # the last good JointState name list and the model joints' slots in it
        self._slots: list[int] = []
        self._names_tuple: tuple[str, ...] | None = None
        self._joint_names = spec.joint_names
        # read on every update: kept as plain attributes (spec.wheeled is a property)
        self._wheeled = spec.wheeled
        self._stationary_mode = self.config.mode == "stationary"
        self._rest_speed = max(self.config.rest_speed, REST_SPEED)
        self._max_speed = _first_set(self.config.max_speed, spec.limits.max_speed, DEFAULT_MAX_SPEED)
        self._max_accel = _first_set(self.config.max_accel, spec.limits.max_accel, DEFAULT_MAX_ACCEL)
        self._joint_order = _StampOrder()
        self._odom_order = _StampOrder()
        self._accel_order = _StampOrder()

    def warm_up(self) -> float:
        """Run throwaway updates of each kind; return the seconds taken.

        The numerical kernels are compiled on a machine's first run (tens of
        seconds) and loaded from the cache after that (under a second). A
        node calls this before it subscribes, so no input waits on a compiler.
        The estimator's state is not touched.
        """
        t0 = time.perf_counter()
        if self._core is not None:
            self._core.warm_up()
            return time.perf_counter() - t0
        theta = np.zeros(self.spec.n_links)
        model = build_linear_model(self.spec, theta)
        for speed in (0.0, 1.0):
            stationary_covariance(model, speed).principal
            prop = TransientPropagator(self.spec)
            prop.initialize(theta, speed, forward_accel=0.5, model=model)
            prop.step(0.01, theta, speed + 0.01, 0.5, model=model)
            prop.step_moments(0.01, theta, speed + 0.01, 0.5, model=model)
            prop.tip_moments()
        return time.perf_counter() - t0

    # -- inputs ------------------------------------------------------------
    def _reject(self, source: str, reason: str) -> Rejection:
        self.counters.rejected[(source, reason)] += 1
        return Rejection(source, reason)

    def on_skipped(self, source: str, reason: str, *, counted: bool = False) -> Rejection:
        """Count an input of ``source`` that was not used, and why: one never given to the estimator, or
        (``counted``) one it had already counted as received when something failed."""
        if not counted:
            self.counters.received[source] += 1
        return self._reject(source, reason)

    def on_odometry(self, stamp: float, speed: float) -> Rejection | None:
        """A forward-speed sample (odometry ``twist.twist.linear.x``), m/s at ``stamp`` s."""
        self.counters.received["odometry"] += 1
        if not (math.isfinite(stamp) and math.isfinite(speed)):
            return self._reject("odometry", "non-finite stamp or speed")
        if abs(speed) > self._max_speed:
            return self._reject("odometry", f"speed beyond max_speed ({self._max_speed:g} m/s)")
        s = self._speed
        order = self._odom_order.check(stamp)
        if order == "behind":
            return self._reject("odometry", "stamp not after the previous one")
        if order == "restart":
            s.stamp, s.accel = math.nan, 0.0  # a new timeline: nothing to difference against
        if math.isfinite(s.stamp):
            dt = stamp - s.stamp
            if not math.isfinite(s.accel_stamp) or stamp - s.accel_stamp > self.config.odom_timeout:
                # filtered differentiation: first-order low pass of the finite difference
                raw = (speed - s.speed) / dt
                if dt > self.config.odom_timeout:
                    accel = 0.0  # after a gap the difference says nothing about now
                elif abs(raw) > self._max_accel:
                    return self._reject("odometry", f"speed change beyond max_accel ({self._max_accel:g} m/s^2)")
                else:
                    tc = self.config.accel_time_constant
                    w = 1.0 if tc == 0.0 else 1.0 - math.exp(-dt / tc)
                    accel = s.accel + w * (raw - s.accel)
                s.accel = accel
        s.stamp, s.speed = stamp, speed
        self._odom_order.last = stamp
        self.counters.used["odometry"] += 1
        return None

    def on_accel(self, stamp: float, accel: float) -> Rejection | None:
        """An explicit forward-acceleration sample (m/s^2), e.g. robot_localization's."""
        self.counters.received["accel"] += 1
        if not (math.isfinite(stamp) and math.isfinite(accel)):
            return self._reject("accel", "non-finite stamp or acceleration")
        if abs(accel) > self._max_accel:
            return self._reject("accel", f"acceleration beyond max_accel ({self._max_accel:g} m/s^2)")
        if self._accel_order.check(stamp) == "behind":
            return self._reject("accel", "stamp not after the previous one")
        self._speed.accel, self._speed.accel_stamp = accel, stamp
        self._accel_order.last = stamp
        self.counters.used["accel"] += 1
        return None

    def joint_angles(self, names, positions) -> list[float] | str:
        """Model angles (rad) from a JointState's names and positions, or the reason they are unusable."""
        if len(names) != len(positions):
            return f"{len(names)} names but {len(positions)} positions"
        given = names
        if given is self._names_tuple:
            pass  # the very tuple mapped last time (a decoder hands the same one on): nothing can have changed
        elif (names := list(given)) != self._names:
            # a new name list (the first, or the publisher changed it): map it to the model's joints once
            index: dict[str, int] = {}
            for i, name in enumerate(names):
                if name in index:
                    return f"duplicated joint name {name!r}"
                index[name] = i
            missing = next((joint for joint in self._joint_names if joint not in index), None)
            if missing is not None:
                return f"missing joint {missing!r}"
            self._names = names
            self._slots = [index[joint] for joint in self._joint_names]
        self._names_tuple = given if type(given) is tuple else None
        theta = []
        for joint, slot, sign, offset in zip(self._joint_names, self._slots, self._signs, self._offsets):
            value = float(positions[slot])
            if not math.isfinite(value):
                return f"non-finite position of {joint!r}"
            if abs(value) > MAX_JOINT_POSITION:
                return f"position of {joint!r} beyond +-{MAX_JOINT_POSITION:g} rad"
            theta.append(sign * value + offset)
        return theta

    def on_joint_state(self, stamp: float, names, positions) -> Estimate | Rejection:
        """Advance to ``stamp`` with the pose of this joint state; return the estimate.

        Never raises on input: whatever cannot be used, the core's failures on
        it included, comes back as a counted :class:`Rejection`.
        """
        t0 = time.perf_counter()
        self.counters.received["joint_states"] += 1
        if not math.isfinite(stamp):
            return self._reject("joint_states", "non-finite stamp")
        theta = self.joint_angles(names, positions)
        if isinstance(theta, str):
            return self._reject("joint_states", theta)
        order = self._joint_order.check(stamp)
        if order == "behind":
            return self._reject("joint_states", "stamp not after the previous one")
        if order == "restart":
            self._restart()
        speed, accel = 0.0, 0.0
        if self._wheeled:
            s = self._speed
            if not math.isfinite(s.stamp):
                return self._reject("joint_states", "no odometry yet")
            if abs(stamp - s.stamp) > self.config.odom_timeout:
                return self._reject("joint_states", "odometry stale")
            speed, accel = s.speed, s.accel
        try:
            estimate = self._update(stamp, theta, speed, accel, t0)
        except CoreError as err:
            self._restart()  # the propagator may be part-way through a step: start afresh at the next input
            return self._reject("joint_states", f"model: {err}")
        if not (estimate.is_valid() if self._spatial else _moments_are_valid(estimate.moments)):
            self._restart()
            return self._reject("joint_states", "model: non-finite or indefinite covariance")
        self._joint_order.last = stamp
        self.counters.used["joint_states"] += 1
        self.counters.published += 1
        self.last_estimate = estimate
        return estimate

    def _restart(self) -> None:
        """Forget the propagated state: the next joint state initialises afresh."""
        if self._prop is not None or (self._core is not None and self._core.propagating):
            self.counters.reinitialisations += 1
        self._prop = None
        if self._core is not None:
            self._core.restart()
        self._joint_order.last = None

    # -- core ------------------------------------------------------------------
    def _pose_in_use(self, theta: list[float]) -> _Pose:
        """The pose and model to compute with: rebuilt only when the arm really moved."""
        pose = self._pose
        if pose is not None and not pose_moved(theta, pose.angles, self.config.pose_tolerance):
            return pose
        arr = np.array(theta)
        model = build_linear_model(self.spec, arr)
        ox, oz = self.config.origin
        tip = model.tip_position[0]
        pose = self._pose = _Pose(theta, arr, model, np.array([tip[0] + ox, tip[1] + oz, sum(theta)]),
                                  model.joint_positions[0] + np.array([ox, oz]))
        return pose

    def _update(self, stamp: float, theta: list[float], speed: float, accel: float, t0: float) -> Estimate:
        spec = self.spec
        if self._core is not None:
            last = self._joint_order.last
            gap = None if last is None or stamp - last > self.config.joint_timeout else stamp - last
            if gap is None and self._core.propagating:
                self.counters.reinitialisations += 1
            return self._core.update(stamp, gap, theta, speed, accel, self.config.max_step,
                                     self._regime(speed, accel, stamp), t0)
        pose = self._pose_in_use(theta)
        model = pose.model
        body_cov = body_mean = None
        if self._stationary_mode:
            # the same pose and speed as last time (an arm at rest, cruise control) give the same answer
            memo = self._stationary
            if memo is None or memo.model is not model or memo.speed != speed:
                memo = self._stationary = _stationary_memo(spec, model, speed)
            moments = TipMoments(memo.flat.copy())
            if memo.unit_mean is not None:
                moments.mean[:] = accel * memo.unit_mean  # (a view into the moments' vector)
            if self.config.body_moments:
                body_cov = memo.body_covariance
                body_mean = accel * memo.unit_body_mean if memo.unit_body_mean is not None else np.zeros(2)
        else:
            last = self._joint_order.last  # the stamp of the last joint state answered
            gap = None if last is None else stamp - last
            moments = None
            if self._prop is None or gap > self.config.joint_timeout:
                if self._prop is not None:
                    self.counters.reinitialisations += 1
                self._prop = TransientPropagator(spec)
                self._prop.initialize(pose.array, speed, forward_accel=accel, model=model)
            else:
                # the step from the last joint state to this one runs at the mean of the speeds at its
                # ends (trapezoid): holding the newest speed would overstate the road input on a ramp
                step_speed = 0.5 * (speed + self._speed_at_last_estimate)
                max_step = self.config.max_step
                n_sub = 1 if gap <= max_step else math.ceil(gap / max_step - 1e-9)
                for _ in range(n_sub - 1):
                    self._prop.step(gap / n_sub, pose.array, step_speed, accel, model=model)
                moments = self._prop.step_moments(gap / n_sub, pose.array, step_speed, accel, model=model)
            if moments is None:
                moments = self._prop.tip_moments()
            if self.config.body_moments:
                Jb = model.tip_jacobian_body[0][:2]
                f = Jb.shape[1]
                body_cov = Jb @ self._prop.P[:f, :f] @ Jb.T
                body_mean = Jb @ self._prop.mean[:f]
        self._speed_at_last_estimate = speed
        return Estimate(stamp, pose.array, speed, accel, self._regime(speed, accel, stamp), pose.nominal_tip, moments,
                        pose.joint_positions, time.perf_counter() - t0, body_cov, body_mean)

    def _regime(self, speed: float, accel: float, stamp: float) -> str:
        if not self._wheeled:
            modulated = (self.spec.modulation if self._spatial else self.spec.base_excitation.modulation) is not None
            return "modulated" if modulated else "stationary"
        if abs(accel) > self.config.accel_threshold:
            return "accelerating"
        if abs(speed) <= self._rest_speed:
            return "at rest"
        return "stationary"


class _StationaryMemo(NamedTuple):
    """The stationary answer at one pose and speed (an arm at rest at a steady speed asks it again and again)."""

    model: object
    speed: float
    flat: np.ndarray  # TipMoments' vector at zero acceleration
    unit_mean: np.ndarray | None  # (3,) mean tip deflection per m/s^2 (wheeled)
    body_covariance: np.ndarray  # (2, 2) of the tip's (x, z), body measure
    unit_body_mean: np.ndarray | None  # (2,) its mean per m/s^2 (wheeled)


def _stationary_memo(spec, model, speed: float) -> _StationaryMemo:
    cov = stationary_covariance(model, speed)
    tip_cov = cov.tip_covariance_full[0]
    flat = TipMoments.from_parts(np.zeros(3), tip_cov, cov.tip_velocity_covariance_full[0],
                                 principal_axes(tip_cov[:2, :2])).flat
    if not spec.wheeled:
        return _StationaryMemo(model, speed, flat, None, cov.tip_covariance_body_full[0][:2, :2], None)
    # the mean deflection is linear in the acceleration: its value per m/s^2 is kept
    unit = static_mean_deflection(model, 1.0)[0]
    return _StationaryMemo(model, speed, flat, model.tip_jacobian[0] @ unit, cov.tip_covariance_body_full[0][:2, :2],
                           model.tip_jacobian_body[0][:2] @ unit)


def _first_set(*values):
    return next(value for value in values if value is not None)


def _moments_are_valid(moments: TipMoments) -> bool:
    """Finite, with positive semi-definite displacement and velocity covariances (to rounding).

    The rounding margin is relative to the largest variance of either: the
    projections round at the state covariance's scale, so a velocity block
    that is zero up to rounding may be "indefinite" on its own tiny scale.
    """
    cov = moments.covariance.ravel().tolist()
    vel = moments.velocity_covariance.ravel().tolist()
    if not math.isfinite(sum(cov) + sum(vel) + sum(moments.mean.tolist())):  # (a sum with a NaN or inf is not)
        return False
    scale = max(cov[0], cov[4], cov[8], vel[0], vel[4], vel[8])
    return _is_psd3(cov, scale) and _is_psd3(vel, scale)


def _is_psd3(c: list[float], scale: float, eps: float = 1e-9) -> bool:
    """Every principal minor of a symmetric 3x3 (row-major) >= 0, to a margin of ``eps * scale`` per variance."""
    a, b, d, e, f, i = c[0], c[1], c[2], c[4], c[5], c[8]
    if scale <= 0.0:
        return scale == 0.0 and not any(c)
    tol = eps * scale
    if min(a, e, i) < -tol:
        return False
    tol2 = tol * scale
    if a * e - b * b < -tol2 or a * i - d * d < -tol2 or e * i - f * f < -tol2:
        return False
    det = a * (e * i - f * f) - b * (b * i - f * d) + d * (b * f - e * d)
    return det >= -tol2 * scale
