"""Bags the project writes: ros2 profile, read back by rosbags and the shared checker."""


import numpy as np
import pytest
import yaml

from conftest import mcap_check, read_with_rosbags
from mobman_ros.bag import BagError, BagReader, BagWriter, decode_messages
from mobman_ros.bag.msgdefs import SEPARATOR, schema_text


def joint_state(t, pos):
    return {"header": {"stamp": {"sec": int(t), "nanosec": int(round((t % 1) * 1e9))}, "frame_id": ""},
            "name": ["a", "b"], "position": pos, "velocity": [], "effort": []}


def write_sample(path, n=20, chunk_size=1024 * 1024):
    with BagWriter(path, chunk_size=chunk_size) as bag:
        for k in range(n):
            bag.write("/joint_states", "sensor_msgs/msg/JointState", joint_state(k * 0.1, [0.1 * k, -0.2]),
                      10**9 + k * 10**8, qos="sensor")
            bag.write("/odom", "nav_msgs/msg/Odometry",
                      {"header": {"stamp": {"sec": 0, "nanosec": k}, "frame_id": "odom"}, "child_frame_id": "b",
                       "twist": {"twist": {"linear": {"x": 0.5 * k}}}}, 10**9 + k * 10**8 + 1)
    return path


def test_round_trip_with_rosbags_and_checker(tmp_path):
    path = write_sample(tmp_path / "a.mcap")
    out = mcap_check(path)
    assert "/joint_states" in out and "ok" in out
    other = read_with_rosbags(path)
    assert len(other["/joint_states"]) == 20 and len(other["/odom"]) == 20
    np.testing.assert_allclose(other["/joint_states"][7][1].position, [0.7, -0.2])
    assert other["/odom"][3][1].twist.twist.linear.x == 1.5
    with BagReader(path) as reader:
        ours = [(raw.topic, msg) for raw, msg in decode_messages(reader)]
        assert reader.errors == []
    assert [t for t, _ in ours[:4]] == ["/joint_states", "/odom", "/joint_states", "/odom"]  # log-time order
    assert list(ours[14][1].position) == pytest.approx([0.7, -0.2])


def test_partial_mappings_of_hot_path_types(tmp_path):
    # the hand-written encoders want every field; a mapping that leaves some to their defaults is still written
    path = tmp_path / "partial.mcap"
    with BagWriter(path) as bag:
        bag.write("/v", "geometry_msgs/msg/Vector3Stamped", {"header": {"frame_id": "a"}, "vector": {"x": 2.0}}, 5)
        bag.write("/p", "geometry_msgs/msg/PoseWithCovarianceStamped", {"pose": {"pose": {"position": {"z": 1.0}}}}, 6)
    other = read_with_rosbags(path)
    vector = other["/v"][0][1]
    assert (vector.header.frame_id, vector.vector.x, vector.vector.y) == ("a", 2.0, 0.0)
    pose = other["/p"][0][1].pose
    # (the .msg gives w a default of 1)
    assert pose.pose.position.z == 1.0 and pose.pose.orientation.w == 1.0 and not pose.covariance.any()


def test_schema_text_standard_form():
    text = schema_text("nav_msgs/msg/Odometry")
    lines = text.splitlines()
    deps = [l[5:] for l in lines if l.startswith("MSG: ")]
    assert "std_msgs/Header" in deps and "geometry_msgs/Vector3" in deps
    assert len(deps) == len(set(deps))
    for i, line in enumerate(lines):
        if line.startswith("MSG: "):
            assert lines[i - 1] == SEPARATOR
    with pytest.raises(BagError):
        schema_text("not_a_pkg/msg/Nothing")


def test_qos_metadata_parses(tmp_path):
    from mcap.reader import make_reader

    path = write_sample(tmp_path / "q.mcap", n=2)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"]) for c in summary.channels.values()}
    assert by_topic["/joint_states"][0]["reliability"] == "best_effort"
    assert by_topic["/odom"][0]["durability"] == "volatile"


