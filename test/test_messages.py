"""The per-estimate payloads, decoded by rclpy and rosbags, say what the estimate says (MODEL.md section 2)."""

import math

import numpy as np
import pytest

from conftest import CONFIG
from mobman_ros import messages
from mobman_ros.estimator import TipVarianceEstimator
from mobman_ros.messages import planar_covariance


def payloads(estimate, frame):
    """(pose, velocity, principal) CDR payloads of one estimate."""
    return messages.estimate_payloads(estimate, frame)


@pytest.fixture(scope="module")
def estimate(quarter_car):
    est = TipVarianceEstimator(quarter_car)
    est.on_odometry(12.25, 3.0)
    return est.on_joint_state(12.25, ["shoulder", "elbow"], [0.3, -0.7])


@pytest.mark.parametrize("frame", ["", "a", "odom", "base_footprint", "1234567"])  # every alignment pad
def test_payloads_decode_to_the_estimate(estimate, quarter_car, frame):
    """A planar model's messages: its tip in the x-z plane, turned about y, the covariances at x, z and rot y
    (against the planar formulation's (x, z, angle), MODEL.md section 2), the rest zero."""
    from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, Vector3Stamped
    from rclpy.serialization import deserialize_message

    from planar_reference.builder import build_linear_model
    from planar_reference.covariance import stationary_covariance

    pose_cdr, twist_cdr, principal_cdr = payloads(estimate, frame)
    pose = deserialize_message(pose_cdr, PoseWithCovarianceStamped)
    assert (pose.header.stamp.sec, pose.header.stamp.nanosec, pose.header.frame_id) == (12, 250_000_000, frame)
    p, q = pose.pose.pose.position, pose.pose.pose.orientation
    assert (p.x, p.y, p.z) == tuple(estimate.tip_position) and abs(p.y) < 1e-15
    model = build_linear_model(quarter_car, [0.3, -0.7])
    reference = stationary_covariance(model, 3.0)
    x, z, angle = model.tip_position[0].tolist() + [-0.4]  # the tip's planar angle: the sum of the joints'
    np.testing.assert_allclose([p.x, p.z], [x, z], rtol=1e-12)
    # a rotation about +y by -angle (the planar angle is about -y); the mean deflection turns it by micro-radians
    assert abs(q.x) < 1e-12 and abs(q.z) < 1e-12 and math.isclose(2 * math.atan2(q.y, q.w), -angle, abs_tol=1e-5)
    assert np.array(pose.pose.covariance).tobytes() == estimate.pose_covariance.ravel().tobytes()
    R = reference.tip_covariance_full[0]
    np.testing.assert_allclose(planar_covariance(pose.pose.covariance), R, rtol=1e-9, atol=1e-10 * R.max())
    cov6 = np.array(pose.pose.covariance).reshape(6, 6)
    assert np.abs(cov6[[1, 3, 5]]).max() < 1e-12 * R.max() and np.abs(cov6[:, [1, 3, 5]]).max() < 1e-12 * R.max()

    twist = deserialize_message(twist_cdr, TwistWithCovarianceStamped)
    assert twist.header.frame_id == frame
    assert not any(getattr(v, a) for v in (twist.twist.twist.linear, twist.twist.twist.angular) for a in "xyz")
    V = reference.tip_velocity_covariance_full[0]
    np.testing.assert_allclose(planar_covariance(twist.twist.covariance), V, rtol=1e-9, atol=1e-10 * V.max())

    principal = deserialize_message(principal_cdr, Vector3Stamped)
    assert principal.header.frame_id == frame
    variances = (principal.vector.x, principal.vector.y, principal.vector.z)
    assert variances == tuple(estimate.principal_variances)
    # major and minor of the (x, z) block, then the plane's normal (y): zero
    np.testing.assert_allclose(variances[:2], np.linalg.eigvalsh(R[:2, :2])[::-1], rtol=1e-9)
    assert abs(variances[2]) < 1e-12 * variances[0]


