"""tip_variance: the online tip-vibration covariance node.

Subscribes to ``sensor_msgs/msg/JointState`` and, for wheeled models,
``nav_msgs/msg/Odometry`` (and optionally an acceleration topic); publishes
``~/pose``, ``~/velocity``, ``~/principal``, ``~/markers`` and
``/diagnostics`` (see :mod:`mobman_ros.messages`). The node only translates
messages and parameters: the estimate comes from
:class:`mobman_ros.estimator.TipVarianceEstimator`, what is published when
from :class:`mobman_ros.outputs.OutputStage`, exactly as ``mobman-process``
does offline.

Run: ``ros2 run mobman_ros tip_variance --ros-args -p model_file:=... `` or,
in a plain environment, ``tip_variance --ros-args --params-file FILE``.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from collections import deque
from contextlib import contextmanager

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import (AccelWithCovarianceStamped, PoseWithCovarianceStamped, TwistWithCovarianceStamped,
                               Vector3Stamped)
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, Float64, String
from visualization_msgs.msg import MarkerArray

from ..bag.cdr import CdrError, ScalarSample, decode_accel_x, decode_joint_state, decode_odometry_speed
from ..core.analysis.decisions import MEASURES, SettledGate, speed_limit
from ..core.errors import CoreError, ModelSpecError
from ..core.model.robot import ModelSource, read_model_source
from ..estimator.excitation import OnlineBaseExcitation, OnlineRoadExcitation
from ..estimator.online import OTHER_JOINTS, Counters, Rejection, TipVarianceEstimator
from ..estimator.pose import pose_moved
from ..messages import TYPES, fill_ros_message, imu_readings, ns_seconds, stamp_parts, stamp_seconds
from ..outputs import OutputStage
from ..resources import model_file
from ..parameters import (PARAMETERS, TYPE_NAMES, ParameterError, check_choices, estimator_config,
                          excitation_settings, output_config)
from . import run_node

MESSAGE_CLASSES = {
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
    "geometry_msgs/msg/TwistWithCovarianceStamped": TwistWithCovarianceStamped,
    "geometry_msgs/msg/Vector3Stamped": Vector3Stamped,
    "visualization_msgs/msg/MarkerArray": MarkerArray,
    "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray,
}

# sensor-data QoS (best effort, volatile) with room for bursts: a burst must not drop inputs
SENSOR_IN = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST)


#: the parameters of the speed limit and the settled gate, changeable at run time
DECISION_PARAMETERS = ("tolerance", "sigma_level", "measure", "max_speed", "settled_hysteresis", "settled_dwell")
#: s without an answer while joint states arrive before the node warns why; and between two such warnings
SILENCE = 1.0
SILENCE_WARN_PERIOD = 10.0
_JOINT_NAMES = ("joint_states_topic, joint_prefix (a driver's tf_prefix), or the model's joint names (its URDF "
                "chain, or links[].name)")
#: what changes each rejection: (words in its reason, the parameter or model key to look at)
REMEDIES = (
    ("max_speed", "the max_speed parameter, or the model file's limits.max_speed"),
    ("max_accel", "the max_accel parameter, or the model file's limits.max_accel"),
    ("missing joint", f"{_JOINT_NAMES}; for a chain split across drivers, joint_timeout (each joint's last position "
                      "counts that long)"),
    (OTHER_JOINTS, _JOINT_NAMES),
    ("no odometry yet", "odom_topic: is the odometry published there?"),
    ("odometry stale", "odom_timeout, or the odometry's clock against the joint states' (stamp_source receive "
                       "where a driver leaves its stamps zero)"),
    ("stamp not after", "the publisher's clock (use_sim_time when a bag is replayed with --clock; stamp_source "
                        "receive where a driver leaves its stamps zero)"),
    ("frame", "imu_frame_id"),
    ("non-finite", "the publisher: it sends NaN or inf"),
)


def remedy(reason: str) -> str:
    """The parameter or model key that changes a rejection's ``reason`` ("" when none does)."""
    return next((what for words, what in REMEDIES if words in reason), "")


