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
