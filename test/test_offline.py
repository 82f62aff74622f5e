"""mobman-process: accounting, outputs, bad bags."""

import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIG, mcap_check, read_with_rosbags, unstamped_copy
from mobman_ros.bag import BagError, BagReader, BagWriter
from mobman_ros.core.model.spec import load_model
from mobman_ros.estimator import TipVarianceEstimator
from mobman_ros.messages import header
from mobman_ros.offline import process_bag
from mobman_ros.sim.drive import SpeedProfile, simulate_drive
from mobman_ros.sim.recording import EPOCH_NS, write_drive_bag, write_input_bag

QC = CONFIG / "quarter_car_two_link.yaml"


@pytest.fixture(scope="module")
def drive_bag(tmp_path_factory):
    spec = load_model(QC)
    drive = simulate_drive(spec, [0.2, 0.5], rate=50.0, n_realisations=50, seed=1,
                           profile=SpeedProfile(cruise_time=1.0, cruise_speed=2.0))
    path = tmp_path_factory.mktemp("bags") / "drive.mcap"
    write_drive_bag(path, spec, drive)
    return spec, drive, path


def decoded_stamp(t: float) -> float:
    """Seconds of the header stamp the simulator writes at ``t`` s into its drive, as a reader decodes it."""
    sec, nanosec = divmod(EPOCH_NS + int(round(t * 1e9)), 1_000_000_000)
    return float(sec) + float(nanosec) * 1e-9


def test_accounting_and_outputs(drive_bag, tmp_path):
    spec, drive, path = drive_bag
    out = tmp_path / "out.mcap"
    report = process_bag(path, spec, out)
    assert report.balanced() and not report.errors
    n = drive.times.size
    assert report.used["/joint_states"] == n and report.used["/odom"] == n
    assert report.not_consumed["/ground_truth/tip_covariance"] == n
    assert report.written["/tip_variance/pose"] == n
    mcap_check(out)
    ours = read_with_rosbags(out)
    # the processor only translates: its poses equal the estimator fed the same messages directly
    est = TipVarianceEstimator(spec)
    direct = []
    for k, t in enumerate(drive.times):
        stamp = decoded_stamp(t)
        est.on_odometry(stamp, drive.speed[k])
        direct.append(est.on_joint_state(stamp, list(spec.joint_names), list(drive.theta)))
    for (t, msg), e in zip(ours["/tip_variance/pose"], direct):
        np.testing.assert_allclose(np.array(msg.pose.covariance), e.pose_covariance.ravel(), rtol=1e-12, atol=0)
        assert msg.header.frame_id == "base_footprint"
    diag = ours["/diagnostics"][-1][1].status[0]
    keys = {v.key: v.value for v in diag.values}
    assert keys["regime"] in ("at rest", "stationary", "accelerating")
    assert float(keys["rate_joint_states_hz"]) == pytest.approx(50.0, rel=0.05)
    principal = ours["/tip_variance/principal"][-1][1].vector
    assert principal.x == pytest.approx(direct[-1].principal_variances[0])


def odometry_ticks(bag, n):
    """Write an odometry message (1 m/s) every 0.1 s from t = 1 s; yield (k, t s, log time ns) after each."""
    for k in range(n):
        t = 1.0 + 0.1 * k
        ns = int(t * 1e9)
        bag.write("/odom", "nav_msgs/msg/Odometry", {"header": header(t, "odom"),
                                                     "twist": {"twist": {"linear": {"x": 1.0}}}}, ns)
        yield k, t, ns


def test_passthrough_and_rejections(tmp_path):
    spec = load_model(QC)
    path = tmp_path / "in.mcap"
    with BagWriter(path) as bag:
        for k, t, ns in odometry_ticks(bag, 5):
            names = ["shoulder", "elbow"] if k != 2 else ["shoulder", "shoulder"]
            bag.write("/joint_states", "sensor_msgs/msg/JointState",
                      {"header": header(t, ""), "name": names, "position": [0.1, 0.2]}, ns + 1)
            bag.write("/tf", "tf2_msgs/msg/TFMessage", {"transforms": []}, ns + 2)
    out = tmp_path / "out.mcap"
    report = process_bag(path, spec, out)
    assert report.balanced()
    assert report.rejected["/joint_states"] == {"duplicated joint name 'shoulder'": 1}
    assert report.passed["/tf"] == 5 and report.used["/joint_states"] == 4
    assert len(read_with_rosbags(out)["/tf"]) == 5


