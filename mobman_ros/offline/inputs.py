"""A bag's messages as the estimator's loop takes them (:mod:`.items`), read here or by a forked process.

The usual CDR inputs go through the hand-written decoders of
:mod:`mobman_ros.bag.cdr`; anything else (big-endian CDR, another type)
through the generic decoder, which also says what is wrong with a message
neither can read.
"""

from __future__ import annotations

from collections import Counter
from functools import partial
from itertools import islice
from pathlib import Path
from typing import Callable, Collection, Iterable, Iterator, NamedTuple

from ..bag.cdr import DECODERS, ImuSample, JointStateSample, ScalarSample
from ..bag.errors import BagError
from ..bag.reader import BagReader, Decoder, RawMessage, cdr_decoder, read_fields
from ..messages import imu_readings, stamp_seconds
from .fork import FORK, enlarge_buffers, ignore_interrupts
from .items import (HelperError, ImuInput, InputBatch, InputEnd, JointStateInput, OtherMessage, ScalarInput,
                    UndecodableInput)

#: input kind -> the message type it must be
INPUT_TYPES = {"joint_states": "sensor_msgs/msg/JointState", "odometry": "nav_msgs/msg/Odometry",
               "accel": "geometry_msgs/msg/AccelWithCovarianceStamped", "imu": "sensor_msgs/msg/Imu"}




def _read_sample(raw, decode: Decoder, kind: str) -> JointStateSample | ImuSample | ScalarSample:
    """The fields the estimator reads from one input message, by the generic decoder.

    Raises
    ------
    BagError
        If the message is of another type (any other failure: :func:`~mobman_ros.bag.reader.read_fields` says it).
    """
    expected = INPUT_TYPES[kind]
    if raw.msgtype and raw.msgtype != expected:
        raise BagError(f"the topic carries {raw.msgtype}, not {expected}")
    msg = decode(raw)
    stamp = stamp_seconds(msg.header.stamp)
    if kind == "joint_states":
        return JointStateSample(stamp, tuple(msg.name), tuple(msg.position))
    if kind == "imu":
        return ImuSample(stamp, *imu_readings(msg))
    value = {"odometry": lambda: msg.twist.twist.linear.x, "accel": lambda: msg.accel.accel.linear.x}[kind]()
    return ScalarSample(stamp, float(value))


class _Channel(NamedTuple):
    channel: object
    kind: str | None  # its input kind, None for any other topic
    fast: Callable | None  # its hand-written decoder, if any
    generic: Callable | None  # its input fields from the generic decoder


def input_items(messages: Iterable[RawMessage], kinds: dict[str, str], batch: int = 256) -> Iterator[tuple]:
    """The messages as input items (:mod:`.items`), in order; decoded a batch at a time (the decoders, then the
    estimator, stay warm in the caches over a whole batch)."""
    source = iter(messages)
    decode = Decoder()
    # per channel, looked up once; keyed by the channel object's id and checked against it (ids repeat across the
    # files of a bag)
    channels: dict[int, _Channel] = {}
    while chunk := list(islice(source, batch)):
        out = []
        for raw in chunk:
            channel = raw.channel
            entry = channels.get(id(channel))
            if entry is None or entry.channel is not channel:
                kind = kinds.get(raw.topic)
                msgtype = INPUT_TYPES.get(kind, "")
                fast = cdr_decoder(raw, msgtype, DECODERS.get(msgtype))
                entry = channels[id(channel)] = _Channel(channel, kind, fast,
                                                         partial(_read_sample, decode=decode, kind=kind))
            kind = entry.kind
            if kind is None:
                out.append(OtherMessage(raw.topic, raw.log_time_ns, raw.msgtype,
                                        raw.channel.metadata.get("offered_qos_profiles", "reliable"),
                                        (raw.schema.encoding, raw.schema.data), raw.data))
                continue
            try:
                sample = read_fields(raw, entry.fast, entry.generic)
            except BagError as err:
                out.append(UndecodableInput(raw.topic, raw.log_time_ns, kind, str(err)))
                continue
            if kind == "joint_states":
                out.append(JointStateInput(raw.topic, raw.log_time_ns, *sample))
            elif kind == "imu":
                out.append(ImuInput(raw.topic, raw.log_time_ns, *sample))
            else:
                out.append(ScalarInput(raw.topic, raw.log_time_ns, kind, *sample))
        yield from out


class Inputs:
    """The input items of a bag read in this process (:func:`input_items` over the reader)."""

    def __init__(self, reader: BagReader, kinds: dict[str, str], passthrough: Collection[str]) -> None:
        self._reader, self._kinds, self._passthrough = reader, kinds, tuple(passthrough)

    def __iter__(self) -> Iterator[tuple]:
        return input_items(self._reader.messages(topics=[*self._kinds, *self._passthrough]), self._kinds)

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


class ForkedInputs:
    """The same input items, read and decoded by a forked process that runs ahead of the estimator.

    It reads through the estimator's start-up (the numerical kernels' first
    load, half a second) and, after that, on whichever core is free. The
    child runs :class:`Inputs` on the same bag, so the items are the same.
    After the last item, :attr:`errors`, :attr:`skipped` and
    :attr:`time_range` are the child's reader's.
    """

    def __init__(self, path: str | Path, kinds: dict[str, str], passthrough: Collection[str]) -> None:
        self._conn, child_end = FORK.Pipe()
        for end in (self._conn, child_end):
            enlarge_buffers(end)
        self._child = FORK.Process(target=_read_inputs, args=(child_end, path, kinds, tuple(passthrough)),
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
            if type(message) is InputBatch:
                yield from message.items
            elif type(message) is InputEnd:
                self.errors, self.skipped, self.time_range = message
                return
            else:
                raise BagError(message.message)

    def close(self) -> None:
        """Stop the child if it is still reading (the items were not all taken), and tidy up."""
        if self._child.is_alive():
            self._child.terminate()
        self._child.join()
        self._conn.close()


def _read_inputs(conn, path: str | Path, kinds: dict[str, str], passthrough: tuple[str, ...]) -> None:
    """The reading process: the bag's input items out in batches, then its reader's accounting."""
    ignore_interrupts()
    try:
        with BagReader(path) as reader:
            batch: list[tuple] = []
            for item in Inputs(reader, kinds, passthrough):
                batch.append(item)
                if len(batch) == _INPUT_BATCH:
                    conn.send(InputBatch(batch))
                    batch = []
            if batch:
                conn.send(InputBatch(batch))
            conn.send(InputEnd(reader.errors, reader.skipped, reader.time_range))
    except (BrokenPipeError, ConnectionResetError):
        pass  # the estimator's process stopped taking items (an error there): nothing to report to it
    except Exception as err:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(HelperError(f"reading {path}: {type(err).__name__}: {err}"))
    finally:
        conn.close()
