"""Offline processing of a recorded bag through the online estimator.

Deterministic and faster than real time: messages are fed in log-time order
to the same :class:`~mobman_ros.estimator.TipVarianceEstimator` and
:class:`~mobman_ros.outputs.OutputStage` the node uses, and the outputs are
written to a new MCAP. Every input message is accounted for: used, rejected
(with the reason), passed through, or not consumed.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import sys
from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import islice
from pathlib import Path
from typing import Callable, Collection, Iterable, Iterator

import numpy as np

from .bag.cdr import DECODERS, CdrError, JointStateSample, ScalarSample
from .bag.errors import BagError
from .bag.reader import BagReader, Decoder, RawMessage
from .bag.writer import BagWriter
from .core.spec import ModelSpec
from .estimator.online import Estimate, EstimatorConfig, Rejection, TipVarianceEstimator
from .estimator.spatial import SpatialEstimate
from .messages import ESTIMATE_ROW, TYPES, pack_estimate, stamp_seconds, tf_static_message, unpack_estimate
from .outputs import OutputConfig, OutputStage, default_frame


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


def _fast_decoder(raw: RawMessage, kind: str) -> Callable | None:
    """The hand-written decoder for an input message of this channel, or None (another type or encoding)."""
    if raw.msgtype == INPUT_TYPES[kind] and raw.channel.message_encoding == "cdr":
        return DECODERS.get(raw.msgtype)
    return None


def _read_sample(raw, decode: Decoder, kind: str) -> JointStateSample | ScalarSample:
    """The fields the estimator reads from one input message, by the generic decoder.

    (The hand-written decoders of :func:`_fast_decoder` do this for the
    usual CDR inputs; this takes the rest, e.g. big-endian CDR, and says
    what is wrong with a message neither can read.)

    Raises
    ------
    BagError
        If the message is of another type, or cannot be decoded as its type.
    """
    expected = INPUT_TYPES[kind]
    if raw.msgtype and raw.msgtype != expected:
        raise BagError(f"the topic carries {raw.msgtype}, not {expected}")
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


def default_jobs() -> int:
    """2 where processes can be forked and there is a second core, else 1."""
    return 2 if _FORK is not None and (os.cpu_count() or 1) >= 2 else 1


def process_bag(input_path: str | Path, spec: ModelSpec, output_path: str | Path, *,
                estimator: EstimatorConfig | None = None, outputs: OutputConfig | None = None,
                topics: InputTopics | None = None, progress: Callable[[int], None] | None = None,
                jobs: int | None = None) -> ProcessReport:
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

    Raises
    ------
    BagError
        If the bag cannot be opened, is empty, or lacks the needed topics,
        or the output cannot be written.
    """
    topics = topics or InputTopics()
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs: must be 1 or more, got {jobs}")
    est = TipVarianceEstimator(spec, estimator)
    out_cfg = outputs or OutputConfig(frame_id=default_frame(spec.wheeled),
                                      hardware_id=spec.name or spec.model)
    stage = OutputStage(out_cfg)
    report = ProcessReport()
    kinds = {topics.joint_states: "joint_states"}
    if spec.wheeled:
        kinds[topics.odometry] = "odometry"
        if topics.accel:
            kinds[topics.accel] = "accel"
    forked = jobs > 1 and _FORK is not None
    with BagReader(input_path) as reader:
        available = reader.topics()
        if available and topics.joint_states not in available:
            raise BagError(f"{input_path}: no {topics.joint_states} topic (topics: {', '.join(sorted(available))})")
        if available and spec.wheeled and topics.odometry not in available:
            raise BagError(f"{input_path}: a {spec.model} needs {topics.odometry} (topics: "
                           f"{', '.join(sorted(available))})")
        sink = (_ForkedOutputs if forked else _Outputs)(output_path, out_cfg, spec.n_links)
        try:
            inputs = (_ForkedInputs(input_path, kinds, topics.passthrough) if forked
                      else _Inputs(reader, kinds, topics.passthrough))
            try:
                _run(inputs, est, stage, sink, topics, report, progress)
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