def test_rosbag2_directory_input(tmp_path):
    bag_dir = tmp_path / "rec"
    bag_dir.mkdir()
    write_sample(bag_dir / "rec_0.mcap")
    (bag_dir / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap", "relative_file_paths": ["rec_0.mcap"]}}))
    with BagReader(bag_dir) as reader:
        assert sum(1 for _ in reader) == 40
    with pytest.raises(BagError, match="metadata.yaml"):
        BagReader(tmp_path)


def test_truncated_bag_reads_what_is_readable(tmp_path):
    path = write_sample(tmp_path / "t.mcap", n=400, chunk_size=2048)  # many chunks
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with BagReader(cut) as reader:
        n = sum(1 for _ in reader)
        assert any("truncated" in e for e in reader.errors), reader.errors
    assert 100 < n < 700  # the first half is delivered, the rest reported
    bad = tmp_path / "bad.mcap"
    garbled = bytearray(data)
    garbled[len(data) // 3: len(data) // 3 + 64] = b"\xff" * 64
    bad.write_bytes(bytes(garbled))
    with BagReader(bad) as reader:
        n_bad = sum(1 for _ in reader)
        assert reader.errors
    assert n_bad < 800


@pytest.mark.parametrize("cut", [False, True])
def test_topic_selection_counts_what_it_skips(tmp_path, cut):
    # only the asked topics are delivered; the others are counted, and the time range covers both
    path = write_sample(tmp_path / "t.mcap", n=100, chunk_size=1024)
    if cut:  # no summary: the sequential reader selects the same way
        data = path.read_bytes()
        path.write_bytes(data[: len(data) * 3 // 4])
    with BagReader(path) as reader:
        everything = [(m.topic, m.log_time_ns) for m in reader]
    with BagReader(path) as reader:
        odom = [(m.topic, m.log_time_ns) for m in reader.messages(topics=["/odom"])]
        skipped, span = dict(reader.skipped), reader.time_range
    assert odom == [e for e in everything if e[0] == "/odom"] and odom
    assert skipped == {"/joint_states": sum(1 for t, _ in everything if t == "/joint_states")}
    assert span[0] == everything[0][1]
    assert span[1] >= everything[-1][1] if cut else span[1] == everything[-1][1]


def test_missing_bag():
    with pytest.raises(BagError, match="no such bag"):
        BagReader("/nonexistent/x.mcap")


def test_copy_keeps_files_independent(tmp_path):
    # passthrough writes raw bytes under a copied schema: readable by rosbags too
    src = write_sample(tmp_path / "s.mcap", n=3)
    dst = tmp_path / "d.mcap"
    with BagReader(src) as reader, BagWriter(dst) as writer:
        for raw in reader:
            writer.add_topic(raw.topic, raw.msgtype, "reliable", schema=(raw.schema.encoding, raw.schema.data))
            writer.write_raw(raw.topic, raw.data, raw.log_time_ns)
    mcap_check(dst)
    assert len(read_with_rosbags(dst)["/odom"]) == 3


def test_log_time_order_across_overlapping_chunks(tmp_path):
    # out-of-order log times in small, overlapping chunks: the reader yields log-time order, ties in file
    # order, the same as mcap's own ordered iteration
    from mcap.reader import make_reader

    path = tmp_path / "shuffled.mcap"
    rng = np.random.default_rng(5)
    times = (10**9 + rng.permutation(400) * 10**6 // 3).tolist()  # repeats: ties
    with BagWriter(path, chunk_size=600) as bag:
        for k, t in enumerate(times):
            bag.write("/joint_states", "sensor_msgs/msg/JointState", joint_state(k, [float(k), 0.0]), t)
    with BagReader(path) as reader:
        got = [(m.log_time_ns, decode_messages([m]).__next__()[1].position[0]) for m in reader]
    expected = sorted((t, float(k)) for k, t in enumerate(times))
    assert got == expected
    with open(path, "rb") as f:
        theirs = [(msg.log_time, msg.sequence) for _, _, msg in make_reader(f).iter_messages(log_time_order=True)]
    assert [t for t, _ in theirs] == [t for t, _ in got]


def test_log_time_order_with_ordered_disjoint_and_overlapping_chunks(tmp_path):
    # chunks in order and apart (passed on as they are), one shuffled inside but apart from the rest, and an
    # interleaved stretch where chunks overlap (merged): the same order as mcap's own ordered iteration
    from mcap.reader import make_reader

    rng = np.random.default_rng(8)
    ordered = list(range(0, 200))
    shuffled = (300 + rng.permutation(100)).tolist()
    interleaved = [t for pair in zip(range(500, 600), range(550, 650)) for t in pair]
    times = [10**9 + t * 10**6 for t in ordered + shuffled + [1000] * 3 + interleaved + list(range(700, 800))]
    path = tmp_path / "mixed.mcap"
    with BagWriter(path, chunk_size=1500) as bag:
        for k, t in enumerate(times):
            bag.write("/joint_states", "sensor_msgs/msg/JointState", joint_state(k, [float(k), 0.0]), t)
    with BagReader(path) as reader:
        got = [(m.log_time_ns, decode_messages([m]).__next__()[1].position[0]) for m in reader]
    assert got == sorted((t, float(k)) for k, t in enumerate(times))
    with open(path, "rb") as f:
        theirs = [msg.log_time for _, _, msg in make_reader(f).iter_messages(log_time_order=True)]
    assert theirs == [t for t, _ in got]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_every_chunk_compression_reads_back(tmp_path, compression):
    path = write_sample(tmp_path / f"{compression}.mcap", n=30, chunk_size=500)
    with BagReader(path) as reader:
        got = [(m.topic, m.log_time_ns) for m in reader]
    assert len(got) == 60 and [t for _, t in got] == sorted(t for _, t in got)
    assert [t for topic, t in got if topic == "/joint_states"] == [10**9 + k * 10**8 for k in range(30)]
    assert len(read_with_rosbags(path)["/joint_states"]) == 30


def test_each_chunk_is_read_once(tmp_path, monkeypatch):
    # chunks apart in time but out of order inside are merged as first read, not read a second time
    from mobman_ros.bag import reader as reader_module

    from mcap.reader import make_reader

    path = tmp_path / "reversed.mcap"
    with BagWriter(path, chunk_size=1000) as bag:  # small chunks, each out of order inside
        for block in range(6):
            for k in reversed(range(15)):
                bag.write("/joint_states", "sensor_msgs/msg/JointState", joint_state(k, [float(k), 0.0]),
                          10**9 * (block + 1) + k)
    with open(path, "rb") as f:
        chunks = len(make_reader(f).get_summary().chunk_indexes)
    assert chunks > 3
    reads = []
    original = reader_module._chunk_messages
    monkeypatch.setattr(reader_module, "_chunk_messages", lambda *a, **kw: reads.append(1) or original(*a, **kw))
    with BagReader(path) as reader:
        times = [m.log_time_ns for m in reader]
    assert times == sorted(times) and len(times) == 90
    assert len(reads) == chunks


def _sqlite_bag(path, messages, *, version=9):
    """A rosbag2 directory in sqlite3 storage written by rosbags (another implementation): ``messages`` are
    (topic, type, log time ns, CDR bytes)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store, connections = get_typestore(Stores.ROS2_JAZZY), {}
    with Writer(path, version=version, storage_plugin=StoragePlugin.SQLITE3) as bag:
        for topic, msgtype, t, data in messages:
            if topic not in connections:
                known = {"typestore": store} if msgtype in store.fielddefs else {"msgdef": "", "rihs01": "RIHS01_" + "0" * 64}
                connections[topic] = bag.add_connection(topic, msgtype, **known)
            bag.write(connections[topic], t, data)
    return path


def _messages_of(path, topics=None):
    with BagReader(path) as reader:
        out = [(raw.topic, raw.msgtype, raw.log_time_ns, raw.data) for raw in reader.messages(topics)]
        return out, reader


def test_a_sqlite3_rosbag2_reads_as_its_mcap(tmp_path):
    """The same messages from a .db3 bag (rosbags' writer) as from the MCAP they came from: topics, types, times,
    bytes and order; decodable by their schemas; the directory, its .db3 alone, and a topic selection."""
    source = write_sample(tmp_path / "a.mcap")
    expected, _ = _messages_of(source)
    bag = _sqlite_bag(tmp_path / "db3", list(reversed(expected)))  # (stored out of order: read in time order)
    got, reader = _messages_of(bag)
    assert got == expected and reader.errors == [] and reader.time_range == (expected[0][2], expected[-1][2])
    assert reader.topics() == {"/joint_states": "sensor_msgs/msg/JointState", "/odom": "nav_msgs/msg/Odometry"}
    with BagReader(bag) as again:
        decoded = [msg for _, msg in decode_messages(again)]
    np.testing.assert_allclose(decoded[14].position, [0.7, -0.2])
    assert _messages_of(next(bag.glob("*.db3")))[0] == expected
    odom, reader = _messages_of(bag, ["/odom"])
    assert odom == [m for m in expected if m[0] == "/odom"] and reader.skipped == {"/joint_states": 20}


def test_a_humble_sqlite3_bag_takes_the_packages_definitions(tmp_path):
    """Humble's .db3 has no message_definitions table and writes its QoS as integers: the schema is the one
    this package finds for the type, the QoS reads as offered; a type without a definition is delivered raw."""
    import sqlite3

    from mobman_ros.bag.qos import parse_offered_qos

    bag = _sqlite_bag(tmp_path / "humble", [("/odom", "nav_msgs/msg/Odometry", 5, b"\x00\x01\x00\x00" + bytes(8)),
                                            ("/x", "my_pkg/msg/Unknown", 6, b"\x00\x01\x00\x00")])
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as connection:
        connection.execute("DROP TABLE message_definitions")
        connection.execute("UPDATE topics SET offered_qos_profiles = ? WHERE name = '/odom'",
                           ("- history: 3\n  depth: 0\n  reliability: 2\n  durability: 1\n",))
    with BagReader(bag) as reader:
        raws = list(reader.messages())
    assert [(r.topic, r.log_time_ns) for r in raws] == [("/odom", 5), ("/x", 6)]
    assert raws[0].schema.encoding == "ros2msg" and raws[0].schema.data.decode() == schema_text("nav_msgs/msg/Odometry")
    assert parse_offered_qos(raws[0].channel.metadata["offered_qos_profiles"])["reliability"] == "best_effort"
    assert raws[1].schema.encoding == "" and raws[1].data == b"\x00\x01\x00\x00"


def test_what_a_sqlite3_bag_cannot_be_read_as_is_named(tmp_path):
    bag = _sqlite_bag(tmp_path / "zipped", [("/odom", "nav_msgs/msg/Odometry", 5, b"\x00\x01\x00\x00")])
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"].update(compression_format="zstd", compression_mode="file")
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(BagError, match="ros2 bag decompress"):
        BagReader(bag)
    info["rosbag2_bagfile_information"].update(compression_format="", compression_mode="",
                                               storage_identifier="rosbag_v2")
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(BagError, match="mcap and sqlite3 are supported"):
        BagReader(bag)
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"not a database" * 100)
    with pytest.raises(BagError, match="not a rosbag2 sqlite3 file"):
        BagReader(junk).topics()


def test_a_foxy_sqlite3_bag_without_qos_reads_with_the_default_qos(tmp_path):
    """Foxy's topics table has no offered_qos_profiles column: the messages read, with an empty QoS string (the
    readers' defaults)."""
    import sqlite3

    bag = _sqlite_bag(tmp_path / "foxy", [("/odom", "nav_msgs/msg/Odometry", 5, b"\x00\x01\x00\x00" + bytes(8))])
    with sqlite3.connect(next(bag.glob("*.db3"))) as connection:
        connection.execute("ALTER TABLE topics DROP COLUMN offered_qos_profiles")
    with BagReader(bag) as reader:
        (raw,) = list(reader.messages())
    assert (raw.topic, raw.log_time_ns, raw.channel.metadata["offered_qos_profiles"]) == ("/odom", 5, "")
