"""Principal axes: closed form against numpy's symmetric eigensolver."""

import numpy as np
import pytest

from mobman_ros.core.dynamics.principal import ellipse_points, principal_axes


def test_against_eigh():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((500, 2, 2))
    cov = X @ np.swapaxes(X, -1, -2)
    pa = principal_axes(cov)
    w, V = np.linalg.eigh(cov)
    np.testing.assert_allclose(pa.variances, w[:, ::-1], rtol=1e-10, atol=1e-13)
    major = V[:, :, 1]
    direction = np.stack([np.cos(pa.major_axis_angle), np.sin(pa.major_axis_angle)], axis=-1)
    np.testing.assert_allclose(np.abs(np.einsum("pi,pi->p", major, direction)), 1.0, rtol=1e-9)
    assert np.all(pa.major_axis_angle > -np.pi / 2) and np.all(pa.major_axis_angle <= np.pi / 2)


def test_single_link_direction():
    # rank-one tip covariance along J = l(-sin, cos): major axis is perpendicular to the link (4.23)
    th = np.radians(30.0)
    J = np.array([-np.sin(th), np.cos(th)])
    pa = principal_axes(np.outer(J, J)[None])
    assert pa.variances[0, 1] == pytest.approx(0.0, abs=1e-15)
    assert np.degrees(pa.major_axis_angle[0]) == pytest.approx(120.0 - 180.0)


def test_ellipse_points_lie_on_the_ellipse():
    cov = np.array([[4.0, 1.0], [1.0, 2.0]])
    pa = principal_axes(cov)
    pts = ellipse_points([1.0, -2.0], pa, k=2.0, n=50) - [1.0, -2.0]
    m = np.einsum("pi,ij,pj->p", pts, np.linalg.inv(cov), pts)
    np.testing.assert_allclose(m, 4.0, rtol=1e-10)


def test_rejects_bad_shapes():
    with pytest.raises(ValueError):
        principal_axes(np.eye(3))
    from mobman_ros.core.errors import NumericalError

    with pytest.raises(NumericalError, match="non-finite"):
        principal_axes(np.full((2, 2), np.nan))


def test_3d_against_eigh():
    """Variances largest first, each axis an eigenvector of its variance, the frame right-handed."""
    from mobman_ros.core.dynamics.principal import principal_axes_3d

    rng = np.random.default_rng(1)
    X = rng.standard_normal((300, 3, 3))
    cov = (X @ np.swapaxes(X, -1, -2)).reshape(30, 10, 3, 3)
    pa = principal_axes_3d(cov)
    assert pa.variances.shape == (30, 10, 3) and pa.axes.shape == (30, 10, 3, 3)
    w = np.linalg.eigvalsh(cov)
    np.testing.assert_allclose(pa.variances, w[..., ::-1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cov @ pa.axes, pa.axes * pa.variances[..., None, :], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(pa.axes), 1.0, rtol=1e-12)
    rank_one = principal_axes_3d(np.outer([1.0, 2.0, 2.0], [1.0, 2.0, 2.0]))
    assert rank_one.variances[0] == pytest.approx(9.0) and rank_one.variances[1:].min() >= 0.0  # never negative
    with pytest.raises(ValueError):
        principal_axes_3d(np.eye(2))
    from mobman_ros.core.errors import NumericalError

    with pytest.raises(NumericalError, match="non-finite"):
        principal_axes_3d(np.full((3, 3), np.inf))