def _run(items: Iterable[tuple], est: TipVarianceEstimator, stage: OutputStage, sink: "_Outputs",
         topics: InputTopics, report: ProcessReport, progress: Callable[[int], None] | None) -> None:
    """Feed the input items (see :func:`_input_items`) to the estimator in order; hand what comes out to ``sink``."""
    wrote_static = False
    read, used = report.read, report.used
    note_input, on_joint_state, on_odometry = stage.note_input, est.on_joint_state, est.on_odometry
    for n, item in enumerate(items):
        if progress is not None and n % 1000 == 0:
            progress(n)
        topic, log_ns, kind = item[0], item[1], item[2]
        read[topic] += 1
        if not wrote_static:
            sink.messages([("/tf_static", TYPES["tf_static"],
                            tf_static_message(log_ns * 1e-9, stage.config.frame_id,
                                              "tip_variance_model_origin", est.config.origin))], log_ns)
            wrote_static = True
        if kind is None:
            if topic in topics.passthrough:
                sink.passthrough(*item)
                report.passed[topic] += 1
            else:
                report.not_consumed[topic] += 1
            continue
        if item[3] is None:
            report.reject(topic, f"undecodable as {INPUT_TYPES[kind]}: {item[4]}")
            continue
        if kind == "joint_states":
            stamp = item[3]
            note_input("joint_states", stamp)
            result = on_joint_state(stamp, item[4], item[5])
            stale = ""
            if type(result) is Rejection:
                stale = result.reason if "odometry" in result.reason else ""
            else:
                stage.note_estimate(result)
                sink.estimate(result, log_ns)
            diagnostics = stage.on_time(stamp if math.isfinite(stamp) else log_ns * 1e-9, est.counters, stale)
            if diagnostics:
                sink.messages(diagnostics, log_ns)
        elif kind == "odometry":
            note_input("odometry", item[3])
            result = on_odometry(item[3], item[4])
        else:
            result = est.on_accel(item[3], item[4])
        if type(result) is Rejection:
            report.reject(topic, result.reason)
        else:
            used[topic] += 1


def _input_items(messages: Iterable[RawMessage], kinds: dict[str, str], passthrough: Collection[str],
                 batch: int = 256) -> Iterator[tuple]:
    """The messages as the plain tuples :func:`_run` takes, in order:

    * an input: (topic, log ns, kind, stamp, names, positions) for a joint
      state, (topic, log ns, kind, stamp, value) for odometry (forward speed)
      or an acceleration; (topic, log ns, kind, None, why) if it cannot be
      decoded;
    * any other message: (topic, log ns, None, type, offered QoS, (schema
      encoding, schema data), CDR payload), to copy.

    Plain tuples: they cross to the estimator's process at a fraction of the
    cost of objects. Decoded a batch at a time (the decoders, then the
    estimator, stay warm in the caches over a whole batch).
    """
    source = iter(messages)
    decode = Decoder()
    # per channel, looked up once: (the channel, its input kind or None, its hand-written decoder or None); keyed by
    # the channel object's id and checked against it (ids repeat across the files of a bag)
    channels: dict[int, tuple] = {}
    while chunk := list(islice(source, batch)):
        out = []
        for raw in chunk:
            channel = raw.channel
            entry = channels.get(id(channel))
            if entry is None or entry[0] is not channel:
                kind = kinds.get(raw.topic)
                entry = channels[id(channel)] = (channel, kind, _fast_decoder(raw, kind) if kind else None)
            _, kind, fast = entry
            head = (raw.topic, raw.log_time_ns, kind)
            if kind is None:
                out.append(head + _passthrough_topic(raw)[1:] + (raw.data,))
                continue
            if fast is not None:
                try:
                    out.append(head + fast(raw.data))
                    continue
                except CdrError:
                    pass  # the generic decoder tries (and says what is wrong)
            try:
                out.append(head + _read_sample(raw, decode, kind))
            except BagError as err:
                out.append(head + (None, str(err)))
        yield from out


