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
* :func:`spatial_stationary_covariance`: the Lyapunov solution by
  Bartels-Stewart (scipy), O(N^3): white base accelerations, or two road
  tracks with the delay between the corners on each and the correlation
  across them; the vehicle at rest on a random road at v = 0.

Checked against pinocchio (``crba``, ``getFrameJacobian``) on URDFs this
code never wrote, against the planar builder on planar chains, and against
the frequency-domain integral (``test/core/test_spatial.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chain import Chain
from .spatial_spec import BODY_COLUMNS
from .errors import ModelSpecError, NoStationaryCovarianceError, SingularMassMatrixError
from .excitation import road_noise_intensity
from .linalg import check_hurwitz, expm
from .principal import SpatialPrincipalAxes, principal_axes_3d


@dataclass(frozen=True)
class ChainKinematics:
    """Rigid-body terms of a chain at one pose.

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


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` about unit ``axis``."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (..., 3) arrays (np.cross costs more than the arithmetic at these sizes)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _point_jacobians(points: np.ndarray, carried: np.ndarray, axes_w: np.ndarray, origins_w: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3, 6 + n) linear and angular Jacobians of k points, point i moved by joints j with carried[i, j]."""
    k = points.shape[0]
    Jv = np.zeros((k, 3, 6 + n))
    Jw = np.zeros((k, 3, 6 + n))
    Jv[:, :, :3] = np.eye(3)
    # v + w x p: the angular base columns carry -skew(p)
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    Jv[:, 0, 4], Jv[:, 0, 5] = pz, -py
    Jv[:, 1, 3], Jv[:, 1, 5] = -pz, px
    Jv[:, 2, 3], Jv[:, 2, 4] = py, -px
    Jw[:, :, 3:6] = np.eye(3)
    if n:
        lever = _cross(axes_w[None, :, :], points[:, None, :] - origins_w[None, :, :])  # (k, n, 3)
        mask = carried[:, :, None]
        Jv[:, :, 6:] = np.swapaxes(lever * mask, 1, 2)
        Jw[:, :, 6:] = np.swapaxes(np.broadcast_to(axes_w, (k, n, 3)) * mask, 1, 2)
    return Jv, Jw


def chain_kinematics(chain: Chain, theta) -> ChainKinematics:
    """Mass matrix and tip Jacobian of ``chain`` at joint positions ``theta`` (URDF positions, rad), base level.

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    """
    theta = np.asarray(theta, dtype=float).ravel()
    n = chain.n_joints
    if theta.shape != (n,):
        raise ModelSpecError("theta", f"expected {n} joint position(s) ({', '.join(chain.joint_names)}), "
                                      f"got {theta.size}")
    if not np.isfinite(theta).all():
        raise ModelSpecError("theta", "joint positions must be finite")
    frames = np.empty((n + 1, 4, 4))  # the root frame, then each joint's child frame, in the root frame
    frames[0] = np.eye(4)
    axes_w = np.empty((n, 3))
    origins_w = np.empty((n, 3))
    T = frames[0]
    for j in range(n):
        T = T @ chain.origins[j]
        axes_w[j] = T[:3, :3] @ chain.axes[j]
        origins_w[j] = T[:3, 3]
        R = np.eye(4)
        R[:3, :3] = _axis_rotation(chain.axes[j], theta[j])
        T = T @ R
        frames[j + 1] = T
    data = chain.body_arrays
    poses = frames[data.carrier + 1] @ data.transforms  # (b, 4, 4) each body's inertial frame
    Jv, Jw = _point_jacobians(poses[:, :3, 3], data.carried, axes_w, origins_w, n)
    R = poses[:, :3, :3]
    inertia = R @ data.inertias @ np.swapaxes(R, 1, 2)
    M = np.einsum("k,kia,kic->ac", data.masses, Jv, Jv) + np.einsum("kia,kij,kjc->ac", Jw, inertia, Jw)
    tip = frames[n] @ chain.tip_transform
    Jv, Jw = _point_jacobians(tip[None, :3, 3], np.ones((1, n), dtype=bool), axes_w, origins_w, n)
    return ChainKinematics(0.5 * (M + M.T), np.vstack([Jv[0], Jw[0]]), tip, np.vstack([origins_w, tip[:3, 3]]))


def _twist_map(mount: np.ndarray) -> np.ndarray:
    """(6, 6) from the body twist [v; w] at the CG (body axes) to the chain root's twist (root axes)."""
    R, p = mount[:3, :3], mount[:3, 3]
    T = np.zeros((6, 6))
    T[:3, :3] = R.T
    T[:3, 3:] = -R.T @ _skew(p)  # v_root = R^T (v + w x p)
    T[3:, 3:] = R.T
    return T


@dataclass(frozen=True, eq=False)
class SpatialLinearModel:
    """Linearised equations of motion of a spatial model's free coordinates at one pose.

    ``mass @ qdd + damping @ qd + stiffness @ q = inputs`` with

    * non-wheeled: ``base_accel_inputs @ a``, a the six root-frame base accelerations;
    * wheeled: ``road_stiffness_inputs.T @ r + road_damping_inputs.T @ rd + forward_accel_input * a_x``,
      r the road heights under the corners.

    Attributes
    ----------
    spec : the model.
    theta : (n,) URDF joint positions, rad.
    coordinates : the free coordinates: body (heave m, roll and pitch rad, REP-103) then flexible joints.
    mass, damping, stiffness : (f, f).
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


def build_spatial_model(spec, theta) -> SpatialLinearModel:
    """Linearise a spatial model at joint positions ``theta`` (URDF positions, rad, chain order).

    Raises
    ------
    ModelSpecError
        If ``theta`` has the wrong length or is not finite.
    SingularMassMatrixError
        If the free coordinates' mass matrix is singular (a joint that moves no mass).
    """
    kin = chain_kinematics(spec.chain, theta)
    n = spec.n_links
    M, J = kin.mass_matrix, kin.tip_jacobian
    tip_pose, points = kin.tip_pose, kin.joint_positions
    vehicle = spec.vehicle
    if vehicle is not None:
        mount = vehicle.mount
        T = np.eye(6 + n)
        T[:6, :6] = _twist_map(mount)
        M = T.T @ M @ T
        M[:6, :6] += np.diag([vehicle.mass] * 3 + [vehicle.roll_inertia, vehicle.pitch_inertia, 0.0])
        R = np.kron(np.eye(2), mount[:3, :3])
        J = R @ J @ T
        tip_pose = mount @ tip_pose
        points = points @ mount[:3, :3].T + mount[:3, 3]
    body = [BODY_COLUMNS[c] for c in spec.base_coordinates]
    free = np.array(body + [6 + i for i in spec.flexible_indices], dtype=int)
    nb = len(body)
    D = M[np.ix_(free, free)]
    try:
        np.linalg.cholesky(D)
    except np.linalg.LinAlgError as err:
        raise SingularMassMatrixError("the mass matrix of the free coordinates is singular at this pose: a joint "
                                      "moves no mass (a massless link?)") from err
    f = free.size
    K = np.zeros((f, f))
    C = np.zeros((f, f))
    K[nb:, nb:] = np.diag([j.stiffness for j in spec.flexible_joints])
    C[nb:, nb:] = np.diag([j.damping for j in spec.flexible_joints])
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
    J_level = J[:, free]
    J_body = J_level.copy()
    J_body[:, :nb] = 0.0
    return SpatialLinearModel(spec, np.asarray(theta, dtype=float), spec.coordinates, 0.5 * (D + D.T), C, K, f_d,
                              f_v, -M[free, 0], -M[free, :6], J_level, J_body, tip_pose, points)


@dataclass(frozen=True)
class SpatialStateSpace:
    """y' = A y + B nu + accel_input a_x, y = [q (f), qd (f), road heights (c)]."""

    A: np.ndarray
    noise_inputs: np.ndarray  # (N, w): the corners' road innovations, or the six base accelerations
    accel_input: np.ndarray  # (N,)


def spatial_state_space(model: SpatialLinearModel, speed: float = 0.0) -> SpatialStateSpace:
    """State space at forward speed ``speed`` (m/s): the road height under corner i obeys
    rd_i = -alpha |v| r_i + nu_i, and its damper sees that rate."""
    f = model.n_free
    c = model.road_stiffness_inputs.shape[0]
    Dinv = np.linalg.inv(model.mass)
    A = np.zeros((2 * f + c, 2 * f + c))
    A[:f, f:2 * f] = np.eye(f)
    A[f:2 * f, :f] = -Dinv @ model.stiffness
    A[f:2 * f, f:2 * f] = -Dinv @ model.damping
    accel = np.zeros(2 * f + c)
    accel[f:2 * f] = Dinv @ model.forward_accel_input
    if not c:
        B = np.zeros((2 * f, 6))
        B[f:] = Dinv @ model.base_accel_inputs
        return SpatialStateSpace(A, B, accel)
    decay = model.spec.vehicle.road.alpha * abs(float(speed))
    A[f:2 * f, 2 * f:] = Dinv @ (model.road_stiffness_inputs - decay * model.road_damping_inputs).T
    A[2 * f:, 2 * f:] = -decay * np.eye(c)
    B = np.zeros((2 * f + c, c))
    B[f:2 * f] = Dinv @ model.road_damping_inputs.T
    B[2 * f:] = np.eye(c)
    return SpatialStateSpace(A, B, accel)


def track_correlations(vehicle) -> np.ndarray:
    """(c, c) rho_ij of the corners' tracks: 1 on the same track, track_correlation across."""
    track = np.array([corner.track for corner in vehicle.corners])
    return np.where(track[:, None] == track[None, :], 1.0, vehicle.track_correlation)


def delayed_road_intensity(vehicle, B: np.ndarray, speed: float, gain) -> np.ndarray:
    """(N, N) Q of the corners' road innovations, the delays between the corners included.

    Corner k meets a point of its track L = |x_k - x_j| (in the direction of travel) before corner j meets the
    same point of its own, so E[y(t) nu_j(t)] = X_j = q (sum_k rho_kj gain(k, L) + 1/2 sum of the corners side
    by side rho_kj B_k) and Q = sum_j X_j B_j^T + B_j X_j^T (MODEL.md section 8). ``gain(k, L)`` is the state's
    response to corner k's innovation met L behind: expm(A L / |v|) B_k in steady driving, the delay line's
    value while the speed changes.
    """
    q = road_noise_intensity(vehicle.road, speed)
    x = np.array([corner.x for corner in vehicle.corners])
    rho = track_correlations(vehicle)
    X = 0.5 * q * B @ (rho * (x[:, None] == x[None, :]))
    lead = np.sign(speed) * (x[:, None] - x[None, :])  # lead[k, j] > 0: k ahead of j
    for k, j in zip(*np.nonzero(lead > 0.0)):
        X[:, j] += q * rho[k, j] * gain(int(k), float(lead[k, j]))
    return X @ B.T + B @ X.T


def road_noise_intensity_matrix(model: SpatialLinearModel, ss: SpatialStateSpace, speed: float) -> np.ndarray:
    """(N, N) Q of A P + P A^T + Q = 0 in steady driving at ``speed`` (see :func:`delayed_road_intensity`)."""
    propagators = {}

    def gain(k: int, lead: float) -> np.ndarray:
        if lead not in propagators:
            propagators[lead] = expm(ss.A * (lead / abs(speed)))
        return propagators[lead] @ ss.noise_inputs[:, k]

    return delayed_road_intensity(model.spec.vehicle, ss.noise_inputs, speed, gain)


@dataclass(frozen=True)
class SpatialCovariance:
    """Covariances of a spatial model's free coordinates and tip at one pose.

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
        return self.state_covariance[:f, :f]

    @property
    def joint_velocity_covariance(self) -> np.ndarray:
        f = self.model.n_free
        return self.state_covariance[f:2 * f, f:2 * f]

    @property
    def tip_covariance(self) -> np.ndarray:
        """(3, 3) of the tip position (x, y, z), m^2."""
        return self.tip_pose_covariance[:3, :3]

    @property
    def tip_covariance_body(self) -> np.ndarray:
        return self.tip_pose_covariance_body[:3, :3]

    @property
    def tip_orientation_covariance(self) -> np.ndarray:
        """(3, 3) of the tip's small rotation (about x, y, z), rad^2."""
        return self.tip_pose_covariance[3:, 3:]

    @property
    def tip_velocity_covariance(self) -> np.ndarray:
        """(3, 3) of the tip's linear velocity, m^2/s^2."""
        return self.tip_twist_covariance[:3, :3]

    @property
    def principal(self) -> SpatialPrincipalAxes:
        return principal_axes_3d(self.tip_covariance)

    @property
    def principal_body(self) -> SpatialPrincipalAxes:
        return principal_axes_3d(self.tip_covariance_body)


def spatial_covariance_from_state(model: SpatialLinearModel, P: np.ndarray) -> SpatialCovariance:
    """Project a state covariance onto the tip (J P J^T), both measures."""
    f = model.n_free
    Pqq, Pvv = P[:f, :f], P[f:2 * f, f:2 * f]
    J, Jb = model.tip_jacobian, model.tip_jacobian_body

    def project(G: np.ndarray, C: np.ndarray) -> np.ndarray:
        X = G @ C @ G.T
        return 0.5 * (X + X.T)  # exactly symmetric, as a covariance message must be

    return SpatialCovariance(model, P, project(J, Pqq), project(Jb, Pqq), project(J, Pvv), project(Jb, Pvv))


def rest_state_covariance(model: SpatialLinearModel) -> np.ndarray:
    """(N, N) state covariance of a wheeled vehicle at rest on a random road (MODEL.md 5.2, both tracks).

    The body sits statically on its springs over the road heights, whose covariance is
    rho_ij sigma2 e^{-alpha |x_i - x_j|}; nothing moves, the arm is not deflected.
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
    return C0 @ heights @ C0.T


def spatial_stationary_covariance(spec, theta, speed: float = 0.0, *,
                                  model: SpatialLinearModel | None = None) -> SpatialCovariance:
    """Stationary covariance of a spatial model at joint positions ``theta`` (rad, chain order).

    Parameters
    ----------
    spec : the model (any base).
    theta : URDF joint positions, chain order.
    speed : forward speed, m/s (wheeled; at ``|speed| <= REST_SPEED`` the vehicle rests on the road).
    model : the linear model at ``theta``, if the caller has it (saves a rebuild).

    Raises
    ------
    SingularMassMatrixError, NoStationaryCovarianceError
        If the free coordinates' mass matrix is singular, or an excited mode is undamped.
    ModelSpecError
        If ``theta`` or ``speed`` is malformed.
    """
    from scipy.linalg import solve_continuous_lyapunov

    from .covariance import REST_SPEED, damping_is_definite

    speed = float(speed)
    if not np.isfinite(speed):
        raise ModelSpecError("speed", f"must be finite, got {speed}")
    if model is None:
        model = build_spatial_model(spec, theta)
    if spec.wheeled and abs(speed) <= REST_SPEED:
        return spatial_covariance_from_state(model, rest_state_covariance(model))
    ss = spatial_state_space(model, speed)
    if spec.wheeled:
        Q = road_noise_intensity_matrix(model, ss, speed)
    else:
        B = ss.noise_inputs
        Q = B @ np.diag(spec.intensities) @ B.T
    if not Q.any():
        return spatial_covariance_from_state(model, np.zeros_like(ss.A))
    if not damping_is_definite(model.damping):
        # some coordinate is undamped: only the eigenvalues can tell whether coupling damps every mode
        check_hurwitz(ss.A, f"model {spec.name or spec.model!r}")
    P = solve_continuous_lyapunov(ss.A, -Q)  # Bartels-Stewart, O(N^3)
    if not np.isfinite(P).all():
        raise NoStationaryCovarianceError("the stationary covariance is not finite")
    return spatial_covariance_from_state(model, 0.5 * (P + P.T))


def spatial_mean_deflection(model: SpatialLinearModel, forward_accel: float) -> np.ndarray:
    """(f,) steady mean deflection of the free coordinates under a constant forward acceleration, K q = f_ax a_x."""
    return np.linalg.solve(model.stiffness, model.forward_accel_input * float(forward_accel))