def test_a_chain_split_across_drivers_gives_the_merged_poses(tmp_path):
    """Two drivers on /joint_states, one joint each, 4 ms apart: each joint state is answered with its joint and
    the other's last position, the poses of a bag of those merged joint states (read back with rosbags); the
    first, before the elbow is named, is dropped as missing it."""
    spec = load_model(QC)
    split, merged = tmp_path / "split.mcap", tmp_path / "merged.mcap"
    pose = {"shoulder": 0.1, "elbow": 0.2}
    with BagWriter(split) as a, BagWriter(merged) as b:
        for k in range(30):
            for joint, t in (("shoulder", 1.0 + 0.01 * k), ("elbow", 1.004 + 0.01 * k)):
                ns = int(round(t * 1e9))
                pose[joint] = 0.1 * math.sin(3.0 * t) + (0.2 if joint == "elbow" else 0.1)
                for bag in (a, b):
                    bag.write("/odom", "nav_msgs/msg/Odometry", {"header": header(t, "odom"),
                                                                 "twist": {"twist": {"linear": {"x": 1.5}}}}, ns)
                a.write("/joint_states", "sensor_msgs/msg/JointState",
                        {"header": header(t, ""), "name": [joint], "position": [pose[joint]]}, ns + 1)
                if k or joint == "elbow":
                    b.write("/joint_states", "sensor_msgs/msg/JointState",
                            {"header": header(t, ""), "name": ["shoulder", "elbow"],
                             "position": [pose["shoulder"], pose["elbow"]]}, ns + 1)
    reports = [process_bag(path, spec, tmp_path / f"out_{path.stem}.mcap") for path in (split, merged)]
    assert reports[0].balanced() and reports[0].rejected["/joint_states"] == {"missing joint 'elbow'": 1}
    assert reports[0].used["/joint_states"] == reports[1].used["/joint_states"] == 59
    poses = [read_with_rosbags(tmp_path / f"out_{path.stem}.mcap")["/tip_variance/pose"] for path in (split, merged)]
    assert len(poses[0]) == len(poses[1]) == 59
    for (_, ours), (_, theirs) in zip(*poses):
        assert ours.header.stamp == theirs.header.stamp
        assert list(ours.pose.covariance) == list(theirs.pose.covariance)
        assert [getattr(ours.pose.pose.position, a) for a in "xyz"] == [
            getattr(theirs.pose.pose.position, a) for a in "xyz"]


def test_undecodable_and_big_endian_messages(tmp_path):
    # a damaged payload is rejected and counted, never fatal; a big-endian one (valid CDR the hand-written
    # decoder does not take) goes to the generic decoder and is used
    from rosbags.typesys import Stores, get_typestore

    spec = load_model(QC)
    store = get_typestore(Stores.ROS2_JAZZY)
    JS, Header, Time = (store.types[t] for t in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header",
                                                 "builtin_interfaces/msg/Time"))
    path = tmp_path / "in.mcap"
    with BagWriter(path) as bag:
        for k, t, ns in odometry_ticks(bag, 6):
            msg = {"header": header(t, ""), "name": ["shoulder", "elbow"], "position": [0.1, 0.2]}
            if k == 2:
                bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
                bag.write_raw("/joint_states", b"\x00\x01\x00\x00\xff\xff", ns + 1)  # cut short
            elif k == 4:
                sec, nanosec = msg["header"]["stamp"]["sec"], msg["header"]["stamp"]["nanosec"]
                big = JS(header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=""), name=["shoulder", "elbow"],
                         position=np.array([0.1, 0.2]), velocity=np.array([]), effort=np.array([]))
                data = bytes(store.serialize_cdr(big, "sensor_msgs/msg/JointState", little_endian=False))
                bag.write_raw("/joint_states", data, ns + 1)
            else:
                bag.write("/joint_states", "sensor_msgs/msg/JointState", msg, ns + 1)
    report = process_bag(path, spec, tmp_path / "out.mcap")
    assert report.balanced()
    assert report.used["/joint_states"] == 5
    (reason,) = report.rejected["/joint_states"]
    assert reason.startswith("undecodable as sensor_msgs/msg/JointState")


