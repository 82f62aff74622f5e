"""State-space form y' = A y + sum_w B_w nu_w of a linearised model.

State y = [q (f), qd (f), road heights (s)]: the free coordinates, their
rates, and one road-height shaping-filter state per suspension (MODEL.md
section 5). The suspension damper sees the road rate yd_s = -alpha |v| y_s +
nu_s, so the white innovation enters the body through c_s as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobman_ros.core.kernels.records import StateInputs

from . import kernels
from .builder import LinearModel
from mobman_ros.core.dynamics.linalg import expm
from mobman_ros.core.dynamics.excitation import road_noise_intensity


@dataclass(frozen=True)
class StateSpace:
    """Batched state-space matrices at one forward speed.

    Attributes
    ----------
    A : (P, N, N) state matrix.
    noise_inputs : (P, N, w) input columns of the white noises: the road
        innovations (one per suspension, leading wheel first as stored in the
        model) or the base accelerations (ax, az, a_th).
    accel_input : (P, N) input column of the deterministic forward acceleration.
    n_free : f, number of free coordinates.
    n_road : s, number of road states.
    """

    A: np.ndarray
    noise_inputs: np.ndarray
    accel_input: np.ndarray
    n_free: int
    n_road: int

    @property
    def n_state(self) -> int:
        """N = 2 f + s."""
        return 2 * self.n_free + self.n_road


def state_space_inputs(model: LinearModel, speed: float) -> tuple:
    """Arguments of :func:`kernels.state_matrices` after the matrices: road vectors, decay, base inputs, a_x input."""
    f = model.n_free
    spec = model.spec
    if spec.wheeled:
        return (model.road_stiffness_inputs, model.road_damping_inputs, spec.road.alpha * abs(float(speed)),
                np.zeros((model.n_poses, f, 0)), model.forward_accel_input)
    empty = np.zeros((0, f))
    return empty, empty, 0.0, np.ascontiguousarray(model.base_accel_inputs), model.forward_accel_input


def build_state_space(model: LinearModel, speed: float = 0.0) -> StateSpace:
    """Assemble A and the input columns at forward speed ``speed`` (m/s, signed)."""
    inputs = state_space_inputs(model, speed)
    A, B, accel = kernels.state_matrices(StateInputs(model.mass, model.stiffness, model.damping, *inputs))
    return StateSpace(A, B, accel, model.n_free, inputs[0].shape[0])


def noise_weights(model: LinearModel, speed: float) -> np.ndarray | None:
    """W with Q = B diag(W) B^T: the base intensities (non-wheeled) or the road's q (quarter car).

    None for the half car, whose Q also holds the wheelbase-delay terms.
    """
    spec = model.spec
    if not spec.wheeled:
        return np.array(spec.base_excitation.intensities)
    if spec.model == "quarter_car":
        return np.array([road_noise_intensity(spec.road, speed)])
    return None


def rest_state_map(model: LinearModel) -> np.ndarray:
    """Map C0 (N, s) from road heights to the state of a vehicle resting on them.

    The body sits statically on its springs (q = K^-1 sum f_d,s y_s), the arm
    carries no elastic deflection, nothing moves (MODEL.md 5.2).
    """
    spec = model.spec
    f = model.n_free
    s = len(spec.suspensions)
    C0 = np.zeros((2 * f + s, s))
    C0[:f, :] = np.linalg.solve(model.stiffness, model.road_stiffness_inputs.T)
    C0[2 * f:, :] = np.eye(s)
    return C0


def road_height_covariance(model: LinearModel) -> np.ndarray:
    """Stationary covariance (s, s) of the road heights under the wheels, m^2."""
    spec = model.spec
    road = spec.road
    if spec.model == "half_car":
        rho = np.exp(-road.alpha * spec.wheelbase)
        return road.variance * np.array([[1.0, rho], [rho, 1.0]])
    return np.array([[road.variance]])


def leading_order(speed: float, n_road: int) -> tuple[int, ...]:
    """Road-state indices (leading, trailing) for a direction of travel.

    Driving backward swaps which wheel leads (MODEL.md 5.1).
    """
    if n_road == 1:
        return (0,)
    return (0, 1) if speed >= 0.0 else (1, 0)


def noise_intensity(model: LinearModel, ss: StateSpace, speed: float,
                    delayed_gain: np.ndarray | None = None) -> np.ndarray:
    """(P, N, N) white-noise intensity Q of dP/dt = A P + P A^T + Q.

    * non-wheeled: B W B^T with W = diag(q_x, q_z, q_pitch);
    * quarter car: q B B^T, q = 2 alpha sigma2 |v|;
    * half car: q [B1 B1^T + B2 B2^T + X B2^T + B2 X^T], B1 the leading wheel.
      X = ``delayed_gain`` (P, N) is the state's correlation with the trailing
      wheel's innovation per unit intensity: expm(A tau) B1 in steady driving
      (:func:`steady_delayed_gain`), a step-wise value while the speed changes.
    """
    spec = model.spec
    B = ss.noise_inputs
    weights = noise_weights(model, speed)
    if weights is not None:
        return kernels.noise_covariance(B, weights)
    q = road_noise_intensity(spec.road, speed)
    if delayed_gain is None:
        raise ValueError("the half car needs the delayed gain X of its trailing wheel")
    lead, trail = leading_order(speed, 2)
    B1, B2 = B[:, :, lead], B[:, :, trail]
    X = np.broadcast_to(delayed_gain, B1.shape)

    def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a[:, :, None] * b[:, None, :]

    return q * (outer(B1, B1) + outer(B2, B2) + outer(X, B2) + outer(B2, X))


def steady_delayed_gain(model: LinearModel, ss: StateSpace, speed: float) -> np.ndarray:
    """(P, N) X = expm(A tau) B1, tau = L / |v|: the trailing wheel meets the road the leading wheel met tau ago."""
    lead, _ = leading_order(speed, 2)
    tau = model.spec.wheelbase / abs(speed)
    return (expm(ss.A * tau) @ ss.noise_inputs[:, :, lead, None])[..., 0]
