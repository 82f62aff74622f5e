"""Spatial chains on any base (MODEL.md section 8): mass matrix, tip Jacobian, covariance.

One model (:class:`~mobman_ros.core.model.robot.SpatialModelSpec`: a URDF
chain with flexible joints on a shaken base or a wheeled body), algorithms
over it:

* :func:`chain_kinematics`: at a pose, the rigid-body mass matrix over the
  base's six velocity coordinates [v_x, v_y, v_z, w_x, w_y, w_z] (at the
  chain root's origin, root axes) and the chain joints, ``sum m Jv^T Jv +
  Jw^T I Jw`` over every body (full inertia tensors), and the tip frame's
  6 x (6 + n) geometric Jacobian (rows: linear, then angular velocity);
* :func:`build_spatial_model`: the free coordinates' equations of motion:
  the chain's terms moved to the body's CG and axes, the body's own
  inertia, the corners' springs and dampers (heave, roll, pitch);
* :func:`spatial_stationary_covariance`: the Lyapunov solution, O(N^3),
  from the modes (:mod:`~mobman_ros.core.dynamics.modes`; Bartels-Stewart where
  the eigenvectors are ill-conditioned): white base accelerations, or two
  road tracks with the delay between the corners on each and the
  correlation across them; the vehicle at rest on a random road at v = 0.

Every function takes one pose or a batch of them (leading axes), so a
sweep runs the same code as one update.

Checked against pinocchio (``crba``, ``getFrameJacobian``) on URDFs this
code never wrote, against the planar builder on planar chains, and against
the frequency-domain integral (``test/core/test_spatial.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np

from .. import kernels
from ..kernels.records import ChainTerms, DelayTerms, Linearized, RoadNoise, SpeedState, StateInputs
from ..model.chain import Chain
from ..model.robot import BODY_COLUMNS
from . import modes as dynamics_settings
from .modes import DenseDynamics, ModalDynamics, mechanical_modes, mechanical_rate
from ..errors import ModelSpecError, NoStationaryCovarianceError, SingularMassMatrixError
from .excitation import REST_SPEED, road_noise_intensity
from .linalg import SINGULAR_LYAPUNOV, check_eigenvalues, damping_is_definite
from .principal import SpatialPrincipalAxes, principal_axes_3d


@dataclass(frozen=True)
class ChainKinematics:
    """Rigid-body terms of a chain at one pose (or a batch: leading axes on every array).

    Attributes
    ----------
    mass_matrix : (6 + n, 6 + n) over [v (3), w (3), joint rates (n)], SI.
    tip_jacobian : (6, 6 + n) tip [linear; angular] velocity, root axes.
    tip_pose : (4, 4) tip frame in the root frame.
    joint_positions : (n + 1, 3) joint origins and the tip, root frame, m.
    """

    mass_matrix: np.ndarray
    tip_jacobian: np.ndarray
    tip_pose: np.ndarray
    joint_positions: np.ndarray


def _shaped_theta(chain: Chain, theta) -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    n = chain.n_joints
    if theta.ndim == 0 or theta.shape[-1] != n:
        raise ModelSpecError("theta", f"expected {n} joint position(s) ({', '.join(chain.joint_names)}), "
                                      f"got shape {theta.shape}")
    return theta


def chain_kinematics(chain: Chain, theta) -> ChainKinematics:
    """Mass matrix and tip Jacobian of ``chain`` at joint positions ``theta`` (URDF positions, rad), base level.

    ``theta`` is (n,) or a batch (..., n); the outputs get the same leading axes.

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    """
    theta = _shaped_theta(chain, theta)
    if not np.isfinite(theta).all():
        raise ModelSpecError("theta", "joint positions must be finite")
    n = chain.n_joints
    batch = theta.shape[:-1]
    data = chain.body_arrays
    M, J, tip, points = kernels.spatial_chain(np.ascontiguousarray(theta.reshape(-1, n)), chain.origins,
                                              chain.axes, chain.tip_transform, data.carrier, data.transforms,
                                              data.masses, data.inertias)
    return ChainKinematics(M.reshape(batch + M.shape[1:]), J.reshape(batch + J.shape[1:]),
                           tip.reshape(batch + (4, 4)), points.reshape(batch + points.shape[1:]))


def _twist_map(mount: np.ndarray) -> np.ndarray:
    """(6, 6) from the body twist [v; w] at the CG (body axes) to the chain root's twist (root axes)."""
    R, p = mount[:3, :3], mount[:3, 3]
    skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    T = np.zeros((6, 6))
    T[:3, :3] = R.T
    T[:3, 3:] = -R.T @ skew  # v_root = R^T (v + w x p)
    T[3:, 3:] = R.T
    return T