def test_input_topic_of_the_wrong_type_is_rejected(tmp_path):
    # odometry recorded on the joint-state topic: every such message is rejected with both types named
    spec = load_model(QC)
    path = tmp_path / "in.mcap"
    with BagWriter(path) as bag:
        for k, t, ns in odometry_ticks(bag, 4):
            bag.write("/joint_states", "nav_msgs/msg/Odometry", {"header": header(t, "odom")}, ns + 1)
    report = process_bag(path, spec, tmp_path / "out.mcap")
    assert report.balanced() and report.used["/odom"] == 4 and report.used["/joint_states"] == 0
    assert report.rejected["/joint_states"] == {
        "undecodable as sensor_msgs/msg/JointState: the topic carries nav_msgs/msg/Odometry, "
        "not sensor_msgs/msg/JointState": 4}


def test_bags_without_the_needed_topics(tmp_path):
    spec = load_model(QC)
    empty = tmp_path / "empty.mcap"
    with BagWriter(empty):
        pass
    with pytest.raises(BagError, match="no messages"):
        process_bag(empty, spec, tmp_path / "o1.mcap")
    only_odom = tmp_path / "odom.mcap"
    with BagWriter(only_odom) as bag:
        bag.write("/odom", "nav_msgs/msg/Odometry", {"header": header(1.0, "odom")}, 1)
    with pytest.raises(BagError, match="no /joint_states topic"):
        process_bag(only_odom, spec, tmp_path / "o2.mcap")


def run_process(*args):
    return subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_cli_truncated_bag_exits_nonzero(drive_bag, tmp_path):
    spec, drive, path = drive_bag
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    proc = run_process(cut, "--model", QC, "-o", tmp_path / "o.mcap")
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "damaged" in proc.stderr and "Traceback" not in proc.stderr
    assert "/joint_states" in proc.stdout  # what was readable is accounted for


def test_cli_ok_and_missing_bag(drive_bag, tmp_path):
    spec, drive, path = drive_bag
    proc = run_process(path, "--model", QC, "-o", tmp_path / "o.mcap", "--mode", "stationary")
    assert proc.returncode == 0, proc.stderr
    assert "real time" in proc.stdout
    proc = run_process(tmp_path / "nope.mcap", "--model", QC, "-o", tmp_path / "o.mcap")
    assert proc.returncode == 4 and "no such bag" in proc.stderr
    proc = run_process(path, "--model", QC, "-o", tmp_path / "o.mcap", "--speed-tolerance", "-0.1")
    assert proc.returncode == 2 and "--speed-tolerance: must be within [0.0, 10.0], got -0.1" in proc.stderr


def bag_messages(path):
    from mobman_ros.bag import BagReader

    with BagReader(path) as reader:
        return [(m.topic, m.log_time_ns, m.msgtype, m.data) for m in reader]


