"""The record-level MCAP writer, read back by mcap (with CRC checks), rosbags and the shared checker."""

import io

import numpy as np
import pytest

from conftest import mcap_check, read_with_rosbags
from mobman_ros.bag import BagError, BagReader, BagWriter
from mobman_ros.bag.mcap_writer import McapWriter
from mobman_ros.bag.msgdefs import schema_text

RNG = np.random.default_rng(3)


def vector3(k):
    return {"header": {"stamp": {"sec": k, "nanosec": 7 * k}, "frame_id": "f" * (k % 9)},
            "vector": {"x": float(k), "y": -float(k), "z": 0.5}}


def written(path, n=300, chunk_size=2000, compression="zstd", shuffle=True):
    """n messages on three topics, log times shuffled, small chunks; returns what was written, in file order."""
    times = (10**9 + (RNG.permutation(n) if shuffle else np.arange(n)) * 1000).tolist()
    out = []
    with BagWriter(path, chunk_size=chunk_size, compression=compression) as bag:
        for k, t in enumerate(times):
            topic = ("/a", "/b", "/c")[k % 3]
            bag.write(topic, "geometry_msgs/msg/Vector3Stamped", vector3(k), t, qos="sensor" if topic == "/c" else "reliable")
            out.append((topic, t, k))
        bag.add_metadata("mobman", {"k": "v", "n": str(n)})
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcap_reads_every_message_and_checks_every_crc(tmp_path, compression):
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "w.mcap"
    expected = written(path, compression=compression)
    with open(path, "rb") as f:  # the streaming reader checks the chunk and data-section CRCs
        records = list(StreamReader(f, validate_crcs=True).records)
    assert sum(type(r).__name__ == "Message" for r in records) == len(expected)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        got = [(ch.topic, m.log_time, int(d.vector.x), m.sequence, m.publish_time)
               for _, ch, m, d in reader.iter_decoded_messages(log_time_order=False)]
        metadata = {r.name: r.metadata for r in reader.iter_metadata()}
    assert [(t, lt, k) for t, lt, k, _, _ in got] == expected  # file order kept
    for topic in ("/a", "/b", "/c"):  # sequence numbers count per topic
        assert [s for t, _, _, s, _ in got if t == topic] == list(range(len(expected) // 3))
    assert all(pt == lt for _, lt, _, _, pt in got)
    stats = summary.statistics
    assert stats.message_count == len(expected) and stats.channel_count == 3 and stats.schema_count == 1
    assert stats.chunk_count == len(summary.chunk_indexes) > 5
    assert stats.message_start_time == min(t for _, t, _ in expected)
    assert stats.message_end_time == max(t for _, t, _ in expected)
    assert sorted(stats.channel_message_counts.values()) == [100, 100, 100]
    assert metadata == {"mobman": {"k": "v", "n": "300"}}
    for index in summary.chunk_indexes:  # every chunk index points at its chunk and its message indexes
        assert index.message_start_time <= index.message_end_time and index.message_index_offsets
    assert summary.schemas[1].data.decode() == schema_text("geometry_msgs/msg/Vector3Stamped")


def test_rosbags_and_the_profile_checker_read_it(tmp_path):
    path = tmp_path / "w.mcap"
    expected = written(path)
    assert "ok" in mcap_check(path)
    other = read_with_rosbags(path)
    assert sorted((topic, t, int(m.vector.x)) for topic, msgs in other.items() for t, m in msgs) == sorted(expected)
    with BagReader(path) as reader:  # and ours, in log-time order
        assert [(m.topic, m.log_time_ns) for m in reader] == [(t, lt) for t, lt, _ in sorted(expected, key=lambda e: e[1])]
        assert reader.metadata("mobman") == {"k": "v", "n": "300"}


def test_message_indexes_locate_every_message(tmp_path):
    # read each chunk's message index records and check each (log time, offset) against the record there
    import struct

    import zstandard
    from mcap.reader import make_reader

    path = tmp_path / "w.mcap"
    written(path)
    blob = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    seen = 0
    for index in summary.chunk_indexes:
        head = index.chunk_start_offset + 9
        start, end, size, _crc, clen = struct.unpack_from("<QQQII", blob, head)
        comp = blob[head + 32:head + 32 + clen].decode()
        (dlen,) = struct.unpack_from("<Q", blob, head + 32 + clen)
        data = blob[head + 40 + clen:head + 40 + clen + dlen]
        records = zstandard.decompress(data, size) if comp == "zstd" else data
        assert index.chunk_length == 9 + 40 + clen + dlen
        for channel_id, offset in index.message_index_offsets.items():
            opcode, _length, cid, nbytes = struct.unpack_from("<BQHI", blob, offset)
            assert opcode == 0x07 and cid == channel_id
            entries = struct.unpack_from(f"<{nbytes // 8}Q", blob, offset + 15)
            for log_time, at in zip(entries[::2], entries[1::2]):
                op, _, mcid, _, mtime = struct.unpack_from("<BQHIQ", records, at)
                assert (op, mcid, mtime) == (0x05, channel_id, log_time)
                assert start <= log_time <= end
                seen += 1
    assert seen == 300


def test_empty_file_is_valid(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "empty.mcap"
    with BagWriter(path):
        pass
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == 0
        assert list(reader.iter_messages()) == []


def test_schemas_only_chunk_goes_to_the_data_section():
    # a channel registered after the last message still reaches a streaming reader
    from mcap.stream_reader import StreamReader

    buf = io.BytesIO()
    writer = McapWriter(buf, profile="ros2")
    schema = writer.add_schema("x/msg/Y", "ros2msg", b"int32 a")
    writer.add_message(writer.add_channel("/one", "cdr", schema), 0, 5, 5, b"\x00\x01\x00\x00")
    writer.add_metadata("m", {})  # closes the chunk
    writer.add_channel("/two", "cdr", schema)
    writer.finish()
    buf.seek(0)
    names = [type(r).__name__ for r in StreamReader(buf, validate_crcs=True).records]
    assert names.count("Channel") >= 2 and names[-1] == "Footer"


def test_bad_use_is_named():
    with pytest.raises(BagError, match="compression"):
        McapWriter(io.BytesIO(), compression="brotli")
    writer = McapWriter(io.BytesIO())
    with pytest.raises(BagError, match="unregistered channel 3"):
        writer.add_message(3, 0, 0, 0, b"")
