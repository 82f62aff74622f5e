"""BagWriter (MCAP in the ROS 2 profile), read back by mcap (with CRC checks), rosbags and the shared checker; its
MCAP writer against the mcap library's, byte for byte."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import mcap_check, read_with_rosbags
from mobman_ros.bag import BagError, BagReader, BagWriter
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


def test_empty_file_is_valid(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "empty.mcap"
    with BagWriter(path):
        pass
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == 0
        assert list(reader.iter_messages()) == []


def test_a_bad_compression_is_named(tmp_path):
    with pytest.raises(BagError, match="compression"):
        BagWriter(tmp_path / "x.mcap", compression="brotli")


_TOPIC_OR_NAME = st.text(alphabet="abc/_xé", max_size=8)
_CALLS = st.lists(st.one_of(
    st.tuples(st.just("schema"), _TOPIC_OR_NAME, st.sampled_from(["ros2msg", ""]), st.binary(max_size=40)),
    st.tuples(st.just("channel"), _TOPIC_OR_NAME, st.sampled_from(["cdr", "json"]),
              st.dictionaries(_TOPIC_OR_NAME, _TOPIC_OR_NAME, max_size=2)),
    st.tuples(st.just("metadata"), _TOPIC_OR_NAME, st.dictionaries(_TOPIC_OR_NAME, _TOPIC_OR_NAME, max_size=2)),
    st.tuples(st.just("message"), st.integers(0, 2**64 - 1), st.binary(max_size=300), st.integers(0, 2**64 - 1),
              st.integers(0, 2**32 - 1), st.integers(0, 10))), max_size=60)


@settings(max_examples=300, deadline=None)
@given(calls=_CALLS, chunk_size=st.sampled_from([0, 64, 700, 1 << 20]), compression=st.sampled_from(["zstd", "lz4", ""]))
def test_the_mcap_writer_writes_the_bytes_of_mcaps_writer(calls, chunk_size, compression):
    """The same calls (schemas, channels and metadata between messages, log times in any order, chunks closed by
    size) give the same file, byte for byte, as the mcap library's writer."""
    import io

    from mcap.writer import CompressionType, Writer

    from mobman_ros.bag.mcap_writer import McapWriter

    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
    files = []
    for writer in (Writer, McapWriter):
        stream = io.BytesIO()
        out = (Writer(stream, chunk_size=chunk_size, compression=kinds[compression]) if writer is Writer
               else McapWriter(stream, chunk_size=chunk_size, compression=compression))
        out.start(profile="ros2", library="test")
        schemas = channels = 0
        for kind, *args in calls:
            if kind == "schema":
                schemas = out.register_schema(*args)
            elif kind == "channel":
                channels = out.register_channel(args[0], args[1], schemas, args[2])
            elif kind == "metadata":
                out.add_metadata(*args)
            elif channels:  # a message on one of the channels so far
                log_time, data, publish_time, sequence, which = args
                out.add_message(1 + which % channels, log_time, data, publish_time, sequence)
        out.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1]
