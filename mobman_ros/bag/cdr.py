"""Hand-written CDR for the hot path: decoders of the inputs, an encoder of the per-estimate outputs.

* The decoders of what is read per joint state (JointState, the odometry's
  speed, an acceleration) read only the fields the estimator uses, where a
  generic decoder builds the whole message.
* :func:`stamped_doubles` writes a message that is a header and float64
  fields (every estimate's pose, velocity and principal; a simulated IMU's
  and tip's), :func:`decode_stamped_doubles` reads one (a campaign's IMU and
  tip), :func:`joint_state` writes a JointState (simulated recordings),
  :func:`marker_array` the markers of an estimate, :func:`diagnostic_array`
  and :func:`tf_message` the diagnostics and /tf_static from their mappings.

Everything else goes through rosbags (:mod:`.encode`). Each part stays for
its measured gain of the whole ``mobman-process`` (docs/fast-paths.md,
``benchmarks/bench_offline.py``); tests check them against rclpy's
serialiser and rosbags.

CDR as ROS 2 uses it: a 4-byte encapsulation header (``00 01 00 00`` for
little-endian CDR), then the fields, each aligned to its own size counted
from the end of that header; strings are a uint32 length including the
terminating NUL, then the bytes and the NUL.
"""

from __future__ import annotations

import struct
from functools import lru_cache, wraps
from typing import Any, Callable, NamedTuple

import numpy as np


from .errors import BagError

CDR_LE = b"\x00\x01\x00\x00"
_HEADER = struct.Struct("<iII")  # stamp (sec, nanosec), then the frame_id's length
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_STAMP = struct.Struct("<iI")


class CdrError(BagError):
    """A payload is not a valid CDR encoding of the expected type."""


class JointStateSample(NamedTuple):
    """What the estimator reads from a sensor_msgs/msg/JointState (a named tuple: one per message read)."""

    stamp: float  # s
    names: tuple[str, ...]
    positions: tuple[float, ...]  # rad (or m for prismatic joints)


class ImuSample(NamedTuple):
    """What the excitation estimate reads from a sensor_msgs/msg/Imu."""

    stamp: float  # s
    accel: tuple[float, float, float]  # m/s^2, gravity included
    rates: tuple[float, float, float] | None  # rad/s; None: the message has none (REP-145)


class StampedDoubles(NamedTuple):
    """A message that is a std_msgs/Header and float64 fields: its stamp, frame and fields."""

    stamp: float  # s
    frame_id: str
    values: tuple[float, ...]


#: sensor_msgs/msg/Imu is a header and 37 doubles: orientation (4) and its covariance (9), angular_velocity (3) and
#: its covariance (9), linear_acceleration (3) and its covariance (9)
IMU_DOUBLES = 37
_IMU_ORIENTATION_W, _IMU_ORIENTATION_COVARIANCE = 3, 4
_IMU_RATES, _IMU_RATES_COVARIANCE = slice(13, 16), 16
_IMU_ACCEL, _IMU_ACCEL_VARIANCES = slice(25, 28), [28, 32, 36]  # (the covariance's diagonal)
#: geometry_msgs/msg/PoseStamped: a header, the position (3) and the orientation (4)
POSE_DOUBLES = 7


def imu_values(accel, rates, accel_variance: float = 0.0) -> np.ndarray:
    """The 37 doubles of a sensor_msgs/msg/Imu of these readings, no orientation (its covariance[0] -1, REP-145)
    and, with ``rates`` None, no rates either; ``accel_variance`` on the acceleration covariance's diagonal."""
    values = np.zeros(IMU_DOUBLES)
    values[_IMU_ORIENTATION_W], values[_IMU_ORIENTATION_COVARIANCE] = 1.0, -1.0  # the identity, unknown
    values[_IMU_ACCEL] = accel
    values[_IMU_ACCEL_VARIANCES] = accel_variance
    if rates is None:
        values[_IMU_RATES_COVARIANCE] = -1.0
    else:
        values[_IMU_RATES] = rates
    return values


