"""The estimator's computation: poses, covariances, one estimate per joint state.

:class:`~mobman_ros.estimator.online.TipVarianceEstimator` handles the
inputs (ranges, stamps, odometry, accounting); it hands the pose, speed and
acceleration of each accepted joint state to :class:`EstimateCore`, which
answers with an :class:`Estimate`: the stationary solution at the pose and
speed, or the transient propagator stepped from the last joint state.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..core import kernels
from ..core.dynamics.principal import SpatialPrincipalAxes
from ..core.dynamics.spatial import (SpatialLinearModel, build_spatial_model, spatial_mean_deflection,
                                     stationary_state_covariance)
from ..core.kernels import moments as M
from ..core.dynamics.spatial_transient import SpatialTransientPropagator
from .pose import major_and_mean, pose_moved


@dataclass(slots=True)
class Estimate:
    """One output of the estimator, for the joint state stamped ``stamp``; read-only by convention.

    Frames: the vehicle frame (x forward, y left, z up, origin at the body's CG) of a wheeled model, the
    chain root's of a shaken base, shifted by the estimator's ``origin``. A planar model's chain lies in the x-z
    plane: its y, rot x and rot z rows and columns are zero (MODEL.md section 2).

    The tip's moments stay in the one flat vector the compiled projection writes (``moments``, the layout of
    :mod:`mobman_ros.core.kernels.moments`); the properties read it.

    Attributes
    ----------
    stamp : s.
    theta : (n,) joint positions, rad (the JointState's).
    speed, accel : m/s and m/s^2 used.
    regime : "at rest", "stationary", "accelerating".
    nominal_tip : (4, 4) the undeflected tip frame.
    moments : (TIP_MOMENTS_SIZE,) the tip's covariances, mean deflection and principal axes.
    joint_positions : (n + 1, 3) joint origins and the tip.
    update_seconds : wall time of the update.
    mean : (6,) mean tip [displacement m; rotation rad] deflection.
    pose_covariance : (6, 6) of [x, y, z, rot x, rot y, rot z] (ROS order), level measure.
    twist_covariance : (6, 6) of the tip's [linear; angular] velocity.
    pose_covariance_body : (6, 6) relative to the vehicle body.
    body_mean : (3,) mean tip displacement relative to the vehicle body, m.
    principal : principal variances (major, middle, minor) and axes of the position block.
    """

    stamp: float
    theta: np.ndarray
    speed: float
    accel: float
    regime: str
    nominal_tip: np.ndarray
    moments: np.ndarray
    joint_positions: np.ndarray
    update_seconds: float

    @property
    def mean(self) -> np.ndarray:
        return self.moments[M.MEAN:M.MEAN + 6]

    @property
    def body_mean(self) -> np.ndarray:
        return self.moments[M.BODY_MEAN:M.BODY_MEAN + 3]

    @property
    def pose_covariance(self) -> np.ndarray:
        return self.moments[M.POSE:M.POSE + 36].reshape(6, 6)

    @property
    def twist_covariance(self) -> np.ndarray:
        return self.moments[M.TWIST:M.TWIST + 36].reshape(6, 6)

    @property
    def pose_covariance_body(self) -> np.ndarray:
        return self.moments[M.POSE_BODY:M.POSE_BODY + 36].reshape(6, 6)

    @property
    def principal(self) -> SpatialPrincipalAxes:
        return SpatialPrincipalAxes(self.principal_variances, self.moments[M.AXES:M.AXES + 9].reshape(3, 3))

    @property
    def principal_variances(self) -> np.ndarray:
        return self.moments[M.VARIANCES:M.VARIANCES + 3]

    @property
    def tip_position(self) -> np.ndarray:
        """(3,) nominal tip plus mean deflection, m."""
        return self.nominal_tip[:3, 3] + self.mean[:3]

    @property
    def tip_covariance(self) -> np.ndarray:
        """(3, 3) of the tip position (x, y, z), m^2."""
        return self.pose_covariance[:3, :3]

    @property
    def tip_velocity_covariance(self) -> np.ndarray:
        """(3, 3) of the tip's linear velocity, m^2/s^2."""
        return self.twist_covariance[:3, :3]

    def scaled(self, ratio: float) -> "Estimate":
        """This estimate for an excitation ``ratio`` times the model's: every covariance scales with it (they are
        linear in the excitation's intensity), the mean deflection does not."""
        moments = self.moments.copy()
        for start, size in ((M.POSE, 36), (M.TWIST, 36), (M.POSE_BODY, 36), (M.VARIANCES, 3)):
            moments[start:start + size] *= ratio
        return replace(self, moments=moments)

    def deflection(self, measure: str) -> tuple[float, float]:
        """(sigma_major, |mean|) of the tip position in ``measure`` (core.analysis.decisions.MEASURES): m, or m/s and 0
        for the velocity."""
        if measure == "level":
            return math.sqrt(float(self.moments[M.VARIANCES])), float(np.linalg.norm(self.mean[:3]))
        if measure == "velocity":
            return major_and_mean(self.twist_covariance[:3, :3], None)
        return major_and_mean(self.pose_covariance_body[:3, :3], self.body_mean)

    def is_valid(self) -> bool:
        """Finite, the pose and twist covariances positive semi-definite to rounding (a margin of
        ``SEMIDEFINITE_MARGIN`` of their largest variance)."""
        return self.moments[M.VALID] == 1.0


@dataclass(frozen=True)
class _Pose:
    angles: list[float]
    array: np.ndarray
    model: SpatialLinearModel
    nominal_tip: np.ndarray
    joint_positions: np.ndarray


class EstimateCore:
    """Pose, stationary solution and transient propagation of one chain model (no input handling)."""

    def __init__(self, spec, origin=(0.0, 0.0, 0.0), pose_tolerance: float = 1e-4, stationary: bool = False, *,
                 speed_tolerance: float = 0.0) -> None:
        self.spec = spec
        self._origin = np.asarray(origin, dtype=float)
        self._tolerance = pose_tolerance
        self._speed_tolerance = speed_tolerance
        self._speed_in_use = math.nan
        self._stationary_mode = stationary
        self._pose: _Pose | None = None
        self._prop: SpatialTransientPropagator | None = None
        self._last_speed = 0.0
        self._stationary: _Stationary | None = None
        self._propagated: _Propagated | None = None

    def warm_up(self) -> None:
        """Throwaway updates of each kind, on a core of their own (loads or compiles every kernel an update uses,
        checks included: the first call of each loads it from numba's cache). The second at a moved pose, whose
        modes are refined from the first's."""
        n = self.spec.n_links
        for speed in (0.0, 1.0):
            core = EstimateCore(self.spec, stationary=self._stationary_mode)
            for stamp, gap in ((0.0, None), (0.01, 0.01)):
                core.update(stamp, gap, [0.1 * stamp] * n, speed + stamp, 0.5, 0.01, "warm-up",
                            time.perf_counter()).is_valid()

    def restart(self) -> None:
        """Forget the propagated state."""
        self._prop = None
        self._speed_in_use = math.nan

    @property
    def propagating(self) -> bool:
        return self._prop is not None

    def _pose_in_use(self, theta: list[float]) -> _Pose:
        pose = self._pose
        if pose is not None and not pose_moved(theta, pose.angles, self._tolerance):
            return pose
        arr = np.array(theta)
        model = build_spatial_model(self.spec, arr, near=None if pose is None else pose.model)
        tip = model.tip_pose.copy()
        tip[:3, 3] += self._origin
        pose = self._pose = _Pose(theta, arr, model, tip, model.joint_positions + self._origin)
        return pose

    def update(self, stamp: float, gap: float | None, theta: list[float], speed: float, accel: float,
               max_step: float, regime: str, t0: float) -> Estimate:
        """The estimate at ``stamp``; ``gap`` s since the last one answered (None: initialise)."""
        if not abs(speed - self._speed_in_use) <= self._speed_tolerance:  # (NaN: none in use yet)
            self._speed_in_use = speed
        speed = self._speed_in_use
        pose = self._pose_in_use(theta)
        model = pose.model
        if self._stationary_mode:
            last = self._stationary
            if last is None or last.model is not model or last.speed != speed:
                last = self._stationary = _stationary(self.spec, model, speed)
            moments = last.moments.copy()
            moments[M.MEAN:M.MEAN + 6] = last.unit_mean * accel
            moments[M.BODY_MEAN:M.BODY_MEAN + 3] = last.unit_body_mean * accel
        else:
            if self._prop is None or gap is None:
                self._prop = SpatialTransientPropagator(self.spec)
                self._prop.initialize(pose.array, speed, forward_accel=accel, model=model)
            else:
                step_speed = 0.5 * (speed + self._last_speed)  # the mean of the speeds at the step's ends
                n_sub = 1 if gap <= max_step else math.ceil(gap / max_step - 1e-9)
                for _ in range(n_sub):
                    self._prop.step(gap / n_sub, pose.array, step_speed, accel, model=model)
            P, mean = self._prop.P, self._prop.mean
            last = self._propagated
            if last is None or last.P is not P or last.mean is not mean or last.model is not model:
                # (else a step left P and mean where they were: a stationary start held)
                moments = np.empty(M.TIP_MOMENTS_SIZE)
                kernels.tip_moments(P, mean, model.tip_jacobian, model.tip_jacobian_body, moments)
                last = self._propagated = _Propagated(P, mean, model, moments)
            moments = last.moments.copy()
        self._last_speed = speed
        return Estimate(stamp, pose.array, speed, accel, regime, pose.nominal_tip, moments, pose.joint_positions,
                        time.perf_counter() - t0)


class _Propagated(NamedTuple):
    """The propagator's last P and mean (the arrays themselves: a step that changes them makes new ones) and the
    tip's moments from them."""

    P: np.ndarray
    mean: np.ndarray
    model: SpatialLinearModel
    moments: np.ndarray


class _Stationary(NamedTuple):
    """The last stationary solution and what follows from it alone: an arm at rest at a steady speed asks for it
    again and again."""

    model: SpatialLinearModel
    speed: float
    moments: np.ndarray  # the tip's moments at zero acceleration
    unit_mean: np.ndarray  # (6,) the mean tip deflection per m/s^2 of forward acceleration (linear in it)
    unit_body_mean: np.ndarray  # (3,) the same relative to the body


def _stationary(spec, model: SpatialLinearModel, speed: float) -> _Stationary:
    P = stationary_state_covariance(model, speed)
    moments = np.empty(M.TIP_MOMENTS_SIZE)
    kernels.tip_moments(P, np.zeros(P.shape[0]), model.tip_jacobian, model.tip_jacobian_body, moments)
    unit = spatial_mean_deflection(model, 1.0) if spec.wheeled else np.zeros(model.n_free)
    return _Stationary(model, speed, moments, model.tip_jacobian @ unit, model.tip_jacobian_body[:3] @ unit)