class _Inputs:
    """The input items of a bag read in this process (:func:`_input_items` over the reader)."""

    def __init__(self, reader: BagReader, kinds: dict[str, str], passthrough: Collection[str]) -> None:
        self._reader, self._kinds, self._passthrough = reader, kinds, tuple(passthrough)

    def __iter__(self) -> Iterator[tuple]:
        messages = self._reader.messages(topics=[*self._kinds, *self._passthrough])
        return _input_items(messages, self._kinds, self._passthrough)

    @property
    def errors(self) -> list[str]:
        return self._reader.errors

    @property
    def skipped(self) -> Counter:
        return self._reader.skipped

    @property
    def time_range(self) -> tuple[int, int] | None:
        return self._reader.time_range

    def close(self) -> None:
        pass


_INPUT_BATCH = 1024  # items per hand-over from the reading process
_SOCKET_BUFFER = 4 * 1024 * 1024  # bytes: what the reading process may run ahead by, as far as the system allows


class _ForkedInputs:
    """The same input items, read and decoded by a forked process that runs ahead of the estimator.

    It reads through the estimator's start-up (the numerical kernels' first
    load, half a second) and, after that, on whichever core is free. The
    child runs :func:`_input_items` on the same bag, so the items are the
    same as with :class:`_Inputs`. After the last item, :attr:`errors`,
    :attr:`skipped` and :attr:`time_range` are the child's reader's.
    """

    def __init__(self, path: str | Path, kinds: dict[str, str], passthrough: Collection[str]) -> None:
        self._conn, child_end = _FORK.Pipe()
        for end in (self._conn, child_end):
            _enlarge_buffers(end)
        self._child = _FORK.Process(target=_read_inputs, args=(child_end, path, kinds, tuple(passthrough)),
                                    daemon=True)
        self._child.start()
        child_end.close()
        self.errors: list[str] = []
        self.skipped: Counter = Counter()
        self.time_range: tuple[int, int] | None = None

    def __iter__(self) -> Iterator[tuple]:
        while True:
            try:
                message = self._conn.recv()
            except EOFError:
                raise BagError(f"the reading process ended (exit code {self._child.exitcode})") from None
            if message[0] == "items":
                yield from message[1]
            elif message[0] == "end":
                self.errors, self.skipped, self.time_range = message[1:]
                return
            else:
                raise BagError(message[1])

    def close(self) -> None:
        """Stop the child if it is still reading (the items were not all taken), and tidy up."""
        if self._child.is_alive():
            self._child.terminate()
        self._child.join()
        self._conn.close()


def _enlarge_buffers(conn) -> None:
    """Give a socket-pair connection large send and receive buffers (best effort: the system caps them)."""
    import socket

    try:
        sock = socket.socket(fileno=os.dup(conn.fileno()))
    except OSError:
        return
    try:
        for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            sock.setsockopt(socket.SOL_SOCKET, option, _SOCKET_BUFFER)
    except OSError:
        pass
    finally:
        sock.close()


def _read_inputs(conn, path: str | Path, kinds: dict[str, str], passthrough: tuple[str, ...]) -> None:
    """The reading process: the bag's input items out in batches, then ("end", errors, skipped, time range)."""
    _ignore_interrupts()
    try:
        with BagReader(path) as reader:
            batch: list[tuple] = []
            for item in _Inputs(reader, kinds, passthrough):
                batch.append(item)
                if len(batch) == _INPUT_BATCH:
                    conn.send(("items", batch))
                    batch = []
            if batch:
                conn.send(("items", batch))
            conn.send(("end", reader.errors, reader.skipped, reader.time_range))
    except (BrokenPipeError, ConnectionResetError):
        pass  # the estimator's process stopped taking items (an error there): nothing to report to it
    except Exception as err:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", f"reading {path}: {type(err).__name__}: {err}"))
    finally:
        conn.close()