def test_each_estimate_has_its_own_messages(quarter_car):
    # a moving arm at changing speed, a stamp that rounds up to the next second: each decodes to its estimate
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message

    est = TipVarianceEstimator(quarter_car)
    poses = []
    for k in range(40):
        t = 100.0 + 0.01 * k + (0.0099999999996 if k == 20 else 0.0)
        est.on_odometry(t, 0.1 * k)
        e = est.on_joint_state(t, ["shoulder", "elbow"], [0.3 + 0.01 * k, -0.7])
        poses.append(payloads(e, "base_footprint")[0])
        pose = deserialize_message(poses[-1], PoseWithCovarianceStamped)
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == messages.stamp_parts(e.stamp)
        assert (pose.pose.pose.position.x, pose.pose.pose.position.z) == (e.tip_position[0], e.tip_position[2])
        assert np.array(pose.pose.covariance).tobytes() == e.pose_covariance.ravel().tobytes()
    assert len(set(poses)) == 40


def test_payloads_decode_with_rosbags(estimate):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    pose = store.deserialize_cdr(payloads(estimate, "base_footprint")[0],
                                 "geometry_msgs/msg/PoseWithCovarianceStamped")
    assert pose.header.frame_id == "base_footprint" and pose.pose.pose.position.x == estimate.tip_position[0]
    assert pose.pose.covariance.tobytes() == estimate.pose_covariance.ravel().tobytes()
    principal = store.deserialize_cdr(payloads(estimate, "x")[2], "geometry_msgs/msg/Vector3Stamped")
    assert principal.vector.x == estimate.principal_variances[0]


@pytest.mark.parametrize("seconds,parts", [(0.0, (0, 0)), (1.5, (1, 500_000_000)), (2.9999999999, (3, 0)),
                                           (-0.25, (-1, 750_000_000)), (1767225600.01, (1767225600, 10_000_000))])
def test_stamp_parts(seconds, parts):
    sec, nanosec = messages.stamp_parts(seconds)
    assert 0 <= nanosec < 1_000_000_000
    assert sec == parts[0] and abs(nanosec - parts[1]) <= 240  # float seconds carry 0.24 us at epoch times
    assert messages.stamp_msg(seconds) == {"sec": sec, "nanosec": nanosec}


@pytest.mark.parametrize("frame", ["", "base_footprint", "abc"])
def test_markers_payload_draws_the_estimate(estimate, frame):
    # a planar model's ellipsoid: its (x, z) section checked against the 2x2 covariance itself (inverse), flat
    # across the plane; the links in the plane; the label
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    k, scale = 3.0, 10.0
    msg = deserialize_message(messages.markers_payload(estimate, frame, k, scale), MarkerArray)
    assert [m.id for m in msg.markers] == [0, 2, 3]
    assert all(m.ns == "tip_variance" and m.header.frame_id == frame and m.action == Marker.ADD for m in msg.markers)
    assert all((m.header.stamp.sec, m.header.stamp.nanosec) == (12, 250_000_000) for m in msg.markers)
    sphere, links, label = msg.markers
    assert sphere.type == Marker.SPHERE
    centre = estimate.tip_position
    assert (sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z) == tuple(centre)
    q = sphere.pose.orientation
    x, y, z, w = q.x, q.y, q.z, q.w
    axes = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    semi = 0.5 * np.array([sphere.scale.x, sphere.scale.y, sphere.scale.z])
    cov = estimate.tip_covariance[np.ix_([0, 2], [0, 2])] * scale ** 2
    # the ellipsoid's two in-plane axes: their ends lie on the k-sigma ellipse of the (x, z) covariance
    in_plane = [i for i in range(3) if abs(axes[1, i]) < 1e-9]
    assert len(in_plane) == 2 and semi[3 - sum(in_plane)] <= 1e-6
    for i in in_plane:
        d = semi[i] * axes[[0, 2], i]
        assert d @ np.linalg.inv(cov) @ d == pytest.approx(k ** 2, rel=1e-12)  # (reached 1e-15)
    np.testing.assert_array_equal([(p.x, p.y, p.z) for p in links.points], estimate.joint_positions)
    assert not estimate.joint_positions[:, 1].any()
    major_mm = math.sqrt(np.linalg.eigvalsh(cov)[-1]) / scale * 1e3
    assert label.type == Marker.TEXT_VIEW_FACING and label.text == f"major sigma {major_mm:.2f} mm, {estimate.regime}"
    assert (label.pose.position.x, label.pose.position.z) == (centre[0], centre[2] + 0.15)
    assert sphere.color.r == 1.0 and abs(sphere.color.g - 0.3) < 1e-7  # float32


