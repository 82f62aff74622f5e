"""Hand-written CDR (the input decoders, the per-estimate encoders): against rclpy's serialiser and rosbags."""

import math
import struct

import numpy as np
import pytest

from mobman_ros.bag.cdr import CdrError, decode_accel_x, decode_joint_state, decode_odometry_speed

RNG = np.random.default_rng(11)


def serialize(message) -> bytes:
    """rosbags' CDR (little-endian) of one of its message objects: the reference the encoders are checked against."""
    from mobman_ros.bag.encode import typestore

    return bytes(typestore().serialize_cdr(message, message.__msgtype__))


@pytest.mark.parametrize("frame", ["", "a", "ab", "odom", "base_footprint", "tip_frame_7", "1234567"])
def test_the_stamped_doubles_encoder_matches_rosbags_and_rclpy(frame):
    # a header + doubles, for every alignment pad of the frame id: the bytes rosbags serialises for the same
    # messages, and what rclpy's deserialiser reads back
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message

    from mobman_ros.bag.cdr import stamped_doubles
    from mobman_ros.bag.encode import typestore

    T = typestore().types
    for i in range(5):
        sec, nanosec = int(RNG.integers(-2 ** 31, 2 ** 31)), int(RNG.integers(0, 10 ** 9))
        v = RNG.standard_normal(43) if i else np.full(43, -0.0)
        header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nanosec), frame)
        point, vector = T["geometry_msgs/msg/Point"](*v[:3]), T["geometry_msgs/msg/Vector3"]
        pose = T["geometry_msgs/msg/Pose"](point, T["geometry_msgs/msg/Quaternion"](*v[3:7]))
        ours = stamped_doubles(sec, nanosec, frame, v)
        assert ours == serialize(T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header, T["geometry_msgs/msg/PoseWithCovariance"](pose, v[7:43].copy())))
        twist = T["geometry_msgs/msg/Twist"](vector(*v[:3]), vector(*v[3:6]))
        assert stamped_doubles(sec, nanosec, frame, v[:42]) == serialize(
            T["geometry_msgs/msg/TwistWithCovarianceStamped"](
                header, T["geometry_msgs/msg/TwistWithCovariance"](twist, v[6:42].copy())))
        assert stamped_doubles(sec, nanosec, frame, v[:3]) == serialize(
            T["geometry_msgs/msg/Vector3Stamped"](header, vector(*v[:3])))
        ros = deserialize_message(ours, PoseWithCovarianceStamped)
        assert (ros.header.stamp.sec, ros.header.stamp.nanosec, ros.header.frame_id) == (sec, nanosec, frame)
        assert list(ros.pose.covariance) == v[7:43].tolist()
    with pytest.raises(CdrError, match="stamp"):
        stamped_doubles(2 ** 31, 0, frame, np.zeros(3))
    with pytest.raises(CdrError, match="stamp"):
        stamped_doubles(0, -1, frame, np.zeros(3))


@pytest.mark.parametrize("frame", ["", "a", "base_link", "1234567"])
@pytest.mark.parametrize("names", [[], ["a"], ["shoulder_pan_joint", "elbow"], ["j1", "j22", "j333", "j4444"]])
def test_the_joint_state_encoder_matches_rosbags_and_rclpy(frame, names):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from mobman_ros.bag.cdr import joint_state
    from mobman_ros.bag.encode import typestore

    T = typestore().types
    for velocities in (False, True):
        sec, nanosec = int(RNG.integers(-2 ** 31, 2 ** 31)), int(RNG.integers(0, 10 ** 9))
        positions = RNG.standard_normal(len(names))
        speeds = RNG.standard_normal(len(names)) if velocities else np.zeros(0)
        ours = joint_state(sec, nanosec, frame, names, positions, speeds)
        header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nanosec), frame)
        assert ours == serialize(T["sensor_msgs/msg/JointState"](header, list(names), positions, speeds,
                                                                 np.zeros(0)))
        ros = deserialize_message(ours, JointState)
        assert (ros.header.stamp.sec, ros.header.frame_id, list(ros.name)) == (sec, frame, names)
        assert list(ros.position) == positions.tolist() and list(ros.velocity) == speeds.tolist()
    with pytest.raises(CdrError, match="stamp"):
        joint_state(2 ** 31, 0, frame, names, np.zeros(len(names)))


