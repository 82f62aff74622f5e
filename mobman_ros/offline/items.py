"""What travels between the stages of offline processing (and between their processes): small named tuples, and
a batch's estimates as columns (:class:`EstimateTable`).

Named tuples cross a pipe in about the bytes of plain tuples (their values
plus a class reference), and every reader names the field it reads.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import NamedTuple, Sequence

import numpy as np

from ..estimator.core import Estimate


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
class EstimateOp(NamedTuple):
    """The next of the batch's estimates: its outputs (pose, velocity, principal, and the markers when due)."""

    log_ns: int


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
    """A full batch to the writer: the ops in order, and the estimates their :class:`EstimateOp` take in turn."""

    ops: list
    estimates: Sequence[Estimate]


_ESTIMATE_FIELDS = tuple(field.name for field in dataclasses.fields(Estimate))


@dataclasses.dataclass(frozen=True)
class EstimateTable:
    """Estimates as one column per field: how a batch's estimates cross to the writing process. The array fields
    are stacked into one array each, which pickles at the cost of its bytes (one Estimate pickles dearer than the
    messages built from it); the others are lists. Row ``i`` reads back as the ``i``-th estimate, every field bit
    for bit."""

    columns: dict  # Estimate's field name -> (k, ...) array or list

    @classmethod
    def of(cls, estimates: Sequence[Estimate]) -> "EstimateTable":
        """The table of ``estimates`` (of one model: the same array shapes), in order."""
        columns = {}
        for name in _ESTIMATE_FIELDS:
            values = [getattr(est, name) for est in estimates]
            columns[name] = np.array(values) if values and type(values[0]) is np.ndarray else values
        return cls(columns)

    def __len__(self) -> int:
        return len(self.columns["stamp"])

    def __getitem__(self, i: int) -> Estimate:
        return Estimate(**{name: column[i] for name, column in self.columns.items()})


class WriterAnswer(NamedTuple):
    """The writing process's answer: ``ok`` and a value (the counts at the end), or the error."""

    ok: bool
    value: object
