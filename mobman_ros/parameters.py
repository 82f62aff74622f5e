"""The tip_variance node's parameters, without ROS: their table, their checks, the settings they make, and a ROS 2
params file read as the node reads it.

The node declares :data:`PARAMETERS` and builds its settings with the functions here; ``mobman-process
--params-file`` reads the file the node was started with through :func:`read_params_file` and builds the same
settings with the same functions, so a recorded run is processed as the node ran.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Mapping

from .core.analysis.decisions import MEASURES
from .core.analysis.excitation_estimate import EstimateSettings
from .estimator.excitation import ExcitationSettings
from .estimator.online import EstimatorConfig, EstimatorError
from .messages import STAMP_SOURCES
from .outputs import OutputConfig, default_frame


class ParameterError(ValueError):
    """A parameter is invalid: names it and says why (``name``: the parameter's, the message's start)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.name = message.split(":", 1)[0]


# name: (default, description, (min, max) or None)
PARAMETERS: dict[str, tuple[Any, str, tuple | None]] = {
    "model_file": ("", "model file (YAML, SI units): a path, or the name of a bundled config; a URDF chain model "
                       "without urdf takes the robot's URDF from robot_description_topic", None),
    "robot_description_topic": ("robot_description", "std_msgs/msg/String URDF (transient local, as "
                                                     "robot_state_publisher publishes it), for a chain model "
                                                     "without urdf", None),
    "joint_states_topic": ("joint_states", "sensor_msgs/msg/JointState input", None),
    "joint_prefix": ("", "prefix of the model's joint names in the joint states (a driver's tf_prefix: with left_, "
                         "the model's shoulder_pan_joint is left_shoulder_pan_joint)", None),
    "odom_topic": ("odom", "nav_msgs/msg/Odometry input (wheeled models); speed = twist.twist.linear.x", None),
    "accel_topic": ("", "optional geometry_msgs/msg/AccelWithCovarianceStamped input (e.g. /accel/filtered); "
                        "empty: acceleration by filtered differentiation of the odometry speed", None),
    "frame_id": ("", "output frame; empty: base_footprint (wheeled) or base_link (non-wheeled)", None),
    "mode": ("transient", "transient: propagate the covariance ODE; stationary: steady state per pose and speed", None),
    "publish_rate": (0.0, "Hz; 0: one output per JointState message, > 0: the latest estimate at this rate",
                     (0.0, 10000.0)),
    "sigma_scale": (3.0, "k of the k-sigma ellipse marker", (0.1, 100.0)),
    "marker_rate": (10.0, "markers per second at most; 0: with every estimate", (0.0, 1000.0)),
    "marker_exaggeration": (10.0, "scale of the ellipse and arrow markers (mm vibration on an arm of m)",
                            (0.001, 100000.0)),
    "joint_timeout": (0.5, "s; joint states older than this are stale; a longer gap re-initialises; a joint of a chain "
                           "split across drivers keeps its last position this long", (1e-3, 3600.0)),
    "odom_timeout": (0.5, "s; odometry older than this (relative to a joint state) is stale", (1e-3, 3600.0)),
    "accel_time_constant": (0.1, "s; low-pass time constant of the speed differentiation", (0.0, 100.0)),
    "origin": ([0.0, 0.0, 0.0], "[x, y, z] m of the model origin (vehicle CG or arm mount) in frame_id; [x, z] is "
                                "taken as [x, 0, z]", None),
    "pose_tolerance": (1e-4, "rad; the model is rebuilt only when a joint moved more than this", (0.0, 1.0)),
    "speed_tolerance": (0.0, "m/s; the speed in use changes only when the odometry's moved more than this from it "
                             "(0: every speed as it is; a wheel odometry's noise at a steady speed makes a new "
                             "state every message)", (0.0, 10.0)),
    "max_speed": (0.0, "m/s; odometry faster than this is rejected as a fault; 0: the model file's "
                       "limits.max_speed, else 30", (0.0, 1000.0)),
    "max_accel": (0.0, "m/s^2; accelerations (given, or implied by the odometry) beyond this are rejected; "
                       "0: the model file's limits.max_accel, else 20", (0.0, 1000.0)),
    "diagnostics_period": (1.0, "s between /diagnostics messages", (0.01, 3600.0)),
    "tolerance": (0.0, "m (m/s for measure velocity): the k-sigma major vibration (and mean deflection) that "
                       "~/speed_limit keeps and ~/settled waits for; 0: neither is published", (0.0, 100.0)),
    "sigma_level": (2.0, "k of the k-sigma held against the tolerance", (0.01, 100.0)),
    "measure": ("body", "the vibration held against the tolerance: body (relative to the vehicle), level or velocity",
                None),
    "settled_hysteresis": (0.1, "fraction of the tolerance: ~/settled turns true below (1 - this) x tolerance and "
                                "false above the tolerance", (0.0, 0.99)),
    "settled_dwell": (0.5, "s: ~/settled turns true only after this long below (1 - settled_hysteresis) x tolerance",
                      (0.0, 3600.0)),
    "speed_limit_period": (1.0, "s: the speed limit is recomputed at most this often, when the pose moved",
                           (0.01, 3600.0)),
    "estimate_excitation": (False, "estimate the excitation online from imu_topic: a wheeled model's road variance "
                                   "(the published covariances scaled by it: they are linear in it), a shaken "
                                   "base's acceleration intensities (the model run with them)", None),
    "imu_topic": ("base_imu", "sensor_msgs/msg/Imu on the vehicle body or the base, where the model file's imu puts "
                              "it (default: the CG or the chain root, their axes), gravity included (with "
                              "estimate_excitation)", None),
    "imu_frame_id": ("", "the IMU's frame: a message in another is rejected; empty: any", None),
    "excitation_window": (60.0, "s of IMU samples an estimate uses", (5.0, 3600.0)),
    "excitation_segment": (10.0, "s, the Welch segment of the estimate", (0.5, 600.0)),
    "excitation_overlap": (0.5, "fraction of a Welch segment shared with the next", (0.0, 0.9)),
    "excitation_band_low": (0.0, "Hz, the fit's band from; 0: from 2 / excitation_segment", (0.0, 1.0e4)),
    "excitation_band_high": (0.0, "Hz, the fit's band to; 0: to 0.4 x the IMU's rate", (0.0, 1.0e4)),
    "excitation_period": (5.0, "s between estimates (off the update path)", (0.05, 3600.0)),
    "excitation_max_age": (120.0, "s (IMU time): an older estimate falls back to the model file's", (1.0, 1.0e6)),
    "excitation_max_relative_ci": (0.5, "an estimate is used only if the half-width of its 95 % interval is within "
                                        "this fraction of it", (0.01, 10.0)),
    "imu_noise_density": (0.0, "(m/s^2)/sqrt(Hz), the accelerometer's white noise (one-sided), subtracted",
                          (0.0, 10.0)),
    "input_depth": (5, "messages of each input the subscription keeps (best effort, keep last): a node that falls "
                       "behind answers from the newest, not through a queue of stale ones", (1, 1000)),
    "joint_backlog": (4, "joint states answered one by one when the node falls behind by at most this many (a "
                         "passing stall); beyond, the oldest waiting are skipped and the newest answered", (1, 1000)),
    "stamp_source": ("header", "header: the inputs' header stamps; receive: their arrival time on the node's clock "
                               "(for drivers that leave the stamp zero; the sim clock with use_sim_time)", None),
    "executor": ("events", "events: rclpy's events executor (dispatches from C++; the one that keeps up at 500 Hz); "
                           "single: the standard single-threaded executor", None),
}
EXECUTORS = ("events", "single")
#: the string parameters that take one of a few values
CHOICES = {"mode": ("transient", "stationary"), "measure": MEASURES, "executor": EXECUTORS,
           "stamp_source": STAMP_SOURCES}