@dataclass(frozen=True)
class _PoseFreeTerms:
    """What a spatial model's linearisation shares at every pose."""

    free: np.ndarray  # (f,) columns of the free coordinates among [base twist (6), joints (n)]
    n_body: int
    stiffness: np.ndarray  # (f, f)
    damping: np.ndarray
    road_stiffness_inputs: np.ndarray  # (c, f)
    road_damping_inputs: np.ndarray
    twist_map: np.ndarray  # (6 + n, 6 + n) body CG twist and joints -> root twist and joints (a shaken base: I)
    body_inertia: np.ndarray  # (6, 6) the body's own, over the CG twist (a shaken base: 0)
    mount_rotation: np.ndarray  # (6, 6) the mount's rotation on [linear; angular] rows (a shaken base: I)
    mount: np.ndarray  # (4, 4) the chain root in the body frame (a shaken base: I)
    damped: bool  # the damping matrix definite: with the mass and stiffness matrices, every mode damped


@lru_cache(maxsize=16)  # pose-free, asked at every new pose (the gain: docs/fast-paths.md)
def _pose_free_terms(spec) -> _PoseFreeTerms:
    n = spec.n_links
    body = [BODY_COLUMNS[c] for c in spec.base_coordinates]
    free = np.array(body + [6 + i for i in spec.flexible_indices], dtype=int)
    nb, f = len(body), free.size
    K = np.zeros((f, f))
    C = np.zeros((f, f))
    K[nb:, nb:] = np.diag([j.stiffness for j in spec.flexible_joints])
    C[nb:, nb:] = np.diag([j.damping for j in spec.flexible_joints])
    vehicle = spec.vehicle
    corners = vehicle.corners if vehicle is not None else ()
    f_d = np.zeros((len(corners), f))
    f_v = np.zeros((len(corners), f))
    for i, corner in enumerate(corners):
        # deflection_i = z + phi y_i - theta x_i - r_i (MODEL.md section 8)
        lever = {"heave": 1.0, "roll": corner.y, "pitch": -corner.x}
        e = np.zeros(f)
        e[:nb] = [lever[c] for c in spec.base_coordinates]
        K += corner.stiffness * np.outer(e, e)
        C += corner.damping * np.outer(e, e)
        f_d[i], f_v[i] = corner.stiffness * e, corner.damping * e
    T = np.eye(6 + n)
    damped = damping_is_definite(C)
    if vehicle is None:
        return _PoseFreeTerms(free, nb, K, C, f_d, f_v, T, np.zeros((6, 6)), np.eye(6), np.eye(4), damped)
    T[:6, :6] = _twist_map(vehicle.mount)
    inertia = np.diag([vehicle.mass] * 3 + [vehicle.roll_inertia, vehicle.pitch_inertia, 0.0])
    return _PoseFreeTerms(free, nb, K, C, f_d, f_v, T, inertia, np.kron(np.eye(2), vehicle.mount[:3, :3]),
                          np.array(vehicle.mount, dtype=float), damped)


@dataclass(eq=False)
class SpatialLinearModel:
    """Linearised equations of motion of a spatial model's free coordinates at one pose (or a batch of poses).

    ``mass @ qdd + damping @ qd + stiffness @ q = inputs`` with

    * non-wheeled: ``base_accel_inputs @ a``, a the six root-frame base accelerations;
    * wheeled: ``road_stiffness_inputs.T @ r + road_damping_inputs.T @ rd + forward_accel_input * a_x``,
      r the road heights under the corners.

    A batch puts leading axes on the pose-dependent arrays (``theta``, ``mass``, the inputs from the mass
    matrix, the Jacobians and poses); stiffness, damping and the road inputs do not depend on the pose.

    Attributes
    ----------
    spec : the model.
    theta : (n,) URDF joint positions, rad.
    coordinates : the free coordinates: body (heave m, roll and pitch rad, REP-103) then flexible joints.
    mass : (f, f); damping, stiffness : (f, f).
    mechanical_matrix : (2f, 2f) the state matrix of [q, qd] (the same at every speed).
    road_stiffness_inputs, road_damping_inputs : (c, f) k_i e_i and c_i e_i per corner (wheeled; else (0, f)).
    forward_accel_input : (f,) -M_f,vx.
    base_accel_inputs : (f, 6) -M_f,base (non-wheeled).
    tip_jacobian : (6, f) tip [displacement; rotation] per coordinate, vehicle frame (level measure) or root frame.
    tip_jacobian_body : (6, f) the same with the body columns zeroed (the deflection relative to the body).
    tip_pose : (4, 4) nominal tip in the vehicle frame (origin at the CG) or the root frame.
    joint_positions : (n + 1, 3) joint origins and the tip, same frame.
    modes_near : the modes of a nearby pose to refine into this pose's (see :func:`build_spatial_model`), or None.
    """

    spec: object
    theta: np.ndarray
    coordinates: tuple[str, ...]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    mechanical_matrix: np.ndarray
    road_stiffness_inputs: np.ndarray
    road_damping_inputs: np.ndarray
    forward_accel_input: np.ndarray
    base_accel_inputs: np.ndarray
    tip_jacobian: np.ndarray
    tip_jacobian_body: np.ndarray
    tip_pose: np.ndarray
    joint_positions: np.ndarray
    modes_near: ModalDynamics | None = field(default=None, repr=False)

    @property
    def n_free(self) -> int:
        return len(self.coordinates)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.theta.shape[:-1]

    @cached_property  # an eigendecomposition per pose, not per speed (docs/fast-paths.md)
    def mechanical_modes(self) -> tuple[ModalDynamics, np.ndarray]:
        """Modes of the mechanical states [q, qd] (the pose's, at any speed) and where they are usable."""
        return mechanical_modes(self.mechanical_matrix, self.modes_near)