def test_markers_payload_decodes_with_rosbags(estimate):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msg = store.deserialize_cdr(messages.markers_payload(estimate, "base_footprint"), "visualization_msgs/msg/MarkerArray")
    assert [m.id for m in msg.markers] == [0, 2, 3] and len(msg.markers[1].points) == 3
    assert msg.markers[2].text.startswith("major sigma")


def test_spatial_pose_and_ellipsoid_orientations():
    """A URDF arm's estimate's pose and SPHERE marker: their quaternions, turned back into matrices by the formula
    written here, are the tip frame (the mean rotation vector applied by Rodrigues) and the principal axes; the
    ellipsoid's scale is 2 k sqrt(variance) per axis."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from mobman_ros.core.model.robot import load_any_model
    from mobman_ros.estimator import TipVarianceEstimator
    from mobman_ros.messages import estimate_payloads, markers_payload

    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    est = TipVarianceEstimator(spec)
    theta = [0.7, -1.1, 1.5, -1.8, -1.4, 0.3]
    for k in range(30):
        est.on_odometry(0.01 * k, 0.02 * k)
        out = est.on_joint_state(0.01 * k, spec.joint_names, theta)

    def matrix(q):  # unit quaternion (x, y, z, w) -> rotation matrix
        x, y, z, w = q.x, q.y, q.z, q.w
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])

    pose = deserialize_message(estimate_payloads(out, "base_footprint")[0], PoseWithCovarianceStamped)
    r = out.mean[3:]
    angle = np.linalg.norm(r)
    K = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) / max(angle, 1e-300)
    mean_rotation = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    np.testing.assert_allclose(matrix(pose.pose.pose.orientation), mean_rotation @ out.nominal_tip[:3, :3], atol=1e-12)
    markers = deserialize_message(markers_payload(out, "base_footprint", 3.0, 10.0), MarkerArray).markers
    sphere = next(m for m in markers if m.type == 2)
    np.testing.assert_allclose(matrix(sphere.pose.orientation), out.principal.axes, atol=1e-12)
    np.testing.assert_allclose([sphere.scale.x, sphere.scale.y, sphere.scale.z],
                               2 * 3.0 * 10.0 * np.sqrt(out.principal.variances), rtol=1e-12)


def test_quaternions_equal_scipys():
    """The pose's quaternions against scipy's Rotation: from matrices (every branch of Shepperd's method: turns
    near 0 and pi about each axis, random ones) and a small rotation vector applied after; w >= 0."""
    from scipy.spatial.transform import Rotation

    from mobman_ros.messages import _quaternion, _turned

    rng = np.random.default_rng(2)
    vectors = [np.zeros(3)] + [np.pi * (1 - 1e-9) * e for e in np.eye(3)] + [0.1 * e for e in np.eye(3)]
    vectors += list(Rotation.random(200, random_state=3).as_rotvec())
    for v in vectors:
        R = Rotation.from_rotvec(v)
        want = R.as_quat(canonical=True)
        np.testing.assert_allclose(_quaternion(R.as_matrix()), want if want[3] > 1e-12 else np.abs(want),
                                   atol=1e-12)
        for small in (rng.normal(scale=1e-3, size=3), rng.normal(scale=1e-6, size=3), np.zeros(3)):
            got = np.array(_turned(small, _quaternion(R.as_matrix())))
            ref = (Rotation.from_rotvec(small) * R).as_quat()
            assert got[3] >= 0.0
            np.testing.assert_allclose(got, ref * np.sign(ref @ got), atol=1e-12)