def without_cost(diagnostics_cdr):
    """A DiagnosticArray with the wall-clock update cost blanked: the one value that differs between runs."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    msg = deserialize_message(diagnostics_cdr, DiagnosticArray)
    return [(s.level, s.message, [(v.key, v.value) for v in s.values if v.key != "update_cost_ms"])
            for s in msg.status]


def test_estimates_cross_to_the_writer_bit_for_bit(drive_bag, tmp_path):
    # the writing process rebuilds each estimate from the batch's columns: every field must come back exactly
    # (its messages are built from it), through a pickle as the pipe carries it, in every regime of the drive
    import pickle

    from mobman_ros.estimator import EstimatorConfig
    from mobman_ros.offline.items import EstimateTable

    spec, _, path = drive_bag
    estimates = []
    process_bag(path, spec, tmp_path / "out.mcap", estimator=EstimatorConfig(mode="transient"), jobs=1,
                observer=estimates.append)
    assert {est.regime for est in estimates} == {"at rest", "accelerating", "stationary"}
    table = pickle.loads(pickle.dumps(EstimateTable.of(estimates), protocol=pickle.HIGHEST_PROTOCOL))
    assert len(table) == len(estimates) > 100
    rebuilt = list(table)
    assert len(rebuilt) == len(estimates)
    for want, got in zip(estimates, rebuilt):
        for name in want.__dataclass_fields__:
            a, b = getattr(want, name), getattr(got, name)
            assert type(a) is type(b), name
            if type(a) is np.ndarray:
                assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
            else:
                assert a == b, name
    assert len(EstimateTable.of([])) == 0 and list(EstimateTable.of([])) == []


@pytest.mark.parametrize("model,mode", [("quarter_car_two_link", "transient"), ("half_car_two_link", "stationary"),
                                        ("nonwheeled_two_link", "transient")])
def test_second_process_writes_the_same_bag(tmp_path, model, mode):
    # jobs 2 (outputs built and written in a forked process) against jobs 1: the same messages in the same
    # order, byte for byte, the same accounting; passthrough, rejections and diagnostics included
    from mobman_ros.estimator import EstimatorConfig

    bag = {"quarter_car_two_link": "quarter_car_drive", "half_car_two_link": "half_car_drive",
           "nonwheeled_two_link": "ship_deck"}[model]
    spec = load_model(CONFIG / f"{model}.yaml")
    path = CONFIG.parent / "bags" / f"{bag}.mcap"
    if model == "quarter_car_two_link":  # add /tf to pass through and a bad joint state, in time order
        path = tmp_path / "in.mcap"
        with BagWriter(path) as bag_out:
            for raw in bag_messages(CONFIG.parent / "bags" / f"{bag}.mcap"):
                bag_out.add_topic(raw[0], raw[2])
                bag_out.write_raw(raw[0], raw[3], raw[1])
                if raw[0] == "/odom" and raw[1] % 7 == 0:
                    bag_out.write("/tf", "tf2_msgs/msg/TFMessage", {"transforms": []}, raw[1])
            for k, names in enumerate((["shoulder"], ["x"])):  # a bad joint state, and another publisher's
                bag_out.write("/joint_states", "sensor_msgs/msg/JointState",
                              {"header": header(1.0, ""), "name": names, "position": [0.0]}, raw[1] + 1 + k)
    reports = [process_bag(path, spec, tmp_path / f"out{jobs}.mcap", estimator=EstimatorConfig(mode=mode), jobs=jobs)
               for jobs in (1, 2)]
    assert reports[0].lines() == reports[1].lines() and reports[1].balanced()
    one, two = bag_messages(tmp_path / "out1.mcap"), bag_messages(tmp_path / "out2.mcap")
    assert [m[:3] for m in one] == [m[:3] for m in two] and len(one) > 100
    for a, b in zip(one, two):
        assert a[3] == b[3] if a[0] != "/diagnostics" else without_cost(a[3]) == without_cost(b[3])
    if model == "quarter_car_two_link":
        assert reports[1].passed["/tf"] > 0 and reports[1].rejected["/joint_states"] == {"missing joint 'elbow'": 1}
        assert reports[1].ignored["/joint_states"] == {"none of the model's joints": 1}
    mcap_check(tmp_path / "out2.mcap")


def test_second_process_names_an_unwritable_output(tmp_path, drive_bag):
    spec, _, path = drive_bag
    blocker = tmp_path / "file"
    blocker.write_text("")
    for jobs in (1, 2):
        with pytest.raises(BagError, match="cannot write"):
            process_bag(path, spec, blocker / "out.mcap", jobs=jobs)
    with pytest.raises(ValueError, match="jobs"):
        process_bag(path, spec, tmp_path / "o.mcap", jobs=0)


def test_second_process_follows_a_moving_arm(tmp_path):
    # a moving arm's outputs from the second process match one process's
    spec = load_model(QC)
    path = tmp_path / "in.mcap"
    with BagWriter(path) as bag:
        for k, t, ns in odometry_ticks(bag, 40):
            elbow = 0.2 + (0.05 * (k // 5))  # still for five joint states, then a step
            bag.write("/joint_states", "sensor_msgs/msg/JointState",
                      {"header": header(t, ""), "name": ["shoulder", "elbow"], "position": [0.1, elbow]}, ns + 1)
    for jobs in (1, 2):
        process_bag(path, spec, tmp_path / f"out{jobs}.mcap", jobs=jobs)
    one, two = bag_messages(tmp_path / "out1.mcap"), bag_messages(tmp_path / "out2.mcap")
    assert [m for m in one if m[0] != "/diagnostics"] == [m for m in two if m[0] != "/diagnostics"]
    links = [m for m in read_with_rosbags(tmp_path / "out2.mcap")["/tip_variance/markers"]]
    assert len({round(msg.markers[1].points[-1].x, 9) for _, msg in links}) > 3  # the links marker moved


def test_reading_process_gives_the_same_items(tmp_path, drive_bag):
    # the forked reader hands over exactly what reading here gives: items, errors, skipped topics, time range;
    # a truncated bag and a bag with pass-through, undecodable and unused topics included
    from mobman_ros.bag import BagReader
    from mobman_ros.offline.inputs import ForkedInputs, Inputs
    from mobman_ros.offline.items import UndecodableInput

    _, _, drive = drive_bag
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(drive.read_bytes()[: int(drive.stat().st_size * 0.6)])
    mixed = tmp_path / "mixed.mcap"
    with BagWriter(mixed) as bag:
        for k, t, ns in odometry_ticks(bag, 8):
            bag.write("/joint_states", "sensor_msgs/msg/JointState",
                      {"header": header(t, ""), "name": ["shoulder", "elbow"], "position": [0.1, 0.2]}, ns + 1)
            bag.write("/tf", "tf2_msgs/msg/TFMessage", {"transforms": []}, ns + 2)
            bag.write("/unused", "geometry_msgs/msg/Vector3Stamped", {"header": header(t, ""), "vector": {"x": 1.0}}, ns + 3)
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        bag.write_raw("/odom", b"\x00\x01\x00\x00\x01", ns + 4)
    kinds = {"/joint_states": "joint_states", "/odom": "odometry"}
    for path in (drive, cut, mixed):
        with BagReader(path) as reader:
            local = Inputs(reader, kinds, ("/tf",))
            here = list(local)
        forked = ForkedInputs(path, kinds, ("/tf",))
        try:
            there = list(forked)
        finally:
            forked.close()
        assert there == here and len(here) > 10
        assert (forked.errors, forked.skipped, forked.time_range) == (local.errors, local.skipped, local.time_range)
    assert forked.skipped["/unused"] == 8 and any(type(item) is UndecodableInput for item in here)  # (mixed: skipped, undecodable)


def test_reading_process_stops_with_the_estimator(tmp_path, drive_bag):
    # items left untaken (an error downstream): close stops the reader; a bag it cannot read is a BagError here
    from mobman_ros.offline.inputs import ForkedInputs
    from mobman_ros.offline.items import JointStateInput, ScalarInput

    _, _, drive = drive_bag
    forked = ForkedInputs(drive, {"/joint_states": "joint_states", "/odom": "odometry"}, ())
    first = next(iter(forked))
    assert type(first) in (JointStateInput, ScalarInput)
    forked.close()
    assert not forked._child.is_alive()
    missing = ForkedInputs(tmp_path / "nope.mcap", {"/joint_states": "joint_states"}, ())
    with pytest.raises(BagError, match="nope.mcap"):
        list(missing)
    missing.close()


def test_cli_interrupted_closes_the_output(tmp_path):
    # Ctrl-C mid-bag: exit 130 with a one-line message, no traceback from any of the three processes, and the
    # output written so far is a complete, readable bag
    import signal
    import time

    source = CONFIG.parent / "bags" / "quarter_car_drive.mcap"
    messages = bag_messages(source)
    span = messages[-1][1] - messages[0][1] + 10_000_000
    path = tmp_path / "long.mcap"
    with BagWriter(path) as bag:  # the sample drive end to end, again and again: tens of seconds of work
        for k in range(60):
            for topic, log_ns, msgtype, data in messages:
                if topic in ("/joint_states", "/odom"):
                    bag.add_topic(topic, msgtype)
                    bag.write_raw(topic, _restamped(data, k * span), log_ns + k * span)
    out = tmp_path / "out.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "mobman_ros.cli.process", str(path), "--model", str(QC),
                             "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    # into the bag: the output's first chunk (1 MB of messages, about a thousand estimates) is written
    while not (out.exists() and out.stat().st_size > 4096) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the command ended before it was interrupted"
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stdout + stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    mcap_check(out)
    joint_states = 60 * sum(topic == "/joint_states" for topic, *_ in messages)
    assert 0 < len(read_with_rosbags(out)["/tip_variance/pose"]) < joint_states  # stopped part-way


def _restamped(joint_state_or_odometry_cdr, shift_ns):
    """The CDR message with its header stamp moved on by shift_ns (the stamp sits right after the encapsulation)."""
    import struct

    sec, nanosec = struct.unpack_from("<iI", joint_state_or_odometry_cdr, 4)
    total = sec * 10**9 + nanosec + shift_ns
    return joint_state_or_odometry_cdr[:4] + struct.pack("<iI", total // 10**9, total % 10**9) + \
        joint_state_or_odometry_cdr[12:]


def test_split_rosbag2_directory_with_channel_ids_swapped(tmp_path):
    # a rosbag2 directory of two files whose channel ids mean different topics in each: every message is taken as
    # the input its own file says it is, in one process and in three
    import yaml

    spec = load_model(QC)
    bag_dir = tmp_path / "rec"
    bag_dir.mkdir()
    for part, first in ((0, "/joint_states"), (1, "/odom")):
        with BagWriter(bag_dir / f"rec_{part}.mcap") as bag:
            types = {"/joint_states": "sensor_msgs/msg/JointState", "/odom": "nav_msgs/msg/Odometry"}
            bag.add_topic(first, types[first])  # channel 1 in this file
            for k in range(10):
                t = 1.0 + 1.0 * part + 0.1 * k
                ns = int(t * 1e9)
                bag.write("/odom", "nav_msgs/msg/Odometry", {"header": header(t, "odom"),
                                                             "twist": {"twist": {"linear": {"x": 1.0}}}}, ns)
                bag.write("/joint_states", "sensor_msgs/msg/JointState",
                          {"header": header(t, ""), "name": ["shoulder", "elbow"], "position": [0.1, 0.2]}, ns + 1)
    (bag_dir / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap", "relative_file_paths": ["rec_0.mcap", "rec_1.mcap"]}}))
    reports = [process_bag(bag_dir, spec, tmp_path / f"out{jobs}.mcap", jobs=jobs) for jobs in (1, 2)]
    for report in reports:
        assert report.balanced() and not report.rejected
        assert report.used["/joint_states"] == 20 and report.read["/odom"] == 20
    assert reports[0].lines() == reports[1].lines()


def test_a_bag_whose_every_chunk_is_damaged_says_so(drive_bag, tmp_path):
    """Every chunk's compressed data overwritten: no readable messages, N of N chunks damaged, and the error."""
    from mcap.reader import make_reader

    spec, drive, path = drive_bag
    data = bytearray(path.read_bytes())
    with open(path, "rb") as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    for chunk in chunks:
        start = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4  # opcode, length, times, size, crc
        start += 4 + len(chunk.compression) + 8  # compression string, compressed size
        data[start:start + 64] = b"\xff" * 64
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(BagError) as err:
        process_bag(damaged, spec, tmp_path / "o.mcap")
    assert "no readable messages" in str(err.value)
    assert f"{len(chunks)} of {len(chunks)} chunks damaged" in str(err.value)
    assert "first: chunk at byte" in str(err.value)
    # one damaged chunk of several loses its own messages only: the rest is processed, the damage reported
    if len(chunks) > 1:
        one = bytearray(path.read_bytes())
        start = chunks[0].chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(chunks[0].compression) + 8
        one[start:start + 64] = b"\xff" * 64
        partly = tmp_path / "partly.mcap"
        partly.write_bytes(bytes(one))
        report = process_bag(partly, spec, tmp_path / "o2.mcap")
        assert any(f"1 of {len(chunks)} chunks damaged" in e for e in report.errors)
        assert 0 < report.used["/joint_states"]


