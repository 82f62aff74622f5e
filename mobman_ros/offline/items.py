"""What travels between the stages of offline processing (and between their processes): small named tuples.

Named tuples cross a pipe at the cost of plain tuples (they pickle as their
values plus a class reference), and every reader names the field it reads.
"""

from __future__ import annotations

from collections import Counter
from typing import NamedTuple



# -- input items, in log-time order, from the reader to the estimator's loop -----------------------------------
class JointStateInput(NamedTuple):
    topic: str
    log_ns: int
    stamp: float  # header stamp, s
    names: tuple
    positions: tuple


class ScalarInput(NamedTuple):
    """Odometry (its forward speed, m/s) or an acceleration (m/s^2)."""

    topic: str
    log_ns: int
    kind: str  # "odometry" or "accel"
    stamp: float
    value: float


class ImuInput(NamedTuple):
    """A base IMU's sample (see :class:`mobman_ros.bag.cdr.ImuSample`)."""

    topic: str
    log_ns: int
    stamp: float
    accel: tuple
    rates: tuple | None


class UndecodableInput(NamedTuple):
    topic: str
    log_ns: int
    kind: str
    reason: str


class OtherMessage(NamedTuple):
    """A message that is no input: copied unchanged when its topic passes through, else not consumed."""

    topic: str
    log_ns: int
    msgtype: str
    qos: str  # offered QoS profiles (the rosbag2 metadata)
    schema: tuple[str, bytes]  # (encoding, data)
    data: bytes  # CDR payload


class InputBatch(NamedTuple):
    """A batch of input items from the reading process."""

    items: list


class InputEnd(NamedTuple):
    """The reading process's last word: its reader's accounting."""

    errors: list[str]
    skipped: Counter
    time_range: tuple[int, int] | None


class HelperError(NamedTuple):
    """A helper process failed: why."""

    message: str


# -- output ops, in output order, from the estimator's loop to the writer --------------------------------------
class MarkersOp(NamedTuple):
    """An estimate whose markers are due: built by the writer (they cost several times the other messages)."""

    log_ns: int
    estimate: object  # an Estimate


class MessagesOp(NamedTuple):
    """Ready messages: (topic, type, payload) items."""

    log_ns: int
    items: list


class TopicOp(NamedTuple):
    """Register a copied topic with its schema (once per topic)."""

    topic: str
    msgtype: str
    qos: str
    schema: tuple[str, bytes]


class RawOp(NamedTuple):
    """A copied message's bytes."""

    topic: str
    data: bytes
    log_ns: int


class OutputBatch(NamedTuple):
    """A full batch to the writing process: the ops in order."""

    ops: list


class WriterAnswer(NamedTuple):
    """The writing process's answer: ``ok`` and a value (the counts at the end), or the error."""

    ok: bool
    value: object