#: what a bag processed offline has no use for: the live node's plumbing, and what it decides (the speed limit and
#: the settled gate are published live only)
LIVE_ONLY = ("publish_rate", "tolerance", "sigma_level", "measure", "settled_hysteresis",
             "settled_dwell", "speed_limit_period", "imu_frame_id", "input_depth", "joint_backlog", "executor")
#: parameters every ROS 2 node has (a params file may set them for all nodes, ``ros2 param dump`` writes them); no
#: setting of this node's: their names, and the prefix of rclpy's QoS overrides
STANDARD = ("use_sim_time", "start_type_description_service")
STANDARD_PREFIX = "qos_overrides."
TYPE_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string", list: "a list"}


def defaults() -> dict[str, Any]:
    """Every parameter at its default."""
    return {name: (list(default) if isinstance(default, list) else default)
            for name, (default, _, _) in PARAMETERS.items()}


def live_only_changes(p: Mapping[str, Any]) -> list[str]:
    """The parameters of :data:`LIVE_ONLY` that ``p`` sets away from their defaults (what an offline run says it
    does not do)."""
    base = defaults()
    return [name for name in LIVE_ONLY if p[name] != base[name]]


def check_choices(p: Mapping[str, Any]) -> None:
    """Raise :class:`ParameterError` naming a string parameter set to none of its choices."""
    for name, choices in CHOICES.items():
        if p[name] not in choices:
            raise ParameterError(f"{name}: must be one of {', '.join(choices)}, got {p[name]!r}")


