"""Where process_bag's outputs go: built (:class:`~mobman_ros.outputs.OutputStage`) and written, in order, here
or by a forked process."""

from __future__ import annotations

from pathlib import Path

from ..bag.errors import BagError
from ..bag.writer import BagWriter
from ..estimator.core import Estimate
from ..outputs import OutputConfig, OutputStage
from .fork import FORK, enlarge_buffers, ignore_interrupts
from .items import EstimateOp, EstimateTable, MessagesOp, OtherMessage, OutputBatch, RawOp, TopicOp, WriterAnswer

_BATCH = 256  # output ops per hand-over to the writing process


def _qos(topic: str) -> str:
    """QoS profile an output topic is recorded with: latched for /tf_static and the markers, as the node offers."""
    return "latched" if topic == "/tf_static" or topic.endswith("markers") else "reliable"


class Outputs:
    """The outputs, built and written in this process.

    The outputs wait as ops (:mod:`.items`), in order, with the estimates
    they take; a batch at a time, their messages are built and written
    (:meth:`write_batch`).
    """

    def __init__(self, path: str | Path, config: OutputConfig) -> None:
        self.stage = OutputStage(config)  # (the run's bookkeeping too: rates, regime, diagnostics)
        self._writer = BagWriter(path)
        self._init_batches()

    def _init_batches(self) -> None:
        self._registered: set[str] = set()
        self._new_batch()

    def _new_batch(self) -> None:
        self._ops: list[tuple] = []
        self._estimates: list[Estimate] = []

    def _add(self, op) -> None:
        self._ops.append(op)
        if len(self._ops) >= _BATCH:
            self._flush()

    def estimate(self, est: Estimate, log_ns: int) -> None:
        """An estimate's messages, built when its batch is written (at jobs 2 by the writing process, off the
        estimator's, the busier one)."""
        self._estimates.append(est)
        self._add(EstimateOp(log_ns))

    def messages(self, items, log_ns: int) -> None:
        self._add(MessagesOp(log_ns, list(items)))

    def passthrough(self, message: OtherMessage) -> None:
        """Copy a message unchanged (same schema, same CDR bytes)."""
        if message.topic not in self._registered:  # its schema is noted once per topic
            self._registered.add(message.topic)
            self._ops.append(TopicOp(message.topic, message.msgtype, message.qos, message.schema))
        self._add(RawOp(message.topic, message.data, message.log_ns))

    def _flush(self) -> None:
        self.write_batch(OutputBatch(self._ops, self._estimates))
        self._new_batch()

    def write_batch(self, batch: OutputBatch) -> None:
        """Build the batch's messages and write them, in the order of its ops."""
        writer, stage = self._writer, self.stage
        estimates = iter(batch.estimates)
        for op in batch.ops:
            kind = type(op)
            if kind is EstimateOp:
                self._write(stage.estimate_outputs(next(estimates)), op.log_ns)
            elif kind is MessagesOp:
                self._write(op.items, op.log_ns)
            elif kind is TopicOp:
                writer.add_topic(op.topic, op.msgtype, op.qos, schema=op.schema)
            elif kind is RawOp:
                writer.write_raw(op.topic, op.data, op.log_ns)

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


class ForkedOutputs(Outputs):
    """The same outputs, built and written by a forked process: the estimator goes on meanwhile.

    Each full batch crosses to the child, which runs :meth:`Outputs.write_batch` on it: the same code on the same
    ops in the same order, so the bag holds the same bytes as with one process.
    """

    def __init__(self, path: str | Path, config: OutputConfig) -> None:
        self.stage = OutputStage(config)
        self._conn, child_end = FORK.Pipe()
        for end in (self._conn, child_end):
            enlarge_buffers(end)
        self._child = FORK.Process(target=_write_outputs, args=(child_end, path, config), daemon=True)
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
            answer = self._conn.recv()
        except EOFError:
            answer = WriterAnswer(False, f"the writing process ended (exit code {self._child.exitcode})")
        if not answer.ok:
            raise BagError(answer.value)
        return answer.value

    def _flush(self) -> None:
        try:
            self._conn.send(OutputBatch(self._ops, EstimateTable.of(self._estimates)))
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


def _write_outputs(conn, path: str | Path, config: OutputConfig) -> None:
    """The writing process: batches in (None: the end), the output bag out; answers each with a WriterAnswer."""
    ignore_interrupts()
    try:
        sink = Outputs(path, config)
    except BagError as err:
        conn.send(WriterAnswer(False, str(err)))
        return
    conn.send(WriterAnswer(True, None))
    try:
        while (batch := conn.recv()) is not None:
            sink.write_batch(batch)
        conn.send(WriterAnswer(True, sink._finish()))
    except Exception as err:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(WriterAnswer(False, f"writing {path}: {type(err).__name__}: {err}"))
    finally:
        sink.abort()
