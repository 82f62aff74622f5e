"""The online estimator behind the ``tip_variance`` node and ``mobman-process``.

Inputs are plain values: a joint-state sample (stamp, names, positions), a
forward speed sample from odometry, optionally a forward acceleration
sample. Each accepted joint state yields one :class:`~.core.Estimate`: the
tip's nominal pose plus mean deflection, the covariances of its pose and
twist, and the principal variances and axes. Every model is a chain
(a planar model file's too: :func:`~mobman_ros.core.model.robot.as_chain`).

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
from dataclasses import dataclass, field
from typing import NamedTuple

from ..core.dynamics.excitation import REST_SPEED
from ..core.errors import CoreError
from ..core.model.robot import SpatialModelSpec, as_chain
from ..core.model.spec import ModelSpec
from .core import Estimate, EstimateCore

#: m/s and m/s^2: the input limits when neither the model file nor the settings give them
DEFAULT_MAX_SPEED = 30.0
DEFAULT_MAX_ACCEL = 20.0
#: rad: a joint position beyond this is no pose (an unset or corrupted value)
MAX_JOINT_POSITION = 1.0e4
#: s: an estimate's stamp (its joint state's, as float seconds) must convert back to builtin_interfaces/Time (int32
#: sec): at the top of the range float rounding lifts sec to 2^31, which no output message can carry
MAX_STAMP = 2.0 ** 31 - 1.0
#: why a joint state is ignored, not dropped: it carries none of the model's joints (another publisher's on a shared
#: /joint_states: the base's wheels, a gripper), so it is no fault of the input this model reads
OTHER_JOINTS = "none of the model's joints"
#: why a joint state that names only some of the model's joints, stamped before the last estimate, gives none: its
#: positions are merged into the next (two drivers' stamps interleave), so it is no fault either
MERGED_BEHIND = "part of the chain, behind the last estimate: merged into the next"
#: distinct JointState name lists whose mapping to the model's joints is kept (one per publisher)
NAME_LISTS = 16
#: consecutive stamps, each after the one before, that confirm an input's clock jumped back (simulated
#: time restarted, a bag looped): one stray stamp far ahead must not lock the input out for good
CLOCK_JUMP_CONFIRM = 5


class _NameMap(NamedTuple):
    """Where a JointState name list holds the model's joints."""

    size: int  # the names' count, which the positions must match
    slots: tuple[int, ...]  # per model joint, its index among the names; -1 where it is not named
    complete: bool  # every model joint named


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
    origin : (x, y, z) m of the model origin (vehicle CG, or mount point for the
        non-wheeled model) in the output frame.
    max_step : s; longer joint-state intervals are split into steps of at most this.
    pose_tolerance : rad; the model is rebuilt only when a joint moved more than
        this since the pose in use (encoder jitter would otherwise rebuild it on
        every message); 0 rebuilds on any change.
    speed_tolerance : m/s; the speed in use changes only when the odometry's differs from it by more than this
        (the noise of a wheel odometry at a steady speed would otherwise make a new state, far costlier than a held
        one, every message: docs/fast-paths.md); 0, the default, takes every speed as it is.
    max_speed : m/s; odometry beyond +-this is rejected (a driver's unit bug,
        a glitch), as the model's linearisation and road model mean nothing there.
        None: the model file's ``limits.max_speed``, else ``DEFAULT_MAX_SPEED``.
    max_accel : m/s^2; an acceleration sample, or a speed change implying one,
        beyond +-this is rejected. None: ``limits.max_accel``, else ``DEFAULT_MAX_ACCEL``.
    joint_prefix : what the joint states put before the model's joint names (a driver's ``tf_prefix``, one arm
        of several: ``left_shoulder_pan_joint``); "" by default.
    """

    mode: str = "transient"
    joint_timeout: float = 0.5
    odom_timeout: float = 0.5
    accel_time_constant: float = 0.1
    rest_speed: float = 0.01
    accel_threshold: float = 0.05
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_step: float = 0.05
    pose_tolerance: float = 1e-4
    speed_tolerance: float = 0.0
    max_speed: float | None = None
    max_accel: float | None = None
    joint_prefix: str = ""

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
        for name in ("accel_time_constant", "rest_speed", "accel_threshold", "pose_tolerance", "speed_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise EstimatorError(f"{name}: must be >= 0, got {value}")
        if len(self.origin) != 3 or not all(math.isfinite(v) for v in self.origin):
            raise EstimatorError(f"origin: must be three finite numbers [x, y, z], got {self.origin}")


@dataclass(frozen=True)
class Rejection:
    """An input not used and why: dropped (a fault), or ``ignored`` (not meant for this model: :data:`OTHER_JOINTS`)."""

    source: str  # "joint_states", "odometry", "accel"
    reason: str
    ignored: bool = False


@dataclass
class _Speed:
    stamp: float = math.nan
    speed: float = 0.0
    accel: float = 0.0
    accel_stamp: float = math.nan  # of an explicit acceleration sample


@dataclass
class Counters:
    """Accounting of every input: received = used + rejected + ignored, the last two by reason."""

    received: Counter = field(default_factory=Counter)
    used: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)  # (source, reason) -> count
    ignored: Counter = field(default_factory=Counter)  # (source, reason) -> count: inputs for no part of the model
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

    def __init__(self, spec: SpatialModelSpec | ModelSpec, config: EstimatorConfig | None = None) -> None:
        self.spec = spec = as_chain(spec)
        self.config = config or EstimatorConfig()
        self.config.validate()
        self.counters = Counters()
        self._speed = _Speed()
        self._core = EstimateCore(spec, self.config.origin, self.config.pose_tolerance,
                                  self.config.mode == "stationary", speed_tolerance=self.config.speed_tolerance)
        self.last_estimate: Estimate | None = None
        # the model's joints as the joint states name them
        self._joint_names = [self.config.joint_prefix + name for name in spec.joint_names]
        self._joint_set = frozenset(self._joint_names)
        # per name list (a publisher's), where it holds the model's joints; the last one's tuple, for a decoder
        # that hands the same one on
        self._name_maps: dict[tuple, _NameMap | str] = {}
        self._last_names: tuple | None = None
        self._last_map: _NameMap | str | None = None
        # every model joint's last position and its stamp (a chain split across drivers is merged from them)
        self._held: list[float] = [math.nan] * len(self._joint_names)
        self._held_at: list[float] = [-math.inf] * len(self._joint_names)
        # read on every update: kept as plain attributes (spec.wheeled is a property)
        self._wheeled = spec.wheeled
        self._modulated = spec.modulation is not None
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
        self._core.warm_up()
        return time.perf_counter() - t0

    # -- inputs ------------------------------------------------------------
    def _reject(self, source: str, reason: str) -> Rejection:
        self.counters.rejected[(source, reason)] += 1
        return Rejection(source, reason)

    def on_skipped_joint_state(self, names, reason: str, stamp: float = math.nan, positions=()) -> Rejection:
        """Count a joint state never given to the estimator (the node was behind): ignored when it names none of
        the model's joints, else dropped for ``reason``. Its positions (given its ``stamp``) still count for the
        joints it names, so that a chain split across drivers keeps the skipped driver's latest."""
        self.counters.received["joint_states"] += 1
        if self.other_joints(names):
            return self._ignore("joint_states", OTHER_JOINTS)
        if positions:
            self._joint_angles(names, positions, stamp)
        return self._reject("joint_states", reason)

    def prefix_in(self, names) -> str | None:
        """The prefix that makes the joint-state ``names`` hold every model joint (a driver's tf_prefix the
        configuration lacks), or None: what the node's WARN suggests for ``joint_prefix``."""
        model = self.spec.joint_names
        if not model:
            return None
        present = {str(name) for name in names}  # (a set: a message of any number of names is one pass)
        for name in present:
            if name.endswith(model[0]) and name != self.config.joint_prefix + model[0]:
                prefix = name[:len(name) - len(model[0])]
                if all(prefix + joint in present for joint in model):
                    return prefix
        return None

    def other_joints(self, names) -> bool:
        """Whether a JointState's names hold none of the model's joints (another publisher's): what
        :meth:`on_joint_state` ignores, whatever else the message holds."""
        return self._joint_set.isdisjoint(names)

    def _ignore(self, source: str, reason: str) -> Rejection:
        self.counters.ignored[(source, reason)] += 1
        return Rejection(source, reason, ignored=True)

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

    def _name_map(self, names: tuple) -> _NameMap | str:
        """Where a name list holds the model's joints, or why it cannot be used."""
        if self.other_joints(names):
            return OTHER_JOINTS
        index: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in index:
                return f"duplicated joint name {name!r}"
            index[name] = i
        slots = tuple(index.get(joint, -1) for joint in self._joint_names)
        return _NameMap(len(names), slots, -1 not in slots)

    def _joint_angles(self, names, positions, stamp: float) -> tuple[list[float] | str, bool]:
        """The model joints' positions (rad) from a JointState, or the reason they are unusable
        (:data:`OTHER_JOINTS`: none of the model's joints is named, whatever the arrays hold; a wheel driver's may
        carry velocities only); and whether the joint state named only some of them.

        A chain split across drivers: the joints a joint state does not name take their last positions, each
        named within ``joint_timeout`` of ``stamp`` (else the joint is missing), as robot_state_publisher merges
        them.
        """
        if names is self._last_names:
            name_map = self._last_map  # the very tuple mapped last time: nothing can have changed
        else:
            key = names if type(names) is tuple else tuple(names)
            name_map = self._name_maps.get(key)
            if name_map is None:
                if len(self._name_maps) >= NAME_LISTS:  # a publisher that changes its names every time
                    self._name_maps.clear()
                name_map = self._name_maps[key] = self._name_map(key)
            self._last_names, self._last_map = (names, name_map) if type(names) is tuple else (None, None)
        if type(name_map) is str:
            return name_map, False
        if len(positions) != name_map.size:
            return f"{name_map.size} names but {len(positions)} positions", False
        theta = []
        for joint, slot in zip(self._joint_names, name_map.slots):
            if slot < 0:
                theta.append(math.nan)
                continue
            value = float(positions[slot])
            if not math.isfinite(value):
                return f"non-finite position of {joint!r}", False
            if abs(value) > MAX_JOINT_POSITION:
                return f"position of {joint!r} beyond +-{MAX_JOINT_POSITION:g} rad", False
            theta.append(value)
        fault = _stamp_fault(stamp)  # (a stamp no estimate can carry must not age the other drivers' joints)
        if name_map.complete:
            if fault is None:
                self._held, self._held_at = theta, [stamp] * len(theta)
            return theta, False
        if fault is not None:
            return fault, True
        held, held_at = list(self._held), list(self._held_at)  # (new lists: the core may keep the last pose)
        for j, slot in enumerate(name_map.slots):
            if slot >= 0:
                held[j], held_at[j] = theta[j], stamp
        self._held, self._held_at = held, held_at
        for joint, at in zip(self._joint_names, held_at):
            if not abs(stamp - at) <= self.config.joint_timeout:
                return f"missing joint {joint!r}", True
        return held, True

    def on_joint_state(self, stamp: float, names, positions) -> Estimate | Rejection:
        """Advance to ``stamp`` with the pose of this joint state; return the estimate.

        Never raises on input: whatever cannot be used, the core's failures on
        it included, comes back as a counted :class:`Rejection`.
        """
        t0 = time.perf_counter()
        self.counters.received["joint_states"] += 1
        # first: another publisher's joint states are no fault of ours
        theta, partial = self._joint_angles(names, positions, stamp)
        if isinstance(theta, str):
            return (self._ignore if theta == OTHER_JOINTS else self._reject)("joint_states", theta)
        fault = _stamp_fault(stamp)
        if fault is not None:
            return self._reject("joint_states", fault)
        order = self._joint_order.check(stamp)
        if order == "behind":
            if partial:
                return self._ignore("joint_states", MERGED_BEHIND)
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
        if not estimate.is_valid():
            self._restart()
            return self._reject("joint_states", "model: non-finite or indefinite covariance")
        self._joint_order.last = stamp
        self.counters.used["joint_states"] += 1
        self.counters.published += 1
        self.last_estimate = estimate
        return estimate

    def _restart(self) -> None:
        """Forget the propagated state: the next joint state initialises afresh."""
        if self._core.propagating:
            self.counters.reinitialisations += 1
        self._core.restart()
        self._joint_order.last = None

    # -- core ------------------------------------------------------------------
    def _update(self, stamp: float, theta: list[float], speed: float, accel: float, t0: float) -> Estimate:
        last = self._joint_order.last
        gap = None if last is None or stamp - last > self.config.joint_timeout else stamp - last
        if gap is None and self._core.propagating:
            self.counters.reinitialisations += 1
        return self._core.update(stamp, gap, theta, speed, accel, self.config.max_step,
                                 self._regime(speed, accel, stamp), t0)

    def _regime(self, speed: float, accel: float, stamp: float) -> str:
        if not self._wheeled:
            return "modulated" if self._modulated else "stationary"
        if abs(accel) > self.config.accel_threshold:
            return "accelerating"
        if abs(speed) <= self._rest_speed:
            return "at rest"
        return "stationary"


def _stamp_fault(stamp: float) -> str | None:
    """Why a joint state's stamp is unusable, or None."""
    if not math.isfinite(stamp):
        return "non-finite stamp"
    if not -MAX_STAMP <= stamp < MAX_STAMP:
        return "stamp beyond builtin_interfaces/Time"
    return None


def _first_set(*values):
    return next(value for value in values if value is not None)
