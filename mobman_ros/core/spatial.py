"""Spatial chains on any base (MODEL.md section 8): mass matrix, tip Jacobian, covariance.

One model (:class:`~mobman_ros.core.spatial_spec.SpatialModelSpec`: a URDF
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
  from the modes (:mod:`~mobman_ros.core.dynamics`; Bartels-Stewart where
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

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from . import kernels
from .chain import Chain
from .spatial_spec import BODY_COLUMNS
from .dynamics import DenseDynamics, ModalDynamics, mechanical_modes, with_road_modes
from .errors import ModelSpecError, SingularMassMatrixError
from .excitation import road_noise_intensity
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


def chain_kinematics(chain: Chain, theta) -> ChainKinematics:
    """Mass matrix and tip Jacobian of ``chain`` at joint positions ``theta`` (URDF positions, rad), base level.

    ``theta`` is (n,) or a batch (..., n); the outputs get the same leading axes.

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    """
    theta = np.asarray(theta, dtype=float)
    n = chain.n_joints
    if theta.ndim == 0 or theta.shape[-1] != n:
        raise ModelSpecError("theta", f"expected {n} joint position(s) ({', '.join(chain.joint_names)}), "
                                      f"got shape {theta.shape}")
    if not np.isfinite(theta).all():
        raise ModelSpecError("theta", "joint positions must be finite")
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
    twist_map: np.ndarray | None  # (6 + n, 6 + n) body CG twist and joints -> root twist and joints
    body_inertia: np.ndarray | None  # (6, 6) the body's own, over the CG twist
    mount_rotation: np.ndarray | None  # (6, 6) the mount's rotation on [linear; angular] rows


@lru_cache(maxsize=16)  # a stationary update at a new pose 540 -> 430 us (UR5e full car, measured)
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
    if vehicle is None:
        return _PoseFreeTerms(free, nb, K, C, f_d, f_v, None, None, None)
    T = np.eye(6 + n)
    T[:6, :6] = _twist_map(vehicle.mount)
    inertia = np.diag([vehicle.mass] * 3 + [vehicle.roll_inertia, vehicle.pitch_inertia, 0.0])
    return _PoseFreeTerms(free, nb, K, C, f_d, f_v, T, inertia, np.kron(np.eye(2), vehicle.mount[:3, :3]))


@dataclass(frozen=True, eq=False)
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
    road_stiffness_inputs, road_damping_inputs : (c, f) k_i e_i and c_i e_i per corner (wheeled; else (0, f)).
    forward_accel_input : (f,) -M_f,vx.
    base_accel_inputs : (f, 6) -M_f,base (non-wheeled).
    tip_jacobian : (6, f) tip [displacement; rotation] per coordinate, vehicle frame (level measure) or root frame.
    tip_jacobian_body : (6, f) the same with the body columns zeroed (the deflection relative to the body).
    tip_pose : (4, 4) nominal tip in the vehicle frame (origin at the CG) or the root frame.
    joint_positions : (n + 1, 3) joint origins and the tip, same frame.
    """

    spec: object
    theta: np.ndarray
    coordinates: tuple[str, ...]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    road_stiffness_inputs: np.ndarray
    road_damping_inputs: np.ndarray
    forward_accel_input: np.ndarray
    base_accel_inputs: np.ndarray
    tip_jacobian: np.ndarray
    tip_jacobian_body: np.ndarray
    tip_pose: np.ndarray
    joint_positions: np.ndarray

    @property
    def n_free(self) -> int:
        return len(self.coordinates)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.theta.shape[:-1]

    @cached_property  # with mechanical_matrix: a step at a new speed, same pose 365 -> 319 us (UR5e full car)
    def inverse_mass(self) -> np.ndarray:
        return np.linalg.inv(self.mass)

    @cached_property
    def mechanical_matrix(self) -> np.ndarray:
        """(..., 2f, 2f) the state matrix of [q, qd] (the same at every speed)."""
        f = self.n_free
        Dinv = self.inverse_mass
        A = np.zeros(self.batch_shape + (2 * f, 2 * f))
        A[..., :f, f:] = np.eye(f)
        A[..., f:, :f] = -Dinv @ self.stiffness
        A[..., f:, f:] = -Dinv @ self.damping
        return A

    @cached_property  # an eigendecomposition per pose, not per speed: a transient step 0.6 -> 0.2 ms (UR5e full car)
    def mechanical_modes(self) -> tuple[ModalDynamics, np.ndarray]:
        """Modes of the mechanical states [q, qd] (the pose's, at any speed) and where they are usable."""
        return mechanical_modes(self.mechanical_matrix)


