"""Hand-written CDR codecs for the few message types on the hot path.

mcap_ros2's generic codecs walk the message definition per field in Python
(50-100 us a message); the types read and written per joint state have a
fixed layout, so ``struct`` does them in a few microseconds. Everything else
goes through the generic codecs. Tests check these byte for byte against
rclpy's serialiser, mcap_ros2 and rosbags.

CDR as ROS 2 uses it: a 4-byte encapsulation header (``00 01 00 00`` for
little-endian CDR), then the fields, each aligned to its own size counted
from the end of that header; strings are a uint32 length including the
terminating NUL, then the bytes and the NUL.
"""

from __future__ import annotations

import struct
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np

from .errors import BagError

CDR_LE = b"\x00\x01\x00\x00"


class CdrError(BagError):
    """A payload is not a valid CDR encoding of the expected type."""


# -- encoding ---------------------------------------------------------------
_HEADER = struct.Struct("<iII")
_PAD = [b"\0" * n for n in range(8)]
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")


def _align(buf: bytearray, n: int) -> None:
    buf += _PAD[-(len(buf) - 4) % n]


def _put_string(buf: bytearray, text: str) -> None:
    _align(buf, 4)
    buf += _frame(text)[0]


def _put_bytes(buf: bytearray, data: bytes) -> None:
    _align(buf, 4)
    buf += _U32.pack(len(data))
    buf += data


_STAMP = struct.Struct("<iI")
_FRAMES: dict[str, tuple[bytes, int]] = {}  # text -> (its CDR string, its end offset after a stamp)


def _frame(text: str) -> tuple[bytes, int]:
    """The CDR string of ``text`` (a frame_id, a namespace, ...) and where it ends after a header's stamp.

    Cached: a node sends a handful of frames and names over and over.
    """
    got = _FRAMES.get(text)
    if got is None:
        data = text.encode()
        if len(_FRAMES) > 256:
            _FRAMES.clear()
        got = _FRAMES[text] = (_U32.pack(len(data) + 1) + data + b"\0", 4 + 8 + 4 + len(data) + 1)
    return got


def _head(sec: int, nanosec: int, frame_id: str) -> bytes:
    """Encapsulation and a std_msgs/Header, padded for an 8-byte field: how the stamped messages here begin."""
    frame, end = _frame(frame_id)
    return CDR_LE + _STAMP.pack(sec, nanosec) + frame + _PAD[-(end - 4) % 8]


def _xyz(v: Mapping[str, float]) -> tuple[float, float, float]:
    return v["x"], v["y"], v["z"]


_POSE_COV = struct.Struct("<7d36d")
_TWIST_COV = struct.Struct("<6d36d")
_VECTOR3 = struct.Struct("<3d")


# value-level encoders: the message from its field values (stamp = (sec, nanosec)); the mapping encoders
# below and mobman_ros.messages both go through these (or their batch form), so each layout is written down once
def pose_with_covariance_stamped(stamp: tuple[int, int], frame_id: str, position: tuple[float, float, float],
                                 orientation: tuple[float, float, float, float], covariance) -> bytes:
    """geometry_msgs/msg/PoseWithCovarianceStamped; orientation (x, y, z, w), covariance 36 row-major."""
    return _head(*stamp, frame_id) + _POSE_COV.pack(*position, *orientation, *covariance)


def twist_with_covariance_stamped(stamp: tuple[int, int], frame_id: str, linear: tuple[float, float, float],
                                  angular: tuple[float, float, float], covariance) -> bytes:
    """geometry_msgs/msg/TwistWithCovarianceStamped; covariance 36 row-major."""
    return _head(*stamp, frame_id) + _TWIST_COV.pack(*linear, *angular, *covariance)


def vector3_stamped(stamp: tuple[int, int], frame_id: str, vector: tuple[float, float, float]) -> bytes:
    """geometry_msgs/msg/Vector3Stamped."""
    return _head(*stamp, frame_id) + _VECTOR3.pack(*vector)


