"""Spatial chains on a shaken base (MODEL.md section 8): mass matrix, tip Jacobian, stationary covariance.

One model (:class:`~mobman_ros.core.spatial_spec.SpatialModelSpec`: a URDF
chain with flexible joints), algorithms over it:

* :func:`chain_kinematics`: at a pose, the rigid-body mass matrix over the
  base's six velocity coordinates [v_x, v_y, v_z, w_x, w_y, w_z] (at the
  chain root's origin, root axes) and the chain joints, ``sum m Jv^T Jv +
  Jw^T I Jw`` over every body (full inertia tensors), and the tip frame's
  6 x (6 + n) geometric Jacobian (rows: linear, then angular velocity, in
  root axes);
* :func:`spatial_stationary_covariance`: the non-wheeled base, its six
  accelerations white with the model's intensities; the joint deflections
  obey ``D qdd + C qd + K q = -M_qp a`` and the stationary state covariance
  solves the Lyapunov equation by Bartels-Stewart (scipy), O(N^3).

Checked against pinocchio (``crba``, ``getFrameJacobian``) on URDFs this
code never wrote, against the planar builder on planar chains, and against
the frequency-domain integral (``test/core/test_spatial.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chain import Chain
from .errors import ModelSpecError, NoStationaryCovarianceError
from .linalg import check_hurwitz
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


def _point_jacobian(point: np.ndarray, n_carrying: int, axes_w: np.ndarray, origins_w: np.ndarray,
                    n: int) -> tuple[np.ndarray, np.ndarray]:
    """(3, 6 + n) linear and angular Jacobians of a point moving with the body carried by joints 0..n_carrying-1."""
    Jv = np.zeros((3, 6 + n))
    Jw = np.zeros((3, 6 + n))
    Jv[:, :3] = np.eye(3)
    Jv[:, 3:6] = -_skew(point)  # v + w x p
    Jw[:, 3:6] = np.eye(3)
    if n_carrying:
        z = axes_w[:n_carrying]
        Jv[:, 6:6 + n_carrying] = np.cross(z, point - origins_w[:n_carrying]).T
        Jw[:, 6:6 + n_carrying] = z.T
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
    frames = np.empty((n, 4, 4))  # each joint's child frame in the root frame
    axes_w = np.empty((n, 3))
    origins_w = np.empty((n, 3))
    T = np.eye(4)
    for j in range(n):
        T = T @ chain.origins[j]
        axes_w[j] = T[:3, :3] @ chain.axes[j]
        origins_w[j] = T[:3, 3]
        R = np.eye(4)
        R[:3, :3] = _axis_rotation(chain.axes[j], theta[j])
        T = T @ R
        frames[j] = T
    M = np.zeros((6 + n, 6 + n))
    for body in chain.bodies:
        carrier = frames[body.frame] if body.frame >= 0 else np.eye(4)
        pose = carrier @ body.transform
        Jv, Jw = _point_jacobian(pose[:3, 3], body.frame + 1, axes_w, origins_w, n)
        inertia = pose[:3, :3] @ body.inertia @ pose[:3, :3].T
        M += body.mass * Jv.T @ Jv + Jw.T @ inertia @ Jw
    tip = (frames[-1] if n else np.eye(4)) @ chain.tip_transform
    Jv, Jw = _point_jacobian(tip[:3, 3], n, axes_w, origins_w, n)
    return ChainKinematics(0.5 * (M + M.T), np.vstack([Jv, Jw]), tip, np.vstack([origins_w, tip[:3, 3]]))


@dataclass(frozen=True)
class SpatialCovariance:
    """Stationary covariances of a spatial chain at one pose.

    Attributes
    ----------
    coordinates : the free coordinates (the flexible joints).
    joint_covariance, joint_velocity_covariance : (f, f) of the deflections and their rates.
    tip_pose_covariance : (6, 6) of the tip's [x, y, z, rot x, rot y, rot z] small motion, root frame
        (ROS order), m^2 / m rad / rad^2.
    tip_twist_covariance : (6, 6) of its [linear; angular] velocity.
    kinematics : the rigid-body terms at the pose.
    """

    coordinates: tuple[str, ...]
    joint_covariance: np.ndarray
    joint_velocity_covariance: np.ndarray
    tip_pose_covariance: np.ndarray
    tip_twist_covariance: np.ndarray
    kinematics: ChainKinematics

    @property
    def tip_covariance(self) -> np.ndarray:
        """(3, 3) of the tip position (x, y, z), m^2."""
        return self.tip_pose_covariance[:3, :3]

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


def flexible_matrices(spec, kin: ChainKinematics):
    """(D, C, K, F, J) over the flexible joints: mass, damping, stiffness, base coupling M_qp, tip Jacobian."""
    idx = 6 + np.array(spec.flexible_indices, dtype=int)
    D = kin.mass_matrix[np.ix_(idx, idx)]
    F = kin.mass_matrix[idx, :6]
    K = np.diag([j.stiffness for j in spec.flexible_joints])
    C = np.diag([j.damping for j in spec.flexible_joints])
    return D, C, K, F, kin.tip_jacobian[:, idx]


def spatial_stationary_covariance(spec, theta) -> SpatialCovariance:
    """Stationary covariance of a non-wheeled spatial model at joint positions ``theta`` (rad, chain order).

    Raises
    ------
    SingularMassMatrixError, NoStationaryCovarianceError
        If the flexible joints' mass matrix is singular, or a mode is undamped.
    """
    from scipy.linalg import solve_continuous_lyapunov

    from .errors import SingularMassMatrixError

    kin = chain_kinematics(spec.chain, theta)
    D, C, K, F, J = flexible_matrices(spec, kin)
    f = D.shape[0]
    try:
        np.linalg.cholesky(D)
    except np.linalg.LinAlgError as err:
        raise SingularMassMatrixError("the flexible joints' mass matrix is singular at this pose: a joint moves "
                                      "no mass (a massless link?)") from err
    Dinv = np.linalg.inv(D)
    A = np.block([[np.zeros((f, f)), np.eye(f)], [-Dinv @ K, -Dinv @ C]])
    B = np.vstack([np.zeros((f, 6)), -Dinv @ F])
    Q = B @ np.diag(spec.intensities) @ B.T
    if not Q.any():
        P = np.zeros((2 * f, 2 * f))
    else:
        check_hurwitz(A, f"model {spec.name or spec.model!r}")
        P = solve_continuous_lyapunov(A, -Q)
        P = 0.5 * (P + P.T)
    if not np.isfinite(P).all():
        raise NoStationaryCovarianceError("the stationary covariance is not finite")
    Pqq, Pvv = P[:f, :f], P[f:, f:]
    return SpatialCovariance(spec.flexible_names, Pqq, Pvv, J @ Pqq @ J.T, J @ Pvv @ J.T, kin)