_BATCH = 256  # joint states per batch of outputs (and per hand-over to the writing process)


class _Outputs:
    """Where process_bag's outputs go: built (:class:`OutputStage`) and written to the output bag, in order.

    Estimates wait in a batch as rows (``messages.ESTIMATE_ROW``), the other
    outputs as ops in between; a full batch is built and written in one go
    (:meth:`write_batch`: the pose, velocity and principal messages of 256
    estimates cost a fraction of 256 one at a time). ``n_links`` sizes the
    pose arrays of the markers until the first estimate brings its own.
    """

    def __init__(self, path: str | Path, config: OutputConfig, n_links: int) -> None:
        self._open(path, config, n_links)
        self._init_batches()

    def _open(self, path: str | Path, config: OutputConfig, n_links: int) -> None:
        self._writer = BagWriter(path)
        self._stage = OutputStage(config)
        self._pose = (np.zeros(n_links), np.zeros((n_links + 1, 2)))  # (theta, joint positions) of the batch's rows

    def _init_batches(self) -> None:
        self._theta: np.ndarray | None = None  # the theta array of the pose last batched
        self._registered: set[str] = set()
        self._new_batch()

    def _new_batch(self) -> None:
        self._rows = np.empty((_BATCH, ESTIMATE_ROW))
        # ("p", theta, joint positions) | ("e", log ns, regime) | ("m", log ns, items) | ("t", ...) | ("r", ...)
        # | ("s", log ns, spatial estimate)
        self._ops: list[tuple] = []
        self._count = 0

    def estimate(self, est: Estimate | SpatialEstimate, log_ns: int) -> None:
        if est.spatial:  # a spatial model's estimate: its messages are built one at a time, in order
            self._ops.append(("s", log_ns, est))
            if len(self._ops) >= 4 * _BATCH:
                self._flush()
            return
        if est.theta is not self._theta:  # a new pose: its arrays are noted once, not with every row
            self._theta = est.theta
            self._ops.append(("p", est.theta, est.joint_positions))
        pack_estimate(self._rows[self._count], est)
        self._ops.append(("e", log_ns, est.regime))
        self._count += 1
        if self._count == _BATCH:
            self._flush()

    def messages(self, items, log_ns: int) -> None:
        self._ops.append(("m", log_ns, list(items)))

    def passthrough(self, topic: str, log_ns: int, kind: None, msgtype: str, qos: str, schema: tuple[str, bytes],
                    data: bytes) -> None:
        """Copy a message unchanged (same schema, same CDR bytes): a pass-through item of :func:`_input_items`."""
        if topic not in self._registered:  # its schema is noted once per topic
            self._registered.add(topic)
            self._ops.append(("t", topic, msgtype, qos, schema))
        self._ops.append(("r", topic, data, log_ns))

    def _flush(self) -> None:
        self.write_batch(self._rows[:self._count], self._ops)
        self._new_batch()

    def write_batch(self, rows: np.ndarray, ops: list[tuple]) -> None:
        """Build the batch's messages and write them, in the order of ``ops`` (the k-th "e" is row k)."""
        rows_info = []  # per row: (regime, (theta, joint positions))
        pose = self._pose
        for op in ops:
            if op[0] == "p":
                pose = op[1:]
            elif op[0] == "e":
                rows_info.append((op[2], pose))
        self._pose = pose

        def estimate_at(i: int) -> Estimate:
            regime, (theta, joint_positions) = rows_info[i]
            return unpack_estimate(rows[i], regime, theta, joint_positions)

        outputs = iter(self._stage.on_estimates(rows, estimate_at))
        writer = self._writer
        for op in ops:
            kind = op[0]
            if kind == "e":
                self._write(next(outputs), op[1])
            elif kind == "m":
                self._write(op[2], op[1])
            elif kind == "s":
                self._write(self._stage.on_estimate(op[2]), op[1])
            elif kind == "t":
                writer.add_topic(op[1], op[2], op[3], schema=op[4])
            elif kind == "r":
                writer.write_raw(op[1], op[2], op[3])

    def _write(self, items, log_ns: int) -> None:
        write = self._writer.write
        for topic, msgtype, data in items:
            write(topic, msgtype, data, log_ns, qos=_qos(topic))

    def close(self) -> dict[str, int]:
        """Write what is left and finish the bag; messages written per topic."""
        self._flush()
        return self._finish()

    def _finish(self) -> dict[str, int]:
        self._writer.close()
        return {topic: n for topic, n in self._writer.counts.items() if n}

    def abort(self) -> None:
        self._writer.close()  # (closing twice is a no-op)