class ScalarSample(NamedTuple):
    """A stamped scalar: Odometry twist.twist.linear.x (m/s) or an acceleration's linear.x (m/s^2)."""

    stamp: float  # s
    value: float


@lru_cache(maxsize=64)  # one per output frame: built once, not per message
def _stamped_head(frame_id: str) -> bytes:
    """A std_msgs/Header's CDR with a zero stamp (bytes 4-12), then zeros to the 8-byte alignment of the doubles."""
    frame = frame_id.encode()
    head = CDR_LE + bytes(8) + _U32.pack(len(frame) + 1) + frame + b"\0"
    return head + bytes(-(len(head) - 4) % 8)


def stamped_doubles(sec: int, nanosec: int, frame_id: str, values: np.ndarray) -> bytes:
    """A message made of a std_msgs/Header and then float64 fields: PoseWithCovarianceStamped is 43 doubles
    (position, orientation, covariance), TwistWithCovarianceStamped 42, Vector3Stamped 3. The header is laid out
    once per frame; the stamp and the values are written after it (cheaper than building and serialising the
    rosbags message: docs/fast-paths.md).

    Raises
    ------
    CdrError
        If the stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec).
    """
    return stamped_head(sec, nanosec, frame_id) + np.ascontiguousarray(values, dtype="<f8").tobytes()


def stamped_head(sec: int, nanosec: int, frame_id: str) -> bytes:
    """The first part of a :func:`stamped_doubles` message, up to its doubles: followed by the doubles'
    little-endian bytes, it is the message. Raises as :func:`stamped_doubles`."""
    head = _stamped_head(frame_id)
    return head[:4] + _stamp(sec, nanosec) + head[12:]


def _stamp(sec: int, nanosec: int) -> bytes:
    """A builtin_interfaces/Time's CDR, or a CdrError if it does not fit one (int32 sec, uint32 nanosec)."""
    if not (-2 ** 31 <= sec < 2 ** 31 and 0 <= nanosec < 2 ** 32):
        raise CdrError("a stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec)")
    return _STAMP.pack(sec, nanosec)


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


def _guard(decode: Callable[..., Any]) -> Callable[..., Any]:
    def wrapped(data: bytes, *args) -> Any:
        try:
            return decode(data, *args)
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
    return JointStateSample(stamp, names, _doubles(count)(data, off))


_DOUBLES: dict[int, Callable] = {}  # n -> unpack_from of n little-endian doubles (the struct cache keys on the text)


def _doubles(count: int) -> Callable:
    """unpack_from of ``count`` little-endian doubles."""
    unpack = _DOUBLES.get(count)
    if unpack is None:
        if len(_DOUBLES) > 64:
            _DOUBLES.clear()
        unpack = _DOUBLES[count] = struct.Struct(f"<{count}d").unpack_from
    return unpack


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


@_guard
def decode_stamped_doubles(data: bytes, count: int) -> StampedDoubles:
    """Stamp, frame and the ``count`` float64 fields of a message that is a header and doubles (the inverse of
    :func:`stamped_doubles`): PoseStamped (:data:`POSE_DOUBLES`), Imu (:data:`IMU_DOUBLES`)."""
    stamp, end = _header_stamp(data)
    off = _align8(end)
    if off + 8 * count > len(data):
        raise CdrError(f"{count} doubles after the header in {len(data)} bytes")
    return StampedDoubles(stamp, data[16:end - 1].decode(), _doubles(count)(data, off))


def imu_readings_of(values: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, ...] | None]:
    """(linear acceleration, angular rates or None where the message has none, REP-145) of an Imu's 37 doubles."""
    return values[_IMU_ACCEL], None if values[_IMU_RATES_COVARIANCE] == -1.0 else values[_IMU_RATES]


def decode_imu(data: bytes) -> ImuSample:
    """Stamp, linear acceleration and angular rates (None where the message has none, REP-145) of a
    sensor_msgs/msg/Imu."""
    stamp, _, values = decode_stamped_doubles(data, IMU_DOUBLES)
    return ImuSample(stamp, *imu_readings_of(values))


