"""rosbag2's sqlite3 storage (``.db3``, the default of Humble and older): its topics and messages as the MCAP
reader gives them.

A ``.db3`` file holds a ``topics`` table (name, type, serialization format,
offered QoS profiles), a ``messages`` table (topic id, receive time in ns,
CDR payload) indexed by time and, from Iron on, ``message_definitions``.
Each topic becomes an MCAP :class:`~mcap.records.Channel` and
:class:`~mcap.records.Schema` (the file's definition, else the one this
package finds for the type, else none), so every reader of
:class:`~mobman_ros.bag.reader.RawMessage` takes them alike.
"""

from __future__ import annotations

import sqlite3
from collections import Counter
from contextlib import closing
from pathlib import Path
from typing import Callable, Iterator, NamedTuple

from mcap.records import Channel, Schema

from .errors import BagError
from .msgdefs import schema_text
from .reader import RawMessage


def _connect(file: Path) -> sqlite3.Connection:
    try:
        connection = sqlite3.connect(f"{file.resolve().as_uri()}?mode=ro", uri=True)
        connection.execute("SELECT id, name, type, serialization_format FROM topics LIMIT 1")
        return connection
    except sqlite3.DatabaseError as err:
        raise BagError(f"{file}: not a rosbag2 sqlite3 file ({err})") from err


def _definitions(connection: sqlite3.Connection) -> dict[str, tuple[str, bytes]]:
    """type -> (schema encoding, text) of the file's message definitions (Iron and later; {} before)."""
    try:
        rows = connection.execute(
            "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions").fetchall()
    except sqlite3.DatabaseError:
        return {}
    return {name: (encoding, text.encode()) for name, encoding, text in rows
            if encoding in ("ros2msg", "ros2idl") and text}


def _schema(topic_id: int, msgtype: str, given: dict[str, tuple[str, bytes]]) -> Schema:
    if msgtype in given:
        encoding, data = given[msgtype]
    else:
        try:
            encoding, data = "ros2msg", schema_text(msgtype).encode()
        except BagError:  # a type this package has no definition of: its messages pass through undecoded
            encoding, data = "", b""
    return Schema(id=topic_id, name=msgtype, encoding=encoding, data=data)


class _Topic(NamedTuple):
    """A topic of the file as the MCAP reader's records give it (its type is the schema's name)."""

    schema: Schema
    channel: Channel


def _topics(connection: sqlite3.Connection) -> dict[int, _Topic]:
    """topic id -> its schema and channel."""
    try:
        rows = connection.execute(
            "SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics").fetchall()
    except sqlite3.OperationalError:  # (Foxy and older lack the QoS column)
        rows = [(*row, "") for row in connection.execute(
            "SELECT id, name, type, serialization_format FROM topics").fetchall()]
    given = _definitions(connection)
    return {topic_id: _Topic(_schema(topic_id, msgtype, given),
                             Channel(id=topic_id, topic=name, message_encoding=encoding,
                                     metadata={"offered_qos_profiles": qos or ""}, schema_id=topic_id))
            for topic_id, name, msgtype, encoding, qos in rows}


def sqlite_topics(file: Path) -> dict[str, str]:
    """topic -> message type of a ``.db3`` file."""
    with closing(_connect(file)) as connection:
        return {t.channel.topic: t.schema.name for t in _topics(connection).values()}


def sqlite_messages(file: Path, wanted: frozenset[str] | None, skipped: Counter,
                    span: Callable[[int, int], None]) -> Iterator[RawMessage]:
    """A ``.db3`` file's messages in time order (ties: insertion order); those on other topics than ``wanted``
    counted in ``skipped``, never read."""
    with closing(_connect(file)) as connection:
        topics = _topics(connection)
        first, last = connection.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
        if first is not None:
            span(first, last)
        taken = [tid for tid, t in topics.items() if wanted is None or t.channel.topic in wanted]
        marks = ",".join("?" * len(taken))
        for topic_id, count in connection.execute(
                f"SELECT topic_id, COUNT(*) FROM messages WHERE topic_id NOT IN ({marks}) GROUP BY topic_id", taken):
            skipped[topics[topic_id].channel.topic if topic_id in topics else f"(unknown topic {topic_id})"] += count
        rows = connection.execute(f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                                  "ORDER BY timestamp, id", taken)
        for topic_id, timestamp, data in rows:
            schema, channel = topics[topic_id]
            yield RawMessage(channel.topic, schema.name, timestamp, bytes(data), schema, channel)
