"""BagWriter: one MCAP file in the ROS 2 profile."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from mcap.well_known import MessageEncoding, SchemaEncoding

from .cdr import ENCODERS
from .encode import encoder_for
from .errors import BagError
from .mcap_writer import McapWriter
from .msgdefs import schema_text
from .qos import PROFILES

_COMPRESSION = {"zstd": "zstd", "lz4": "lz4", "none": ""}  # the option's names -> the chunks'


class _Channel:
    """A registered topic: its MCAP channel id, type, whether mappings of it can be encoded, and the next sequence
    number."""

    __slots__ = ("channel_id", "msgtype", "encodable", "sequence")

    def __init__(self, channel_id: int, msgtype: str, encodable: bool) -> None:
        self.channel_id = channel_id
        self.msgtype = msgtype
        self.encodable = encodable  # False for a copied schema, written raw only
        self.sequence = 0


class BagWriter:
    """Write ROS 2 messages (plain mappings) to an MCAP file; a context manager.

    Examples
    --------
    >>> with BagWriter("out.mcap") as bag:                               # doctest: +SKIP
    ...     bag.write("/odom", "nav_msgs/msg/Odometry", {...}, t_ns)     # doctest: +SKIP
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_size: int = 1024 * 1024) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as err:
            raise BagError(f"cannot write {self.path}: {err.strerror or err}") from err
        if compression not in _COMPRESSION:
            self._file.close()
            raise BagError(f"compression: must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self._writer = McapWriter(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile="ros2", library="mobman_ros")
        self._schemas: dict[str, tuple[int, bool]] = {}  # msgtype -> schema id, whether its mappings can be encoded
        self._encoders: dict[str, Any] = {}  # msgtype -> its mapping encoder, built at its first mapping
        self._channels: dict[str, _Channel] = {}
        self._closed = False

    @property
    def counts(self) -> dict[str, int]:
        """topic -> messages written so far."""
        return {topic: channel.sequence for topic, channel in self._channels.items()}

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _schema(self, msgtype: str, given: tuple[str, bytes] | None = None) -> tuple[int, bool]:
        if msgtype not in self._schemas:
            encoding, data = given if given is not None else (SchemaEncoding.ROS2, schema_text(msgtype).encode())
            schema_id = self._writer.register_schema(msgtype, encoding, data)
            self._schemas[msgtype] = (schema_id, given is None)  # a copied schema is only ever written raw
        return self._schemas[msgtype]

    def add_topic(self, topic: str, msgtype: str, qos: str = "reliable",
                  schema: tuple[str, bytes] | None = None) -> None:
        """Register a channel (optional: :meth:`write` does it on first use).

        ``qos`` is a profile name of :data:`~mobman_ros.bag.qos.PROFILES` or a
        ready offered_qos_profiles string; ``schema`` (encoding, data) copies
        another bag's schema instead of resolving the type's definition.
        """
        if topic in self._channels:
            if self._channels[topic].msgtype != msgtype:
                raise BagError(f"topic {topic} already has type {self._channels[topic].msgtype}, not {msgtype}")
            return
        schema_id, encodable = self._schema(msgtype, schema)
        metadata = {"offered_qos_profiles": PROFILES.get(qos, qos)}
        channel_id = self._writer.register_channel(topic, MessageEncoding.CDR, schema_id, metadata)
        self._channels[topic] = _Channel(channel_id, msgtype, encodable)

    def write(self, topic: str, msgtype: str, message: Mapping[str, Any] | Any, log_time_ns: int,
              *, qos: str = "reliable") -> None:
        """Encode and write one message; ``log_time_ns`` is the receive time in ns.

        ``message`` is a mapping, or the message's CDR payload (bytes), written as it is.
        """
        channel = self._channels.get(topic)
        if channel is None or channel.msgtype != msgtype:
            self.add_topic(topic, msgtype, qos)  # registers it, or says why it cannot
            channel = self._channels[topic]
        if type(message) is not bytes:
            message = self._encoder(topic, channel)(message)
        self._append(channel, message, log_time_ns)

    def write_raw(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write an already CDR-encoded message to a registered topic."""
        self._append(self._channels[topic], data, log_time_ns)

    def _encoder(self, topic: str, channel: "_Channel"):
        """The mapping encoder of the channel's type: hand-written (:data:`.cdr.ENCODERS`) or rosbags' generic one,
        built when a mapping of the type is first written (a bag of payloads alone never builds a typestore)."""
        if not channel.encodable:
            raise BagError(f"topic {topic}: type {channel.msgtype} was registered from a copied schema; write it raw")
        encoder = self._encoders.get(channel.msgtype)
        if encoder is None:
            msgtype = channel.msgtype
            encoder = self._encoders[msgtype] = ENCODERS.get(msgtype) or encoder_for(msgtype, schema_text(msgtype))
        return encoder

    def _append(self, channel: "_Channel", data: bytes, log_time_ns: int) -> None:
        log_time_ns = int(log_time_ns)
        # (the sequence number counts the topic's messages too: see counts)
        self._writer.add_message(channel.channel_id, log_time_ns, data, log_time_ns, channel.sequence)
        channel.sequence += 1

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