def test_a_urdf_chain_model_through_a_bag(tmp_path):
    """The UR5e full car panning and speeding up: mobman-process writes, for every joint state, the estimator's own
    6 x 6 covariance (the estimator fed directly, a separate run), read back by rosbags; one and two processes
    write the same messages (the diagnostics' update cost aside)."""
    from mobman_ros.core.model.robot import load_any_model
    from mobman_ros.sim.recording import write_input_bag

    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    times = np.arange(301) / 100.0
    positions = np.tile([0.0, -1.2, 1.6, -1.9, -1.57, 0.0], (times.size, 1))
    positions[:, 0] = 0.8 * np.sin(times)
    speeds = np.minimum(0.4 * times, 0.9)
    bag = tmp_path / "pan.mcap"
    write_input_bag(bag, spec.joint_names, times, positions, speeds)
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}.mcap"
        report = process_bag(bag, spec, out, jobs=jobs)
        assert report.balanced() and report.used["/joint_states"] == times.size
        outs.append(out)
    one, two = bag_messages(outs[0]), bag_messages(outs[1])
    assert [m[:3] for m in one] == [m[:3] for m in two]
    for a, b in zip(one, two):
        assert a[3] == b[3] if a[0] != "/diagnostics" else without_cost(a[3]) == without_cost(b[3])
    mcap_check(outs[1])
    est = TipVarianceEstimator(spec)
    ref = []
    for k, t in enumerate(times):
        stamp = decoded_stamp(t)
        est.on_odometry(stamp, speeds[k])
        ref.append(est.on_joint_state(stamp, spec.joint_names, positions[k].tolist()))
    poses = read_with_rosbags(outs[0])["/tip_variance/pose"]
    assert len(poses) == times.size
    for (_, msg), r in zip(poses, ref):
        np.testing.assert_allclose(np.reshape(msg.pose.covariance, (6, 6)), r.pose_covariance, rtol=0,
                                   atol=1e-12 * np.abs(r.pose_covariance).max())
        np.testing.assert_allclose([msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z],
                                   r.tip_position, rtol=0, atol=1e-12)
    assert any(m.type == 2 for _, msg in read_with_rosbags(outs[0])["/tip_variance/markers"] for m in msg.markers)


