"""Stationary covariance of joints and tip (MODEL.md 5.1), batched over poses.

The state covariance solves A P + P A^T + Q = 0. Tip covariances follow from
the tip Jacobians: R_xx = J R_qq J^T (velocities likewise). At v = 0 the road
does not excite the vehicle: the answer is the vehicle resting on a random
road (finite, the v -> 0+ limit), never a singular solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernels
from .kernels import ANGLE, COVARIANCE, FINITE, MAJOR, MEAN, MINOR, VELOCITY_COVARIANCE
from .builder import LinearModel
from mobman_ros.core.errors import ModelSpecError, NoStationaryCovarianceError, NumericalError
from mobman_ros.core.dynamics.excitation import REST_SPEED
from mobman_ros.core.dynamics.linalg import SINGULAR_LYAPUNOV, check_hurwitz, damping_is_definite
from .kernels import solve_lyapunov_batched
from mobman_ros.core.dynamics.principal import PrincipalAxes, principal_axes
from .statespace import (build_state_space, noise_intensity, noise_weights, rest_state_map, road_height_covariance,
                         state_space_inputs, steady_delayed_gain)


@dataclass(frozen=True)
class CovarianceResult:
    """Covariances of the free coordinates and of the tip, for a batch of poses.

    Attributes
    ----------
    coordinates : names of the free coordinates.
    state_covariance : (P, N, N) covariance of [q, qd, road].
    joint_covariance : (P, f, f) of q (m^2, m rad, rad^2).
    joint_velocity_covariance : (P, f, f) of qd.
    tip_covariance_full : (P, 3, 3) of tip (x, z, planar angle), level measure
        (wheeled) or base frame (non-wheeled).
    tip_velocity_covariance_full : (P, 3, 3) of the tip rates.
    tip_covariance_body_full, tip_velocity_covariance_body_full : (P, 3, 3),
        the body measure (deflection relative to the vehicle body).
    """

    coordinates: tuple[str, ...]
    state_covariance: np.ndarray
    joint_covariance: np.ndarray
    joint_velocity_covariance: np.ndarray
    tip_covariance_full: np.ndarray
    tip_velocity_covariance_full: np.ndarray
    tip_covariance_body_full: np.ndarray
    tip_velocity_covariance_body_full: np.ndarray

    @property
    def tip_covariance(self) -> np.ndarray:
        """(P, 2, 2) tip displacement covariance in (x, z), m^2."""
        return self.tip_covariance_full[:, :2, :2]

    @property
    def tip_velocity_covariance(self) -> np.ndarray:
        """(P, 2, 2) tip velocity covariance in (x, z), m^2/s^2."""
        return self.tip_velocity_covariance_full[:, :2, :2]

    @property
    def tip_covariance_body(self) -> np.ndarray:
        """(P, 2, 2) body-measure tip displacement covariance, m^2."""
        return self.tip_covariance_body_full[:, :2, :2]

    @property
    def principal(self) -> PrincipalAxes:
        """Principal variances and direction of the tip displacement."""
        return principal_axes(self.tip_covariance)

    @property
    def principal_body(self) -> PrincipalAxes:
        """Principal variances and direction of the body-measure tip displacement."""
        return principal_axes(self.tip_covariance_body)


class TipMoments:
    """Mean and covariances of the tip at one pose and time (read-only by convention).

    A view of one flat vector as the compiled step writes it (``flat``, its
    layout in :mod:`~mobman_ros.core.kernels.moments`); one is made per
    estimator update, and the fields are read far less often than that.

    Attributes
    ----------
    flat : (25,) the vector.
    mean : (3,) mean tip (x, z, planar angle) deflection, m / rad.
    covariance : (3, 3) of the tip displacement (x, z, angle).
    velocity_covariance : (3, 3) of the tip rates.
    principal_variances : (2,) [major, minor] of the (x, z) block of ``covariance``, m^2.
    major_axis_angle : rad from +x toward +z.
    """

    __slots__ = ("flat",)

    def __init__(self, flat: np.ndarray) -> None:
        self.flat = flat

    @classmethod
    def from_flat(cls, flat: np.ndarray) -> "TipMoments":
        """From the output of ``kernels.tip_moments`` (a view of it).

        Raises
        ------
        NumericalError
            If the covariance was not finite.
        """
        if flat[FINITE] != 1.0:
            raise NumericalError("covariance contains non-finite values")
        return cls(flat)

    @classmethod
    def from_parts(cls, mean: np.ndarray, covariance: np.ndarray, velocity_covariance: np.ndarray,
                   principal: PrincipalAxes) -> "TipMoments":
        """From the mean (3,), the two (3, 3) covariances and the principal axes of the (x, z) block."""
        flat = np.empty(kernels.TIP_MOMENTS_SIZE)
        flat[MEAN:MEAN + 3] = mean
        flat[COVARIANCE:COVARIANCE + 9] = np.asarray(covariance).ravel()
        flat[VELOCITY_COVARIANCE:VELOCITY_COVARIANCE + 9] = np.asarray(velocity_covariance).ravel()
        flat[MAJOR], flat[MINOR] = principal.variances
        flat[ANGLE] = principal.major_axis_angle
        flat[FINITE] = 1.0 if np.isfinite(flat[:FINITE]).all() else 0.0
        return cls(flat)

    @property
    def mean(self) -> np.ndarray:
        return self.flat[MEAN:MEAN + 3]

    @property
    def covariance(self) -> np.ndarray:
        return self.flat[COVARIANCE:COVARIANCE + 9].reshape(3, 3)

    @property
    def velocity_covariance(self) -> np.ndarray:
        return self.flat[VELOCITY_COVARIANCE:VELOCITY_COVARIANCE + 9].reshape(3, 3)

    @property
    def principal_variances(self) -> np.ndarray:
        return self.flat[MAJOR:MINOR + 1]

    @property
    def major_axis_angle(self) -> float:
        return float(self.flat[ANGLE])


def tip_moments(model: LinearModel, P: np.ndarray, mean: np.ndarray) -> TipMoments:
    """Tip moments of a single-pose ``model`` from its (N, N) state covariance and (N,) state mean.

    One compiled call (the per-update path of the estimator); the same
    projection as :func:`result_from_state_covariance`.

    Raises
    ------
    NumericalError
        If the covariance is not finite.
    """
    return TipMoments.from_flat(kernels.tip_moments(P, mean, model.tip_jacobian[0]))


def result_from_state_covariance(model: LinearModel, P: np.ndarray) -> CovarianceResult:
    """Project a (P, N, N) state covariance onto joints and tip."""
    # J R J^T, symmetric, variances clipped at 0
    return CovarianceResult(model.coordinates, P,
                            *kernels.project_state(P, model.n_free, model.tip_jacobian, model.tip_jacobian_body))


def rest_state_covariance(model: LinearModel) -> np.ndarray:
    """(P, N, N) state covariance of a wheeled vehicle at rest on the road."""
    C0 = rest_state_map(model)
    R = road_height_covariance(model)
    P0 = C0 @ R @ C0.T
    return np.broadcast_to(P0, (model.n_poses,) + P0.shape).copy()


def stationary_covariance(model: LinearModel, speed: float = 0.0) -> CovarianceResult:
    """Stationary covariance at every pose of ``model``.

    Parameters
    ----------
    model
        Linearised model (any kind, batch of poses).
    speed
        Forward speed, m/s (wheeled models; ignored by the non-wheeled one).
        At ``|speed| <= REST_SPEED`` a wheeled vehicle is at rest.

    Raises
    ------
    NoStationaryCovarianceError
        If a mode is undamped or unstable while excited.
    """
    spec = model.spec
    speed = float(speed)
    if not math.isfinite(speed):
        raise ModelSpecError("speed", f"must be finite, got {speed}")
    if spec.wheeled and abs(speed) <= REST_SPEED:
        return result_from_state_covariance(model, rest_state_covariance(model))
    weights = noise_weights(model, speed)
    if weights is not None and not weights.any():  # nothing excites the arm (a quiet base)
        n_state = 2 * model.n_free + len(spec.suspensions)
        return result_from_state_covariance(model, np.zeros((model.n_poses, n_state, n_state)))
    if weights is not None and damping_is_definite(model.damping):
        # the common case in one compiled call: every mode damped, Q = B diag(W) B^T
        try:
            blocks = kernels.stationary_solution(model.mass, model.stiffness, model.damping,
                                                 *state_space_inputs(model, speed), weights,
                                                 model.tip_jacobian, model.tip_jacobian_body)
        except np.linalg.LinAlgError as err:
            raise NoStationaryCovarianceError(SINGULAR_LYAPUNOV) from err
        return CovarianceResult(model.coordinates, *blocks)
    ss = build_state_space(model, speed)
    gain = steady_delayed_gain(model, ss, speed) if spec.model == "half_car" else None
    Q = noise_intensity(model, ss, speed, gain)
    if not damping_is_definite(model.damping):
        # some coordinate is undamped: only the eigenvalues can tell whether coupling damps every mode
        check_hurwitz(ss.A, f"model {spec.name or spec.model!r}")
    return result_from_state_covariance(model, solve_lyapunov_batched(ss.A, Q))  # exactly symmetric


def static_mean_deflection(model: LinearModel, forward_accel: float) -> np.ndarray:
    """(P, f) steady mean deflection of the free coordinates under constant a_x.

    The solution of K q = f_ax a_x (the transient mean converges to it).
    """
    return np.linalg.solve(model.stiffness, (model.forward_accel_input * forward_accel).T).T


def mean_tip_deflection(model: LinearModel, mean_q: np.ndarray) -> np.ndarray:
    """(P, 3) mean tip (x, z, angle) deflection for a mean of the free coordinates."""
    return np.einsum("pij,pj->pi", model.tip_jacobian, np.atleast_2d(mean_q))