#: the usable flag of one pose's refined modes, 0-d as mechanical_modes' (one read-only array: a new one, by np.ones,
#: cost 2 % of a UR5e full car's transient step)
_USABLE = np.array(True)
_USABLE.flags.writeable = False


def _usable_modes(model: SpatialLinearModel | None) -> ModalDynamics | None:
    """``model``'s modes if they are already computed (this does not compute them) and usable at every pose."""
    computed = None if model is None else vars(model).get("mechanical_modes")  # cached_property's slot
    # count_nonzero, not .all(): the cheaper call on one pose's 0-d flag (docs/fast-paths.md)
    return computed[0] if computed is not None and np.count_nonzero(computed[1]) == computed[1].size else None


def build_spatial_model(spec, theta, near: SpatialLinearModel | None = None) -> SpatialLinearModel:
    """Linearise a spatial model at joint positions ``theta`` (URDF positions, rad, chain order; (n,) or (..., n)).

    ``near``: the model at a nearby pose of the same batch shape (an arm's last), whose modes, if computed, this
    model's are refined from (:func:`~mobman_ros.core.dynamics.modes.mechanical_modes`).

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    SingularMassMatrixError
        If the free coordinates' mass matrix is singular (a joint that moves no mass).
    """
    chain = spec.chain
    theta = _shaped_theta(chain, theta)
    linearized = kernels.spatial_linearize(np.ascontiguousarray(theta.reshape(-1, chain.n_joints)), _chain_terms(spec))
    batch = theta.shape[:-1]
    return _linear_model(spec, theta, linearized,
                         _usable_modes(near) if near is not None and near.batch_shape == batch else None)


@lru_cache(maxsize=16)  # pose-free, asked at every new pose
def _chain_terms(spec) -> ChainTerms:
    """kernels.spatial_linearize's pose-free record: the chain's and the pose-free terms' arrays."""
    chain, terms = spec.chain, _pose_free_terms(spec)
    data = chain.body_arrays
    return ChainTerms(chain.origins, chain.axes, chain.tip_transform, data.carrier, data.transforms, data.masses,
                      data.inertias, terms.twist_map, terms.body_inertia, terms.mount_rotation, terms.mount, terms.free,
                      terms.n_body, terms.stiffness, terms.damping)


def _linear_model(spec, theta, lin: Linearized, near_modes) -> SpatialLinearModel:
    """The model from kernels.spatial_linearize's record (poses flattened), its status checked."""
    if lin.status == kernels.LINEARIZE_NOT_FINITE:
        raise ModelSpecError("theta", "joint positions must be finite")
    if lin.status == kernels.LINEARIZE_SINGULAR:
        raise SingularMassMatrixError("the mass matrix of the free coordinates is singular at this pose: a joint "
                                      "moves no mass (a massless link?)")
    terms = _pose_free_terms(spec)
    batch = theta.shape[:-1]
    f = terms.free.size
    # one pose: the arrays themselves, not reshapes (with ModalDynamics' views for one system; docs/fast-paths.md)
    if not batch:
        return SpatialLinearModel(spec, theta, spec.coordinates, lin.mass[0], terms.damping, terms.stiffness,
                                  lin.mechanical_matrix[0], terms.road_stiffness_inputs, terms.road_damping_inputs,
                                  lin.forward_accel_input[0], lin.base_accel_inputs[0], lin.tip_jacobian[0],
                                  lin.tip_jacobian_body[0], lin.tip_pose[0], lin.points[0], near_modes)
    return SpatialLinearModel(spec, theta, spec.coordinates, lin.mass.reshape(batch + (f, f)), terms.damping,
                              terms.stiffness, lin.mechanical_matrix.reshape(batch + (2 * f, 2 * f)),
                              terms.road_stiffness_inputs, terms.road_damping_inputs,
                              lin.forward_accel_input.reshape(batch + (f,)),
                              lin.base_accel_inputs.reshape(batch + (f, 6)), lin.tip_jacobian.reshape(batch + (6, f)),
                              lin.tip_jacobian_body.reshape(batch + (6, f)), lin.tip_pose.reshape(batch + (4, 4)),
                              lin.points.reshape(batch + lin.points.shape[1:]), near_modes)


@dataclass(eq=False)
class SpatialStateSpace:
    """y' = A y + B nu + accel_input a_x, y = [q (f), qd (f), road heights (c)]; leading axes for a batch."""

    A: np.ndarray
    noise_inputs: np.ndarray  # (N, w): the corners' road innovations, or the six base accelerations
    accel_input: np.ndarray  # (N,)

    def pose(self, p: int) -> "SpatialStateSpace":
        """Pose ``p`` of the batch, its leading axes flattened (C order)."""
        N = self.A.shape[-1]
        w = self.noise_inputs.shape[-1]
        return SpatialStateSpace(self.A.reshape(-1, N, N)[p], self.noise_inputs.reshape(-1, N, w)[p],
                                 self.accel_input.reshape(-1, N)[p])


