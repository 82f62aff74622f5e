"""BagReader: MCAP files, rosbag2 directories (MCAP or sqlite3 storage) and .db3 files, read in log-time order."""

from __future__ import annotations

import heapq
import struct
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Collection, Iterable, Iterator, Mapping, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap_ros2.decoder import DecoderFactory

from .cdr import CdrError
from .errors import BagError


class RawMessage(NamedTuple):
    """One undecoded message: topic, type name, log time (ns), CDR payload and its schema.

    (A named tuple: one is made per message read, and it costs a fraction of a dataclass.)
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes
    schema: Schema | None
    channel: Channel


#: rosbag2 storages read: MCAP, and sqlite3 (.db3, the default of Humble and older: :mod:`.sqlite`)
_STORAGES = {"mcap": ".mcap", "sqlite3": ".db3"}


def _bag_files(path: Path) -> list[Path]:
    """The files of a bag: an MCAP or ``.db3`` file, or a rosbag2 directory's (its metadata.yaml's order)."""
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise BagError(f"{path} is a directory without metadata.yaml (not a rosbag2 bag)")
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"{meta} is not a rosbag2 metadata file") from err
        storage = info.get("storage_identifier", "mcap")
        if storage not in _STORAGES:
            raise BagError(f"{path} uses storage {storage!r}; {' and '.join(_STORAGES)} are supported")
        if info.get("compression_format") or info.get("compression_mode"):
            raise BagError(f"{path} is compressed by rosbag2 ({info.get('compression_mode')} "
                           f"{info.get('compression_format')}); `ros2 bag decompress` it first (MCAP's own chunk "
                           f"compression needs nothing)")
        files = [path / rel for rel in info.get("relative_file_paths", [])]
        if not files:
            files = sorted(path.glob(f"*{_STORAGES[storage]}"))
        return files
    if not path.is_file():
        raise BagError(f"no such bag: {path}")
    return [path]


def _is_sqlite(file: Path) -> bool:
    return file.suffix == ".db3"


class BagReader:
    """Read every message of a bag; a context manager.

    Messages come in log-time order for an intact file. A truncated or
    corrupted file is read as far as it is readable: what was read is
    delivered, and :attr:`errors` says what was not.

    Attributes
    ----------
    errors : list of str, problems met while reading (empty for an intact bag).
    skipped : Counter, topic -> messages read but not delivered (not among
        the ``topics`` asked of :meth:`messages`).
    time_range : (first, last) log time in ns of the messages read so far,
        delivered or skipped; None before the first.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.files = _bag_files(self.path)
        self.errors: list[str] = []
        self.skipped: Counter = Counter()
        self.time_range: tuple[int, int] | None = None
        self._handles: list[Any] = []

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        for handle in self._handles:
            handle.close()
        self._handles.clear()

    def topics(self) -> dict[str, str]:
        """topic -> message type, from the summaries (or a full pass if there is none)."""
        out: dict[str, str] = {}
        for file in self.files:
            if _is_sqlite(file):
                from .sqlite import sqlite_topics

                out.update(sqlite_topics(file))
                continue
            with open(file, "rb") as handle:
                try:
                    summary = make_reader(handle).get_summary()
                except Exception:  # noqa: BLE001 - damaged file: fall back to reading
                    summary = None
                if summary is None:
                    continue
                for channel in summary.channels.values():
                    out[channel.topic] = summary.schemas[channel.schema_id].name
        return out

    def metadata(self, name: str) -> dict[str, str]:
        """The named MCAP metadata record of the first file that has it, or {}."""
        for file in self.files:
            if _is_sqlite(file):
                continue
            with open(file, "rb") as handle:
                try:
                    for record in make_reader(handle).iter_metadata():
                        if record.name == name:
                            return dict(record.metadata)
                except Exception:  # noqa: BLE001 - damaged or without a summary
                    continue
        return {}

    def __iter__(self) -> Iterator[RawMessage]:
        return self.messages()

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Every message (or only those on ``topics``) in log-time order.

        Messages on other topics are read and counted in :attr:`skipped`,
        never unpacked: a bag's bulky topics cost next to nothing.
        """
        wanted = None if topics is None else frozenset(topics)
        for file in self.files:
            yield from self._read_file(file, wanted)

    def _read_file(self, file: Path, wanted: frozenset[str] | None) -> Iterator[RawMessage]:
        if _is_sqlite(file):
            from .sqlite import sqlite_messages

            yield from self._accounted(file, sqlite_messages(file, wanted, self.skipped, self._span))
            return
        handle = open(file, "rb")
        self._handles.append(handle)
        summary = None
        try:
            summary = make_reader(handle).get_summary()
        except Exception:  # noqa: BLE001
            summary = None
        handle.seek(0)
        damaged: list[str] = []
        if summary is not None and summary.chunk_indexes:
            source: Iterable = _log_time_ordered(handle, summary, wanted, self.skipped, self._span, damaged)
        else:
            if summary is None:  # a file cut short: stream its records until they stop
                self.errors.append(f"{file.name}: no summary section (truncated or not closed); read sequentially")
            source = self._stream(handle, wanted, self.skipped, self._span)  # (or a file without chunks)
        yield from self._accounted(file, source)
        if damaged:
            self.errors.append(f"{file.name}: {len(damaged)} of {len(summary.chunk_indexes)} chunks damaged, "
                               f"their messages lost (first: {damaged[0]})")

    def _accounted(self, file: Path, source: Iterable[RawMessage]) -> Iterator[RawMessage]:
        """``source``'s messages until it fails; the failure in :attr:`errors`."""
        count = 0
        try:
            for raw in source:
                count += 1
                yield raw
        except Exception as err:  # noqa: BLE001 - report and stop at the damage
            self.errors.append(f"{file.name}: unreadable after {count} messages: {type(err).__name__}: {err}")

    def _span(self, first: int, last: int) -> None:
        """Widen :attr:`time_range` to [first, last]."""
        if self.time_range is None:
            self.time_range = (first, last)
        else:
            self.time_range = (min(self.time_range[0], first), max(self.time_range[1], last))

    @staticmethod
    def _stream(handle: Any, wanted: frozenset[str] | None, skipped: Counter,
                span: Callable[[int, int], None]) -> Iterator[RawMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in _iter_records(handle):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                span(record.log_time, record.log_time)
                if wanted is not None and channel.topic not in wanted:
                    skipped[channel.topic] += 1
                    continue
                schema = schemas.get(channel.schema_id)
                yield RawMessage(channel.topic, schema.name if schema else "", record.log_time, record.data, schema,
                                 channel)


def _log_time_ordered(handle: Any, summary: Any, wanted: frozenset[str] | None = None,
                      skipped: Counter | None = None,
                      span: Callable[[int, int], None] | None = None,
                      damaged: list[str] | None = None) -> Iterator[RawMessage]:
    """An indexed file's messages in log-time order (ties: file order).

    A chunk that cannot be read (bad compression, cut short) is passed
    over and its error appended to ``damaged``; the other chunks still are.

    The same order as ``mcap``'s ``iter_messages(log_time_order=True)``, at a
    fraction of its cost: message records are cut out of each chunk with
    ``struct``; a chunk that ends before the next one begins, with its
    messages in order (what a recorder writes), is passed on as it is; where
    chunks overlap in time or a chunk is out of order, a heap of plain tuples
    (compared in C) merges them. A chunk is opened only when it may hold a
    message earlier than the heap's head, so memory stays at about the
    chunks that overlap in time.
    """
    heads: dict[int, tuple] = {}  # channel id -> (topic, type name, schema, channel), of the wanted channels
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        if wanted is None or channel.topic in wanted:
            heads[channel_id] = (channel.topic, schema.name if schema else "", schema, channel)
    dropped: Counter = Counter()  # channel id -> messages skipped

    def read(chunk_index) -> list[RawMessage]:
        handle.seek(chunk_index.chunk_start_offset + 1 + 8)  # past the opcode and the record length
        try:
            records = _chunk_messages(Chunk.read(ReadDataStream(handle)), heads, dropped)
        except Exception as err:  # noqa: BLE001 - a damaged chunk loses its own messages only
            if damaged is None:
                raise
            damaged.append(f"chunk at byte {chunk_index.chunk_start_offset}: {type(err).__name__}: {err}")
            return []
        if span is not None:
            span(chunk_index.message_start_time, chunk_index.message_end_time)
        return records

    chunks = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    heap: list[tuple[int, int, int, RawMessage]] = []
    k = 0
    try:
        while k < len(chunks) or heap:
            records = None
            if not heap and (k + 1 == len(chunks) or _before(chunks[k], chunks[k + 1])):
                records = read(chunks[k])
                times = [r[2] for r in records]
                if all(a <= b for a, b in zip(times, times[1:])):
                    k += 1
                    yield from records
                    continue
            while k < len(chunks) and (not heap or chunks[k].message_start_time <= heap[0][0]):
                offset = chunks[k].chunk_start_offset
                if records is None:  # (a chunk just read and found out of order is merged as read, not read again)
                    records = read(chunks[k])
                for position, raw in enumerate(records):
                    heapq.heappush(heap, (raw[2], offset, position, raw))
                records = None
                k += 1
            if heap:
                yield heapq.heappop(heap)[3]
    finally:
        if skipped is not None:
            for channel_id, count in dropped.items():
                channel = summary.channels.get(channel_id)
                skipped[channel.topic if channel else f"(unknown channel {channel_id})"] += count


def _before(chunk, following) -> bool:
    """True if every message of ``chunk`` comes before every message of the chunks from ``following`` on.

    The chunks are sorted by (start time, file offset); a tie at the boundary
    goes to the chunk earlier in the file, as the merge orders ties.
    """
    end, start = chunk.message_end_time, following.message_start_time
    return end < start or (end == start and chunk.chunk_start_offset < following.chunk_start_offset)


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD_SIZE, _MESSAGE_HEAD_SIZE = _RECORD_HEAD.size, _MESSAGE_HEAD.size
_OP_MESSAGE = 0x05


def _chunk_messages(chunk: Chunk, heads: Mapping[int, tuple], dropped: Counter) -> list[RawMessage]:
    """The Message records in a chunk, in record order, of the channels in ``heads``; the others counted in ``dropped``.

    ``heads`` maps a channel id to (topic, type name, schema, channel), the
    rest of its messages' :class:`RawMessage`.
    """
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif not chunk.compression:
        data = chunk.data
    else:
        raise BagError(f"unsupported chunk compression {chunk.compression!r}")
    out = []
    off, end = 0, len(data)
    head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while off < end:
        opcode, length = head(data, off)
        body = off + _RECORD_HEAD_SIZE
        off = body + length
        if off > end:
            raise BagError(f"a record runs past the end of its chunk ({off} > {end} bytes)")
        if opcode == _OP_MESSAGE:
            channel_id, _, log_time, _ = message_head(data, body)
            channel = heads.get(channel_id)
            if channel is None:
                dropped[channel_id] += 1
                continue
            topic, msgtype, schema, info = channel
            out.append(RawMessage(topic, msgtype, log_time, data[body + _MESSAGE_HEAD_SIZE:off], schema, info))
    return out


def _iter_records(handle: Any) -> Iterator[Any]:
    from mcap.stream_reader import StreamReader

    yield from StreamReader(handle, skip_magic=False, emit_chunks=False).records


class Decoder:
    """Decodes raw messages to objects, one cached decoder per schema."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._decoders: dict[int, Any] = {}

    def __call__(self, raw: RawMessage) -> Any:
        """The decoded message (attributes as the .msg fields).

        Raises
        ------
        BagError
            If the schema is not ros2msg or cannot be parsed.
        """
        decoder = self._decoders.get(raw.schema.id)
        if decoder is None:
            decoder = self._factory.decoder_for(raw.channel.message_encoding, raw.schema)
            if decoder is None:
                raise BagError(f"topic {raw.topic}: cannot decode encoding {raw.channel.message_encoding!r} "
                               f"with schema encoding {raw.schema.encoding!r}")
            self._decoders[raw.schema.id] = decoder
        return decoder(raw.data)


def cdr_decoder(raw: RawMessage, msgtype: str, decoder: Callable[[bytes], Any] | None) -> Callable | None:
    """A hand-written ``decoder`` of ``msgtype`` where the message's channel carries that type in CDR, else None."""
    return decoder if raw.msgtype == msgtype and raw.channel.message_encoding == "cdr" else None


def read_fields(raw: RawMessage, fast: Callable[[bytes], Any] | None, generic: Callable[[RawMessage], Any]) -> Any:
    """A message's fields by its hand-written decoder ``fast`` (None: none for its channel), or by ``generic`` (from
    the generic decoder's message) where that cannot read it: big-endian CDR, or a damaged message.

    Raises
    ------
    BagError
        If neither reads the message, saying why (any failure of the generic decoder is the message's fault).
    """
    if fast is not None:
        try:
            return fast(raw.data)
        except CdrError:
            pass
    try:
        return generic(raw)
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 - a damaged message may fail the decoder anywhere
        raise BagError(f"{type(err).__name__}: {err}") from err


def decode_messages(messages: Iterable[RawMessage]) -> Iterator[tuple[RawMessage, Any]]:
    """Pair each raw message with its decoded object."""
    decode = Decoder()
    for raw in messages:
        yield raw, decode(raw)