def build_spatial_model(spec, theta) -> SpatialLinearModel:
    """Linearise a spatial model at joint positions ``theta`` (URDF positions, rad, chain order; (n,) or (..., n)).

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    SingularMassMatrixError
        If the free coordinates' mass matrix is singular (a joint that moves no mass).
    """
    kin = chain_kinematics(spec.chain, theta)
    terms = _pose_free_terms(spec)
    M, J = kin.mass_matrix, kin.tip_jacobian
    tip_pose, points = kin.tip_pose, kin.joint_positions
    vehicle = spec.vehicle
    if vehicle is not None:
        mount, T = vehicle.mount, terms.twist_map
        M = T.T @ M @ T
        M[..., :6, :6] += terms.body_inertia
        J = terms.mount_rotation @ J @ T
        tip_pose = mount @ tip_pose
        points = points @ mount[:3, :3].T + mount[:3, 3]
    free, nb = terms.free, terms.n_body
    D = M[..., free[:, None], free[None, :]]
    try:
        np.linalg.cholesky(D)
    except np.linalg.LinAlgError as err:
        raise SingularMassMatrixError("the mass matrix of the free coordinates is singular at this pose: a joint "
                                      "moves no mass (a massless link?)") from err
    J_level = J[..., :, free]
    J_body = J_level.copy()
    J_body[..., :, :nb] = 0.0
    return SpatialLinearModel(spec, np.asarray(theta, dtype=float), spec.coordinates,
                              0.5 * (D + np.swapaxes(D, -1, -2)), terms.damping, terms.stiffness,
                              terms.road_stiffness_inputs, terms.road_damping_inputs, -M[..., free, 0],
                              -M[..., free, :6], J_level, J_body, tip_pose, points)


@dataclass(frozen=True)
class SpatialStateSpace:
    """y' = A y + B nu + accel_input a_x, y = [q (f), qd (f), road heights (c)]; leading axes for a batch."""

    A: np.ndarray
    noise_inputs: np.ndarray  # (N, w): the corners' road innovations, or the six base accelerations
    accel_input: np.ndarray  # (N,)

    def at(self, index) -> "SpatialStateSpace":
        """One pose of a batch."""
        return SpatialStateSpace(self.A[index], self.noise_inputs[index], self.accel_input[index])


def spatial_state_space(model: SpatialLinearModel, speed: float = 0.0) -> SpatialStateSpace:
    """State space at forward speed ``speed`` (m/s): the road height under corner i obeys
    rd_i = -alpha |v| r_i + nu_i, and its damper sees that rate."""
    f = model.n_free
    c = model.road_stiffness_inputs.shape[0]
    batch = model.batch_shape
    Dinv = model.inverse_mass
    A = np.zeros(batch + (2 * f + c, 2 * f + c))
    A[..., :2 * f, :2 * f] = model.mechanical_matrix
    accel = np.zeros(batch + (2 * f + c,))
    accel[..., f:2 * f] = (Dinv @ model.forward_accel_input[..., None])[..., 0]
    if not model.spec.wheeled:
        B = np.zeros(batch + (2 * f, 6))
        B[..., f:, :] = Dinv @ model.base_accel_inputs
        return SpatialStateSpace(A, B, accel)
    B = np.zeros(batch + (2 * f + c, c))
    if not c:
        return SpatialStateSpace(A, B, accel)
    decay = model.spec.vehicle.road.alpha * abs(float(speed))
    A[..., f:2 * f, 2 * f:] = Dinv @ (model.road_stiffness_inputs - decay * model.road_damping_inputs).T
    A[..., 2 * f:, 2 * f:] = -decay * np.eye(c)
    B[..., f:2 * f, :] = Dinv @ model.road_damping_inputs.T
    B[..., 2 * f:, :] = np.eye(c)
    return SpatialStateSpace(A, B, accel)


def state_modes(model: SpatialLinearModel, ss: SpatialStateSpace, speed: float) -> tuple[ModalDynamics, np.ndarray]:
    """The state's modes at ``speed`` (any batch of poses; the road's appended for a wheeled model) and where they
    are usable (see :mod:`~mobman_ros.core.dynamics`)."""
    modes, ok = model.mechanical_modes
    if model.spec.wheeled:
        modes, road_ok = with_road_modes(modes, ss.A, model.spec.vehicle.road.alpha * abs(float(speed)))
        ok = ok & road_ok
    return modes, ok


def state_dynamics(model: SpatialLinearModel, ss: SpatialStateSpace, speed: float):
    """The state's dynamics at ``speed`` for one pose: modal, or dense where the eigenvectors are ill-conditioned."""
    modes, ok = state_modes(model, ss, speed)
    return modes if ok else DenseDynamics(ss.A)


def track_correlations(vehicle) -> np.ndarray:
    """(c, c) rho_ij of the corners' tracks: 1 on the same track, track_correlation across."""
    return road_geometry(vehicle).rho


@dataclass(frozen=True)
class RoadGeometry:
    """Where a vehicle's corners stand on its tracks."""

    x: np.ndarray  # (c,) corners' x from the CG, m
    rho: np.ndarray  # (c, c) track correlations
    side_by_side: np.ndarray  # (c, c) 1/2 rho where x_i = x_j
    leads: dict  # direction (+1, -1) -> [(k, j, L)]: corner k a distance L ahead of corner j