@lru_cache(maxsize=64)
def _qos(topic: str) -> str:
    """QoS profile an output topic is recorded with: latched for /tf_static and the markers, as the node offers."""
    return "latched" if topic == "/tf_static" or topic.endswith("markers") else "reliable"


_FORK = mp.get_context("fork") if sys.platform.startswith("linux") else None  # spawn would re-import everything


class _ForkedOutputs(_Outputs):
    """The same outputs, built and written by a forked process: the estimator goes on meanwhile.

    Each full batch (its rows as one float array, its ops as they are)
    crosses to the child, which runs :meth:`_Outputs.write_batch` on it: the
    same code on the same inputs in the same order, so the bag holds the same
    bytes as with one process.
    """

    def __init__(self, path: str | Path, config: OutputConfig, n_links: int) -> None:
        self._conn, child_end = _FORK.Pipe()
        self._child = _FORK.Process(target=_write_outputs, args=(child_end, path, config, n_links), daemon=True)
        self._child.start()
        child_end.close()
        try:
            self._answer()  # the child opened the output bag, or says why not
        except BagError:
            self.abort()
            raise
        self._init_batches()

    def _answer(self):
        try:
            kind, value = self._conn.recv()
        except EOFError:
            kind, value = "error", f"the writing process ended (exit code {self._child.exitcode})"
        if kind == "error":
            raise BagError(value)
        return value

    def _flush(self) -> None:
        try:
            self._conn.send((self._rows[:self._count], self._ops))
        except (BrokenPipeError, EOFError):
            self._answer()  # raises with the child's reason
            raise BagError("the writing process ended early") from None
        self._new_batch()

    def _finish(self) -> dict[str, int]:
        self._conn.send(None)
        counts = self._answer()
        self._child.join()
        return counts

    def abort(self) -> None:
        """After :meth:`close`, tidy up; before it (an error here), let the child close what it has, then stop it."""
        if self._child.is_alive():
            try:
                self._conn.send(None)
            except OSError:
                pass
            self._child.join(timeout=30.0)
            if self._child.is_alive():
                self._child.terminate()
        self._child.join()
        self._conn.close()


def _ignore_interrupts() -> None:
    """In a forked helper: Ctrl-C is the parent's to handle (it stops the reader and has the writer close the bag)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _write_outputs(conn, path: str | Path, config: OutputConfig, n_links: int) -> None:
    """The writing process: batches in, the output bag out; answers ("ok" | "error", value)."""
    _ignore_interrupts()
    try:
        sink = _Outputs(path, config, n_links)
    except BagError as err:
        conn.send(("error", str(err)))
        return
    conn.send(("ok", None))
    try:
        while (batch := conn.recv()) is not None:
            sink.write_batch(*batch)
        conn.send(("ok", sink._finish()))
    except Exception as err:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", f"writing {path}: {type(err).__name__}: {err}"))
    finally:
        sink.abort()


def _passthrough_topic(raw: RawMessage) -> tuple[str, str, str, tuple[str, bytes]]:
    """(topic, type, offered QoS, schema) to register a copied topic with."""
    return (raw.topic, raw.msgtype, raw.channel.metadata.get("offered_qos_profiles", "reliable"),
            (raw.schema.encoding, raw.schema.data))