def origin(values) -> tuple[float, float, float]:
    """The model origin (x, y, z) of the ``origin`` parameter: [x, y, z], or a planar file's [x, z]."""
    values = [float(v) for v in values]
    if len(values) == 2:
        return values[0], 0.0, values[1]
    if len(values) != 3:
        raise ParameterError(f"origin: must be [x, y, z] (or [x, z]), got {values}")
    return values[0], values[1], values[2]


def estimator_config(p: Mapping[str, Any]) -> EstimatorConfig:
    """The estimator's settings of the parameters ``p`` (every name of :data:`PARAMETERS`)."""
    config = EstimatorConfig(mode=p["mode"], joint_timeout=p["joint_timeout"], odom_timeout=p["odom_timeout"],
                             accel_time_constant=p["accel_time_constant"], pose_tolerance=p["pose_tolerance"],
                             speed_tolerance=p["speed_tolerance"], origin=origin(p["origin"]),
                             max_speed=p["max_speed"] or None, max_accel=p["max_accel"] or None,
                             joint_prefix=p["joint_prefix"])
    try:
        config.validate()
    except EstimatorError as err:
        raise ParameterError(str(err)) from err
    return config


def output_config(p: Mapping[str, Any], wheeled: bool, *, prefix: str, name: str, hardware_id: str) -> OutputConfig:
    """The outputs' settings of the parameters ``p``; ``prefix`` of the estimates' topics, ``name`` the node's."""
    return OutputConfig(frame_id=p["frame_id"] or default_frame(wheeled), sigma_scale=p["sigma_scale"],
                        marker_rate=p["marker_rate"], marker_exaggeration=p["marker_exaggeration"],
                        diagnostics_period=p["diagnostics_period"], prefix=prefix, name=name,
                        hardware_id=hardware_id)


def excitation_settings(p: Mapping[str, Any]) -> ExcitationSettings | None:
    """The online excitation estimate's settings, or None without ``estimate_excitation``."""
    if not p["estimate_excitation"]:
        return None
    return ExcitationSettings(
        window=p["excitation_window"], period=p["excitation_period"], max_age=p["excitation_max_age"],
        max_relative_ci=p["excitation_max_relative_ci"],
        estimate=EstimateSettings(window=p["excitation_segment"], overlap=p["excitation_overlap"],
                                  band=_band(p["excitation_band_low"], p["excitation_band_high"],
                                             p["excitation_segment"]),
                                  accel_noise_density=p["imu_noise_density"]))


