"""BagWriter: one MCAP file in the ROS 2 profile."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from mcap.well_known import SchemaEncoding, MessageEncoding
from mcap_ros2._dynamic import serialize_dynamic

from .cdr import ENCODERS
from .errors import BagError
from .mcap_writer import McapWriter
from .msgdefs import schema_text
from .qos import PROFILES


class BagWriter:
    """Write ROS 2 messages (plain mappings) to an MCAP file; a context manager.

    Examples
    --------
    >>> with BagWriter("out.mcap") as bag:                               # doctest: +SKIP
    ...     bag.write("/odom", "nav_msgs/msg/Odometry", {...}, t_ns)     # doctest: +SKIP
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_size: int = 1024 * 1024) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, "wb")
        except OSError as err:
            raise BagError(f"cannot write {self.path}: {err.strerror or err}") from err
        try:
            self._writer = McapWriter(self._file, profile="ros2", library="mobman_ros", compression=compression,
                                      chunk_size=chunk_size)
        except BagError:
            self._file.close()
            raise
        self._schemas: dict[str, tuple[int, Any]] = {}
        self._channels: dict[str, list] = {}  # topic -> [channel id, type, next sequence number]
        self.counts: dict[str, int] = {}
        self._closed = False

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _schema(self, msgtype: str, given: tuple[str, bytes] | None = None) -> tuple[int, Any]:
        if msgtype not in self._schemas:
            encoding, data = given if given is not None else (SchemaEncoding.ROS2, schema_text(msgtype).encode())
            schema_id = self._writer.add_schema(msgtype, encoding, data)
            encoder = None
            if given is None:  # a copied schema is only ever written raw
                try:
                    encoder = serialize_dynamic(msgtype, data.decode())[msgtype]
                except Exception as err:  # the vendored parser raises plain exceptions
                    raise BagError(f"cannot build a CDR encoder for {msgtype}: {err}") from err
            self._schemas[msgtype] = (schema_id, encoder)
        return self._schemas[msgtype]

    def add_topic(self, topic: str, msgtype: str, qos: str = "reliable",
                  schema: tuple[str, bytes] | None = None) -> None:
        """Register a channel (optional: :meth:`write` does it on first use).

        ``qos`` is a profile name of :data:`~mobman_ros.bag.qos.PROFILES` or a
        ready offered_qos_profiles string; ``schema`` (encoding, data) copies
        another bag's schema instead of resolving the type's definition.
        """
        if topic in self._channels:
            if self._channels[topic][1] != msgtype:
                raise BagError(f"topic {topic} already has type {self._channels[topic][1]}, not {msgtype}")
            return
        schema_id, _ = self._schema(msgtype, schema)
        metadata = {"offered_qos_profiles": PROFILES.get(qos, qos)}
        channel_id = self._writer.add_channel(topic, MessageEncoding.CDR, schema_id, metadata)
        self._channels[topic] = [channel_id, msgtype, 0]
        self.counts[topic] = 0

    def write(self, topic: str, msgtype: str, message: Mapping[str, Any] | Any, log_time_ns: int,
              *, qos: str = "reliable") -> None:
        """Encode and write one message; ``log_time_ns`` is the receive time in ns."""
        channel = self._channels.get(topic)
        if channel is None or channel[1] != msgtype:
            self.add_topic(topic, msgtype, qos)  # registers it, or says why it cannot
        _, encoder = self._schemas[msgtype]
        if encoder is None:
            raise BagError(f"topic {topic}: type {msgtype} was registered from a copied schema; write it raw")
        fast = ENCODERS.get(msgtype)
        if fast is not None and type(message) is dict:
            encoder = fast  # the hand-written codec of a hot-path type (same bytes, ~20x faster)
        self.write_raw(topic, encoder(message), log_time_ns)

    def write_raw(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write an already CDR-encoded message to a registered topic."""
        channel = self._channels[topic]
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel[0], channel[2], log_time_ns, log_time_ns, data)
        channel[2] += 1
        self.counts[topic] += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A named MCAP metadata record (string keys and values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def close(self) -> None:
        """Write the summary (indexes, statistics) and close the file."""
        if not self._closed:
            try:
                self._writer.finish()
            finally:
                self._file.close()
            self._closed = True
