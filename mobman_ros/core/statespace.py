"""State-space form y' = A y + sum_w B_w nu_w of a linearised model.

State y = [q (f), qd (f), road heights (s)]: the free coordinates, their
rates, and one road-height shaping-filter state per suspension (MODEL.md
section 5). The suspension damper sees the road rate yd_s = -alpha |v| y_s +
nu_s, so the white innovation enters the body through c_s as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .builder import LinearModel
from .excitation import road_noise_intensity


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


def build_state_space(model: LinearModel, speed: float = 0.0) -> StateSpace:
    """Assemble A and the input columns at forward speed ``speed`` (m/s, signed)."""
    P, f = model.n_poses, model.n_free
    spec = model.spec
    s = len(spec.suspensions)
    N = 2 * f + s
    Dinv = np.linalg.inv(model.mass)
    A = np.zeros((P, N, N))
    A[:, :f, f:2 * f] = np.eye(f)
    A[:, f:2 * f, :f] = -Dinv @ model.stiffness
    A[:, f:2 * f, f:2 * f] = -Dinv @ model.damping
    if spec.wheeled:
        decay = spec.road.alpha * abs(speed)
        for k in range(s):
            fd = model.road_stiffness_inputs[k]
            fv = model.road_damping_inputs[k]
            A[:, f:2 * f, 2 * f + k] = Dinv @ (fd - decay * fv)
            A[:, 2 * f + k, 2 * f + k] = -decay
        B = np.zeros((P, N, s))
        for k in range(s):
            B[:, f:2 * f, k] = Dinv @ model.road_damping_inputs[k]
            B[:, 2 * f + k, k] = 1.0
    else:
        B = np.zeros((P, N, 3))
        B[:, f:2 * f, :] = Dinv @ model.base_accel_inputs
    accel = np.zeros((P, N))
    accel[:, f:2 * f] = np.einsum("pij,pj->pi", Dinv, model.forward_accel_input)
    return StateSpace(A, B, accel, f, s)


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
    if not spec.wheeled:
        return B @ np.diag(spec.base_excitation.intensities) @ np.swapaxes(B, -1, -2)
    q = road_noise_intensity(spec.road, speed)
    if spec.model == "quarter_car":
        return q * B @ np.swapaxes(B, -1, -2)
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
    import scipy.linalg

    lead, _ = leading_order(speed, 2)
    tau = model.spec.wheelbase / abs(speed)
    return (scipy.linalg.expm(ss.A * tau) @ ss.noise_inputs[:, :, lead, None])[..., 0]