def _road_decay(spec, speed: float) -> float:
    """1/s, alpha |v|: how fast the road heights under the corners decorrelate at ``speed`` (0 for a shaken base)."""
    return spec.vehicle.road.alpha * abs(float(speed)) if spec.wheeled else 0.0


def _state_inputs(model: SpatialLinearModel, speed: float) -> StateInputs:
    """What kernels.state_matrices builds the state at ``speed`` from, poses flattened."""
    f = model.n_free
    return StateInputs(model.mass.reshape(-1, f, f), model.stiffness, model.damping, model.road_stiffness_inputs,
                       model.road_damping_inputs, _road_decay(model.spec, speed), _mechanical_inputs(model),
                       model.forward_accel_input.reshape(-1, f))


def _mechanical_inputs(model: SpatialLinearModel) -> np.ndarray:
    """(P, f, w) the noise inputs that act through the mass matrix, as kernels.state_matrices takes them: a shaken
    base's six accelerations; none (w = 0) on wheels, whose noise is the road's."""
    f = model.n_free
    base = model.base_accel_inputs.reshape(-1, f, 6)
    return base[:, :, :0] if model.spec.wheeled else base


def spatial_state_space(model: SpatialLinearModel, speed: float = 0.0) -> SpatialStateSpace:
    """State space at forward speed ``speed`` (m/s): the road height under corner i obeys
    rd_i = -alpha |v| r_i + nu_i, and its damper sees that rate."""
    batch = model.batch_shape
    A, B, accel = kernels.state_matrices(_state_inputs(model, speed))
    N = A.shape[-1]
    return SpatialStateSpace(A.reshape(batch + (N, N)), B.reshape(batch + (N, B.shape[-1])),
                             accel.reshape(batch + (N,)))


class StateAtSpeed(NamedTuple):
    """One pose's state at one speed: what a transient step needs."""

    state_space: SpatialStateSpace
    dynamics: ModalDynamics | DenseDynamics  # modal; dense for a small state, or where the eigenvectors are
    # ill-conditioned
    felt_rate: float  # 1/s, how fast the mechanical modes the tip feels turn (core.dynamics.modes.mechanical_rate;
    # NaN where no delay line asks for it)


def _dense_suffices(spec, speed: float) -> bool:
    """A state of at most DIRECT_STATES whose noise needs no delay terms: one exponential a step costs less than
    its modes (the gain: docs/fast-paths.md)."""
    corners = spec.vehicle.corners if spec.wheeled else ()
    return (2 * len(spec.coordinates) + len(corners) <= DIRECT_STATES
            and not (corners and delay_columns(spec.vehicle, speed).corner.size))


def state_at_speed(model: SpatialLinearModel, speed: float) -> StateAtSpeed:
    """The state space at ``speed`` of a model at one pose, its dynamics (the road's modes appended for a wheeled
    model, see :mod:`~mobman_ros.core.dynamics.modes`) and the felt rate.

    One compiled pass (:func:`~mobman_ros.core.kernels.modal.state_at_speed`) also refines the model's mechanical
    modes from ``modes_near`` if they are not computed yet, and keeps them on the model; where that does not
    converge, they are decomposed afresh. One pass costs less than the four calls
    apart (state space, modes, road modes, felt rate; docs/fast-paths.md).

    Raises
    ------
    ValueError
        If ``model`` is a batch of poses.
    """
    if model.batch_shape:
        raise ValueError(f"state_at_speed takes a model at one pose, not a batch of shape {model.batch_shape}")
    if _dense_suffices(model.spec, speed):
        ss = spatial_state_space(model, speed)
        return StateAtSpeed(ss, DenseDynamics(ss.A), math.nan)
    refine = "mechanical_modes" not in vars(model) and model.modes_near is not None  # cached_property's slot
    if refine:
        seed = model.modes_near
    else:
        seed, usable = model.mechanical_modes
        if not usable:
            ss = spatial_state_space(model, speed)
            rate = mechanical_rate(ss.A, ss.noise_inputs, model.tip_jacobian[:3])
            return StateAtSpeed(ss, DenseDynamics(ss.A), rate)
    state = kernels.state_at_speed(_state_inputs(model, speed), seed.flat(), refine, model.tip_jacobian[:3],
                                   dynamics_settings.refine_settings())
    if refine and not state.converged:
        return _state_afresh(model, speed)
    return _state(model, refine, state)


def _state_afresh(model, speed: float) -> StateAtSpeed:
    """The state at a speed with the model's modes decomposed afresh: the refinement from the last pose's did not
    converge (too far from them)."""
    model.mechanical_modes = mechanical_modes(model.mechanical_matrix)
    return state_at_speed(model, speed)


