"""McapWriter: chunked, indexed MCAP, the bytes mcap's ``Writer`` writes for the same calls.

Each message costs one struct pack and two appends to the open chunk, where
mcap's writer builds a record object and makes a stream write per field (the
gain for ``mobman-process`` and the fleet: docs/fast-paths.md). What the file
holds and where is mcap's default writer's: schemas and channels in the chunk
open when they are registered, a message index per channel after each chunk,
metadata records between chunks, and the summary (schemas, channels,
statistics, chunk, attachment and metadata indexes, their offsets) with the
footer's CRC. The tests compare the two writers' files byte for byte.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO, Mapping

MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _CHUNK_INDEX = 1, 2, 3, 4, 5, 6, 7, 8
_ATTACHMENT_INDEX, _STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 10, 11, 12, 13, 14, 15

_OPCODE_LENGTH = struct.Struct("<BQ")
#: a message record's opcode, length, channel id, sequence, log and publish time (the data follows)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - _OPCODE_LENGTH.size
_U32 = struct.Struct("<I")


def _string(value: str) -> bytes:
    data = value.encode()
    return _U32.pack(len(data)) + data


def _map(entries: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in entries.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _OPCODE_LENGTH.pack(opcode, len(body)) + body


def _compressor(compression: str):
    """(name written in the chunk, function) of a chunk compression: "zstd", "lz4" or "" (none)."""
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.compress
    if compression == "lz4":
        import lz4.frame

        return "lz4", lz4.frame.compress
    if compression == "":
        return "", bytes
    raise ValueError(f"compression: one of 'zstd', 'lz4', '' (none), got {compression!r}")


class McapWriter:
    """Write an MCAP file to ``stream`` (opened for binary writing, left open by :meth:`finish`).

    Parameters
    ----------
    chunk_size
        Bytes of records after which the open chunk is closed (it ends with the record that passes it).
    compression
        "zstd", "lz4" or "" (none).
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1024 * 1024, compression: str = "zstd") -> None:
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self._compression, self._compress = _compressor(compression)
        self._offset = 0  # bytes written to the stream
        self._chunk = bytearray()  # the open chunk's records, uncompressed
        self._chunk_indexes: dict[int, list[int]] = {}  # channel id -> [log time, offset, ...] in the open chunk
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0  # the open chunk's message times
        self._schemas: list[bytes] = []  # their records, for the summary
        self._channels: list[bytes] = []
        self._counts: dict[int, int] = {}  # channel id -> messages, in the order of each channel's first
        self._start = self._end = 0  # the file's message times
        self._messages = self._chunks = self._metadata = 0
        self._summary_chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the header record."""
        self._write(MAGIC + _record(_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema record (in the open chunk); its id (1, 2, ...)."""
        schema_id = len(self._schemas) + 1
        record = _record(_SCHEMA, struct.pack("<H", schema_id) + _string(name) + _string(encoding)
                         + _U32.pack(len(data)) + bytes(data))
        self._schemas.append(record)
        self._chunk += record
        self._close_full_chunk()
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        """A channel record (in the open chunk); its id (1, 2, ...)."""
        channel_id = len(self._channels) + 1
        record = _record(_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic)
                         + _string(message_encoding) + _map(metadata or {}))
        self._channels.append(record)
        self._chunk += record
        self._close_full_chunk()
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """A message record in the open chunk (times in ns; ``data`` the encoded message)."""
        chunk = self._chunk
        index = self._chunk_indexes.get(channel_id)
        if index is None:
            index = self._chunk_indexes[channel_id] = []
            self._counts.setdefault(channel_id, 0)
        if self._chunk_messages:
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            if log_time > self._chunk_end:
                self._chunk_end = log_time
        else:
            self._chunk_start = self._chunk_end = log_time
        self._chunk_messages += 1
        index += (log_time, len(chunk))
        chunk += _MESSAGE_HEAD.pack(_MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
                                    publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._close_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record, between chunks (the open one stays open), and its index in the summary."""
        record = _record(_METADATA, _string(name) + _map(data))
        self._metadata_indexes.append(_record(_METADATA_INDEX, struct.pack("<QQ", self._offset, len(record))
                                              + _string(name)))
        self._metadata += 1
        self._write(record)

    def _close_full_chunk(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """The open chunk and its message indexes, written; its index kept for the summary. A chunk without
        messages is not written (as mcap's writer does: its schemas and channels are in the summary)."""
        if not self._chunk_messages:
            return
        records = bytes(self._chunk)
        compressed = self._compress(records)
        start, end = self._chunk_start, self._chunk_end
        chunk = _record(_CHUNK, struct.pack("<QQQI", start, end, len(records), zlib.crc32(records))
                        + _string(self._compression) + struct.pack("<Q", len(compressed)) + compressed)
        chunk_offset = self._offset
        self._write(chunk)
        index_offsets, indexes = [], []
        position = self._offset
        for channel_id, entries in self._chunk_indexes.items():
            index_offsets.append(struct.pack("<HQ", channel_id, position))
            record = _record(_MESSAGE_INDEX, struct.pack(f"<HI{len(entries)}Q", channel_id, 8 * len(entries),
                                                         *entries))
            indexes.append(record)
            position += len(record)
            self._counts[channel_id] += len(entries) // 2
        self._messages += self._chunk_messages
        indexes = b"".join(indexes)
        self._write(indexes)
        offsets = b"".join(index_offsets)
        self._summary_chunk_indexes.append(_record(
            _CHUNK_INDEX, struct.pack("<QQQQ", start, end, chunk_offset, len(chunk)) + _U32.pack(len(offsets))
            + offsets + struct.pack("<Q", len(indexes)) + _string(self._compression)
            + struct.pack("<QQ", len(compressed), len(records))))
        if self._chunks == 0:
            self._start, self._end = start, end
        else:
            self._start, self._end = min(self._start, start), max(self._end, end)
        self._chunks += 1
        self._chunk = bytearray()
        self._chunk_indexes = {}
        self._chunk_messages = 0

    def finish(self) -> None:
        """The last chunk, the data end, the summary, the footer and the closing magic (the stream stays open)."""
        self._close_chunk()
        self._write(_record(_DATA_END, _U32.pack(0)))  # (no data section CRC, as mcap's default)
        summary_start = self._offset
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in self._counts.items())
        statistics = _record(_STATISTICS, struct.pack("<QHIIIIQQ", self._messages, len(self._schemas),
                                                      len(self._channels), 0, self._metadata, self._chunks,
                                                      self._start, self._end) + _U32.pack(len(counts)) + counts)
        groups = [(_SCHEMA, b"".join(self._schemas)), (_CHANNEL, b"".join(self._channels)), (_STATISTICS, statistics),
                  (_CHUNK_INDEX, b"".join(self._summary_chunk_indexes)), (_ATTACHMENT_INDEX, b""),
                  (_METADATA_INDEX, b"".join(self._metadata_indexes))]
        summary, offsets, position = [], [], summary_start
        for opcode, group in groups:
            summary.append(group)
            offsets.append(_record(_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, position, len(group))))
            position += len(group)
        summary = b"".join(summary + offsets)
        summary_offset_start = position
        footer_fields = struct.pack("<QQ", summary_start, summary_offset_start)
        crc = zlib.crc32(_OPCODE_LENGTH.pack(_FOOTER, 20) + footer_fields, zlib.crc32(summary))
        self._write(summary + _record(_FOOTER, footer_fields + _U32.pack(crc)) + MAGIC)