@pytest.mark.parametrize("frame", ["", "a", "base_footprint", "1234567"])
@pytest.mark.parametrize("ns", ["", "tip_variance", "abc"])
def test_the_marker_array_encoder_matches_rosbags_and_rclpy(frame, ns):
    # every alignment pad of the frame, the namespace, the label and the points' count: the bytes rosbags
    # serialises for the same markers (its message objects, every other field at its default), and what rclpy
    # reads back
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from mobman_ros.bag.cdr import Marker, marker_array
    from mobman_ros.bag.encode import typestore

    T = typestore().types
    empty = np.zeros(0, dtype=np.uint8)

    def theirs(m: Marker):
        header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](m.sec, m.nanosec), m.frame_id)
        default_header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), "")
        return T["visualization_msgs/msg/Marker"](
            header, m.ns, m.id, m.type, 0,
            T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*m.position),
                                        T["geometry_msgs/msg/Quaternion"](*m.orientation)),
            T["geometry_msgs/msg/Vector3"](*m.scale), T["std_msgs/msg/ColorRGBA"](*m.color),
            T["builtin_interfaces/msg/Duration"](0, 0), False,
            [T["geometry_msgs/msg/Point"](*xyz) for xyz in m.points.tolist()], [], "",
            T["sensor_msgs/msg/CompressedImage"](default_header, "", empty), [], m.text, "",
            T["visualization_msgs/msg/MeshFile"]("", empty), False)

    for count in range(6):
        markers = []
        for i in range(count):
            sec, nanosec = int(RNG.integers(-2 ** 31, 2 ** 31)), int(RNG.integers(0, 10 ** 9))
            v = RNG.standard_normal(10)
            points = RNG.standard_normal((int(RNG.integers(0, 9)), 3))
            text = ["", "x", "major sigma 1.25 mm, stationary\nspeed limit 1.3 m/s", "\u03c3 \u00b1 2"][i % 4]
            markers.append(Marker(sec=sec, nanosec=nanosec, frame_id=frame, ns=ns,
                                  id=int(RNG.integers(-2 ** 31, 2 ** 31)), type=int(i * 2), position=tuple(v[:3]),
                                  orientation=tuple(v[3:7]), scale=tuple(v[7:]),
                                  color=tuple(RNG.uniform(0, 1, 4).astype(np.float32).tolist()), points=points,
                                  text=text))
        ours = marker_array(markers)
        assert ours == serialize(T["visualization_msgs/msg/MarkerArray"]([theirs(m) for m in markers]))
        ros = deserialize_message(ours, MarkerArray).markers
        assert [(m.header.stamp.sec, m.header.frame_id, m.ns, m.id, m.text) for m in ros] == [
            (m.sec, frame, ns, m.id, m.text) for m in markers]
        assert all([[p.x, p.y, p.z] for p in r.points] == m.points.tolist() for r, m in zip(ros, markers))
    with pytest.raises(CdrError, match="stamp"):
        marker_array([Marker(sec=2 ** 31, nanosec=0, frame_id=frame, ns=ns, id=0, type=2, position=(0.0,) * 3,
                             orientation=(0.0,) * 4, scale=(0.0,) * 3, color=(0.0,) * 4, points=np.zeros((0, 3)),
                             text="")])