def _state(model, refined: bool, state: SpeedState) -> StateAtSpeed:
    """kernels.state_at_speed's record as the state at a speed, the refined mechanical modes kept on the model."""
    if refined:
        model.mechanical_modes = (ModalDynamics.of(state.mechanical), _USABLE)
    A = state.A
    return StateAtSpeed(SpatialStateSpace(A, state.B, state.accel),
                        ModalDynamics.of(state.modes) if state.usable else DenseDynamics(A), state.felt_rate)


def state_at_pose(spec, theta, speed: float, near: SpatialLinearModel | None) -> tuple[SpatialLinearModel,
                                                                                       StateAtSpeed]:
    """:func:`build_spatial_model` at one pose ``theta`` and :func:`state_at_speed`, in one compiled pass where
    ``near`` (the last pose's model) has usable modes to refine from (the gain: docs/fast-paths.md); else the two
    apart.

    Raises
    ------
    ModelSpecError, SingularMassMatrixError
        As :func:`build_spatial_model`.
    """
    seed = _usable_modes(near) if near is not None and near.batch_shape == () else None
    if seed is None or _dense_suffices(spec, speed):
        model = build_spatial_model(spec, theta, near)
        return model, state_at_speed(model, speed)
    theta = _shaped_theta(spec.chain, theta)
    if theta.ndim != 1:
        raise ModelSpecError("theta", f"expected one pose of {spec.chain.n_joints} joint positions, got shape "
                                      f"{theta.shape}")
    terms = _pose_free_terms(spec)
    both = kernels.pose_at_speed(theta[None], _chain_terms(spec), terms.road_stiffness_inputs,
                                 terms.road_damping_inputs, _road_decay(spec, speed), spec.wheeled, seed.flat(),
                                 dynamics_settings.refine_settings())
    model = _linear_model(spec, theta, both.linearized, seed)
    if not both.state.converged:
        return model, _state_afresh(model, speed)
    return model, _state(model, True, both.state)


def track_correlations(vehicle) -> np.ndarray:
    """(c, c) rho_ij of the corners' tracks: 1 on the same track, track_correlation across."""
    return road_geometry(vehicle).rho


class DelayGroup(NamedTuple):
    """The corners that lead some corner by one distance: one delay line serves them (their columns share its
    transitions)."""

    distance: float  # m
    corners: np.ndarray  # (m,) int


class DelayColumns(NamedTuple):
    """A direction of travel's delay terms, one column each: the state's response R[:, i] to corner ``corner[i]``'s
    innovation met ``distance[i]`` behind enters the correlation X_j with corner j's innovation with weight
    ``weights[i, j]`` (rho_kj where corner k leads corner j by that distance, else 0)."""

    corner: np.ndarray  # (C,) int
    distance: np.ndarray  # (C,) m
    weights: np.ndarray  # (C, c)
    groups: tuple  # the columns by distance, DelayGroups in column order (their corners side by side)


@dataclass(frozen=True)
class RoadGeometry:
    """Where a vehicle's corners stand on its tracks."""

    x: np.ndarray  # (c,) corners' x from the CG, m
    rho: np.ndarray  # (c, c) track correlations
    side_by_side: np.ndarray  # (c, c) 1/2 rho where x_i = x_j
    delays: dict  # direction of travel (+1, -1) -> its DelayColumns


@lru_cache(maxsize=16)  # pose-free, asked by every part of a transient step (docs/fast-paths.md)
def road_geometry(vehicle) -> RoadGeometry:
    x = np.array([corner.x for corner in vehicle.corners])
    track = np.array([corner.track for corner in vehicle.corners])
    rho = np.where(track[:, None] == track[None, :], 1.0, vehicle.track_correlation)
    delays = {}
    for direction in (1.0, -1.0):
        lead = direction * (x[:, None] - x[None, :])  # lead[k, j] > 0: k ahead of j
        leading_at: dict[float, list[int]] = {}  # distance -> the corners that lead some corner by it
        for k, j in zip(*np.nonzero(lead > 0.0)):
            if k not in leading_at.setdefault(float(lead[k, j]), []):
                leading_at[float(lead[k, j])].append(int(k))
        corner = [k for ks in leading_at.values() for k in ks]
        distance = [L for L, ks in leading_at.items() for _ in ks]
        weights = np.zeros((len(corner), x.size))
        for i, (k, L) in enumerate(zip(corner, distance)):
            behind = lead[k] == L
            weights[i, behind] = rho[k, behind]
        groups = tuple(DelayGroup(L, np.array(ks, dtype=np.int64)) for L, ks in leading_at.items())
        delays[direction] = DelayColumns(np.array(corner, dtype=np.int64), np.array(distance), weights, groups)
    return RoadGeometry(x, rho, 0.5 * rho * (x[:, None] == x[None, :]), delays)


def delay_columns(vehicle, speed: float) -> DelayColumns:
    """The delay terms in the direction of travel at ``speed`` (m/s; v >= 0 forward)."""
    return road_geometry(vehicle).delays[1.0 if speed >= 0.0 else -1.0]


