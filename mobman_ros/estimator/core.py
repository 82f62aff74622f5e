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

from ..core.dynamics.linalg import semidefinite
from ..core.dynamics.principal import SpatialPrincipalAxes, principal_axes_3d
from ..core.dynamics.spatial import (SpatialCovariance, SpatialLinearModel, build_spatial_model, spatial_mean_deflection,
                            spatial_stationary_covariance)
from ..core.dynamics.spatial_transient import SpatialTransientPropagator
from .pose import major_and_mean, pose_moved


@dataclass(slots=True)
class Estimate:
    """One output of the estimator, for the joint state stamped ``stamp``; read-only by convention.

    Frames: the vehicle frame (x forward, y left, z up, origin at the body's CG) of a wheeled model, the
    chain root's of a shaken base, shifted by the estimator's ``origin``. A planar model's chain lies in the x-z
    plane: its y, rot x and rot z rows and columns are zero (MODEL.md section 2).

    Attributes
    ----------
    stamp : s.
    theta : (n,) joint positions, rad (the JointState's).
    speed, accel : m/s and m/s^2 used.
    regime : "at rest", "stationary", "accelerating".
    nominal_tip : (4, 4) the undeflected tip frame.
    mean : (6,) mean tip [displacement m; rotation rad] deflection.
    pose_covariance : (6, 6) of [x, y, z, rot x, rot y, rot z] (ROS order), level measure.
    twist_covariance : (6, 6) of the tip's [linear; angular] velocity.
    pose_covariance_body : (6, 6) relative to the vehicle body.
    body_mean : (3,) mean tip displacement relative to the vehicle body, m.
    principal : principal variances (major, middle, minor) and axes of the position block.
    joint_positions : (n + 1, 3) joint origins and the tip.
    update_seconds : wall time of the update.
    """

    stamp: float
    theta: np.ndarray
    speed: float
    accel: float
    regime: str
    nominal_tip: np.ndarray
    mean: np.ndarray
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray
    pose_covariance_body: np.ndarray
    body_mean: np.ndarray
    principal: SpatialPrincipalAxes
    joint_positions: np.ndarray
    update_seconds: float

    @property
    def tip_position(self) -> np.ndarray:
        """(3,) nominal tip plus mean deflection, m."""
        return self.nominal_tip[:3, 3] + self.mean[:3]

    @property
    def principal_variances(self) -> np.ndarray:
        return self.principal.variances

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
        return replace(self, pose_covariance=self.pose_covariance * ratio,
                       twist_covariance=self.twist_covariance * ratio,
                       pose_covariance_body=self.pose_covariance_body * ratio,
                       principal=SpatialPrincipalAxes(self.principal.variances * ratio, self.principal.axes))

    def deflection(self, measure: str) -> tuple[float, float]:
        """(sigma_major, |mean|) of the tip position in ``measure`` (core.analysis.decisions.MEASURES): m, or m/s and 0
        for the velocity."""
        if measure == "level":
            return math.sqrt(float(self.principal.variances[0])), float(np.linalg.norm(self.mean[:3]))
        if measure == "velocity":
            return major_and_mean(self.twist_covariance[:3, :3], None)
        return major_and_mean(self.pose_covariance_body[:3, :3], self.body_mean)

    def is_valid(self) -> bool:
        """Finite, every covariance positive semi-definite to rounding (a margin of 1e-9 of its largest variance)."""
        # (together: both are projections of one state covariance and round at its scale)
        return semidefinite(self.pose_covariance, self.twist_covariance) and bool(np.isfinite(self.mean).all())


@dataclass(frozen=True)
class _Pose:
    angles: list[float]
    array: np.ndarray
    model: SpatialLinearModel
    nominal_tip: np.ndarray
    joint_positions: np.ndarray


class EstimateCore:
    """Pose, stationary solution and transient propagation of one chain model (no input handling)."""

    def __init__(self, spec, origin=(0.0, 0.0, 0.0), pose_tolerance: float = 1e-4, stationary: bool = False) -> None:
        self.spec = spec
        self._origin = np.asarray(origin, dtype=float)
        self._tolerance = pose_tolerance
        self._stationary_mode = stationary
        self._pose: _Pose | None = None
        self._prop: SpatialTransientPropagator | None = None
        self._last_speed = 0.0
        self._stationary: _Stationary | None = None

    def warm_up(self) -> None:
        """Throwaway updates of each kind, on a core of their own (loads or compiles every kernel an update uses,
        checks included: the first one loaded from numba's cache takes ~10 ms). The second at a moved pose, whose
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
        pose = self._pose_in_use(theta)
        model = pose.model
        if self._stationary_mode:
            last = self._stationary
            if last is None or last.model is not model or last.speed != speed:
                last = self._stationary = _stationary(self.spec, model, speed)
            cov, principal = last.covariance, last.principal
            mean, body_mean = last.unit_mean * accel, last.unit_body_mean * accel
        else:
            if self._prop is None or gap is None:
                self._prop = SpatialTransientPropagator(self.spec)
                self._prop.initialize(pose.array, speed, forward_accel=accel, model=model)
            else:
                step_speed = 0.5 * (speed + self._last_speed)  # the mean of the speeds at the step's ends
                n_sub = 1 if gap <= max_step else math.ceil(gap / max_step - 1e-9)
                for _ in range(n_sub):
                    self._prop.step(gap / n_sub, pose.array, step_speed, accel, model=model)
            cov = self._prop.result()
            principal = principal_axes_3d(cov.tip_pose_covariance[:3, :3])
            mean_q = self._prop.mean[:model.n_free]
            mean, body_mean = model.tip_jacobian @ mean_q, model.tip_jacobian_body[:3] @ mean_q
        self._last_speed = speed
        return Estimate(stamp, pose.array, speed, accel, regime, pose.nominal_tip, mean, cov.tip_pose_covariance,
                               cov.tip_twist_covariance, cov.tip_pose_covariance_body, body_mean, principal,
                               pose.joint_positions, time.perf_counter() - t0)


class _Stationary(NamedTuple):
    """The last stationary solution and what follows from it alone: an arm at rest at a steady speed asks for it
    again and again (its gain on the held arm's update: docs/performance.md)."""

    model: SpatialLinearModel
    speed: float
    covariance: SpatialCovariance
    principal: SpatialPrincipalAxes
    unit_mean: np.ndarray  # (6,) the mean tip deflection per m/s^2 of forward acceleration (linear in it)
    unit_body_mean: np.ndarray  # (3,) the same relative to the body


def _stationary(spec, model: SpatialLinearModel, speed: float) -> _Stationary:
    cov = spatial_stationary_covariance(spec, model.theta, speed, model=model)
    unit = spatial_mean_deflection(model, 1.0) if spec.wheeled else np.zeros(model.n_free)
    return _Stationary(model, speed, cov, principal_axes_3d(cov.tip_pose_covariance[:3, :3]), model.tip_jacobian @ unit,
                       model.tip_jacobian_body[:3] @ unit)
