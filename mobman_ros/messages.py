"""Message contents of the tip-variance outputs.

One place decides what every output message says, for the node and
``mobman-process`` alike, so live and offline outputs are the same bytes.
The messages of every estimate (pose, velocity, principal, markers) are
built here as CDR payloads from the estimate's values: the node publishes
them and ``mobman-process`` writes them, by the hand-written encoders of
:mod:`mobman_ros.bag.cdr` (:func:`~mobman_ros.bag.cdr.stamped_doubles`,
:func:`~mobman_ros.bag.cdr.marker_array`). The occasional ones
(diagnostics, /tf_static) are plain mappings, which the bag writer encodes
and the node fills into rclpy messages (:func:`fill_ros_message`).

Topics (relative names; the node publishes them under its own namespace
``tip_variance/``):

* ``pose``: geometry_msgs/msg/PoseWithCovarianceStamped, the tip frame
  (nominal + mean deflection) and the 6 x 6 covariance of (x, y, z, rot x,
  rot y, rot z), MODEL.md sections 2 and 8 (a planar model's chain lies in
  the x-z plane: its entries sit at x, z and rot y, the rest 0);
* ``velocity``: geometry_msgs/msg/TwistWithCovarianceStamped, the tip
  twist's 6 x 6 covariance (the mean twist is zero);
* ``principal``: geometry_msgs/msg/Vector3Stamped with x, y, z = the tip
  position's major, middle and minor variances (m^2);
* ``markers``: visualization_msgs/msg/MarkerArray (the k-sigma ellipsoid,
  the links, a label);
* ``/diagnostics``: diagnostic_msgs/msg/DiagnosticArray.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Mapping, NamedTuple

import numpy as np

from .bag.cdr import Marker, marker_array, stamped_doubles, stamped_head
from .core.kernels import moments as M
from .estimator.core import Estimate
from .estimator.online import OTHER_JOINTS, Counters

TYPES = {
    "pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "velocity": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "principal": "geometry_msgs/msg/Vector3Stamped",
    "markers": "visualization_msgs/msg/MarkerArray",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "tf_static": "tf2_msgs/msg/TFMessage",
}


#: Where a planar chain's (x, z, angle) entries sit in a row-major ROS 6x6 covariance
#: (x, y, z, rot x, rot y, rot z); rot y = -planar angle (MODEL.md section 2).
ROS_COVARIANCE_INDEX = (0, 2, 4)
ROS_COVARIANCE_SIGN = np.array([1.0, 1.0, -1.0])
# flat positions in the row-major 6x6 and signs of the 9 entries of a planar (x, z, angle) covariance
_ROS_FLAT = [6 * r + c for r in ROS_COVARIANCE_INDEX for c in ROS_COVARIANCE_INDEX]
_ROS_SIGNS = np.outer(ROS_COVARIANCE_SIGN, ROS_COVARIANCE_SIGN).ravel()


def planar_covariance(cov6) -> np.ndarray:
    """The (3, 3) covariance of (x, z, planar angle) in a ROS 6x6 covariance (a planar chain's in-plane block)."""
    flat = np.asarray(cov6, dtype=float).ravel()
    return (flat[_ROS_FLAT] * _ROS_SIGNS).reshape(3, 3)


def stamp_parts(seconds: float) -> tuple[int, int]:
    """builtin_interfaces/Time (sec, nanosec) from seconds."""
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def stamp_msg(seconds: float) -> dict[str, int]:
    """builtin_interfaces/Time from seconds."""
    sec, nanosec = stamp_parts(seconds)
    return {"sec": sec, "nanosec": nanosec}


#: where an input's time comes from: its header stamp, or its arrival (a node's clock; a bag's log time)
STAMP_SOURCES = ("header", "receive")


def ns_seconds(ns: int) -> float:
    """Seconds of a time in ns as its header stamp reads them (sec + nanosec * 1e-9, as the decoders do): the
    same float, not one a rounding away."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return sec + nanosec * 1e-9


def stamp_seconds(stamp: Any) -> float:
    """Seconds from a builtin_interfaces/Time (object or mapping)."""
    sec = stamp["sec"] if isinstance(stamp, Mapping) else stamp.sec
    nanosec = stamp["nanosec"] if isinstance(stamp, Mapping) else stamp.nanosec
    return float(sec) + float(nanosec) * 1e-9


def imu_readings(msg: Any) -> tuple[tuple[float, float, float], tuple[float, float, float] | None]:
    """(linear acceleration m/s^2, angular rates rad/s or None) of a sensor_msgs/Imu (rclpy or rosbags object);
    None where the message says it has no rates (angular_velocity_covariance[0] = -1, REP-145)."""
    a, w = msg.linear_acceleration, msg.angular_velocity
    rates = None if msg.angular_velocity_covariance[0] == -1.0 else (float(w.x), float(w.y), float(w.z))
    return (float(a.x), float(a.y), float(a.z)), rates


def header(seconds: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": stamp_msg(seconds), "frame_id": frame_id}


def header_ns(stamp_ns: int, frame_id: str) -> dict[str, Any]:
    """A std_msgs/Header stamped exactly ``stamp_ns`` (float seconds near 2026 keep only ~0.24 us)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def vector3_payload(stamp: tuple[int, int], frame_id: str, vector) -> bytes:
    """Vector3Stamped (CDR)."""
    return stamped_doubles(*stamp, frame_id, np.asarray(vector, dtype=float))


# visualization_msgs/Marker type constants
SPHERE, LINE_STRIP, TEXT_VIEW_FACING = 2, 4, 9
MARKER_NS = "tip_variance"
_NO_POINTS = np.zeros((0, 3))


def _label(major_sigma: float, regime: str, note: str) -> str:
    """The marker label: the true major sigma (m, shown in mm), the regime, and the node's decisions if any."""
    text = f"major sigma {major_sigma * 1e3:.2f} mm, {regime}"
    return f"{text}\n{note}" if note else text


# The quaternions are written out here, not taken from scipy's Rotation, whose per-call cost is a sizeable part of a
# node's update (the gain: docs/fast-paths.md; checked against scipy in test_messages)
def _quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0, of a rotation matrix orthonormal to rounding (the chain's, eigh's axes): Shepperd's
    method, from the largest of the four squared components."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    return q if q[3] >= 0.0 else tuple(-v for v in q)


def _turned(rotation_vector, q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """The quaternion of a small rotation (a rotation vector, rad, in the same axes) applied after q; w >= 0."""
    a, b, c = rotation_vector
    angle = math.sqrt(a * a + b * b + c * c)
    k = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(0.5 * angle) / angle  # sin(angle / 2) / angle
    pw, px, py, pz = math.cos(0.5 * angle), k * a, k * b, k * c
    x, y, z, w = q
    out = (pw * x + px * w + py * z - pz * y, pw * y - px * z + py * w + pz * x,
           pw * z + px * y - py * x + pz * w, pw * w - px * x - py * y - pz * z)
    return out if out[3] >= 0.0 else tuple(-v for v in out)


def estimate_payloads(est: Estimate, frame_id: str) -> tuple[bytes, bytes, bytes]:
    """Pose, velocity and principal payloads (CDR) of an estimate (:func:`~mobman_ros.bag.cdr.stamped_doubles`).

    * pose: the tip frame (nominal plus mean deflection) and the full 6 x 6 covariance (x y z rot x rot y rot z);
    * velocity: the mean twist zero, the 6 x 6 velocity covariance;
    * principal: Vector3Stamped of the major, middle and minor variances, m^2 (the axes: the ellipsoid marker).
    """
    head = stamped_head(*stamp_parts(est.stamp), frame_id)
    moments, tip = est.moments.astype("<f8", copy=False), est.nominal_tip
    mx, my, mz, *rotation = moments[M.MEAN:M.MEAN + 6].tolist()
    x, y, z = tip[:3, 3].tolist()
    frame = _POSE_FRAME.pack(x + mx, y + my, z + mz, *_turned(rotation, _quaternion(tip[:3, :3])))
    return (head + frame + moments[M.POSE:M.POSE + 36].tobytes(),
            head + _ZERO_TWIST + moments[M.TWIST:M.TWIST + 36].tobytes(),
            head + moments[M.VARIANCES:M.VARIANCES + 3].tobytes())


_POSE_FRAME = struct.Struct("<7d")  # position, orientation (x, y, z, w)
_ZERO_TWIST = bytes(6 * 8)  # the mean twist


def markers_payload(est: Estimate, frame_id: str, sigma_scale: float = 3.0, exaggeration: float = 1.0,
                    note: str = "") -> bytes:
    """MarkerArray (CDR) of an estimate: the k-sigma ellipsoid at the tip, the links, a label (``note``: a second
    line, e.g. the speed limit).

    The ellipsoid is a SPHERE marker whose orientation is the principal axes' frame (right-handed) and whose
    scale is 2 k sqrt(variance) per axis, times ``exaggeration`` (MODEL.md section 8); Foxglove's own
    covariance display is an axis-aligned sphere of the diagonal, this is the true shape.
    """
    p = est.principal
    semi = p.ellipsoid_semi_axes(sigma_scale) * exaggeration
    centre = tuple(est.tip_position.tolist())
    sec, nanosec = stamp_parts(est.stamp)
    major = math.sqrt(max(float(p.variances[0]), 0.0))
    upright, origin = (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
    head = {"sec": sec, "nanosec": nanosec, "frame_id": frame_id, "ns": MARKER_NS}
    return marker_array([
        Marker(**head, id=0, type=SPHERE, position=centre, orientation=_quaternion(p.axes),
               scale=tuple(float(max(2.0 * a, 1e-6)) for a in semi), color=(1.0, 0.3, 0.1, 0.6),
               points=_NO_POINTS, text=""),
        Marker(**head, id=2, type=LINE_STRIP, position=origin, orientation=upright, scale=(0.02, 0.0, 0.0),
               color=(0.3, 0.6, 1.0, 1.0), points=est.joint_positions, text=""),
        Marker(**head, id=3, type=TEXT_VIEW_FACING, position=(centre[0], centre[1], centre[2] + 0.15),
               orientation=upright, scale=(0.0, 0.0, 0.06), color=(1.0, 1.0, 1.0, 1.0), points=_NO_POINTS,
               text=_label(major, est.regime, note)),
    ])


class ReportWindow(NamedTuple):
    """The inputs since the last diagnostics: the level says how things stand now, the values count the whole run
    (a drop at start-up, before the odometry came, is no WARN for ever)."""

    dropped: int  # inputs dropped
    ignored: int  # joint states ignored (another publisher's: :data:`~mobman_ros.estimator.online.OTHER_JOINTS`)
    answered: int  # joint states answered

    @classmethod
    def totals(cls, counters: Counters) -> "ReportWindow":
        """The whole run's counts (the window of a first report)."""
        ignored = sum(n for (source, _), n in counters.ignored.items() if source == "joint_states")
        return cls(sum(counters.rejected.values()), ignored, counters.used["joint_states"])

    def since(self, before: "ReportWindow") -> "ReportWindow":
        """The counts after ``before`` (two totals' difference)."""
        return ReportWindow(*(now - then for now, then in zip(self, before)))


def diagnostics_message(seconds: float, counters: Counters, *, name: str, hardware_id: str,
                        regime: str, rates: Mapping[str, float], update_seconds: float,
                        stale: str = "", extra: Mapping[str, str] | None = None,
                        window: ReportWindow | None = None) -> dict[str, Any]:
    """DiagnosticArray with one status: regime, rates, accounting, update cost.

    WARN when an input is stale, or in ``window`` (default: the whole run) an input was dropped, or every joint
    state was another publisher's; the values count every input of the run by what became of it.
    """
    totals = ReportWindow.totals(counters)
    rejected = totals.dropped
    window = totals if window is None else window
    level, message = 0, f"publishing, regime {regime}"
    if stale:
        level, message = 1, stale
    elif window.dropped:
        level = 1
        message = f"{window.dropped} input(s) dropped since the last report ({rejected} in all); regime {regime}"
    elif window.ignored and not window.answered:
        level, message = 1, f"no estimate: the joint states carry {OTHER_JOINTS}"
    elif rejected:
        message = f"publishing, regime {regime} ({rejected} input(s) dropped before)"
    values = [{"key": "regime", "value": regime},
              {"key": "published", "value": str(counters.published)},
              {"key": "reinitialisations", "value": str(counters.reinitialisations)},
              {"key": "update_cost_ms", "value": f"{update_seconds * 1e3:.3f}"}]
    for source, rate in sorted(rates.items()):
        values.append({"key": f"rate_{source}_hz", "value": f"{rate:.2f}"})
    for source, count in sorted(counters.received.items()):
        values.append({"key": f"received_{source}", "value": str(count)})
        values.append({"key": f"used_{source}", "value": str(counters.used[source])})
    for (source, reason), count in sorted(counters.rejected.items()):
        values.append({"key": f"dropped_{source}: {reason}", "value": str(count)})
    for (source, reason), count in sorted(counters.ignored.items()):
        values.append({"key": f"ignored_{source}: {reason}", "value": str(count)})
    values.extend({"key": key, "value": value} for key, value in (extra or {}).items())
    status = {"level": level, "name": name, "message": message, "hardware_id": hardware_id,
              "values": values}
    return {"header": header(seconds, ""), "status": [status]}


def tf_static_message(seconds: float, frame_id: str, child: str, origin: tuple[float, float, float]) -> dict[str, Any]:
    """TFMessage placing the model origin (vehicle CG or mount point) in ``frame_id``."""
    x, y, z = (float(v) for v in origin)
    return {"transforms": [{"header": header(seconds, frame_id), "child_frame_id": child,
                            "transform": {"translation": {"x": x, "y": y, "z": z},
                                          "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]}


def _fields(cls: type) -> dict[str, tuple[str, Any]]:
    """name -> (type string, slot type) of an rclpy message class."""
    types = cls.get_fields_and_field_types()
    return {name: (types[name], slot) for name, slot in zip(types, cls.SLOT_TYPES)}


def fill_ros_message(msg: Any, data: Mapping[str, Any]) -> Any:
    """Copy a mapping (as built here) into an rclpy message object, recursing into fields and sequences.

    Runs on every output of the node, so it checks exact builtin types (the
    mappings come from this module) rather than abstract ones.
    """
    fields = _fields(type(msg))
    for name, value in data.items():
        spec = fields.get(name)
        if spec is None:
            continue
        ftype, slot = spec
        kind = type(value)
        if kind is dict:
            fill_ros_message(getattr(msg, name), value)
        elif kind is np.ndarray:  # a Point sequence (n, 3), see _points
            cls = _element_class(slot)
            setattr(msg, name, [cls(x=x, y=y, z=z) for x, y, z in value.tolist()])
        elif kind is list and value and type(value[0]) is dict:
            current = getattr(msg, name)
            if len(current) == len(value):  # a reused message: refill its elements, construct none
                for element, item in zip(current, value):
                    fill_ros_message(element, item)
            else:
                cls = _element_class(slot)
                setattr(msg, name, [fill_ros_message(cls(), item) for item in value])
        elif kind is int and ftype in ("byte", "octet"):
            setattr(msg, name, bytes([value]))  # rclpy wants bytes for a byte field
        elif kind is int and ftype in ("float", "double"):
            setattr(msg, name, float(value))  # unchecked, rclpy would serialise an int here as 0.0
        elif kind is bytes:
            setattr(msg, name, list(value))
        else:
            setattr(msg, name, value)
    return msg


def _element_class(slot: Any) -> type:
    import importlib

    value_type = slot.value_type
    return getattr(importlib.import_module(".".join(value_type.namespaces)), value_type.name)