@pytest.mark.parametrize("frame", ["", "imu", "base_link", "1234567"])
def test_the_imu_and_pose_decoders_read_what_rclpy_writes(frame):
    """Imu (its rates, or none: REP-145) and PoseStamped as rclpy serialises them; and the Imu of imu_values, as
    stamped_doubles writes it, is the message rosbags serialises of those readings."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from mobman_ros.bag.cdr import (IMU_DOUBLES, POSE_DOUBLES, decode_imu, decode_stamped_doubles, imu_values,
                                    stamped_doubles)
    from mobman_ros.bag.encode import typestore

    for rates in (True, False):
        imu = Imu()
        imu.header.stamp.sec, imu.header.stamp.nanosec, imu.header.frame_id = 1_767_225_600, 123_456_789, frame
        a, w = RNG.standard_normal(3), RNG.standard_normal(3)
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = a.tolist()
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = w.tolist()
        imu.angular_velocity_covariance[0] = 0.01 if rates else -1.0
        got = decode_imu(serialize_message(imu))
        assert got.stamp == 1_767_225_600 + 123_456_789e-9 and got.accel == tuple(a)
        assert got.rates == (tuple(w) if rates else None)
        ours = stamped_doubles(1, 2, frame, imu_values(a, w if rates else None))
        T = typestore().types
        theirs = serialize(T["sensor_msgs/msg/Imu"](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, 2), frame),
            T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0), np.array([-1.0] + [0.0] * 8),
            T["geometry_msgs/msg/Vector3"](*(w if rates else np.zeros(3))),
            np.array([0.0 if rates else -1.0] + [0.0] * 8), T["geometry_msgs/msg/Vector3"](*a), np.zeros(9)))
        assert ours == theirs and decode_stamped_doubles(ours, IMU_DOUBLES).frame_id == frame
    pose = PoseStamped()
    pose.header.stamp.sec, pose.header.frame_id = 5, frame
    v = RNG.standard_normal(7)
    p, q = pose.pose.position, pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = v.tolist()
    assert decode_stamped_doubles(serialize_message(pose), POSE_DOUBLES) == (5.0, frame, tuple(v))
    with pytest.raises(CdrError, match="doubles"):
        decode_stamped_doubles(serialize_message(pose), POSE_DOUBLES + 1)
    with pytest.raises(CdrError):
        decode_stamped_doubles(serialize_message(pose)[:20], POSE_DOUBLES)


def test_joint_state_names_follow_every_change():
    # the decoder reuses the names of an unchanged name block: a changed one, in any frame, is parsed afresh
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    sequence = [("base", ["a", "b"]), ("base", ["a", "b"]), ("base", ["a", "c"]), ("odom", ["a", "c"]),
                ("x", ["a", "c"]), ("base", ["a"]), ("base", ["a", "b", "c"]), ("", []), ("", ["a", "b"])]
    for frame, names in sequence:
        js = JointState()
        js.header.frame_id, js.name, js.position = frame, names, [float(len(n)) for n in names]
        got = decode_joint_state(serialize_message(js))
        assert got.names == tuple(names) and got.positions == tuple(js.position)


def test_decoders_read_rclpy_messages():
    from geometry_msgs.msg import AccelWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    for frame in ("", "a", "base_link", "1234567"):
        for names in ([], ["shoulder"], ["shoulder", "elbow", "wrist_3_joint"]):
            js = JointState()
            js.header.stamp.sec, js.header.stamp.nanosec, js.header.frame_id = 17, 123456789, frame
            js.name = names
            js.position = RNG.standard_normal(len(names)).tolist()
            js.velocity = [1.0] * len(names)
            got = decode_joint_state(serialize_message(js))
            assert got.names == tuple(names) and got.positions == tuple(js.position)
            assert got.stamp == 17 + 123456789e-9
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = frame, frame + "_child"
        odom.header.stamp.sec = 5
        odom.pose.pose.position.x = 99.0
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = 2.25, -7.0
        got = decode_odometry_speed(serialize_message(odom))
        assert (got.stamp, got.value) == (5.0, 2.25)
        acc = AccelWithCovarianceStamped()
        acc.header.frame_id = frame
        acc.accel.accel.linear.x, acc.accel.accel.linear.y = -1.5, 3.0
        assert decode_accel_x(serialize_message(acc)).value == -1.5


def test_decoders_reject_damaged_payloads():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    data = serialize_message(JointState(name=["shoulder", "elbow"], position=[0.1, 0.2]))
    # every cut into the fields it reads (velocity and effort come after the positions and are not read)
    end = data.index(struct.pack("<d", 0.2)) + 8
    for cut in range(end):
        with pytest.raises(CdrError):
            decode_joint_state(data[:cut])
    with pytest.raises(CdrError, match="little-endian"):
        decode_joint_state(b"\x00\x00\x00\x00" + data[4:])  # big-endian: left to the generic decoder
    assert math.isfinite(decode_joint_state(data).positions[1])


@pytest.mark.parametrize("frame", ["", "a", "base_footprint", "1234567"])
def test_the_diagnostics_and_tf_encoders_match_rosbags_and_rclpy(frame):
    # every alignment pad of the strings, the byte level between them, the statuses' and values' counts: the
    # bytes rosbags serialises for the same messages (its message objects), and what rclpy reads back (the
    # TFMessage: rosbags, as tf2_msgs is not among rclpy's wheels)
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from mobman_ros.bag.cdr import diagnostic_array, tf_message
    from mobman_ros.bag.encode import typestore

    T = typestore().types
    texts = ["", "x", "ab", "abc", "rate_joint_states_hz", "\u03c3 \u00b1 2", "dropped_odometry: speed 2.0 m/s"]
    for count in range(4):
        sec, nanosec = int(RNG.integers(-2 ** 31, 2 ** 31)), int(RNG.integers(0, 10 ** 9))
        statuses = [{"level": int(RNG.integers(0, 4)), "name": texts[i % 7], "message": texts[(i + 3) % 7],
                     "hardware_id": texts[(i + 5) % 7],
                     "values": [{"key": texts[(i + k) % 7], "value": texts[(2 * k) % 7]} for k in range(i + count)]}
                    for i in range(count)]
        mapping = {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}, "status": statuses}
        header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nanosec), frame)
        theirs = T["diagnostic_msgs/msg/DiagnosticArray"](header, [T["diagnostic_msgs/msg/DiagnosticStatus"](
            s["level"], s["name"], s["message"], s["hardware_id"],
            [T["diagnostic_msgs/msg/KeyValue"](v["key"], v["value"]) for v in s["values"]]) for s in statuses])
        ours = diagnostic_array(mapping)
        assert ours == serialize(theirs)
        ros = deserialize_message(ours, DiagnosticArray)
        assert [(s.level, s.name, [v.key for v in s.values]) for s in ros.status] == [
            (bytes([s["level"]]), s["name"], [v["key"] for v in s["values"]]) for s in statuses]

        v = RNG.standard_normal((count, 7))
        transforms = [{"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame},
                       "child_frame_id": texts[i % 7],
                       "transform": {"translation": dict(zip("xyz", v[i, :3].tolist())),
                                     "rotation": dict(zip("xyzw", v[i, 3:].tolist()))}} for i in range(count)]
        theirs = T["tf2_msgs/msg/TFMessage"]([T["geometry_msgs/msg/TransformStamped"](
            header, t["child_frame_id"], T["geometry_msgs/msg/Transform"](
                T["geometry_msgs/msg/Vector3"](*v[i, :3]), T["geometry_msgs/msg/Quaternion"](*v[i, 3:])))
            for i, t in enumerate(transforms)])
        ours = tf_message({"transforms": transforms})
        assert ours == serialize(theirs)
        ros = typestore().deserialize_cdr(ours, "tf2_msgs/msg/TFMessage").transforms
        assert [(t.child_frame_id, t.transform.rotation.w) for t in ros] == [
            (t["child_frame_id"], t["transform"]["rotation"]["w"]) for t in transforms]


def test_the_diagnostics_and_tf_encoders_fill_defaults_as_rosbags_encoder_does():
    """A field a mapping leaves out is zero or empty (a rotation's w 1, as the .msg says), as for the generic
    encoder the writer uses for every other type; a value that fits no field is a CdrError naming the type."""
    from mobman_ros.bag.cdr import ENCODERS
    from mobman_ros.bag.encode import encoder_for
    from mobman_ros.bag.msgdefs import schema_text

    cases = {"diagnostic_msgs/msg/DiagnosticArray": [
                 {}, {"header": {}}, {"status": [{}]}, {"status": [{"level": b"\x02", "values": [{}]}]},
                 {"header": {"frame_id": "odom"}, "status": [{"name": "n", "values": [{"key": "k"}]}]}],
             "tf2_msgs/msg/TFMessage": [
                 {}, {"transforms": [{}]}, {"transforms": [{"transform": {"rotation": {"x": 0.5}}}]},
                 {"transforms": [{"header": {"stamp": {"sec": 3}}, "child_frame_id": "tip",
                                  "transform": {"translation": {"y": 2.0}}}]}]}
    for msgtype, mappings in cases.items():
        generic = encoder_for(msgtype, schema_text(msgtype))
        for mapping in mappings:
            assert ENCODERS[msgtype](mapping) == generic(mapping), mapping
    with pytest.raises(CdrError, match="DiagnosticArray"):
        ENCODERS["diagnostic_msgs/msg/DiagnosticArray"]({"status": [{"level": 256}]})
    with pytest.raises(CdrError, match="TFMessage"):
        ENCODERS["tf2_msgs/msg/TFMessage"]({"transforms": [{"transform": {"translation": {"x": "far"}}}]})
    with pytest.raises(CdrError, match="stamp"):
        ENCODERS["tf2_msgs/msg/TFMessage"]({"transforms": [{"header": {"stamp": {"sec": 2 ** 31}}}]})