@lru_cache(maxsize=16)  # 20 us a call, one per part of a transient step of ~200 us (UR5e full car, measured)
def road_geometry(vehicle) -> RoadGeometry:
    x = np.array([corner.x for corner in vehicle.corners])
    track = np.array([corner.track for corner in vehicle.corners])
    rho = np.where(track[:, None] == track[None, :], 1.0, vehicle.track_correlation)
    leads = {}
    for direction in (1.0, -1.0):
        lead = direction * (x[:, None] - x[None, :])  # lead[k, j] > 0: k ahead of j
        leads[direction] = [(int(k), int(j), float(lead[k, j])) for k, j in zip(*np.nonzero(lead > 0.0))]
    return RoadGeometry(x, rho, 0.5 * rho * (x[:, None] == x[None, :]), leads)


def delayed_road_intensity(vehicle, B: np.ndarray, speed: float, gain) -> np.ndarray:
    """(..., N, N) Q of the corners' road innovations, the delays between the corners included.

    Corner k meets a point of its track L = |x_k - x_j| (in the direction of travel) before corner j meets the
    same point of its own, so E[y(t) nu_j(t)] = X_j = q (sum_k rho_kj gain(k, L) + 1/2 sum of the corners side
    by side rho_kj B_k) and Q = sum_j X_j B_j^T + B_j X_j^T (MODEL.md section 8). ``gain(k, L)`` is the state's
    response to corner k's innovation met L behind: expm(A L / |v|) B_k in steady driving, the delay line's
    value while the speed changes.
    """
    q = road_noise_intensity(vehicle.road, speed)
    geometry = road_geometry(vehicle)
    X = q * B @ geometry.side_by_side
    gains = {}
    for k, j, lead in geometry.leads[1.0 if speed >= 0.0 else -1.0]:
        if (k, lead) not in gains:  # a leading corner's response, shared by the corners behind it on both tracks
            gains[(k, lead)] = gain(k, lead)
        X[..., :, j] += q * geometry.rho[k, j] * gains[(k, lead)]
    XB = X @ np.swapaxes(B, -1, -2)
    return XB + np.swapaxes(XB, -1, -2)


def road_noise_intensity_matrix(vehicle, ss: SpatialStateSpace, speed: float, dynamics) -> np.ndarray:
    """(..., N, N) Q of A P + P A^T + Q = 0 in steady driving at ``speed`` (see :func:`delayed_road_intensity`)."""
    B = ss.noise_inputs
    return delayed_road_intensity(vehicle, B, speed,
                                  lambda k, lead: dynamics.response(lead / abs(speed), B[..., :, k]))


@dataclass(frozen=True)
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
    """Project a state covariance onto the tip (J P J^T), both measures."""
    f = model.n_free
    Pqq, Pvv = P[..., :f, :f], P[..., f:2 * f, f:2 * f]
    J, Jb = model.tip_jacobian, model.tip_jacobian_body

    def project(G: np.ndarray, C: np.ndarray) -> np.ndarray:
        X = G @ C @ np.swapaxes(G, -1, -2)
        return 0.5 * (X + np.swapaxes(X, -1, -2))  # exactly symmetric, as a covariance message must be

    return SpatialCovariance(model, P, project(J, Pqq), project(Jb, Pqq), project(J, Pvv), project(Jb, Pvv))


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


def stationary_state(spec, ss: SpatialStateSpace, speed: float, dynamics) -> np.ndarray:
    """P of A P + P A^T + Q = 0 over ``dynamics`` (modal, batched or not, or dense)."""
    if spec.wheeled:
        Q = road_noise_intensity_matrix(spec.vehicle, ss, speed, dynamics)
    else:
        B = ss.noise_inputs
        Q = (B * np.asarray(spec.intensities)) @ np.swapaxes(B, -1, -2)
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
    from .covariance import REST_SPEED

    speed = float(speed)
    if not np.isfinite(speed):
        raise ModelSpecError("speed", f"must be finite, got {speed}")
    if model is None:
        model = build_spatial_model(spec, theta)
    if spec.wheeled and abs(speed) <= REST_SPEED:
        return spatial_covariance_from_state(model, rest_state_covariance(model))
    ss = spatial_state_space(model, speed)
    if not model.batch_shape:
        return spatial_covariance_from_state(model, stationary_state(spec, ss, speed,
                                                                      state_dynamics(model, ss, speed)))
    modes, ok = state_modes(model, ss, speed)
    P = stationary_state(spec, ss, speed, modes)
    for index in zip(*np.nonzero(~ok)):  # ill-conditioned eigenvectors: Bartels-Stewart, pose by pose
        P[index] = stationary_state(spec, ss.at(index), speed, DenseDynamics(ss.A[index]))
    return spatial_covariance_from_state(model, P)


def spatial_mean_deflection(model: SpatialLinearModel, forward_accel: float) -> np.ndarray:
    """(f,) steady mean deflection of the free coordinates under a constant forward acceleration, K q = f_ax a_x."""
    return np.linalg.solve(model.stiffness, (model.forward_accel_input * float(forward_accel))[..., None])[..., 0]