def delayed_road_intensity(vehicle, B: np.ndarray, speed: float, responses: np.ndarray) -> np.ndarray:
    """(..., N, N) Q of the corners' road innovations, the delays between the corners included.

    Corner k meets a point of its track L = |x_k - x_j| (in the direction of travel) before corner j meets the
    same point of its own, so E[y(t) nu_j(t)] = X_j = q (sum_k rho_kj R(k, L) + 1/2 sum of the corners side
    by side rho_kj B_k) and Q = sum_j X_j B_j^T + B_j X_j^T (MODEL.md section 8). ``responses`` (..., N, C):
    R(k, L), the state's response to corner k's innovation met L behind, one column per
    :func:`delay_columns`: expm(A L / |v|) B_k in steady driving, the delay line's value while the speed
    changes.
    """
    geometry = road_geometry(vehicle)
    batch, (N, c) = B.shape[:-2], B.shape[-2:]
    B = np.ascontiguousarray(B).reshape(-1, N, c)
    R = np.ascontiguousarray(responses, dtype=float).reshape(B.shape[:2] + responses.shape[-1:])
    Q = kernels.delayed_intensity(B, road_noise_intensity(vehicle.road, speed), geometry.side_by_side, R,
                                  delay_columns(vehicle, speed).weights)
    return Q.reshape(batch + (N, N))


def _road_noise(vehicle, B: np.ndarray, speed: float, responses: np.ndarray) -> RoadNoise:
    return RoadNoise(np.ascontiguousarray(B, dtype=float), road_noise_intensity(vehicle.road, speed),
                     road_geometry(vehicle).side_by_side, np.ascontiguousarray(responses, dtype=float),
                     delay_columns(vehicle, speed).weights)


def delayed_road_noise(dynamics, vehicle, B: np.ndarray, speed: float, responses: np.ndarray,
                       t: float) -> np.ndarray:
    """(N, N) Qd of a step of ``t`` s: the integral of :func:`delayed_road_intensity` through ``dynamics`` (modal
    or dense)."""
    if not isinstance(dynamics, ModalDynamics):
        return dynamics.noise(delayed_road_intensity(vehicle, B, speed, responses), t)
    return kernels.modal_road_noise(dynamics.flat(), _road_noise(vehicle, B, speed, responses), float(t))


