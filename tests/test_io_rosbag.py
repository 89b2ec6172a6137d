"""ROS bag reader: the ROS 1 bag of ../shared and ROS 2 bags (sqlite3, MCAP) written here, each compared
with what rosbags' AnyReader returns for the same file."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from _logs import Msgs, write_ros2_bag

from hybridtraj import ValidationError, load_track
from hybridtraj.io import read_rosbag

rosbags = pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader  # noqa: E402

STORAGES = ("sqlite3", "mcap")
N = 30
SEC0 = 1_700_000_000
# write order of the samples: 7 and 8 swapped, 12 and 20 published twice (the repeat at a different place)
ORDER = [*range(7), 8, 7, *range(9, 13), 12, *range(13, 21), 20, *range(21, N)]

EXTRACT = {
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose.position,
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: m.pose.pose.position,
    "nav_msgs/msg/Odometry": lambda m: m.pose.pose.position,
    "geometry_msgs/msg/PoseArray": lambda m: m.poses[1].position,
}


@pytest.fixture(scope="module")
def msgs() -> Msgs:
    return Msgs()


@pytest.fixture(scope="module")
def ros1_bag(shared_dir: Path) -> Path:
    path = shared_dir / "data" / "logs" / "ROS_example.bag"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


def _stamp_ns(i: int) -> int:
    return (SEC0 + i // 20) * 10**9 + (i % 20) * 50_000_000 + 123


def _samples(seed: int = 0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(scale=0.1, size=(N, 3)), axis=0) + [1000.0, -2000.0, 30.0], rng.normal(size=(N, 3))


def _messages(msgs: Msgs, msgtype: str, pos, vel, child: str = "odom"):
    """(receive time, message) in write order; the repeats of a sample carry a different position."""
    out = []
    seen = set()
    for k, i in enumerate(ORDER):
        p = pos[i] + (5.0 if i in seen else 0.0)
        seen.add(i)
        ns = _stamp_ns(i)
        if msgtype == "geometry_msgs/msg/PoseStamped":
            m = msgs.pose_stamped(ns, p)
        elif msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
            m = msgs.pose_cov(ns, p)
        elif msgtype == "nav_msgs/msg/Odometry":
            m = msgs.odometry(ns, p, vel[i], child=child)
        else:
            m = msgs.pose_array(ns, [p + 100.0, p, p - 100.0])
        out.append((10**9 + k * 10**7, m))
    return out


def _from_anyreader(path: Path, topic: str, extract=EXTRACT["geometry_msgs/msg/PoseStamped"]):
    """Header stamps (s) and positions of a topic in message order, straight from rosbags."""
    t, p = [], []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for c, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, c.msgtype)
            t.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
            q = extract(m)
            p.append((q.x, q.y, q.z))
    return np.array(t), np.array(p)


def _sorted_first(t, p):
    """Sorted unique times, each with the first sample (in message order) of that time."""
    _, first = np.unique(t, return_index=True)
    return t[first], p[first]


# ------------------------------------------------------------------------------------- ROS 2 round trips
@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("msgtype", list(EXTRACT))
def test_ros2_round_trip_equals_rosbags(tmp_path, msgs, storage, msgtype):
    pos, vel = _samples()
    bag = write_ros2_bag(tmp_path / "bag", storage, [("/target", msgtype, _messages(msgs, msgtype, pos, vel))])
    index = 1 if msgtype == "geometry_msgs/msg/PoseArray" else None
    with pytest.warns(UserWarning, match=r"1 of 32 samples was out of time order.*dropped 2 of 32 samples that"):
        tr = load_track(bag, index=index)
    t_raw, p_raw = _from_anyreader(bag, "/target", EXTRACT[msgtype])
    t_exp, p_exp = _sorted_first(t_raw, p_raw)
    np.testing.assert_array_equal(tr.times, t_exp)
    np.testing.assert_array_equal(tr.positions, p_exp)
    # and the samples are the ones written, the first of each repeated pair
    np.testing.assert_array_equal(tr.positions, pos)
    np.testing.assert_allclose(tr.times, [_stamp_ns(i) * 1e-9 for i in range(N)], rtol=0, atol=1e-6)
    assert tr.frame == ("odom" if msgtype == "nav_msgs/msg/Odometry" else "map") and tr.name == "bag"
    if msgtype == "nav_msgs/msg/Odometry":
        np.testing.assert_array_equal(tr.velocities, vel)
    else:
        assert tr.velocities is None
    # the storage file itself reads the same
    (storage_file,) = [f for f in bag.iterdir() if f.suffix in (".db3", ".mcap")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        np.testing.assert_array_equal(load_track(storage_file, index=index).positions, tr.positions)


def test_odometry_twist_in_child_frame_gives_no_velocities(tmp_path, msgs):
    pos, vel = _samples()
    msgtype = "nav_msgs/msg/Odometry"
    bag = write_ros2_bag(
        tmp_path / "bag", "mcap", [("/odom", msgtype, _messages(msgs, msgtype, pos, vel, child="base_link"))]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = read_rosbag(bag)
    assert tr.velocities is None and tr.frame == "odom"


def test_pose_array_index_selects_a_target(tmp_path, msgs):
    pos, _ = _samples()
    messages = [
        (10**9 + i * 10**7, msgs.pose_array(_stamp_ns(i), [pos[i] + 100.0 * k for k in range(3)])) for i in range(N)
    ]
    messages[4] = (messages[4][0], msgs.pose_array(_stamp_ns(4), [pos[4]]))  # only target 0 seen
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/targets", "geometry_msgs/msg/PoseArray", messages)])
    for k in range(3):
        if k == 0:
            tr = read_rosbag(bag, "/targets", index=k)
            assert len(tr) == N
        else:
            with pytest.warns(UserWarning, match=f"skipped 1 of {N} messages with no pose at index {k}"):
                tr = read_rosbag(bag, "/targets", index=k)
            assert len(tr) == N - 1
        expect = np.delete(pos, 4, axis=0) + 100.0 * k if k else pos
        np.testing.assert_array_equal(tr.positions, expect)
    with pytest.raises(ValidationError, match=r"index must choose a target of bag.*hold 1 to 3 poses; pass index=0..2"):
        read_rosbag(bag)
    with pytest.raises(ValidationError, match=r"hold 1 to 3 poses; got index=7, past all of them \(pass index=0..2\)"):
        read_rosbag(bag, index=7)


def test_pose_arrays_without_a_pose_say_so_with_or_without_an_index(tmp_path, msgs):
    messages = [(10**9 + i * 10**7, msgs.pose_array(_stamp_ns(i), [])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/t", "geometry_msgs/msg/PoseArray", messages)])
    for index in (None, 0):  # index=0 said "hold 0 to 0 poses; got index=0, past all of them (pass index=0..0)"
        with pytest.raises(ValidationError, match="a track needs at least 1 valid sample; no PoseArray holds a pose"):
            read_rosbag(bag, index=index)


def test_pose_array_with_one_pose_needs_no_index(tmp_path, msgs):
    pos, _ = _samples()
    messages = [(10**9 + i * 10**7, msgs.pose_array(_stamp_ns(i), [pos[i]])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/t", "geometry_msgs/msg/PoseArray", messages)])
    np.testing.assert_array_equal(read_rosbag(bag).positions, pos)


def _two_topic_bag(tmp_path: Path, msgs: Msgs) -> Path:
    pos, _ = _samples()
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(_stamp_ns(i), pos[i])) for i in range(N)]
    strings = [(10**9, msgs.T["std_msgs/msg/String"](data="hello"))]
    return write_ros2_bag(
        tmp_path / "bag",
        "mcap",
        [("/pose", "geometry_msgs/msg/PoseStamped", poses), ("/chat", "std_msgs/msg/String", strings)],
    )


def test_unknown_topic_lists_topics_with_types(tmp_path, msgs):
    bag = _two_topic_bag(tmp_path, msgs)
    with pytest.raises(
        ValidationError,
        match=r"topic must be a topic of bag; got '/gps'; topics present: /chat \(std_msgs/msg/String, 1 messages\), "
        r"/pose \(geometry_msgs/msg/PoseStamped, 30 messages\)",
    ):
        load_track(bag, "/gps")
    with pytest.raises(ValidationError, match=r"topic '/chat' of bag holds std_msgs/msg/String; a track needs one of"):
        load_track(bag, "/chat")
    # the only pose topic is the default, and the leading slash may be left out
    np.testing.assert_array_equal(load_track(bag).positions, load_track(bag, "pose").positions)
    with pytest.raises(ValidationError, match="index selects a pose of a geometry_msgs/msg/PoseArray topic"):
        load_track(bag, index=0)
    with pytest.raises(TypeError, match="topic must be a string or None; got int 3"):
        read_rosbag(bag, 3)  # type: ignore[arg-type]


def test_mixed_frames_and_zero_stamps(tmp_path, msgs):
    pos, _ = _samples()
    mixed = [(10**9 + i * 10**7, msgs.pose_stamped(_stamp_ns(i), pos[i], "map" if i < 5 else "odom")) for i in range(N)]
    zero = [(10**9 + i * 10**7, msgs.pose_stamped(0, pos[i])) for i in range(N)]
    bag = write_ros2_bag(
        tmp_path / "bag",
        "sqlite3",
        [("/mixed", "geometry_msgs/msg/PoseStamped", mixed), ("/zero", "geometry_msgs/msg/PoseStamped", zero)],
    )
    with pytest.raises(ValidationError, match="header.frame_id must be one frame for one track; got map, odom"):
        read_rosbag(bag, "/mixed")
    with pytest.warns(UserWarning, match="every header stamp is zero; using the bag's receive times"):
        tr = read_rosbag(bag, "/zero")
    np.testing.assert_allclose(tr.times, 1.0 + 0.01 * np.arange(N), rtol=0, atol=1e-12)


@pytest.mark.parametrize("keep", [0.3, 0.5, 2 / 3, 0.9])
def test_truncated_sqlite3_bag_reads_what_remains(tmp_path, msgs, keep):
    n_msgs = 2000  # the messages table spans many pages (the first seven hold the bag's schema)
    rng = np.random.default_rng(1)
    pos = np.cumsum(rng.normal(scale=0.1, size=(n_msgs, 3)), axis=0)
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(10**9 + i * 10**7, pos[i])) for i in range(n_msgs)]
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    full = load_track(bag)
    (storage_file,) = [f for f in bag.iterdir() if f.suffix == ".db3"]
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[: int(len(data) * keep)])
    with pytest.warns(UserWarning, match=r"is truncated .*read the \d+ complete messages of /pose from the pages"):
        tr = load_track(bag)
    n = len(tr)
    assert 0.5 * keep * n_msgs <= n < n_msgs  # most of what was kept, never more than was written
    np.testing.assert_array_equal(tr.times, full.times[:n])  # a prefix of the whole bag, exactly
    np.testing.assert_array_equal(tr.positions, full.positions[:n])
    assert storage_file.stat().st_size == int(len(data) * keep)  # the file itself is left alone


def test_sqlite3_bag_cut_inside_its_header_is_a_clear_error(tmp_path, msgs):
    pos, _ = _samples()
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(_stamp_ns(i), pos[i])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    (storage_file,) = [f for f in bag.iterdir() if f.suffix == ".db3"]
    storage_file.write_bytes(storage_file.read_bytes()[:300])
    with pytest.raises(
        ValidationError, match=r"rosbags cannot read this ROS 2 bag \(.*\) and no message is recoverable"
    ):
        load_track(bag)


@pytest.mark.parametrize("keep", [0.3, 0.5, 2 / 3, 0.9])
def test_truncated_mcap_bag_reads_what_is_complete(tmp_path, msgs, keep):
    pos, _ = _samples()
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(10**9 + i * 10**7, pos[i])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    full = load_track(bag)
    (storage_file,) = [f for f in bag.iterdir() if f.suffix == ".mcap"]
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[: int(len(data) * keep)])
    with pytest.warns(UserWarning, match=r"is truncated .*read the \d+ complete messages of /pose record by record"):
        tr = load_track(bag)
    n = len(tr)
    assert 1 <= n <= len(full)
    np.testing.assert_array_equal(tr.times, full.times[:n])  # a prefix of the whole bag, exactly
    np.testing.assert_array_equal(tr.positions, full.positions[:n])


def test_mcap_cut_inside_the_first_record_is_a_clear_error(tmp_path, msgs):
    pos, _ = _samples()
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(10**9 + i * 10**7, pos[i])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    (storage_file,) = [f for f in bag.iterdir() if f.suffix == ".mcap"]
    storage_file.write_bytes(storage_file.read_bytes()[:40])
    with pytest.raises(ValidationError, match="no message is recoverable"):
        load_track(bag)


def test_directory_dispatch(tmp_path, msgs):
    pos, _ = _samples()
    poses = [(10**9 + i * 10**7, msgs.pose_stamped(_stamp_ns(i), pos[i])) for i in range(N)]
    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    (bag / "metadata.yaml").unlink()  # a folder with one storage file is enough
    np.testing.assert_array_equal(load_track(bag).positions, pos)
    (storage_file,) = list(bag.iterdir())
    shutil.copy(storage_file, bag / "other.mcap")
    with pytest.raises(
        ValidationError, match=f"hold exactly one .db3 or .mcap file; it holds {storage_file.name}, other"
    ):
        load_track(bag)
    with pytest.raises(FileNotFoundError, match="path must name an existing bag"):
        read_rosbag(tmp_path / "nothing")
    with pytest.raises(ValidationError, match="index must be an integer >= 0; got -1"):
        read_rosbag(bag / "other.mcap", index=-1)


# -------------------------------------------------------------------------------------------- ROS 1 bag
@pytest.mark.shared
@pytest.mark.parametrize(("topic", "count"), [("groundtruth", 12765), ("ORB-SLAM", 8362), ("S-PTAM", 5439)])
def test_ros1_bag_equals_rosbags(ros1_bag, topic, count):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean bag reads without a warning
        tr = load_track(ros1_bag, topic)
    t_raw, p_raw = _from_anyreader(ros1_bag, topic)
    assert len(tr) == count == t_raw.shape[0]
    np.testing.assert_array_equal(tr.times, t_raw)
    np.testing.assert_array_equal(tr.positions, p_raw)
    assert tr.frame == topic and tr.velocities is None and tr.name == "ROS_example"


@pytest.mark.shared
def test_ros1_bag_topic_errors(ros1_bag):
    with pytest.raises(
        ValidationError,
        match=r"got None and it has several; pass topic=... \(--topic on the command line\); topics present: "
        r"ORB-SLAM \(geometry_msgs/msg/PoseStamped, "
        r"8362 messages\), S-PTAM .*groundtruth \(geometry_msgs/msg/PoseStamped, 12765 messages\)",
    ):
        load_track(ros1_bag)
    with pytest.raises(ValidationError, match=r"got '/vicon'; topics present: ORB-SLAM"):
        load_track(ros1_bag, "/vicon")


@pytest.mark.shared
def test_truncated_ros1_bag_reads_the_complete_messages(ros1_bag, tmp_path):
    data = ros1_bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 10])
    with pytest.warns(UserWarning, match=r"cut.bag is truncated \(rosbags: .*\); read the \d+ complete messages of"):
        tr = load_track(cut, "groundtruth")
    t_raw, p_raw = _from_anyreader(ros1_bag, "groundtruth")
    assert 1000 < len(tr) < t_raw.shape[0]
    np.testing.assert_array_equal(tr.times, t_raw[: len(tr)])
    np.testing.assert_array_equal(tr.positions, p_raw[: len(tr)])
    with pytest.raises(ValidationError, match=r"got 'nope'; topics present: groundtruth"):
        load_track(cut, "nope")
    cut.write_bytes(data[:100])
    with pytest.raises(ValidationError, match="cannot read this ROS 1 bag .* and no message is recoverable"):
        load_track(cut, "groundtruth")