def _band(low: float, high: float, segment: float) -> tuple[float, float] | None:
    """The excitation fit's band from its parameters (0: the default end; both 0: None, the default band)."""
    if low == 0.0 and high == 0.0:
        return None
    low = low or 2.0 / segment
    if high and not high > low:
        raise ParameterError(f"excitation_band_high: must be above the band's low end {low:g} Hz, got {high:g}")
    return low, high or math.inf


_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def node_fqn(node: str, namespace: str) -> str:
    """The fully qualified name of a node ``node`` in ``namespace`` (/robot1/tip_variance), or a ParameterError
    saying what is wrong with either (ROS 2 names: letters, digits and underscores, not starting with a digit)."""
    if not _NAME.match(node):
        raise ParameterError(f"node_name: {node!r} is no ROS 2 node name (letters, digits, underscores)")
    parts = namespace.strip("/").split("/") if namespace.strip("/") else []
    if not namespace.startswith("/") or not all(_NAME.match(part) for part in parts):
        raise ParameterError(f"namespace: {namespace!r} is no ROS 2 namespace (/ or /name/...)")
    return "/" + "/".join([*parts, node])


def resolve_topic(name: str, namespace: str) -> str:
    """A topic name as a node in ``namespace`` resolves it: absolute as it is, relative under the namespace."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def input_topics(p: Mapping[str, Any], namespace: str):
    """The :class:`~mobman_ros.offline.InputTopics` of the parameters ``p``, resolved as a node in ``namespace``
    resolves them."""
    from .offline import InputTopics  # (offline imports the estimator, which the node's parameters need not)

    accel = p["accel_topic"]
    return InputTopics(resolve_topic(p["joint_states_topic"], namespace), resolve_topic(p["odom_topic"], namespace),
                       resolve_topic(accel, namespace) if accel else "", imu=resolve_topic(p["imu_topic"], namespace))


# -- a params file, read as the node reads it ---------------------------------------------------------------------
def read_params_file(path: str | Path, node: str = "tip_variance", namespace: str = "/") -> dict[str, Any]:
    """The parameters a ROS 2 params file gives the node ``node`` in ``namespace``, checked as the node checks them.

    Every block whose key matches the node's fully qualified name applies, in the file's order, a later one
    over an earlier (as rcl applies them, a key given twice too): ``/**`` any number of names, ``/*`` one,
    keys nested by namespace, a key without a leading slash from the root. Nested parameter groups join
    with ``.``. A block of any node's (``/**``, ``/robot1/*``) may hold other nodes' parameters, which are
    left out, as the node leaves them; a block of the node's own name may not.

    Returns
    -------
    dict
        The parameters the file sets for the node (of :data:`PARAMETERS`; the standard ones every node has,
        such as ``use_sim_time``, left out).

    Raises
    ------
    ParameterError
        If the file cannot be read, is no params file, or sets a parameter the node lacks, of another type
        than its default's (an integer for a number, as rclpy refuses it), out of its range or none of its
        choices; naming the key.
    """
    import yaml

    class PairsLoader(yaml.SafeLoader):
        """Mappings as :class:`_Pairs` in the file's order, a key given twice kept twice."""

    PairsLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, lambda loader, node: _Pairs(
        (loader.construct_object(k, deep=True), loader.construct_object(v, deep=True)) for k, v in node.value))
    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=PairsLoader)  # noqa: S506 - SafeLoader's constructors only
    except (OSError, yaml.YAMLError) as err:
        raise ParameterError(f"{path}: cannot be read as YAML ({err})") from err
    if not isinstance(data, _Pairs):
        raise ParameterError(f"{path}: a params file maps node names to their ros__parameters")
    fqn = node_fqn(node, namespace)
    found: dict[str, Any] = {}
    for key, values in _node_blocks(data, path):
        if not _matches(key, fqn):
            continue
        for name, value in values:
            # a block for every node (/**) may set what other nodes have: ignored, as the node ignores it; in a
            # block of the node's own name, a name it lacks is a mistake (a typo the node would ignore too)
            if name not in PARAMETERS and (name in STANDARD or name.startswith(STANDARD_PREFIX)
                                           or key.rsplit("/", 1)[-1] != node):
                continue
            found[name] = value
    checked = {}
    for name, value in found.items():
        if name not in PARAMETERS:
            raise ParameterError(f"{name} (in {path}): the node has no such parameter")
        checked[name] = checked_value(name, value)
    check_choices({**defaults(), **checked})
    return checked


class _Pairs(list):
    """A YAML mapping as its (key, value) pairs, in order."""


def _node_blocks(pairs: _Pairs, path: Path, prefix: str = ""):
    """(node key, [(parameter, value), ...]) of every ros__parameters block, in the file's order; the key is the
    nested keys joined as rcl joins them (a ``/`` between two, unless the first ends with one), made absolute."""
    for key, value in pairs:
        separator = "" if not prefix or prefix.endswith("/") else "/"
        name = f"{prefix}{separator}{key}"
        if not isinstance(value, _Pairs):
            raise ParameterError(f"{name} (in {path}): a node name or namespace maps to its block")
        for inner, params in value:
            if inner == "ros__parameters":
                if not isinstance(params, _Pairs):
                    raise ParameterError(f"{name}: ros__parameters (in {path}): must map names to values")
                yield _node_key(name, path), list(_flattened(params))
        rest = _Pairs((k, v) for k, v in value if k != "ros__parameters")
        if rest:
            yield from _node_blocks(rest, path, name)


def _node_key(name: str, path: Path) -> str:
    """A node key checked as rcl checks it, made absolute: each name between slashes a ROS name or a whole-name
    wildcard (``*``, ``**``); rcl refuses the file otherwise (``/robot*/x``, ``//x``, ``x/``)."""
    absolute = name if name.startswith("/") else f"/{name}"
    if absolute in ("/*", "/**"):
        return absolute
    *namespace, node = absolute[1:].split("/")
    for token in namespace:
        if not token:
            raise ParameterError(f"{name} (in {path}): a repeated '/'; rcl refuses the file")
    for token in (*namespace, node):
        if token not in ("*", "**") and not _NAME.match(token):
            what = "no node name after the last '/'" if not token else (
                f"'{token}' is neither a ROS name (letters, digits and '_', not starting with a digit) nor a whole "
                "wildcard (* or **)")
            raise ParameterError(f"{name} (in {path}): {what}; rcl refuses the file")
    return absolute


