"""A record-level MCAP writer (format version 0) with a cheap per-message path.

``mcap``'s own ``Writer`` builds a record object and several Python calls per
message (about 20 us); offline processing writes three messages per joint
state, so that was a fifth of its time. This writer appends one packed
header and the payload to the open chunk and two integers to that chunk's
message index, and does the rest (compression, CRCs, indexes, statistics,
summary) once per chunk or once per file.

The file it writes has what ``mcap``'s writer writes with its defaults:
chunks (zstd, lz4 or none) each followed by its message indexes, schemas
and channels inside the chunk that first needs them, a data-end record, and
a summary with the schemas, channels, statistics, chunk and metadata
indexes and their summary offsets; every CRC is filled in. Tests read its
files with ``mcap``, with ``rosbags`` and with ``mcap_check``.

Records (https://mcap.dev/spec): opcode ``uint8``, length ``uint64``, then
the fields, little-endian; a string is a ``uint32`` byte length and UTF-8;
a map is a ``uint32`` byte length and its key/value pairs.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO, Mapping

from .errors import BagError

MAGIC = b"\x89MCAP0\r\n"

# opcodes
HEADER, FOOTER, SCHEMA, CHANNEL = 0x01, 0x02, 0x03, 0x04
MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX = 0x05, 0x06, 0x07, 0x08
STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

_RECORD_HEAD = struct.Struct("<BQ")
# a Message record's head: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def _string(text: str) -> bytes:
    data = text.encode()
    return _U32.pack(len(data)) + data


def _string_map(items: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(body)) + body


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.ZstdCompressor().compress
    if compression == "lz4":
        import lz4.frame

        return "lz4", lz4.frame.compress
    if compression == "none":
        return "", None
    raise BagError(f"unknown chunk compression {compression!r} (zstd, lz4 or none)")


class McapWriter:
    """Writes an MCAP file to a binary stream, chunked and fully indexed.

    Parameters
    ----------
    stream
        Open binary file; left open by :meth:`finish`.
    profile, library
        Header fields (``ros2`` for a ROS 2 bag).
    compression
        ``zstd`` (default), ``lz4`` or ``none``.
    chunk_size
        Bytes of records after which a chunk is closed.

    Messages may come in any log-time order; each chunk records its own
    time range and the message indexes keep the order written.
    """

    def __init__(self, stream: BinaryIO, *, profile: str = "", library: str = "mobman_ros",
                 compression: str = "zstd", chunk_size: int = 1024 * 1024) -> None:
        self._stream = stream
        self._compression, self._compress = _compressor(compression)
        self._chunk_size = int(chunk_size)
        self._position = 0
        self._data_crc = 0
        self._schemas: list[bytes] = []  # Schema records, for the summary
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._metadata_count = 0
        self._chunk_count = 0
        self._finished = False
        self._new_chunk()
        self._write(MAGIC + _record(HEADER, _string(profile) + _string(library)))

    # -- output ------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._position += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    def _new_chunk(self) -> None:
        self._chunk = bytearray()
        self._chunk_start = 2 ** 64 - 1
        self._chunk_end = 0
        self._chunk_index: dict[int, list[int]] = {}  # channel id -> [log time, offset, log time, offset, ...]

    # -- records -------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; returns its id (1, 2, ...)."""
        schema_id = len(self._schemas) + 1
        record = _record(SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                         + _U32.pack(len(data)) + bytes(data))
        self._schemas.append(record)
        self._chunk += record  # ahead of any message that uses it, in the same chunk
        return schema_id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: Mapping[str, str] | None = None) -> int:
        """Register a channel; returns its id (1, 2, ...)."""
        channel_id = len(self._channels) + 1
        record = _record(CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + _string(topic)
                         + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(record)
        self._channel_counts[channel_id] = 0
        self._chunk += record
        return channel_id

    def add_message(self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes) -> None:
        """Append one Message record to the open chunk (times in ns)."""
        chunk = self._chunk
        index = self._chunk_index.get(channel_id)
        if index is None:
            if channel_id not in self._channel_counts:
                raise BagError(f"message on unregistered channel {channel_id}")
            index = self._chunk_index[channel_id] = []
        index += (log_time, len(chunk))
        chunk += _MESSAGE_HEAD.pack(MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                    publish_time)
        chunk += data
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        if len(chunk) >= self._chunk_size:
            self._close_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A Metadata record (outside chunks), indexed in the summary."""
        self._close_chunk()
        record = _record(METADATA, _string(name) + _string_map(data))
        offset = self._position
        self._write(record)
        self._metadata_indexes.append(_record(METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record))
                                              + _string(name)))
        self._metadata_count += 1

    def _close_chunk(self) -> None:
        records = bytes(self._chunk)
        if not self._chunk_index:
            if records:  # schemas and channels only: plain records in the data section
                self._write(records)
                self._chunk = bytearray()
            return
        compressed = self._compress(records) if self._compress is not None else records
        start, end = self._chunk_start, self._chunk_end
        body = (struct.pack("<QQQI", start, end, len(records), zlib.crc32(records)) + _string(self._compression)
                + _U64.pack(len(compressed)))
        chunk_offset = self._position
        head = _RECORD_HEAD.pack(CHUNK, len(body) + len(compressed)) + body
        self._write(head)
        self._write(compressed)
        chunk_length = self._position - chunk_offset
        index_start = self._position
        offsets = []
        chunk_messages = 0
        for channel_id, entries in self._chunk_index.items():
            # (the messages are counted here, per chunk, rather than one by one as they come)
            self._channel_counts[channel_id] += len(entries) // 2
            chunk_messages += len(entries) // 2
            offsets.append(_U16.pack(channel_id) + _U64.pack(self._position))
            self._write(_record(MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(8 * len(entries))
                                + struct.pack(f"<{len(entries)}Q", *entries)))
        offset_map = b"".join(offsets)
        self._chunk_indexes.append(_record(
            CHUNK_INDEX, struct.pack("<QQQQ", start, end, chunk_offset, chunk_length) + _U32.pack(len(offset_map))
            + offset_map + _U64.pack(self._position - index_start) + _string(self._compression)
            + _U64.pack(len(compressed)) + _U64.pack(len(records))))
        self._message_count += chunk_messages
        self._start_time = start if self._start_time is None else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        self._chunk_count += 1
        self._new_chunk()

    def finish(self) -> None:
        """Close the open chunk, write the data end, the summary and the footer."""
        if self._finished:
            return
        self._finished = True
        self._close_chunk()
        self._write(_record(DATA_END, _U32.pack(self._data_crc)))
        summary_start = self._position
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in self._channel_counts.items())
        statistics = _record(STATISTICS, struct.pack(
            "<QHIIIIQQ", self._message_count, len(self._schemas), len(self._channels), 0, self._metadata_count,
            self._chunk_count, self._start_time or 0, self._end_time) + _U32.pack(len(counts)) + counts)
        groups = [(SCHEMA, self._schemas), (CHANNEL, self._channels), (STATISTICS, [statistics]),
                  (CHUNK_INDEX, self._chunk_indexes), (METADATA_INDEX, self._metadata_indexes)]
        summary = bytearray()
        offsets = bytearray()
        for opcode, records in groups:
            if records:
                group = b"".join(records)
                offsets += _record(SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary),
                                                               len(group)))
                summary += group
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = _RECORD_HEAD.pack(FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._stream.write(bytes(summary) + footer_head + _U32.pack(summary_crc) + MAGIC)
        self._stream.flush()