#: rejection reason of a joint state the node had no time for (a newer one had arrived)
SUPERSEDED = "superseded by a newer joint state (node behind)"
#: rejection reason of an input that arrived before the chain model had its URDF
WAITING_FOR_URDF = "waiting for robot_description"
#: why an input whose bytes are not a CDR encoding of its type (truncated, big-endian, ...) was dropped
UNDECODABLE = "not a decodable CDR message"


class TipVarianceNode(Node):
    """The ROS 2 node; raises :class:`ParameterError` on a bad configuration."""

    def __init__(self) -> None:
        super().__init__("tip_variance")
        for name, (default, description, bounds) in PARAMETERS.items():
            descriptor = ParameterDescriptor(description=description)
            if bounds is not None and isinstance(default, int):
                descriptor.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
            elif bounds is not None:
                descriptor.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1])]
            try:
                self.declare_parameter(name, default, descriptor)
            except InvalidParameterTypeException as err:
                kind = TYPE_NAMES[type(default)]
                raise ParameterError(f"{name}: must be {kind}, as its default {default!r}") from err
            except InvalidParameterValueException as err:
                raise ParameterError(f"{name}: must be within [{bounds[0]}, {bounds[1]}]") from err
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        check_choices(p)
        self._receive_stamps = p["stamp_source"] == "receive"
        source = _load_model_parameter(p["model_file"])
        config = estimator_config(p)
        self._estimator_config = config
        self._counters = Counters()  # the accounting goes on across model swaps and robot descriptions
        self._model_source = source
        self._description_error = ""
        self.spec = None if source.waiting else source.spec
        self.estimator: TipVarianceEstimator | None = None
        wheeled = source.data.get("model", "nonwheeled") != "nonwheeled"
        self.stage = OutputStage(output_config(p, wheeled, prefix="~", name=self.get_fully_qualified_name(),
                                               hardware_id=source.data.get("name") or str(source.data.get("model"))))
        frame = self.stage.config.frame_id
        self.joint_timeout = p["joint_timeout"]
        self.odom_timeout = p["odom_timeout"]
        self.publish_rate = p["publish_rate"]
        self._output_publishers: dict[str, object] = {}
        self._messages: dict[str, object] = {}
        self._pending = None
        self._last_wall: dict[str, float] = {}  # input -> monotonic time of its last message
        self._unanswered_since: float | None = None  # the first joint state's arrival since the last estimate
        self._last_silence_warning = -math.inf
        self._last_rejections: dict[str, str] = {}  # input -> the reason its last message was dropped
        self._last_ignored_names: tuple | None = None  # the joints of the last joint state ignored (OTHER_JOINTS)
        # Joint states are answered from a zero-period timer armed by their arrival: its event queues behind
        # every message already waiting, so it answers every joint state that arrived meanwhile, in order, up to
        # joint_backlog of them (a passing stall costs latency, not answers); a node further behind skips the
        # oldest (the next answer is one exact step over the longer interval) rather than work through a queue
        # of stale ones. Odometry and accelerations arriving meanwhile wait with them, so the estimator sees
        # the inputs in arrival order.
        self.joint_backlog = p["joint_backlog"]
        self._waiting: deque[tuple] = deque()  # (use, sample) of the inputs arrived since the timer was armed
        self._waiting_joints = 0  # of those, joint states
        self._answer_timer = self.create_timer(0.0, self._answer_joint_state)
        self._answer_timer.cancel()
        # the road's roughness from the body IMU: buffered here, estimated on a worker thread at its own rate
        self._excitation: OnlineRoadExcitation | OnlineBaseExcitation | None = None
        self._excitation_settings = excitation_settings(p)
        if self.spec is not None:
            self._start_estimator(self.spec)
        else:
            self.get_logger().warn(f"waiting for the robot's URDF on {p['robot_description_topic']}")
        if source.waiting:
            self.create_subscription(String, p["robot_description_topic"], self._on_robot_description, LATCHED)
        # the fast inputs arrive as CDR bytes and are read by the bag's decoders (the fields the estimator uses):
        # rclpy's conversion to message objects costs far more (docs/fast-paths.md)
        sensor_in = QoSProfile(depth=p["input_depth"], reliability=SENSOR_IN.reliability,
                               durability=SENSOR_IN.durability, history=SENSOR_IN.history)
        self.create_subscription(JointState, p["joint_states_topic"], self._on_joint_state, sensor_in, raw=True)
        if wheeled:
            self.create_subscription(Odometry, p["odom_topic"], self._on_odometry, sensor_in, raw=True)
            if p["accel_topic"]:
                self.create_subscription(AccelWithCovarianceStamped, p["accel_topic"], self._on_accel, sensor_in,
                                         raw=True)
        for name, qos in (("pose", RELIABLE), ("velocity", RELIABLE), ("principal", RELIABLE), ("markers", LATCHED)):
            self._output_publishers[self.stage.topic(name)] = self.create_publisher(
                MESSAGE_CLASSES[TYPES[name]], self.stage.topic(name), qos)
        self._output_publishers["/diagnostics"] = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        if p["publish_rate"] > 0:
            self.create_timer(1.0 / p["publish_rate"], self._publish_pending)
        self.create_timer(p["diagnostics_period"], self._on_timer)
        self.create_timer(SILENCE / 2, self._check_silence)
        self._wheeled = wheeled
        # the speed limit: computed off the update path (a worker thread), at most every speed_limit_period
        self._limit = {name: p[name] for name in DECISION_PARAMETERS}
        self._limit_theta = None  # the pose of the limit published (or being computed)
        self._limit_job = None
        self._limit_text = TOLERANCE_OFF if self._limit["tolerance"] <= 0.0 else LIMIT_PENDING
        self._limit_pool = None
        if wheeled:
            self._speed_limit_pub = self.create_publisher(Float64, "~/speed_limit", LATCHED)
            self.create_timer(p["speed_limit_period"], self._on_speed_limit_timer)
        # the settled gate: on every estimate, published when it changes
        self._settled_pub = self.create_publisher(Bool, "~/settled", LATCHED)
        self._gate: SettledGate | None = None
        self._settled_published: bool | None = None
        self._new_gate()
        self._excitation_job = None
        self._excitation_pool = None
        if self._excitation_settings is not None:
            self._imu_frame = p["imu_frame_id"]
            self.create_subscription(Imu, p["imu_topic"], self._on_imu, SENSOR_IN)
            self._band_pub = self.create_publisher(Vector3Stamped, "~/principal_ci95", RELIABLE)
            self.create_timer(p["excitation_period"], self._on_excitation_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"mode {config.mode}, frame {frame}")

    def _start_estimator(self, spec) -> None:
        """A fresh estimate for the model file's ``spec``; the accounting goes on."""
        self._run_estimator(spec)
        if self._excitation_settings is not None:
            if not spec.wheeled:
                # a new model file's intensities: the estimate starts again from them
                self._excitation = OnlineBaseExcitation(spec, self._excitation_settings)
            elif self._excitation is None:
                self._excitation = OnlineRoadExcitation(spec.road.variance, self._excitation_settings)
            else:  # the estimate is the road's own variance: its scale follows the new model file's
                self._excitation.model_variance = spec.road.variance
        ready = self.estimator.warm_up()
        # what start-up built (modules, compiled kernels, the model) is never scanned by the collector again: a
        # full collection over it stalls an update long enough to lose a burst of joint states
        gc.collect()
        gc.freeze()
        self.get_logger().info(f"model {spec.name or spec.model} ({spec.n_links} joints: "
                               f"{', '.join(spec.joint_names)}), numerical kernels ready in {ready:.1f} s")

    def _run_estimator(self, spec) -> None:
        """Estimate with ``spec`` from the next joint state on (the model file's, or a shaken base's with the
        intensities estimated from its IMU: the propagation starts again from their stationary state)."""
        self.spec = spec
        self._limit_theta = None  # a new model: the speed limit is recomputed
        self.estimator = TipVarianceEstimator(spec, self._estimator_config)
        self.estimator.counters = self._counters

    def _on_robot_description(self, msg: String) -> None:
        """A URDF for the chain model (robot_state_publisher's): build the model, or say why not and wait."""
        source = self._model_source
        try:
            spec = source.with_urdf(msg.data)
        except ModelSpecError as err:
            self._description_error = f"robot_description rejected: {err}"
            self.get_logger().error(self._description_error)
            return
        except Exception as err:  # noqa: BLE001 - a malformed description must not take the node down
            self._description_error = f"robot_description rejected: {type(err).__name__}: {err}"
            self.get_logger().error(self._description_error)
            return
        self._description_error = ""
        if self.spec is not None and spec.joint_names != self.spec.joint_names:
            self.get_logger().warn(f"new robot_description: chain joints {list(spec.joint_names)}")
        self._start_estimator(spec)

    def _on_set_parameters(self, params):
        """model_file may change at run time (e.g. a corrected model from identification); the rest may not."""
        from rcl_interfaces.msg import SetParametersResult

        limit = dict(self._limit)
        for param in params:
            if param.name in DECISION_PARAMETERS:
                if param.name == "measure" and param.value not in MEASURES:
                    return SetParametersResult(successful=False,
                                               reason=f"measure: must be one of {', '.join(MEASURES)}")
                limit[param.name] = param.value
            elif param.name != "model_file":
                return SetParametersResult(successful=False,
                                           reason=f"{param.name} is read at start-up; restart the node to change it")
        if limit != self._limit:
            self._limit, self._limit_theta = limit, None
            self._new_gate()
            if self._wheeled:
                self._on_speed_limit_timer()  # takes effect at once: the new limit's computation starts now
        for param in (p for p in params if p.name == "model_file"):
            try:
                source = _load_model_parameter(param.value)
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
            if source.waiting or self.spec is None:
                return SetParametersResult(successful=False, reason="model_file: a model that takes its URDF from "
                                                                    "robot_description is set at start-up")
            spec = source.spec
            if spec.joint_names != self.spec.joint_names or spec.model != self.spec.model:
                return SetParametersResult(successful=False, reason=(
                    f"model_file: {param.value} is a {spec.model} with joints {list(spec.joint_names)}; "
                    f"this node runs a {self.spec.model} with joints {list(self.spec.joint_names)}"))
            self._model_source = source
            self._start_estimator(spec)
            self.get_logger().info(f"model replaced by {param.value}; the estimate starts afresh")
        return SetParametersResult(successful=True)

    # -- plumbing ------------------------------------------------------------
    def _send(self, outputs) -> None:
        for topic, msgtype, data in outputs:
            if type(data) is bytes:
                # a CDR payload (every per-estimate message): the same bytes mobman-process writes, and a
                # fraction of the cost of filling rclpy objects
                self._output_publishers[topic].publish(data)
                continue
            # one message object per topic, refilled: the mappings set every field, publish() serialises
            # at once, and constructing rclpy messages costs more than filling them
            msg = self._messages.get(topic)
            if msg is None:
                msg = self._messages[topic] = MESSAGE_CLASSES[msgtype]()
            self._output_publishers[topic].publish(fill_ros_message(msg, data))

    # -- callbacks -----------------------------------------------------------
    def _skipped(self, source: str, reason: str) -> None:
        """Count an input received and dropped for ``reason``: the estimator's counters, or before there is a
        model the node's own."""
        self._last_rejections[source] = reason
        if self.estimator is None:
            self._counters.received[source] += 1
            self._counters.rejected[(source, reason)] += 1
        else:
            self.estimator.on_skipped(source, reason)

    def _dropped_before_model(self, source: str) -> bool:
        """Count an input that arrived before there is a model (no URDF yet): True if so."""
        if self.estimator is not None:
            return False
        self._skipped(source, WAITING_FOR_URDF)
        return True

    def _decoded(self, source: str, decode, data: bytes):
        """The sample in a message's CDR bytes (stamped on arrival with ``stamp_source`` receive), or None after
        counting one that does not decode."""
        try:
            sample = decode(data)
        except CdrError as err:
            self.get_logger().debug(f"dropped {source}: {err}")
            self._skipped(source, UNDECODABLE)
            return None
        return sample._replace(stamp=self._arrival()) if self._receive_stamps else sample

    def _arrival(self) -> float:
        """Now on the node's clock (the simulated one with use_sim_time), s."""
        return ns_seconds(self.get_clock().now().nanoseconds)

    def _on_joint_state(self, data: bytes) -> None:
        self._last_wall["joint_states"] = time.monotonic()
        if self._unanswered_since is None:
            self._unanswered_since = self._last_wall["joint_states"]
        sample = self._decoded("joint_states", decode_joint_state, data)
        if sample is None:
            return
        self.stage.note_input("joint_states", sample.stamp)  # the input rate counts every arrival, answered or not
        if self._dropped_before_model("joint_states"):
            return
        if self.estimator.other_joints(sample.names):  # another publisher's: ignored now, never taking a backlog place
            self._use_joint_state(sample)
            return
        if not self._waiting_joints:
            self._answer_timer.reset()
        self._waiting.append((self._use_joint_state, sample))
        self._waiting_joints += 1
        if self._waiting_joints > self.joint_backlog:  # too far behind: the oldest waiting joint state goes
            oldest = next(i for i, (use, _) in enumerate(self._waiting) if use == self._use_joint_state)
            skipped = self._waiting[oldest][1]
            del self._waiting[oldest]
            self._waiting_joints -= 1
            self.estimator.on_skipped_joint_state(skipped.names, SUPERSEDED, skipped.stamp, skipped.positions)

    def _hold_or_use(self, use, msg) -> None:
        """Use a non-joint input now, or after the waiting joint states that arrived before it."""
        if self._waiting_joints:
            self._waiting.append((use, msg))
        else:
            use(msg)

    def _answer_joint_state(self) -> None:
        self._answer_timer.cancel()
        waiting, self._waiting, self._waiting_joints = self._waiting, deque(), 0
        for use, sample in waiting:
            use(sample)

    def _use_joint_state(self, sample) -> None:
        with self._guarded("joint_states"):
            result = self.estimator.on_joint_state(sample.stamp, sample.names, sample.positions)
            if isinstance(result, Rejection):
                if result.ignored:  # another publisher's on a shared topic: the log names its joints if nothing answers
                    self._last_ignored_names = sample.names
                else:
                    self.get_logger().debug(f"dropped joint state: {result.reason}")
                    self._last_rejections["joint_states"] = result.reason
            else:
                self._unanswered_since = None
                result = self._with_excitation(result)
                self._update_gate(result)
                if self.publish_rate > 0:
                    self._pending = result  # the timer publishes the latest
                else:
                    self._send(self.stage.on_estimate(result))

    def _publish_pending(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            try:
                self._send(self.stage.on_estimate(pending))
            except Exception as err:  # noqa: BLE001 - a timer callback's exception would stop the node
                self.get_logger().error(f"estimate at {pending.stamp:.9f} s not published: {err!r}",
                                        throttle_duration_sec=10.0)

    def _on_odometry(self, data: bytes) -> None:
        self._last_wall["odometry"] = time.monotonic()
        sample = self._decoded("odometry", decode_odometry_speed, data)
        if sample is not None and not self._dropped_before_model("odometry"):
            self._hold_or_use(self._use_odometry, sample)

    def _use_odometry(self, sample: ScalarSample) -> None:
        with self._guarded("odometry"):
            self.stage.note_input("odometry", sample.stamp)
            result = self.estimator.on_odometry(sample.stamp, sample.value)
            if isinstance(result, Rejection):
                self.get_logger().debug(f"dropped odometry: {result.reason}")
                self._last_rejections["odometry"] = result.reason
            elif self._excitation is not None:
                self._excitation.note_speed(sample.value)

    def _on_accel(self, data: bytes) -> None:
        sample = self._decoded("accel", decode_accel_x, data)
        if sample is not None and not self._dropped_before_model("accel"):
            self._hold_or_use(self._use_accel, sample)

    def _use_accel(self, sample: ScalarSample) -> None:
        with self._guarded("accel"):
            self.estimator.on_accel(sample.stamp, sample.value)

    @contextmanager
    def _guarded(self, source: str):
        """The last line of defence: an exception in a callback would stop the node; count and report it."""
        received = self.estimator.counters.received[source]
        try:
            yield
        except Exception as err:  # noqa: BLE001 - nothing an input does may take the node down
            self.estimator.on_skipped(source, f"internal error: {type(err).__name__}",
                                      counted=self.estimator.counters.received[source] != received)
            self.get_logger().error(f"{source} message dropped on an internal error: {err!r}",
                                    throttle_duration_sec=10.0)

    def _on_imu(self, msg: Imu) -> None:
        if self._dropped_before_model("imu") or self._excitation is None:
            return
        with self._guarded("imu"):
            self._counters.received["imu"] += 1
            frame = self._imu_frame
            if frame and msg.header.frame_id != frame:
                reason = f"IMU in frame {msg.header.frame_id!r}, not {frame!r}"
            else:
                stamp = self._arrival() if self._receive_stamps else stamp_seconds(msg.header.stamp)
                reason = self._excitation.on_imu_message(stamp, *imu_readings(msg))
            if reason:
                self.estimator.on_skipped("imu", reason, counted=True)
            else:
                self._counters.used["imu"] += 1

    def _on_excitation_timer(self) -> None:
        """Take a finished estimate; start the next on a snapshot of the buffer."""
        excitation, job = self._excitation, self._excitation_job
        if excitation is None:
            return
        if job is not None:
            if not job.done():
                return
            self._excitation_job = None
            try:
                estimate, stamp = job.result()
                excitation.accept(estimate, stamp)
            except Exception as err:  # noqa: BLE001 - no estimate is a status, never the node's end
                excitation.fail(str(err) if isinstance(err, CoreError) else f"internal error: {err!r}")
        estimate = self.estimator.last_estimate if self.estimator is not None else None
        if self.estimator is not None:
            # a shaken base runs with the intensities in use: a new estimate's, or the model file's once it aged
            now = max(excitation.latest_stamp(), estimate.stamp if estimate is not None else -math.inf)
            wanted = excitation.spec_in_use(now, self.spec)
            if wanted is not self.spec:
                self._run_estimator(wanted)
        try:
            snapshot = excitation.snapshot()
        except Exception as err:  # noqa: BLE001 - as a failed estimate: said, never the node's end
            excitation.fail(f"internal error: {err!r}")
            return
        if snapshot is None or estimate is None:
            return
        if self._excitation_pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._excitation_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="excitation")
        spec, theta, stamp = self.spec, np.array(estimate.theta, dtype=float), excitation.latest_stamp()

        def run():
            return excitation.estimate_snapshot(snapshot, spec, theta), stamp

        self._excitation_job = self._excitation_pool.submit(run)

    def _with_excitation(self, estimate):
        """The estimate with the excitation in use (a road's scale; a shaken base's estimator runs with it); its
        major variance's 95 % band published."""
        if self._excitation is None:
            return estimate
        estimate, band = self._excitation.apply(estimate)
        if band is not None:
            msg = Vector3Stamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_parts(estimate.stamp)
            msg.header.frame_id = self.stage.config.frame_id
            msg.vector.x, msg.vector.y, msg.vector.z = band
            self._band_pub.publish(msg)
        return estimate

    def _new_gate(self) -> None:
        """The settled gate for the current settings (none at tolerance 0); it starts unsettled."""
        s = self._limit
        self._gate = None
        self._gate_reading = None  # (sigma, mean, measure) of the last estimate the gate read
        if s["tolerance"] > 0.0:
            self._gate = SettledGate(s["tolerance"], s["sigma_level"], s["settled_hysteresis"], s["settled_dwell"])
            self._publish_settled(False)
        self._refresh_note()

    def _update_gate(self, estimate) -> None:
        gate = self._gate
        if gate is None:
            return
        measure = self._limit["measure"]
        sigma, mean = estimate.deflection(measure)
        settled = gate.update(estimate.stamp, sigma, mean)
        self._gate_reading = (sigma, mean, measure)  # (said in words at the diagnostics' rate, not per update)
        if settled != self._settled_published:
            self._publish_settled(settled)
            self._refresh_note()

    def _publish_settled(self, settled: bool) -> None:
        self._settled_pub.publish(Bool(data=bool(settled)))
        self._settled_published = settled

    def _refresh_note(self) -> None:
        """The second line of the marker label: the speed limit and the settled gate, when on."""
        parts = []
        if self._wheeled and self._limit["tolerance"] > 0.0:
            parts.append(f"speed limit {self._limit_text}")
        if self._gate is not None:
            parts.append("settled" if self._gate.settled else "not settled")
        self.stage.marker_note = ", ".join(parts)

    def _gate_text(self) -> str:
        """The settled gate's last reading, for /diagnostics."""
        gate = self._gate
        if gate is None:
            return TOLERANCE_OFF
        if self._gate_reading is None:
            return "no (no estimate yet)"
        sigma, mean, measure = self._gate_reading
        unit = "mm/s" if measure == "velocity" else "mm"
        return (f"{'yes' if gate.settled else 'no'} ({gate.sigma_level:g} sigma {gate.sigma_level * sigma * 1e3:.2f} "
                f"{unit}, mean {mean * 1e3:.2f} {unit}, tolerance {gate.tolerance * 1e3:.2f} {unit}, {measure})")

    def _check_silence(self) -> None:
        """A throttled WARN when joint states arrive but nothing was answered for ``SILENCE`` s: which inputs are
        dropped, why, and what changes it (/diagnostics counts every drop; the log should say it too)."""
        now = time.monotonic()
        arriving = now - self._last_wall.get("joint_states", -math.inf) < SILENCE
        since = self._unanswered_since
        if (not arriving or since is None or now - since < SILENCE
                or now - self._last_silence_warning < SILENCE_WARN_PERIOD):
            return
        self._last_silence_warning = now
        reasons = dict(self._last_rejections)
        if self.estimator is None:
            reasons.setdefault("joint_states", WAITING_FOR_URDF)
        parts = []
        for source, reason in reasons.items():
            hint = remedy(reason)
            parts.append(f"{source} dropped: {reason}" + (f" (see {hint})" if hint else ""))
        if self._last_ignored_names is not None and not parts:
            names = self._last_ignored_names
            joints = ", ".join(map(str, names[:6])) or "none"
            prefix = self.estimator.prefix_in(names) if self.estimator is not None else None
            setting = prefix or '""'  # (none: the model's names as they are)
            found = (f"; they are the model's joints with the prefix {prefix!r}: joint_prefix:={setting}"
                     if prefix is not None else "")
            parts.append(f"joint_states ignored: {OTHER_JOINTS} (its joints: {joints}){found} "
                         f"(see {remedy(OTHER_JOINTS)})")
        self.get_logger().warn(f"no estimate for {now - since:.1f} s while joint states arrive; "
                               + ("; ".join(parts) or "no input was rejected: is the node keeping up?")
                               + "; /diagnostics counts every drop")

    def _on_timer(self) -> None:
        extra = {"settled": self._gate_text()}
        if self._excitation is not None:
            last = self.estimator.last_estimate if self.estimator is not None else None
            # the inputs' time: the newest IMU sample or joint state (an IMU gone silent falls behind)
            now = max(self._excitation.latest_stamp(), last.stamp if last is not None else -math.inf)
            extra["excitation"] = self._excitation.status(now)
        if self._wheeled:
            extra["speed_limit"] = self._limit_text
        self._send(self.stage.on_time(self.get_clock().now().nanoseconds * 1e-9, self._counters,
                                      self._staleness(), extra))

    def _on_speed_limit_timer(self) -> None:
        """Publish a finished speed limit; start the next when the pose moved (or the settings changed)."""
        job = self._limit_job
        if job is not None:
            if not job.done():
                return
            self._limit_job = None
            try:
                result = job.result()
            except Exception as err:  # noqa: BLE001 - a failed computation is reported, never the node's end
                self._limit_text = f"error: {err}" if isinstance(err, CoreError) else f"internal error: {err!r}"
                self.get_logger().warn(f"speed limit: {self._limit_text}", throttle_duration_sec=10.0)
            else:
                self._speed_limit_pub.publish(Float64(data=float(result.speed_limit)))
                self._limit_text = (f"{result.speed_limit:.4g} m/s" if result.limited
                                    else f"not limited up to {result.max_speed:g} m/s")
                self._refresh_note()
        limit = self._limit
        if limit["tolerance"] <= 0.0:
            self._limit_text = TOLERANCE_OFF
            return
        if self._limit_text == TOLERANCE_OFF:  # turned on: none computed yet
            self._limit_text = LIMIT_PENDING
            self._refresh_note()
        estimate = self.estimator.last_estimate if self.estimator is not None else None
        if estimate is None:
            return
        theta = np.array(estimate.theta, dtype=float)
        if self._limit_theta is None or pose_moved(theta, self._limit_theta, self._estimator_config.pose_tolerance):
            if self._limit_pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._limit_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="speed_limit")
            self._limit_theta = theta
            self._limit_job = self._limit_pool.submit(speed_limit, self.spec, theta, limit["tolerance"],
                                                      sigma_level=limit["sigma_level"],
                                                      max_speed=limit["max_speed"] or None, measure=limit["measure"])

    def _staleness(self) -> str:
        """Why no fresh estimates are coming, or "" when inputs are fresh."""
        if self.estimator is None:
            return self._description_error or f"{WAITING_FOR_URDF}: nothing is published until it arrives"
        now = time.monotonic()
        checks = [("joint_states", self.joint_timeout)]
        if self._wheeled:
            checks.append(("odometry", self.odom_timeout))
        for source, timeout in checks:
            last = self._last_wall.get(source)
            if last is None:
                return f"no {source} received yet"
            if now - last > timeout:
                return f"{source} stale (none for {now - last:.1f} s)"
        return ""


#: what the speed limit and the settled gate say with tolerance 0; the speed limit's before the first is computed
TOLERANCE_OFF, LIMIT_PENDING = "off (tolerance 0)", "not computed yet"


def _load_model_parameter(value: str) -> ModelSource:
    if not value:
        raise ParameterError("model_file: required (a model YAML path or a bundled config name)")
    path = model_file(value)
    if not path.is_file():
        raise ParameterError(f"model_file: {value!r} is neither a file nor a bundled config")
    try:
        return read_model_source(path)
    except ModelSpecError as err:
        raise ParameterError(f"model_file: invalid model {path}: {err}") from err


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``tip_variance`` executable."""
    return run_node(TipVarianceNode, "tip_variance", args, parameters=PARAMETERS,
                    summary="The arm tip's vibration covariance, live: reads joint_states (and odom for a wheeled "
                            "model), publishes ~/pose, ~/velocity, ~/principal, ~/markers and /diagnostics. "
                            "model_file is required; docs/node.md has the rest.")


if __name__ == "__main__":
    sys.exit(main())