def delayed_road_step(dynamics, vehicle, B: np.ndarray, speed: float, responses: np.ndarray, t: float, *,
                      P: np.ndarray, mean: np.ndarray, Phi: np.ndarray, gamma: np.ndarray,
                      accel: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of ``t`` s of one pose's state covariance and mean: Phi P Phi^T + Qd and Phi mean + gamma accel
    (``dynamics``: the state's, modal or dense; ``Phi``, ``gamma`` its step), Qd :func:`delayed_road_noise`'s.
    From the modes in one compiled pass (the gain: docs/fast-paths.md)."""
    if not isinstance(dynamics, ModalDynamics):
        Qd = delayed_road_noise(dynamics, vehicle, B, speed, responses, t)
        return kernels.propagate(P, mean, Phi, Qd, gamma, float(accel))
    return kernels.modal_road_step(dynamics.flat(), _road_noise(vehicle, B, speed, responses), float(t), P, mean,
                                   Phi, gamma, float(accel))


def road_noise_intensity_matrix(vehicle, ss: SpatialStateSpace, speed: float, dynamics) -> np.ndarray:
    """(..., N, N) Q of A P + P A^T + Q = 0 in steady driving at ``speed`` (see :func:`delayed_road_intensity`)."""
    B = ss.noise_inputs
    R = [dynamics.response(group.distance / abs(speed), B[..., :, group.corners])
         for group in delay_columns(vehicle, speed).groups]
    return delayed_road_intensity(vehicle, B, speed, np.concatenate(R or [np.zeros(B.shape[:-1] + (0,))], axis=-1))


@dataclass(eq=False)  # (read-only by convention: one is built per transient result, and a frozen one costs more)
class SpatialCovariance:
    """Covariances of a spatial model's free coordinates and tip at one pose (or a batch: leading axes).

    Attributes
    ----------
    model : the linearised model.
    state_covariance : (N, N) of [q, qd, road heights].
    tip_pose_covariance : (6, 6) of the tip's [x, y, z, rot x, rot y, rot z] small motion (ROS order),
        m^2 / m rad / rad^2: the level measure in the vehicle frame, or the root frame of a shaken base.
    tip_pose_covariance_body : (6, 6) the body measure (relative to the vehicle body).
    tip_twist_covariance, tip_twist_covariance_body : (6, 6) of the tip's [linear; angular] velocity.
    """

    model: SpatialLinearModel
    state_covariance: np.ndarray
    tip_pose_covariance: np.ndarray
    tip_pose_covariance_body: np.ndarray
    tip_twist_covariance: np.ndarray
    tip_twist_covariance_body: np.ndarray

    @property
    def coordinates(self) -> tuple[str, ...]:
        return self.model.coordinates

    @property
    def joint_covariance(self) -> np.ndarray:
        """(f, f) of the free coordinates."""
        f = self.model.n_free
        return self.state_covariance[..., :f, :f]

    @property
    def joint_velocity_covariance(self) -> np.ndarray:
        f = self.model.n_free
        return self.state_covariance[..., f:2 * f, f:2 * f]

    @property
    def tip_covariance(self) -> np.ndarray:
        """(3, 3) of the tip position (x, y, z), m^2."""
        return self.tip_pose_covariance[..., :3, :3]

    @property
    def tip_covariance_body(self) -> np.ndarray:
        return self.tip_pose_covariance_body[..., :3, :3]

    @property
    def tip_orientation_covariance(self) -> np.ndarray:
        """(3, 3) of the tip's small rotation (about x, y, z), rad^2."""
        return self.tip_pose_covariance[..., 3:, 3:]

    @property
    def tip_velocity_covariance(self) -> np.ndarray:
        """(3, 3) of the tip's linear velocity, m^2/s^2."""
        return self.tip_twist_covariance[..., :3, :3]

    @property
    def principal(self) -> SpatialPrincipalAxes:
        return principal_axes_3d(self.tip_covariance)

    @property
    def principal_body(self) -> SpatialPrincipalAxes:
        return principal_axes_3d(self.tip_covariance_body)


def spatial_covariance_from_state(model: SpatialLinearModel, P: np.ndarray) -> SpatialCovariance:
    """Project a state covariance onto the tip (J P J^T, exactly symmetric, as a covariance message must be), both
    measures."""
    f, N = model.n_free, P.shape[-1]
    if P.ndim == 2:  # one pose: a batch of one without the reshapes
        tip = kernels.project_state(np.ascontiguousarray(P)[None], f, model.tip_jacobian[None],
                                    model.tip_jacobian_body[None])
        return SpatialCovariance(model, P, tip.pose[0], tip.pose_body[0], tip.twist[0], tip.twist_body[0])
    batch = P.shape[:-2]
    tip = kernels.project_state(
        np.ascontiguousarray(P).reshape(-1, N, N), f, model.tip_jacobian.reshape(-1, 6, f),
        model.tip_jacobian_body.reshape(-1, 6, f))
    return SpatialCovariance(model, P, *(X.reshape(batch + (6, 6)) for X in (tip.pose, tip.pose_body, tip.twist,
                                                                               tip.twist_body)))


def rest_state_covariance(model: SpatialLinearModel) -> np.ndarray:
    """(N, N) state covariance of a wheeled vehicle at rest on a random road (MODEL.md 5.2, both tracks).

    The body sits statically on its springs over the road heights, whose covariance is
    rho_ij sigma2 e^{-alpha |x_i - x_j|}; nothing moves, the arm is not deflected (the same at every pose).
    """
    vehicle = model.spec.vehicle
    f = model.n_free
    c = len(vehicle.corners)
    x = np.array([corner.x for corner in vehicle.corners])
    heights = (vehicle.road.variance * track_correlations(vehicle)
               * np.exp(-vehicle.road.alpha * np.abs(x[:, None] - x[None, :])))
    C0 = np.zeros((2 * f + c, c))
    C0[:f] = np.linalg.solve(model.stiffness, model.road_stiffness_inputs.T)
    C0[2 * f:] = np.eye(c)
    return np.broadcast_to(C0 @ heights @ C0.T, model.batch_shape + (2 * f + c,) * 2).copy()


def undelayed_intensity(spec, ss: SpatialStateSpace, speed: float) -> np.ndarray:
    """(..., N, N) Q of a noise whose intensity needs no delay terms: a shaken base's six accelerations, B W B^T,
    or the road under corners none of which trails another (:func:`delayed_road_intensity` with no delay column;
    zero at rest, where the road brings nothing new)."""
    B = ss.noise_inputs
    if not spec.wheeled:
        return (B * np.asarray(spec.intensities)) @ np.swapaxes(B, -1, -2)
    v = speed if abs(speed) > REST_SPEED else 0.0
    return delayed_road_intensity(spec.vehicle, B, v, np.zeros(B.shape[:-1] + (0,)))


def stationary_state(spec, ss: SpatialStateSpace, speed: float, dynamics) -> np.ndarray:
    """P of A P + P A^T + Q = 0 over ``dynamics`` (modal, batched or not, or dense)."""
    if spec.wheeled:
        Q = road_noise_intensity_matrix(spec.vehicle, ss, speed, dynamics)
    else:
        Q = undelayed_intensity(spec, ss, speed)
    if not Q.any():
        return np.zeros_like(ss.A)
    dynamics.check_stable(f"model {spec.name or spec.model!r}")
    return dynamics.lyapunov(Q)


def spatial_stationary_covariance(spec, theta, speed: float = 0.0, *,
                                  model: SpatialLinearModel | None = None) -> SpatialCovariance:
    """Stationary covariance of a spatial model at joint positions ``theta`` (rad, chain order; (n,) or (P, n)).

    Parameters
    ----------
    spec : the model (any base).
    theta : URDF joint positions, chain order; a batch of poses gives a batch of covariances.
    speed : forward speed, m/s (wheeled; at ``|speed| <= REST_SPEED`` the vehicle rests on the road).
    model : the linear model at ``theta``, if the caller has it (saves a rebuild).

    Raises
    ------
    SingularMassMatrixError, NoStationaryCovarianceError
        If the free coordinates' mass matrix is singular, or an excited mode is undamped.
    ModelSpecError
        If ``theta`` or ``speed`` is malformed.
    """
    if model is None:
        model = build_spatial_model(spec, theta)
    return spatial_covariance_from_state(model, stationary_state_covariance(model, speed))


def stationary_state_covariance(model: SpatialLinearModel, speed: float = 0.0, *,
                                state_space: SpatialStateSpace | None = None) -> np.ndarray:
    """(..., N, N) stationary covariance of the state [q, qd, road heights] of ``model`` at ``speed`` (m/s); raises as
    :func:`spatial_stationary_covariance`. ``state_space``: the model's at ``speed`` where it is at hand
    (:func:`state_at_speed`'s), else it is built."""
    spec = model.spec
    speed = float(speed)
    if not np.isfinite(speed):
        raise ModelSpecError("speed", f"must be finite, got {speed}")
    if spec.wheeled and abs(speed) <= REST_SPEED:
        return rest_state_covariance(model)
    if _dense_suffices(spec, speed) and _pose_free_terms(spec).damped:
        return _direct_stationary_state(model, speed)
    ss = spatial_state_space(model, speed) if state_space is None else state_space
    modes, ok = model.mechanical_modes
    if spec.wheeled:
        P, road_ok = _steady_road_state(model, ss, modes, speed)
        ok = ok & road_ok
    else:
        P = stationary_state(spec, ss, speed, modes)
    if np.count_nonzero(ok) < ok.size:  # ill-conditioned eigenvectors: Bartels-Stewart, pose by pose
        P = P.reshape((-1,) + P.shape[-2:])
        for p in np.flatnonzero(~ok):
            one = ss.pose(p)
            P[p] = stationary_state(spec, one, speed, DenseDynamics(one.A))
    return P.reshape(ss.A.shape)


#: states up to which the stationary state is solved directly over its symmetric unknowns and a step by one
#: exponential (no modes): the planar chains' 4 to 8 states and a quarter-car arm of three joints (the gain:
#: docs/fast-paths.md)
DIRECT_STATES = 10


def _direct_stationary_state(model: SpatialLinearModel, speed: float) -> np.ndarray:
    """P of A P + P A^T + Q = 0 solved directly over its symmetric unknowns, in one compiled call, for a small state
    with every mode damped (the damping matrix definite, with the mass and stiffness matrices) and a noise
    intensity without delays (:func:`_dense_suffices`)."""
    spec = model.spec
    if spec.wheeled:
        geometry = road_geometry(spec.vehicle)
        W = 2.0 * road_noise_intensity(spec.vehicle.road, speed) * geometry.side_by_side  # the corners side by side
    else:
        W = np.diag(np.asarray(spec.intensities, dtype=float))
    try:
        P = kernels.direct_stationary(_state_inputs(model, speed), W)
    except np.linalg.LinAlgError as err:
        raise NoStationaryCovarianceError(SINGULAR_LYAPUNOV) from err
    return P.reshape(model.batch_shape + P.shape[-2:])


def _steady_road_state(model: SpatialLinearModel, ss: SpatialStateSpace, mech: ModalDynamics,
                       speed: float) -> tuple[np.ndarray, np.ndarray]:
    """The modal stationary state of a wheeled model in steady driving (kernels.steady_road_state) and where the
    modal form was usable (elsewhere P is not computed).

    One kernel pass, not the road's modes, the intensity and the Lyapunov solution called apart
    (the gain: docs/fast-paths.md).
    """
    vehicle = model.spec.vehicle
    q = road_noise_intensity(vehicle.road, speed)
    batch, N = ss.A.shape[:-2], ss.A.shape[-1]
    if q == 0.0:
        return np.zeros(ss.A.shape), np.ones(batch, dtype=bool)
    check_eigenvalues(mech.lam, f"model {model.spec.name or model.spec.model!r}")
    f2 = mech.lam.shape[-1]
    delays = delay_columns(vehicle, speed)
    P, ok = kernels.steady_road_state(mech.flat(), ss.A.reshape(-1, N, N), ss.noise_inputs.reshape(-1, N, N - f2),
                                      _road_decay(model.spec, speed), q, road_geometry(vehicle).side_by_side,
                                      DelayTerms(delays.corner, delays.distance, delays.weights), abs(speed),
                                      dynamics_settings.COND_LIMIT)
    return P.reshape(ss.A.shape), ok.reshape(batch)


def spatial_mean_deflection(model: SpatialLinearModel, forward_accel: float) -> np.ndarray:
    """(f,) steady mean deflection of the free coordinates under a constant forward acceleration, K q = f_ax a_x."""
    return np.linalg.solve(model.stiffness, (model.forward_accel_input * float(forward_accel))[..., None])[..., 0]