def stamped_doubles_batch(sec: np.ndarray, nanosec: np.ndarray, frame_id: str, values: np.ndarray) -> list[bytes]:
    """Messages made of a std_msgs/Header and then float64 fields, one per row: the batch form of the three above.

    PoseWithCovarianceStamped is 43 doubles (position, orientation,
    covariance), TwistWithCovarianceStamped 42, Vector3Stamped 3: ``values``
    is (n, that many). The same bytes as the encoders above, row by row (a
    test checks), at a fraction of the cost for hundreds of messages: the
    header of :func:`_head` is copied into every row and the stamps and the
    values are written over it as arrays.

    Raises
    ------
    CdrError
        If a stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec).
    """
    values = np.ascontiguousarray(values, dtype="<f8")
    n, k = values.shape
    sec, nanosec = np.asarray(sec), np.asarray(nanosec)
    if n and (sec.min() < -2 ** 31 or sec.max() >= 2 ** 31 or nanosec.min() < 0 or nanosec.max() >= 2 ** 32):
        raise CdrError("a stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec)")
    head = _head(0, 0, frame_id)  # encapsulation, then the stamp at bytes 4-12, then the frame and padding
    size = len(head) + 8 * k
    buf = np.empty((n, size), dtype=np.uint8)
    buf[:, :len(head)] = np.frombuffer(head, dtype=np.uint8)
    buf[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    buf[:, len(head):] = values.view(np.uint8).reshape(n, 8 * k)
    data = buf.tobytes()
    return [data[i:i + size] for i in range(0, n * size, size)]


def _stamp(header: Mapping[str, Any]) -> tuple[int, int]:
    return header["stamp"]["sec"], header["stamp"]["nanosec"]


def encode_pose_with_covariance_stamped(msg: Mapping[str, Any]) -> bytes:
    """geometry_msgs/msg/PoseWithCovarianceStamped from its mapping."""
    pose = msg["pose"]
    q = pose["pose"]["orientation"]
    return pose_with_covariance_stamped(_stamp(msg["header"]), msg["header"]["frame_id"],
                                        _xyz(pose["pose"]["position"]), (q["x"], q["y"], q["z"], q["w"]),
                                        pose["covariance"])


def encode_twist_with_covariance_stamped(msg: Mapping[str, Any]) -> bytes:
    """geometry_msgs/msg/TwistWithCovarianceStamped from its mapping."""
    twist = msg["twist"]
    return twist_with_covariance_stamped(_stamp(msg["header"]), msg["header"]["frame_id"],
                                         _xyz(twist["twist"]["linear"]), _xyz(twist["twist"]["angular"]),
                                         twist["covariance"])


def encode_vector3_stamped(msg: Mapping[str, Any]) -> bytes:
    """geometry_msgs/msg/Vector3Stamped from its mapping."""
    return vector3_stamped(_stamp(msg["header"]), msg["header"]["frame_id"], _xyz(msg["vector"]))


_I32X3 = struct.Struct("<3i")
_POSE_SCALE = struct.Struct("<10d")
_RGBA = struct.Struct("<4f")
_UV = struct.Struct("<2f")
_BOOL = struct.Struct("<?")


_COLOR_LIFETIME_LOCKED = struct.Struct("<4fiI?")


class Marker(NamedTuple):
    """The fields of a visualization_msgs/msg/Marker as plain values, for :func:`marker_array`.

    ``stamp`` is (sec, nanosec); ``points`` an (n, 3) array or a sequence of
    (x, y, z); colours (r, g, b, a); ``texture`` (stamp or None for the
    marker's, frame_id, format, data); ``mesh_file`` (filename, data).
    """

    stamp: tuple[int, int]
    frame_id: str
    ns: str
    id: int
    type: int
    action: int = 0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    scale: tuple[float, float, float] = (0.01, 0.01, 0.01)
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    lifetime: tuple[int, int] = (0, 0)
    frame_locked: bool = False
    points: Any = ()
    colors: Any = ()
    texture_resource: str = ""
    texture: tuple = (None, "", "", b"")
    uv_coordinates: Any = ()
    text: str = ""
    mesh_resource: str = ""
    mesh_file: tuple[str, bytes] = ("", b"")
    mesh_use_embedded_materials: bool = False


def _put_header(buf: bytearray, stamp: tuple[int, int], frame_id: str) -> None:
    """A std_msgs/Header inside a message (stamp (sec, nanosec), frame_id)."""
    _align(buf, 4)
    buf += _STAMP.pack(*stamp)
    buf += _frame(frame_id)[0]


def _put_sequence_length(buf: bytearray, n: int) -> None:
    _align(buf, 4)
    buf += _U32.pack(n)


def _put_marker(buf: bytearray, m: Marker) -> None:
    _put_header(buf, m.stamp, m.frame_id)
    _put_string(buf, m.ns)
    _align(buf, 4)
    buf += _I32X3.pack(m.id, m.type, m.action)
    _align(buf, 8)
    buf += _POSE_SCALE.pack(*m.position, *m.orientation, *m.scale)
    # (8-aligned here: the floats, ints and the bool need no padding)
    buf += _COLOR_LIFETIME_LOCKED.pack(*m.color, *m.lifetime, m.frame_locked)
    points = m.points
    _put_sequence_length(buf, len(points))
    if len(points):
        # 24-byte elements keep the 8-byte alignment of the first: pack them in one go
        _align(buf, 8)
        if type(points) is np.ndarray:
            buf += np.ascontiguousarray(points, dtype="<f8").reshape(-1, 3).tobytes()
        else:  # a few (x, y, z): struct is quicker than making an array
            buf += struct.pack(f"<{3 * len(points)}d", *(v for point in points for v in point))
    texture_stamp, texture_frame, texture_format, texture_data = m.texture
    if len(m.colors) or m.texture_resource or texture_frame or texture_format or texture_data or len(m.uv_coordinates):
        _put_sequence_length(buf, len(m.colors))
        for c in m.colors:
            buf += _RGBA.pack(*c)
        _put_string(buf, m.texture_resource)
        _put_header(buf, texture_stamp or m.stamp, texture_frame)
        _put_string(buf, texture_format)
        _put_bytes(buf, texture_data)
        _put_sequence_length(buf, len(m.uv_coordinates))
        for uv in m.uv_coordinates:
            buf += _UV.pack(*uv)
    else:  # (every marker of the node): the same fields, empty, in one go
        _align(buf, 4)
        sec, nanosec = texture_stamp or m.stamp
        buf += _EMPTY_COLORS_TO_UV.pack(0, 1, sec, nanosec, 1, 1, 0, 0)
    _put_string(buf, m.text)
    if m.mesh_resource or m.mesh_file[0] or m.mesh_file[1]:
        _put_string(buf, m.mesh_resource)
        _put_string(buf, m.mesh_file[0])
        _put_bytes(buf, m.mesh_file[1])
        buf += _BOOL.pack(m.mesh_use_embedded_materials)
    else:
        _align(buf, 4)
        buf += _EMPTY_MESH.pack(1, 1, 0, m.mesh_use_embedded_materials)


# The empty fields of a Marker, each 4-aligned after the one before (an empty string is its length 1 and a NUL,
# padded to 4): colors [] | texture_resource "" | texture header stamp (sec, nanosec), frame_id "" | format "" |
# data [] | uv_coordinates []; and mesh_resource "" | mesh_file filename "", data [] | mesh_use_embedded_materials.
# (Pad bytes are zeros: each "4x" is an empty string's NUL and its 3 bytes of padding.)
_EMPTY_COLORS_TO_UV = struct.Struct("<I" "I4x" "iI" "I4x" "I4x" "I" "I")
_EMPTY_MESH = struct.Struct("<I4x" "I4x" "I" "?")


def marker_array(markers: Sequence[Marker]) -> bytes:
    """visualization_msgs/msg/MarkerArray from its markers' values."""
    buf = bytearray(CDR_LE)
    buf += _U32.pack(len(markers))
    for marker in markers:
        _put_marker(buf, marker)
    return bytes(buf)


def _marker_values(m: Mapping[str, Any]) -> Marker:
    """A Marker mapping (every field present) as values."""
    p, q, texture = m["pose"]["position"], m["pose"]["orientation"], m["texture"]
    points = m["points"]
    if not isinstance(points, np.ndarray):
        points = [_xyz(point) for point in points]
    return Marker(_stamp(m["header"]), m["header"]["frame_id"], m["ns"], m["id"], m["type"], m["action"], _xyz(p),
                  (q["x"], q["y"], q["z"], q["w"]), _xyz(m["scale"]),
                  tuple(m["color"][k] for k in "rgba"), (m["lifetime"]["sec"], m["lifetime"]["nanosec"]),
                  m["frame_locked"], points, [tuple(c[k] for k in "rgba") for c in m["colors"]],
                  m["texture_resource"], (_stamp(texture["header"]), texture["header"]["frame_id"], texture["format"],
                                          texture["data"]),
                  [(uv["u"], uv["v"]) for uv in m["uv_coordinates"]], m["text"], m["mesh_resource"],
                  (m["mesh_file"]["filename"], m["mesh_file"]["data"]), m["mesh_use_embedded_materials"])


def encode_marker_array(msg: Mapping[str, Any]) -> bytes:
    """visualization_msgs/msg/MarkerArray from its mapping (every Marker field present)."""
    return marker_array([_marker_values(m) for m in msg["markers"]])


#: msgtype -> encoder of its mapping (the layout of ``mobman_ros.messages``).
ENCODERS: dict[str, Callable[[Mapping[str, Any]], bytes]] = {
    "geometry_msgs/msg/PoseWithCovarianceStamped": encode_pose_with_covariance_stamped,
    "geometry_msgs/msg/TwistWithCovarianceStamped": encode_twist_with_covariance_stamped,
    "geometry_msgs/msg/Vector3Stamped": encode_vector3_stamped,
    "visualization_msgs/msg/MarkerArray": encode_marker_array,
}


# -- decoding ----------------------------------------------------------------
class JointStateSample(NamedTuple):
    """What the estimator reads from a sensor_msgs/msg/JointState (a named tuple: one per message read)."""

    stamp: float  # s
    names: tuple[str, ...]
    positions: tuple[float, ...]  # rad (or m for prismatic joints)


class ScalarSample(NamedTuple):
    """A stamped scalar: Odometry twist.twist.linear.x (m/s) or an acceleration's linear.x (m/s^2)."""

    stamp: float  # s
    value: float




def _check_encapsulation(data: bytes) -> None:
    if data[:4] != CDR_LE:
        raise CdrError(f"not little-endian CDR (encapsulation {data[:4].hex() or 'missing'})")


def _string(data: bytes, off: int) -> tuple[str, int]:
    off += -(off - 4) % 4
    (n,) = _U32.unpack_from(data, off)
    off += 4
    if n == 0 or off + n > len(data) or data[off + n - 1] != 0:
        raise CdrError(f"bad string at byte {off - 4}")
    return data[off:off + n - 1].decode(), off + n


def _skip_string(data: bytes, off: int) -> int:
    """The offset after a string that is not read (checked, not decoded)."""
    off += -(off - 4) % 4
    (n,) = _U32.unpack_from(data, off)
    end = off + 4 + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        raise CdrError(f"bad string at byte {off}")
    return end


def _header_stamp(data: bytes) -> tuple[float, int]:
    """Stamp in seconds and the offset after the frame_id (not read)."""
    if data[:4] != CDR_LE:
        _check_encapsulation(data)
    sec, nanosec, n = _HEADER.unpack_from(data, 4)
    end = 16 + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        raise CdrError("bad string at byte 12")
    return sec + nanosec * 1e-9, end


def _align8(off: int) -> int:
    return off + (-(off - 4) % 8)


def _guard(decode: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    def wrapped(data: bytes) -> Any:
        try:
            return decode(data)
        except (struct.error, UnicodeDecodeError) as err:
            raise CdrError(f"truncated or malformed payload ({len(data)} bytes): {err}") from err

    wrapped.__doc__ = decode.__doc__
    wrapped.__name__ = decode.__name__
    return wrapped


# the last name block seen and its names: a publisher sends the same names every time, and the same
# bytes parse to the same names (CDR strings delimit themselves), so only a changed block is parsed
_last_names: tuple[bytes, tuple[str, ...]] = (b"", ())


@_guard
def decode_joint_state(data: bytes) -> JointStateSample:
    """Stamp, names and positions of a sensor_msgs/msg/JointState (velocity and effort are not read)."""
    global _last_names
    stamp, off = _header_stamp(data)
    off += -(off - 4) % 4
    block, names = _last_names
    if data.startswith(block, off) and block:
        off += len(block)
    else:
        start = off
        (count,) = _U32.unpack_from(data, off)
        off += 4
        if count > len(data):
            raise CdrError(f"name sequence of {count} in {len(data)} bytes")
        parsed = []
        for _ in range(count):
            name, off = _string(data, off)
            parsed.append(name)
        names = tuple(parsed)
        _last_names = (data[start:off], names)
    off += -(off - 4) % 4
    (count,) = _U32.unpack_from(data, off)
    off += 4
    if count:
        off = _align8(off)
    if off + 8 * count > len(data):
        raise CdrError(f"position sequence of {count} in {len(data)} bytes")
    unpack = _DOUBLES.get(count)
    if unpack is None:
        if len(_DOUBLES) > 64:
            _DOUBLES.clear()
        unpack = _DOUBLES[count] = struct.Struct(f"<{count}d").unpack_from
    return JointStateSample(stamp, names, unpack(data, off))


_DOUBLES: dict[int, Callable] = {}  # n -> unpack_from of n little-endian doubles (the struct cache keys on the text)


@_guard
def decode_odometry_speed(data: bytes) -> ScalarSample:
    """Stamp and twist.twist.linear.x of a nav_msgs/msg/Odometry."""
    stamp, off = _header_stamp(data)
    off = _skip_string(data, off)  # child_frame_id
    off = _align8(off) + 8 * (7 + 36)  # past pose.pose and pose.covariance
    (speed,) = _F64.unpack_from(data, off)
    return ScalarSample(stamp, speed)


@_guard
def decode_accel_x(data: bytes) -> ScalarSample:
    """Stamp and accel.accel.linear.x of a geometry_msgs/msg/AccelWithCovarianceStamped."""
    stamp, off = _header_stamp(data)
    (accel,) = _F64.unpack_from(data, _align8(off))
    return ScalarSample(stamp, accel)


#: msgtype -> fast decoder of the fields the estimator reads.
DECODERS: dict[str, Callable[[bytes], Any]] = {
    "sensor_msgs/msg/JointState": decode_joint_state,
    "nav_msgs/msg/Odometry": decode_odometry_speed,
    "geometry_msgs/msg/AccelWithCovarianceStamped": decode_accel_x,
}