def test_a_humble_era_sqlite3_bag_gives_the_outputs_of_its_mcap(tmp_path):
    """The bundled quarter-car drive stored as rosbag2 sqlite3 (rosbags' writer, /tf added to pass through): the
    command's outputs are the MCAP's, message for message and byte for byte, with /tf copied under its schema."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    mcap_in = tmp_path / "in.mcap"
    with BagWriter(mcap_in) as bag_out:
        for topic, t, msgtype, data in bag_messages(CONFIG.parent / "bags" / "quarter_car_drive.mcap"):
            bag_out.add_topic(topic, msgtype)
            bag_out.write_raw(topic, data, t)
            if topic == "/odom" and t % 5 == 0:
                bag_out.write("/tf", "tf2_msgs/msg/TFMessage", {"transforms": []}, t)
    store, connections = get_typestore(Stores.ROS2_JAZZY), {}
    with Writer(tmp_path / "db3", version=9, storage_plugin=StoragePlugin.SQLITE3) as bag_out:
        for topic, t, msgtype, data in bag_messages(mcap_in):
            if topic not in connections:
                connections[topic] = bag_out.add_connection(topic, msgtype, typestore=store)
            bag_out.write(connections[topic], t, data)
    done = [subprocess.run([sys.executable, "-m", "mobman_ros.cli.process", str(path), "--model", str(QC), "-o",
                            str(tmp_path / f"{name}.mcap")], capture_output=True, text=True, timeout=300)
            for name, path in (("from_mcap", mcap_in), ("from_db3", tmp_path / "db3"))]
    assert all(d.returncode == 0 for d in done), [d.stderr for d in done]
    accounts = [[line for line in d.stdout.splitlines() if "s of bag in" not in line] for d in done]
    assert accounts[0] == accounts[1] and any("/tf" in line for line in accounts[1])  # every message's use
    one, two = bag_messages(tmp_path / "from_mcap.mcap"), bag_messages(tmp_path / "from_db3.mcap")
    assert [m[:3] for m in one] == [m[:3] for m in two] and sum(m[0] == "/tf" for m in two) > 10
    for a, b in zip(one, two):
        assert a[3] == b[3] if a[0] != "/diagnostics" else without_cost(a[3]) == without_cost(b[3])
    assert len(read_with_rosbags(tmp_path / "from_db3.mcap")["/tf"]) == sum(m[0] == "/tf" for m in two)


def test_unstamped_inputs_are_timed_by_their_receive_time_with_stamps_receive(tmp_path):
    """A driver that leaves its stamps zero: with the header stamps every joint state but the first is out of
    order (and counted so); with --stamps receive the log times stand in, and the outputs are those of the bag as
    it was stamped (its log times are its stamps), byte for byte."""
    source = CONFIG.parent / "bags" / "quarter_car_drive.mcap"
    unstamped = unstamped_copy(source, tmp_path / "unstamped.mcap")
    spec = load_model(QC)
    header = process_bag(unstamped, spec, tmp_path / "header.mcap", jobs=1)
    assert header.balanced() and header.used["/joint_states"] == 1
    assert header.rejected["/joint_states"] == {"stamp not after the previous one": header.read["/joint_states"] - 1}
    received = process_bag(unstamped, spec, tmp_path / "receive.mcap", jobs=2, stamp_source="receive")
    process_bag(source, spec, tmp_path / "stamped.mcap", jobs=2)
    one, two = bag_messages(tmp_path / "stamped.mcap"), bag_messages(tmp_path / "receive.mcap")
    assert received.used["/joint_states"] == received.read["/joint_states"] and len(two) > 1000
    assert [m[:3] for m in one] == [m[:3] for m in two]
    for a, b in zip(one, two):
        assert a[3] == b[3] if a[0] != "/diagnostics" else without_cost(a[3]) == without_cost(b[3])
    done = run_process(str(unstamped), "--model", str(QC), "-o", str(tmp_path / "cli.mcap"), "--stamps", "receive")
    assert done.returncode == 0 and "rejected" not in done.stdout.split("written:")[0].split("/joint_states")[1]
    with pytest.raises(ValueError, match="stamp_source"):
        process_bag(source, spec, tmp_path / "x.mcap", stamp_source="arrival")


def test_a_model_that_takes_the_robots_urdf_takes_it_from_the_bag(tmp_path, capsys):
    """A model file without urdf (the node takes the robot's from robot_description): mobman-process takes it from
    the bag's /robot_description, as the node takes it live, and gives the poses of the same model with its urdf;
    a bag without it is refused, saying what to record. The fleet's per-bag run does the same."""
    import yaml

    from mobman_ros.cli.process import main
    from mobman_ros.core.model.robot import load_any_model

    spec = load_any_model(CONFIG / "ur5e_husky.yaml")
    data = yaml.safe_load((CONFIG / "ur5e_husky.yaml").read_text())
    urdf = (CONFIG / data.pop("urdf")).read_text()
    (tmp_path / "no_urdf.yaml").write_text(yaml.safe_dump(data))
    times = np.arange(51) / 100.0
    positions = np.tile([0.0, -1.2, 1.6, -1.9, -1.57, 0.0], (times.size, 1))
    plain, described = tmp_path / "plain.mcap", tmp_path / "described.mcap"
    write_input_bag(plain, spec.joint_names, times, positions, np.full(times.size, 0.8))
    with BagReader(plain) as reader, BagWriter(described) as out:
        out.write("/robot_description", "std_msgs/msg/String", {"data": urdf}, EPOCH_NS - 1, qos="latched")
        for raw in reader.messages():
            out.add_topic(raw.topic, raw.msgtype)
            out.write_raw(raw.topic, raw.data, raw.log_time_ns)

    def poses(*args):
        """(exit code, stderr, the output's poses) of mobman-process ARGS (the output last)."""
        capsys.readouterr()
        code = main([*map(str, args), "--jobs", "1"])
        err = capsys.readouterr().err
        if code != 0:
            return code, err, []
        with BagReader(args[-1]) as reader:
            return code, err, [(raw.log_time_ns, bytes(raw.data)) for raw in reader.messages(["/tip_variance/pose"])]

    code, _, taken = poses(described, "--model", tmp_path / "no_urdf.yaml", "-o", tmp_path / "a.mcap")
    assert code == 0 and len(taken) == times.size
    assert taken == poses(plain, "--model", CONFIG / "ur5e_husky.yaml", "-o", tmp_path / "b.mcap")[2]
    code, err, _ = poses(plain, "--model", tmp_path / "no_urdf.yaml", "-o", tmp_path / "c.mcap")
    assert code == 4 and "has no urdf (it takes the robot's, robot_description) and the bag no /robot_description" \
        in err
    from mobman_ros.fleet.run import process_one  # (the fleet's per-bag run takes it the same way)

    row = process_one(str(described), str(tmp_path / "no_urdf.yaml"), None)["rows"][0]
    assert not row["error"] and row["estimates"] == times.size
    assert "the bag no /robot_description" in process_one(str(plain), str(tmp_path / "no_urdf.yaml"), None)[
        "rows"][0]["error"]