def _pad(out: bytearray, size: int) -> None:
    """Zeros to the next multiple of ``size`` bytes, counted from the end of the encapsulation header."""
    out += bytes(-(len(out) - 4) % size)


def _put_u32(out: bytearray, value: int) -> None:
    """A uint32 (a sequence's length), aligned."""
    _pad(out, 4)
    out += _U32.pack(value)


def _put_string(out: bytearray, text: str) -> None:
    encoded = text.encode()
    _put_u32(out, len(encoded) + 1)
    out += encoded + b"\0"


def _put_stamp(out: bytearray, sec: int, nanosec: int) -> None:
    _pad(out, 4)
    out += _stamp(sec, nanosec)


@lru_cache(maxsize=64)  # one per publisher: its frame and names laid out once (docs/fast-paths.md)
def _joint_state_head(frame_id: str, names: tuple[str, ...]) -> bytes:
    """A JointState's CDR to the end of its names, the stamp zero (bytes 4-12)."""
    out = bytearray(CDR_LE + bytes(8))
    _put_string(out, frame_id)
    _put_u32(out, len(names))
    for name in names:
        _put_string(out, name)
    return bytes(out)


def joint_state(sec: int, nanosec: int, frame_id: str, names, positions, velocities=()) -> bytes:
    """The CDR of a sensor_msgs/msg/JointState (no efforts); the header and names laid out once per name list.

    Raises
    ------
    CdrError
        If the stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec).
    """
    out = bytearray(_joint_state_head(frame_id, tuple(names)))
    out[4:12] = _stamp(sec, nanosec)
    for values in (positions, velocities, ()):
        _put_u32(out, len(values))
        if len(values):
            _pad(out, 8)
            out += np.ascontiguousarray(values, dtype="<f8").tobytes()
    return bytes(out)


class Marker(NamedTuple):
    """The fields of a visualization_msgs/msg/Marker that :func:`marker_array` writes; the others stay at their
    defaults (action ADD, no lifetime, per-point colours, texture or mesh)."""

    sec: int
    nanosec: int
    frame_id: str
    ns: str
    id: int
    type: int
    position: tuple[float, float, float]  # m
    orientation: tuple[float, float, float, float]  # x, y, z, w
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]  # r, g, b, a
    points: np.ndarray  # (n, 3), m
    text: str


_MARKER_IDS = struct.Struct("<iii")  # id, type, action
_MARKER_POSE_SCALE = struct.Struct("<10d")  # position, orientation, scale
_MARKER_COLOR_LIFETIME = struct.Struct("<4fiI?")  # color (float32), lifetime (0), frame_locked (False)


def marker_array(markers: list[Marker]) -> bytes:
    """The CDR of a visualization_msgs/msg/MarkerArray (the markers of every estimate: cheaper than building and
    serialising rosbags' message objects, docs/fast-paths.md).

    Raises
    ------
    CdrError
        If a stamp does not fit builtin_interfaces/Time (int32 sec, uint32 nanosec).
    """
    out = bytearray(CDR_LE)
    _put_u32(out, len(markers))
    for m in markers:
        _put_stamp(out, m.sec, m.nanosec)
        _put_string(out, m.frame_id)
        _put_string(out, m.ns)
        _pad(out, 4)
        out += _MARKER_IDS.pack(m.id, m.type, 0)
        _pad(out, 8)
        out += _MARKER_POSE_SCALE.pack(*m.position, *m.orientation, *m.scale)
        out += _MARKER_COLOR_LIFETIME.pack(*m.color, 0, 0, False)
        points = np.ascontiguousarray(m.points, dtype="<f8").reshape(-1, 3)
        _put_u32(out, len(points))
        if len(points):
            _pad(out, 8)
            out += points.tobytes()
        _put_u32(out, 0)  # colors
        _put_string(out, "")  # texture_resource
        _put_stamp(out, 0, 0)  # texture: header, format, data
        _put_string(out, "")
        _put_string(out, "")
        _put_u32(out, 0)
        _put_u32(out, 0)  # uv_coordinates
        _put_string(out, m.text)
        _put_string(out, "")  # mesh_resource
        _put_string(out, "")  # mesh_file: filename, data
        _put_u32(out, 0)
        out += b"\0"  # mesh_use_embedded_materials
    return bytes(out)


