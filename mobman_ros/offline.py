"""Offline processing of a recorded bag through the online estimator.

Deterministic and faster than real time: messages are fed in log-time order
to the same :class:`~mobman_ros.estimator.TipVarianceEstimator` and
:class:`~mobman_ros.outputs.OutputStage` the node uses, and the outputs are
written to a new MCAP. Every input message is accounted for: used, rejected
(with the reason), passed through, or not consumed.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .bag.cdr import DECODERS, CdrError, JointStateSample, ScalarSample
from .bag.errors import BagError
from .bag.reader import BagReader, Decoder
from .bag.writer import BagWriter
from .core.spec import ModelSpec
from .estimator.online import EstimatorConfig, Rejection, TipVarianceEstimator
from .messages import TYPES, stamp_seconds, tf_static_message
from .outputs import OutputConfig, OutputStage


@dataclass(frozen=True)
class InputTopics:
    """Input topic names."""

    joint_states: str = "/joint_states"
    odometry: str = "/odom"
    accel: str = ""  # e.g. /accel/filtered (geometry_msgs/msg/AccelWithCovarianceStamped)
    passthrough: tuple[str, ...] = ("/tf",)


@dataclass
class ProcessReport:
    """Accounting of a processed bag.

    ``read[topic]`` = ``used + sum(rejected) + passed + not_consumed`` for every topic.
    """

    read: Counter = field(default_factory=Counter)
    used: Counter = field(default_factory=Counter)
    rejected: dict[str, Counter] = field(default_factory=dict)
    passed: Counter = field(default_factory=Counter)
    not_consumed: Counter = field(default_factory=Counter)
    written: Counter = field(default_factory=Counter)
    errors: list[str] = field(default_factory=list)
    bag_seconds: float = 0.0

    def reject(self, topic: str, reason: str) -> None:
        self.rejected.setdefault(topic, Counter())[reason] += 1

    def balanced(self) -> bool:
        """True when every read message is accounted for."""
        return all(self.read[t] == self.used[t] + sum(self.rejected.get(t, Counter()).values())
                   + self.passed[t] + self.not_consumed[t] for t in self.read)

    def lines(self) -> list[str]:
        """Human-readable table."""
        out = [f"{'topic':<34} {'read':>7} {'used':>7} {'rejected':>9} {'passed':>7} {'ignored':>8}"]
        for topic in sorted(self.read):
            rej = sum(self.rejected.get(topic, Counter()).values())
            out.append(f"{topic:<34} {self.read[topic]:7d} {self.used[topic]:7d} {rej:9d} "
                       f"{self.passed[topic]:7d} {self.not_consumed[topic]:8d}")
            for reason, count in sorted(self.rejected.get(topic, Counter()).items()):
                out.append(f"    rejected {count}: {reason}")
        out.append("written:")
        for topic in sorted(self.written):
            out.append(f"  {topic:<32} {self.written[topic]:7d}")
        for err in self.errors:
            out.append(f"error: {err}")
        return out


#: input kind -> the message type it must be
INPUT_TYPES = {"joint_states": "sensor_msgs/msg/JointState", "odometry": "nav_msgs/msg/Odometry",
               "accel": "geometry_msgs/msg/AccelWithCovarianceStamped"}


def _read_sample(raw, decode: Decoder, kind: str) -> JointStateSample | ScalarSample:
    """The fields the estimator reads from one input message.

    The hand-written decoder of the type when there is one, else (or for an
    encoding it does not take, e.g. big-endian CDR) the generic decoder.

    Raises
    ------
    BagError
        If the message is of another type, or cannot be decoded as its type.
    """
    expected = INPUT_TYPES[kind]
    if raw.msgtype and raw.msgtype != expected:
        raise BagError(f"the topic carries {raw.msgtype}, not {expected}")
    fast = DECODERS.get(expected)
    if fast is not None and raw.channel.message_encoding == "cdr":
        try:
            return fast(raw.data)
        except CdrError:
            pass  # let the generic decoder try (and say what is wrong)
    try:
        msg = decode(raw)
        stamp = stamp_seconds(msg.header.stamp)
        if kind == "joint_states":
            return JointStateSample(stamp, tuple(msg.name), tuple(msg.position))
        value = msg.twist.twist.linear.x if kind == "odometry" else msg.accel.accel.linear.x
        return ScalarSample(stamp, float(value))
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 - any decoder failure is the message's fault
        raise BagError(f"{type(err).__name__}: {err}") from err


def process_bag(input_path: str | Path, spec: ModelSpec, output_path: str | Path, *,
                estimator: EstimatorConfig | None = None, outputs: OutputConfig | None = None,
                topics: InputTopics | None = None,
                progress: Callable[[int], None] | None = None) -> ProcessReport:
    """Run the estimator over a bag and write its outputs.

    Raises
    ------
    BagError
        If the bag cannot be opened, is empty, or lacks the needed topics.
    """
    topics = topics or InputTopics()
    est = TipVarianceEstimator(spec, estimator)
    out_cfg = outputs or OutputConfig(frame_id="base_footprint" if spec.wheeled else "base_link",
                                      hardware_id=spec.name or spec.model)
    stage = OutputStage(out_cfg)
    report = ProcessReport()
    with BagReader(input_path) as reader:
        available = reader.topics()
        if available and topics.joint_states not in available:
            raise BagError(f"{input_path}: no {topics.joint_states} topic (topics: {', '.join(sorted(available))})")
        if available and spec.wheeled and topics.odometry not in available:
            raise BagError(f"{input_path}: a {spec.model} needs {topics.odometry} (topics: "
                           f"{', '.join(sorted(available))})")
        with BagWriter(output_path) as writer:
            wrote_static = False

            def emit(items, log_ns):  # (the writer counts what it writes)
                for topic, msgtype, data in items:
                    writer.write(topic, msgtype, data, log_ns, qos="latched" if topic.endswith("markers") else "reliable")

            decode = Decoder()
            kinds = {topics.joint_states: "joint_states"}
            if spec.wheeled:
                kinds[topics.odometry] = "odometry"
                if topics.accel:
                    kinds[topics.accel] = "accel"
            # only the inputs and the pass-through topics are unpacked; the rest is counted by the reader
            for n, raw in enumerate(reader.messages(topics=[*kinds, *topics.passthrough])):
                topic = raw.topic
                report.read[topic] += 1
                if not wrote_static:
                    writer.write("/tf_static", TYPES["tf_static"],
                                 tf_static_message(raw.log_time_ns * 1e-9, out_cfg.frame_id,
                                                   "tip_variance_model_origin", est.config.origin),
                                 raw.log_time_ns, qos="latched")
                    wrote_static = True
                kind = kinds.get(topic)
                sample = None
                if kind is not None:  # decode only what is used
                    try:
                        sample = _read_sample(raw, decode, kind)
                    except BagError as err:
                        report.reject(topic, f"undecodable as {INPUT_TYPES[kind]}: {err}")
                        continue
                result: object = None
                if kind == "joint_states":
                    stamp = sample.stamp
                    stage.note_input("joint_states", stamp)
                    result = est.on_joint_state(stamp, sample.names, sample.positions)
                    if not isinstance(result, Rejection):
                        emit(stage.on_estimate(result), raw.log_time_ns)
                    now = stamp if math.isfinite(stamp) else raw.log_time_ns * 1e-9
                    stale = result.reason if isinstance(result, Rejection) and "odometry" in result.reason else ""
                    emit(stage.on_time(now, est.counters, stale), raw.log_time_ns)
                elif kind == "odometry":
                    stage.note_input("odometry", sample.stamp)
                    result = est.on_odometry(sample.stamp, sample.value)
                elif kind == "accel":
                    result = est.on_accel(sample.stamp, sample.value)
                elif topic in topics.passthrough:
                    _passthrough(writer, raw)
                    report.passed[topic] += 1
                    continue
                else:
                    report.not_consumed[topic] += 1
                    continue
                if isinstance(result, Rejection):
                    report.reject(topic, result.reason)
                else:
                    report.used[topic] += 1
                if progress is not None and n % 1000 == 0:
                    progress(n)
        report.written.update({topic: n for topic, n in writer.counts.items() if n})
        report.errors.extend(reader.errors)
        for topic, count in reader.skipped.items():
            report.read[topic] += count
            report.not_consumed[topic] += count
        span = reader.time_range
    if span is None:
        raise BagError(f"{input_path}: the bag holds no messages")
    report.bag_seconds = (span[1] - span[0]) * 1e-9
    return report


def _passthrough(writer: BagWriter, raw) -> None:
    """Copy a message unchanged (same schema, same CDR bytes)."""
    writer.add_topic(raw.topic, raw.msgtype, raw.channel.metadata.get("offered_qos_profiles", "reliable"),
                     schema=(raw.schema.encoding, raw.schema.data))
    writer.write_raw(raw.topic, raw.data, raw.log_time_ns)