def _flattened(pairs: _Pairs, prefix: str = ""):
    for key, value in pairs:
        if isinstance(value, _Pairs):
            yield from _flattened(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _matches(pattern: str, fqn: str) -> bool:
    r"""Whether a node key (checked by :func:`_node_key`) matches a fully qualified node name, as rclpy decides
    it: each ``/*`` becomes ``(/\w+)`` (so ``/**`` is any number of names), matching the whole name."""
    return re.fullmatch(pattern.replace("/*", r"(/\w+)"), fqn) is not None


#: a number with an exponent that YAML 1.1 (PyYAML) reads as a string, rcl as a double: 1e-4, 1.0e5
_EXPONENT_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def checked_value(name: str, value: Any) -> Any:
    """A parameter's value if it is of its default's type and within its range, else a ParameterError."""
    default, _, bounds = PARAMETERS[name]
    kind = type(default)
    if kind is float and isinstance(value, str) and _EXPONENT_NUMBER.match(value):
        value = float(value)
    if kind is list:
        ok = isinstance(value, list) and all(type(v) is float for v in value)
    else:
        ok = type(value) is kind
    if not ok:
        raise ParameterError(f"{name}: must be {TYPE_NAMES[kind]}"
                             f"{' of numbers with a decimal point' if kind is list else ''}, as its default "
                             f"{default!r} (got {value!r})")
    if bounds is not None and not bounds[0] <= value <= bounds[1]:
        raise ParameterError(f"{name}: must be within [{bounds[0]}, {bounds[1]}], got {value!r}")
    return value
