"""process_bag: the estimator's loop over a bag's input items, its outputs handed to the writer."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from ..bag.errors import BagError
from ..bag.reader import BagReader
from ..core.model.robot import SpatialModelSpec, as_chain
from ..core.model.spec import ModelSpec
from ..estimator.excitation import ExcitationSettings, OnlineBaseExcitation, OnlineRoadExcitation
from ..estimator.online import EstimatorConfig, Rejection, TipVarianceEstimator
from ..messages import STAMP_SOURCES, TYPES, ns_seconds, stamp_parts, tf_static_message, vector3_payload
from ..outputs import OutputConfig, default_frame
from .fork import FORK
from .inputs import INPUT_TYPES, ForkedInputs, Inputs
from .items import ImuInput, JointStateInput, OtherMessage, ScalarInput
from .outputs import ForkedOutputs, Outputs
from .report import ProcessReport

_STAMPED = (JointStateInput, ScalarInput, ImuInput)


@dataclass(frozen=True)
class InputTopics:
    """Input topic names."""

    joint_states: str = "/joint_states"
    odometry: str = "/odom"
    accel: str = ""  # e.g. /accel/filtered (geometry_msgs/msg/AccelWithCovarianceStamped)
    passthrough: tuple[str, ...] = ("/tf",)
    imu: str = "/base_imu"  # sensor_msgs/msg/Imu on the body, read with an excitation estimate


def default_jobs() -> int:
    """2 where processes can be forked and there is a second core, else 1."""
    return 2 if FORK is not None and (os.cpu_count() or 1) >= 2 else 1


def process_bag(input_path: str | Path, spec: SpatialModelSpec | ModelSpec, output_path: str | Path, *,
                estimator: EstimatorConfig | None = None, outputs: OutputConfig | None = None,
                topics: InputTopics | None = None, progress: Callable[[int], None] | None = None,
                jobs: int | None = None, observer: Callable[[object], None] | None = None,
                excitation: ExcitationSettings | None = None, stamp_source: str = "header") -> ProcessReport:
    """Run the estimator over a bag and write its outputs.

    Parameters
    ----------
    progress
        Called with the number of messages taken so far, every 1000. An
        exception it raises (KeyboardInterrupt, say) stops the run: the
        helper processes are stopped and the output bag is closed with what
        was written, complete and readable.
    jobs
        1: everything in this process. 2 (or more): the estimator here, the
        bag read and decoded by one forked process (it runs ahead, through
        the estimator's start-up too) and the output messages built and
        written by another: about twice as fast on two cores, the same
        messages. Default :func:`default_jobs`.
    observer
        Called with every estimate, in order (what a fleet report summarises).
    stamp_source
        "header": the inputs' header stamps; "receive": each message's log (receive) time, as the node's
        ``stamp_source`` receive takes its arrival time (drivers that leave their stamps zero).
    excitation
        Estimate the excitation from ``topics.imu`` as the node does with ``estimate_excitation`` (every
        ``period`` s of the bag, inline): a wheeled model's road variance, the covariances scaled by it while it
        is in use; a shaken base's intensities, the model run with them while in use; and write
        ``principal_ci95``.

    Raises
    ------
    BagError
        If the bag cannot be opened, is empty, or lacks the needed topics,
        or the output cannot be written.
    """
    spec = as_chain(spec)
    topics = topics or InputTopics()
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs: must be 1 or more, got {jobs}")
    if stamp_source not in STAMP_SOURCES:
        raise ValueError(f"stamp_source: one of {', '.join(STAMP_SOURCES)}, got {stamp_source!r}")
    est = TipVarianceEstimator(spec, estimator)
    out_cfg = outputs or OutputConfig(frame_id=default_frame(spec.wheeled),
                                      hardware_id=spec.name or spec.model)
    report = ProcessReport()
    kinds = {topics.joint_states: "joint_states"}
    if spec.wheeled:
        kinds[topics.odometry] = "odometry"
        if topics.accel:
            kinds[topics.accel] = "accel"
    if excitation is not None and topics.imu:
        kinds[topics.imu] = "imu"
    forked = jobs > 1 and FORK is not None
    with BagReader(input_path) as reader:
        available = reader.topics()
        if available and topics.joint_states not in available:
            raise BagError(f"{input_path}: no {topics.joint_states} topic{_namespaced(topics.joint_states, available)}"
                           f" (topics: {', '.join(sorted(available))})")
        if available and spec.wheeled and topics.odometry not in available:
            raise BagError(f"{input_path}: a {spec.model} needs {topics.odometry}"
                           f"{_namespaced(topics.odometry, available)} (topics: {', '.join(sorted(available))})")
        sink = (ForkedOutputs if forked else Outputs)(output_path, out_cfg)
        try:
            inputs = (ForkedInputs(input_path, kinds, topics.passthrough) if forked
                      else Inputs(reader, kinds, topics.passthrough))
            try:
                online = None
                if excitation is not None:
                    online = (OnlineRoadExcitation(spec.road.variance, excitation) if spec.wheeled
                              else OnlineBaseExcitation(spec, excitation))
                items = _receive_stamped(inputs) if stamp_source == "receive" else inputs
                _run(items, est, sink, topics, report, progress=progress, observer=observer, online=online)
                report.written.update(sink.close())
            finally:
                inputs.close()
        finally:
            sink.abort()
        report.errors.extend(inputs.errors)
        for topic, count in inputs.skipped.items():
            report.read[topic] += count
            report.not_consumed[topic] += count
        span = inputs.time_range
    if span is None:
        if report.errors:
            raise BagError(f"{input_path}: no readable messages ({'; '.join(report.errors)})")
        raise BagError(f"{input_path}: the bag holds no messages")
    report.bag_seconds = (span[1] - span[0]) * 1e-9
    return report


def _run(items: Iterable[tuple], est: TipVarianceEstimator, sink: Outputs,
         topics: InputTopics, report: ProcessReport, *, progress: Callable[[int], None] | None,
         observer: Callable[[object], None] | None = None,
         online: OnlineRoadExcitation | OnlineBaseExcitation | None = None) -> None:
    """Feed the input items (:mod:`.items`) to the estimator in order; hand what comes out to ``sink``."""
    wrote_static = False
    estimated_at = -math.inf  # IMU time of the last excitation estimate
    extra = None
    read, used = report.read, report.used
    stage = sink.stage  # what the outputs say and when: the sink's, which builds the estimates' messages
    note_input, on_joint_state, on_odometry = stage.note_input, est.on_joint_state, est.on_odometry
    for n, item in enumerate(items):
        if progress is not None and n % 1000 == 0:
            progress(n)
        topic, log_ns = item.topic, item.log_ns
        read[topic] += 1
        if not wrote_static:
            sink.messages([("/tf_static", TYPES["tf_static"],
                            tf_static_message(log_ns * 1e-9, stage.config.frame_id,
                                              "tip_variance_model_origin", est.config.origin))], log_ns)
            wrote_static = True
        kind = type(item)
        if kind is JointStateInput:
            stamp = item.stamp
            note_input("joint_states", stamp)
            wanted = online.spec_in_use(stamp, est.spec) if online is not None else est.spec
            if wanted is not est.spec:
                # a shaken base runs with the intensities in use (as the node does): an estimate's, or the file's
                est = _restarted(est, wanted)
                on_joint_state, on_odometry = est.on_joint_state, est.on_odometry
            result = on_joint_state(stamp, item.names, item.positions)
            stale = ""
            if type(result) is Rejection:
                stale = result.reason if "odometry" in result.reason else ""
            else:
                if online is not None:
                    result, band = online.apply(result)
                    if band is not None:
                        sink.messages([(stage.topic("principal_ci95"), "geometry_msgs/msg/Vector3Stamped",
                                        vector3_payload(stamp_parts(result.stamp), stage.config.frame_id,
                                                            band))], log_ns)
                stage.note_estimate(result)
                sink.estimate(result, log_ns)
                if observer is not None:
                    observer(result)
            diagnostics = stage.on_time(stamp if math.isfinite(stamp) else log_ns * 1e-9, est.counters, stale,
                                        extra)
            if diagnostics:
                sink.messages(diagnostics, log_ns)
        elif kind is ScalarInput:
            if item.kind == "odometry":
                note_input("odometry", item.stamp)
                result = on_odometry(item.stamp, item.value)
                if online is not None and type(result) is not Rejection:
                    online.note_speed(item.value)
            else:
                result = est.on_accel(item.stamp, item.value)
        elif kind is ImuInput:
            reason = online.on_imu_message(item.stamp, item.accel, item.rates)
            result = Rejection("imu", reason) if reason else None
            if not reason and online.due(item.stamp, estimated_at):
                estimated_at = item.stamp
                _estimate_excitation(online, est)
                # said at the estimates' rate (its age to the period), not formatted per joint state
                extra = {"excitation": online.status(item.stamp)}
        elif kind is OtherMessage:
            if topic in topics.passthrough:
                sink.passthrough(item)
                report.passed[topic] += 1
            else:
                report.not_consumed[topic] += 1
            continue
        else:  # UndecodableInput
            report.reject(topic, f"undecodable as {INPUT_TYPES[item.kind]}: {item.reason}")
            continue
        if type(result) is Rejection:
            (report.ignore if result.ignored else report.reject)(topic, result.reason)
        else:
            used[topic] += 1


def _namespaced(topic: str, available) -> str:
    """A hint at the same topic in another namespace (a robot recorded in one, or the node's namespace not the
    bag's), or ""."""
    base = topic.rsplit("/", 1)[-1]
    near = sorted(name for name in available if name.rsplit("/", 1)[-1] == base and name != topic)
    return f"; is it {near[0]} (another namespace)?" if near else ""


def _receive_stamped(items: Iterable[tuple]) -> Iterator[tuple]:
    """The input items with their log (receive) time as their stamp (in seconds as a header stamp reads)."""
    for item in items:
        if type(item) in _STAMPED:
            item = item._replace(stamp=ns_seconds(item.log_ns))
        yield item


def _restarted(est: TipVarianceEstimator, spec) -> TipVarianceEstimator:
    """An estimator of ``spec`` with ``est``'s settings and accounting (its propagation starts again)."""
    new = TipVarianceEstimator(spec, est.config)
    new.counters = est.counters
    return new


def _estimate_excitation(online: OnlineRoadExcitation | OnlineBaseExcitation, est: TipVarianceEstimator) -> None:
    """An estimate of the excitation now, inline (as the node's worker does it), at the arm's current pose."""
    from ..core.errors import CoreError

    snapshot, last = online.snapshot(), est.last_estimate
    if snapshot is None or last is None:
        return
    try:
        online.accept(online.estimate_snapshot(snapshot, est.spec, last.theta), online.latest_stamp())
    except (CoreError, np.linalg.LinAlgError) as err:  # no estimate is a status, never the run's end
        online.fail(str(err))
