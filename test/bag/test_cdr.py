"""Hand-written CDR codecs: byte for byte against rclpy's serialiser, mcap_ros2 and rosbags."""

import math
import struct

import numpy as np
import pytest

from mobman_ros.bag.cdr import (ENCODERS, CdrError, decode_accel_x, decode_joint_state, decode_odometry_speed)
from mobman_ros.bag.msgdefs import schema_text

RNG = np.random.default_rng(11)


def header(frame):
    return {"stamp": {"sec": int(RNG.integers(0, 2**31)), "nanosec": int(RNG.integers(0, 10**9))}, "frame_id": frame}


def xyz():
    return {k: float(v) for k, v in zip("xyz", RNG.standard_normal(3))}


def samples(msgtype):
    # frame ids of every length mod 8 exercise every alignment pad
    for frame in ("", "a", "ab", "odom", "base_footprint", "tip_frame_7", "1234567"):
        if msgtype.endswith("PoseWithCovarianceStamped"):
            yield {"header": header(frame), "pose": {"pose": {"position": xyz(), "orientation": {
                "x": 0.1, "y": -0.2, "z": 0.3, "w": 0.9}}, "covariance": RNG.standard_normal(36).tolist()}}
        elif msgtype.endswith("TwistWithCovarianceStamped"):
            yield {"header": header(frame), "twist": {"twist": {"linear": xyz(), "angular": xyz()},
                                                      "covariance": RNG.standard_normal(36).tolist()}}
        elif msgtype.endswith("MarkerArray"):
            yield marker_array(frame)
        else:
            yield {"header": header(frame), "vector": xyz()}


def marker(frame, marker_id, **fields):
    """A Marker mapping with every field, as mcap_ros2's generic encoder wants it."""
    base = {"header": header(frame), "ns": "tip_variance", "id": marker_id, "type": 4, "action": 0,
            "pose": {"position": xyz(), "orientation": {"x": 0.0, "y": 0.1, "z": 0.0, "w": 0.99}},
            "scale": xyz(), "color": {"r": 1.0, "g": 0.5, "b": 0.25, "a": 1.0}, "lifetime": {"sec": 3, "nanosec": 9},
            "frame_locked": False, "points": [xyz() for _ in range(marker_id)], "colors": [], "texture_resource": "",
            "texture": {"header": header(""), "format": "", "data": b""}, "uv_coordinates": [], "text": "label" * marker_id,
            "mesh_resource": "", "mesh_file": {"filename": "", "data": b""}, "mesh_use_embedded_materials": False}
    base.update(fields)
    return base


def marker_array(frame):
    """Markers like the node's (points as mappings and as an array), and one that fills every field."""
    points = RNG.standard_normal((5, 3))
    full = marker(frame, 3, ns="x" * len(frame), colors=[{"r": 0.5, "g": 0.25, "b": 1.0, "a": 0.125}] * 3,
                  uv_coordinates=[{"u": 0.5, "v": 0.75}] * 2, texture_resource="embedded://t",
                  texture={"header": header(frame[::-1]), "format": "png", "data": bytes(range(len(frame) + 3))},
                  mesh_file={"filename": "m.stl", "data": b"\x01\x02\x03"}, mesh_use_embedded_materials=True,
                  frame_locked=True, points=[])
    return {"markers": [marker(frame, 0), marker(frame, 2), marker(frame, 1, points=points), full]}


def plain(value):
    """The mapping with Point arrays spelled out as dicts, as mcap_ros2's generic encoder wants them."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [{"x": x, "y": y, "z": z} for x, y, z in value.tolist()]
    return value


@pytest.mark.parametrize("msgtype", sorted(ENCODERS))
def test_encoders_match_mcap_ros2_and_rclpy(msgtype):
    from mcap_ros2._dynamic import serialize_dynamic
    from rclpy.serialization import deserialize_message, serialize_message

    from mobman_ros.messages import fill_ros_message
    from mobman_ros.nodes.tip_variance import MESSAGE_CLASSES

    generic = serialize_dynamic(msgtype, schema_text(msgtype))[msgtype]
    cls = MESSAGE_CLASSES[msgtype]
    for msg in samples(msgtype):
        fast = ENCODERS[msgtype](msg)
        assert fast == generic(plain(msg))  # both zero the alignment padding
        assert fast == ENCODERS[msgtype](plain(msg))  # points as arrays or as mappings
        filled = fill_ros_message(cls(), msg)
        # rclpy (Fast CDR) leaves padding bytes uninitialised: compare what both decode to (float32
        # fields round on the way through), and the length
        theirs = serialize_message(filled)
        assert deserialize_message(fast, cls) == deserialize_message(theirs, cls)
        assert len(fast) == len(theirs)


def test_encoders_match_rosbags():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msg = next(samples("geometry_msgs/msg/Vector3Stamped"))
    ros = store.types["geometry_msgs/msg/Vector3Stamped"]
    Header, Time, Vector3 = (store.types[t] for t in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time",
                                                      "geometry_msgs/msg/Vector3"))
    obj = ros(header=Header(stamp=Time(**msg["header"]["stamp"]), frame_id=msg["header"]["frame_id"]),
              vector=Vector3(**msg["vector"]))
    assert ENCODERS["geometry_msgs/msg/Vector3Stamped"](msg) == bytes(
        store.serialize_cdr(obj, "geometry_msgs/msg/Vector3Stamped"))


@pytest.mark.parametrize("frame", ["", "a", "ab", "odom", "base_footprint", "tip_frame_7", "1234567"])
def test_batch_encoder_matches_the_single_ones(frame):
    # rows of header + doubles: the same bytes as the struct encoders, message by message, for every alignment
    from mobman_ros.bag.cdr import (pose_with_covariance_stamped, stamped_doubles_batch,
                                    twist_with_covariance_stamped, vector3_stamped)

    n = 5
    sec = RNG.integers(-2 ** 31, 2 ** 31, n)
    nanosec = RNG.integers(0, 10 ** 9, n)
    values = RNG.standard_normal((n, 43))
    values[0, :] = -0.0
    poses = stamped_doubles_batch(sec, nanosec, frame, values)
    twists = stamped_doubles_batch(sec, nanosec, frame, values[:, :42])
    vectors = stamped_doubles_batch(sec, nanosec, frame, values[:, :3])
    for i in range(n):
        stamp, v = (int(sec[i]), int(nanosec[i])), values[i].tolist()
        assert poses[i] == pose_with_covariance_stamped(stamp, frame, v[0:3], v[3:7], v[7:43])
        assert twists[i] == twist_with_covariance_stamped(stamp, frame, v[0:3], v[3:6], v[6:42])
        assert vectors[i] == vector3_stamped(stamp, frame, v[0:3])
    assert stamped_doubles_batch(sec[:0], nanosec[:0], frame, values[:0]) == []
    with pytest.raises(CdrError, match="stamp"):
        stamped_doubles_batch(np.array([2 ** 31]), np.array([0]), frame, values[:1])
    with pytest.raises(CdrError, match="stamp"):
        stamped_doubles_batch(np.array([0]), np.array([-1]), frame, values[:1])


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
