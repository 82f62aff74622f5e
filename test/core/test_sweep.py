"""Vectorised sweeps equal independent per-pose solves."""

import numpy as np
import scipy.linalg

from planar_reference.builder import build_linear_model
from planar_reference.statespace import build_state_space
from mobman_ros.core.analysis.sweep import pose_grid, sweep_poses


def per_pose_major_variance(spec, theta, speed):
    """Straightforward loop: scipy Bartels-Stewart per pose, numpy eigh for the principal variance."""
    out = []
    for th in theta:
        m = build_linear_model(spec, th)
        ss = build_state_space(m, speed)
        A, B = ss.A[0], ss.noise_inputs[0]
        if spec.wheeled:
            q = 2 * spec.road.alpha * spec.road.variance * abs(speed)
            if spec.model == "half_car":
                X = scipy.linalg.expm(A * spec.wheelbase / abs(speed)) @ B[:, 0]
                Q = q * (np.outer(B[:, 0], B[:, 0]) + np.outer(B[:, 1], B[:, 1]) + np.outer(X, B[:, 1])
                         + np.outer(B[:, 1], X))
            else:
                Q = q * B @ B.T
        else:
            Q = B @ np.diag(spec.base_excitation.intensities) @ B.T
        P = scipy.linalg.solve_continuous_lyapunov(A, -Q)
        f = m.n_free
        J = m.tip_jacobian[0, :2]
        out.append(np.linalg.eigvalsh(J @ P[:f, :f] @ J.T)[-1])
    return np.array(out)


def test_sweep_equals_per_pose(nonwheeled, quarter_car, half_car):
    """The sweep (the chain model, batched, on worker processes) against the planar builder and scipy pose by pose."""
    from mobman_ros.core.model.robot import planar_as_chain

    rng = np.random.default_rng(2)
    for spec, speed in ((nonwheeled, 0.0), (quarter_car, 4.0), (half_car, 4.0)):
        theta = rng.uniform(-np.pi, np.pi, (40, 2))
        res = sweep_poses(planar_as_chain(spec), theta, speed, chunk=16)  # several chunks
        np.testing.assert_allclose(res.principal_variances[:, 0], per_pose_major_variance(spec, theta, speed),
                                   rtol=1e-9)
        assert np.abs(res.principal_variances[:, 2]).max() < 1e-12 * res.principal_variances[:, 0].max()


def test_pose_grid_order(quarter_car):
    axes = {"elbow": np.array([0.0, 1.0]), "shoulder": np.array([0.1, 0.2, 0.3])}
    theta = pose_grid(quarter_car, axes, np.array([9.0, 9.0]))
    assert theta.shape == (6, 2)
    np.testing.assert_allclose(theta[:3, 1], 0.0)  # elbow is the first (slow) axis
    np.testing.assert_allclose(theta[:3, 0], [0.1, 0.2, 0.3])