def _encoder(msgtype: str) -> Callable:
    """A mapping encoder that names its type when a mapping does not fit it (a CdrError, as rosbags' is a
    BagError)."""
    def wrap(encode: Callable[[Any], bytes]) -> Callable[[Any], bytes]:
        @wraps(encode)
        def checked(message) -> bytes:
            try:
                return encode(message)
            except CdrError:
                raise
            except (AttributeError, TypeError, ValueError, struct.error) as err:
                raise CdrError(f"cannot encode a {msgtype}: {type(err).__name__}: {err}") from err
        return checked
    return wrap


def _text(value) -> str:
    return "" if value is None else str(value)


def _put_header(out: bytearray, header) -> None:
    """A std_msgs/Header from its mapping (a field left out is zero or empty, as for rosbags' encoder)."""
    header = header or {}
    stamp = header.get("stamp") or {}
    _put_stamp(out, int(stamp.get("sec") or 0), int(stamp.get("nanosec") or 0))
    _put_string(out, _text(header.get("frame_id")))


@_encoder("diagnostic_msgs/msg/DiagnosticArray")
def diagnostic_array(message) -> bytes:
    """The CDR of a diagnostic_msgs/msg/DiagnosticArray given as a mapping (:func:`mobman_ros.messages.
    diagnostics_message`'s), the bytes rosbags' encoder gives (no typestore to build: docs/fast-paths.md)."""
    out = bytearray(CDR_LE)
    _put_header(out, message.get("header"))
    statuses = message.get("status") or ()
    _put_u32(out, len(statuses))
    for status in statuses:
        level = status.get("level") or 0
        out.append(level[0] if isinstance(level, (bytes, bytearray)) else int(level))  # a byte: no alignment
        for field in ("name", "message", "hardware_id"):
            _put_string(out, _text(status.get(field)))
        values = status.get("values") or ()
        _put_u32(out, len(values))
        for pair in values:
            _put_string(out, _text(pair.get("key")))
            _put_string(out, _text(pair.get("value")))
    return bytes(out)


_TRANSFORM = struct.Struct("<7d")  # translation x, y, z; rotation x, y, z, w


@_encoder("tf2_msgs/msg/TFMessage")
def tf_message(message) -> bytes:
    """The CDR of a tf2_msgs/msg/TFMessage given as a mapping (:func:`mobman_ros.messages.tf_static_message`'s),
    the bytes rosbags' encoder gives; a rotation's w left out is 1, as the .msg says."""
    out = bytearray(CDR_LE)
    transforms = message.get("transforms") or ()
    _put_u32(out, len(transforms))
    for stamped in transforms:
        _put_header(out, stamped.get("header"))
        _put_string(out, _text(stamped.get("child_frame_id")))
        transform = stamped.get("transform") or {}
        translation, rotation = transform.get("translation") or {}, transform.get("rotation") or {}
        w = rotation.get("w")
        _pad(out, 8)
        out += _TRANSFORM.pack(*(float(translation.get(k) or 0.0) for k in "xyz"),
                               *(float(rotation.get(k) or 0.0) for k in "xyz"), 1.0 if w is None else float(w))
    return bytes(out)


#: msgtype -> hand-written encoder of its mapping (the writer's, before rosbags' generic one)
ENCODERS: dict[str, Callable[[Any], bytes]] = {
    "diagnostic_msgs/msg/DiagnosticArray": diagnostic_array,
    "tf2_msgs/msg/TFMessage": tf_message,
}


#: msgtype -> fast decoder of the fields the estimator reads.
DECODERS: dict[str, Callable[[bytes], Any]] = {
    "sensor_msgs/msg/JointState": decode_joint_state,
    "nav_msgs/msg/Odometry": decode_odometry_speed,
    "geometry_msgs/msg/AccelWithCovarianceStamped": decode_accel_x,
    "sensor_msgs/msg/Imu": decode_imu,
}
