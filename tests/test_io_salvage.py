"""Bags cut off or damaged: the salvage readers recover every complete message they can reach, skip (and
count) what cannot be decoded, keep only the chosen topic's payloads, and end in a ValidationError that
names the file when nothing is left, never in a traceback from rosbags."""

from __future__ import annotations

import sqlite3
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from _logs import Msgs, write_ros2_bag

from hybridtraj import ValidationError, load_track


@pytest.fixture(scope="module")
def msgs():
    pytest.importorskip("rosbags")
    return Msgs()


def _read(path, **kw):
    """The track and the warnings' messages."""
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        tr = load_track(path, **kw)
    return tr, [str(w.message) for w in record]


def _poses(msgs, n, frame="map", seed=0):
    pos = np.cumsum(np.random.default_rng(seed).normal(scale=0.1, size=(n, 3)), axis=0)
    return [(10**9 + i * 10**7, msgs.pose_stamped(10**9 + i * 10**7, pos[i], frame)) for i in range(n)]


def _storage(bag: Path, suffix: str) -> Path:
    (f,) = bag.glob(f"*{suffix}")
    return f


# ----------------------------------------------------------------------------------------------- sqlite3
def test_cut_sqlite3_bag_with_a_three_level_tree_keeps_its_orphaned_leaves(tmp_path, msgs):
    n_msgs = 2000  # 1 kB frame ids: three rows a page, so the messages table's tree is three levels deep
    bag = write_ros2_bag(
        tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, n_msgs, "m" * 1000))]
    )
    whole = load_track(bag)
    f = _storage(bag, ".db3")
    with sqlite3.connect(f) as con:
        (root,) = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'messages'").fetchone()
    data = f.read_bytes()
    (page,) = struct.unpack_from(">H", data, 16)
    children = [struct.unpack_from(">I", data, (root - 1) * page + 8)[0]]  # the root's right-most child
    # the premise: the root and its children are interior pages, written after the leaves they point to
    assert data[(root - 1) * page] == 0x05 and data[(children[0] - 1) * page] == 0x05
    assert children[0] > len(data) // page // 2
    f.write_bytes(data[: len(data) // 2])  # cuts off the interior pages: a query through the tree finds nothing
    tr, said = _read(bag)
    assert any("is truncated" in m and "complete messages of /pose from the pages of its sqlite3" in m for m in said)
    assert 0.45 * n_msgs <= len(tr) < 0.5 * n_msgs  # every whole leaf page before the cut
    np.testing.assert_array_equal(tr.times, whole.times[: len(tr)])  # a prefix of the recording, in order
    np.testing.assert_array_equal(tr.positions, whole.positions[: len(tr)])


def test_salvage_keeps_only_the_payloads_of_the_topics_asked_for(tmp_path, msgs):
    from hybridtraj.io._mcap_salvage import salvage_mcap
    from hybridtraj.io._sqlite_salvage import salvage_sqlite

    chat = [(10**9 + i * 10**7 + 1, msgs.T["std_msgs/msg/String"](data="x" * 5000)) for i in range(300)]
    topics = [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 300)), ("/chat", "std_msgs/msg/String", chat)]
    for storage, suffix, salvage in (("sqlite3", ".db3", salvage_sqlite), ("mcap", ".mcap", salvage_mcap)):
        f = _storage(write_ros2_bag(tmp_path / storage, storage, topics), suffix)
        f.write_bytes(f.read_bytes()[: f.stat().st_size * 3 // 4])
        got = salvage(f, lambda name, typ: name == "/pose")
        listed = got.topics if storage == "sqlite3" else got.channels
        ids = {name: cid for cid, (name, _) in listed.items()}
        assert got.truncated and got.counts[ids["/chat"]] > 100 and got.counts[ids["/pose"]] > 100  # both counted
        assert {c for c, _, _ in got.messages} == {ids["/pose"]}  # the 5 kB strings are not kept
        assert len(got.messages) == got.counts[ids["/pose"]]
        tr, said = _read(f.parent, topic="/pose")
        assert len(tr) == got.counts[ids["/pose"]] and any("is truncated" in m for m in said)


def test_cut_bag_recorded_with_compression_mode_message(tmp_path, msgs):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    for storage, plugin, suffix in (("sqlite3", StoragePlugin.SQLITE3, ".db3"), ("mcap", StoragePlugin.MCAP, ".mcap")):
        bag = tmp_path / storage
        writer = Writer(bag, version=9, storage_plugin=plugin)
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)  # each message a zstd frame
        with writer:
            conn = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=msgs.ts)
            for recv, m in _poses(msgs, 2000):
                writer.write(conn, recv, msgs.ts.serialize_cdr(m, "geometry_msgs/msg/PoseStamped"))
        whole = load_track(bag)
        f = _storage(bag, suffix)
        f.write_bytes(f.read_bytes()[: f.stat().st_size * 6 // 10])
        tr, said = _read(bag)
        assert any("is truncated" in m and "complete messages of /pose" in m for m in said), said
        assert not any("cannot be decoded" in m for m in said)
        assert 0.4 * len(whole) < len(tr) < len(whole)
        np.testing.assert_array_equal(tr.positions, whole.positions[: len(tr)])


def test_a_whole_db3_of_compressed_messages_given_alone_is_not_called_damaged(tmp_path, msgs):
    """Opened as a file, without its metadata.yaml, rosbags cannot decode per-message compression; the
    salvage reads every message, and the warning said the file could not be read, as of a damaged one."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    bag = tmp_path / "bag"
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=msgs.ts)
        for recv, m in _poses(msgs, 40):
            writer.write(conn, recv, msgs.ts.serialize_cdr(m, "geometry_msgs/msg/PoseStamped"))
    whole = load_track(bag)
    tr, said = _read(_storage(bag, ".db3"))
    np.testing.assert_array_equal(tr.positions, whole.positions)
    assert len(said) == 1 and "holds zstd-compressed messages, which rosbags reads only with the bag's" in said[0]
    assert "nothing was found damaged; give the bag's directory" in said[0]


def test_sqlite3_bag_whose_pages_sqlite_refuses_is_read_from_its_leaves(tmp_path, msgs):
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 100))])
    whole = load_track(bag)
    f = _storage(bag, ".db3")
    data = bytearray(f.read_bytes())
    with sqlite3.connect(f) as con:
        (root,) = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'messages'").fetchone()
    (page,) = struct.unpack_from(">H", data, 16)
    data[(root - 1) * page] = 0x42  # the messages table's root page: not a b-tree page any more
    f.write_bytes(bytes(data))
    tr, said = _read(bag)
    assert any("cannot be read by rosbags (rosbags: " in m and "read the 100 complete messages" in m for m in said)
    np.testing.assert_array_equal(tr.positions, whole.positions)


# -------------------------------------------------------------------------------------------------- MCAP
def test_mcap_of_only_its_magic_bytes_is_a_clear_error(tmp_path):
    pytest.importorskip("rosbags")
    f = tmp_path / "x.mcap"
    f.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(ValidationError, match=r"x.mcap: rosbags cannot read this ROS 2 bag \(.*\) and no message"):
        load_track(f)


def test_mcap_whose_damaged_length_breaks_rosbags_is_a_clear_error(tmp_path, msgs):
    bag = write_ros2_bag(tmp_path / "b", "mcap", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 50))])
    f = _storage(bag, ".mcap")
    data = bytearray(f.read_bytes())
    chunk = data.index(b"\x06", 8)  # records: opcode (u8), length (u64), content; the header comes first
    assert chunk == 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    (n,) = struct.unpack_from("<I", data, chunk + 9 + 28)  # start, end, size, crc, then the compression's name
    pos = chunk + 9 + 28 + 4 + n + 8  # the chunk's records
    while data[pos] != 0x05:  # to the first message
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    data[pos + 1 : pos + 9] = b"\xff" * 8  # its length: more than any index
    f.write_bytes(bytes(data))
    with pytest.raises(
        ValidationError, match=r"b: rosbags cannot read this ROS 2 bag \(OverflowError: .*\) and no mes"
    ):
        load_track(bag)


def test_messages_without_the_fields_of_their_declared_type_are_a_clear_error():
    from types import SimpleNamespace

    from hybridtraj.io.rosbag import _collect

    header = SimpleNamespace(stamq=SimpleNamespace(sec=1, nanosec=0), frame_id="map")  # a damaged definition's
    with pytest.raises(ValidationError, match=r"b.mcap, topic /pose: the messages do not have the fields of geometry"):
        _collect(
            [(SimpleNamespace(header=header), 0)], "geometry_msgs/msg/PoseStamped", None, "b", "b.mcap, topic /pose"
        )


# ------------------------------------------------------------------------------------------------- ROS 1
def _ros1_bag(path: Path, msgs, n: int) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        conn = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for recv, m in _poses(msgs, n):
            raw = store.serialize_ros1(
                store.types["geometry_msgs/msg/PoseStamped"](
                    header=store.types["std_msgs/msg/Header"](seq=0, stamp=m.header.stamp, frame_id="map"), pose=m.pose
                ),
                "geometry_msgs/msg/PoseStamped",
            )
            writer.write(conn, recv, raw)
    return path


@pytest.mark.parametrize("name", ["X.BAG", "rec.bag.active"])
def test_ros1_bag_under_another_suffix_is_read(tmp_path, msgs, name):
    whole = load_track(_ros1_bag(tmp_path / "a.bag", msgs, 50))
    other = tmp_path / name
    other.write_bytes((tmp_path / "a.bag").read_bytes())
    tr, said = _read(other)
    assert said == [] and tr.name == name.split(".")[0]
    np.testing.assert_array_equal(tr.positions, whole.positions)
    data = other.read_bytes()
    other.write_bytes(data[: len(data) * 2 // 3])  # what `rosbag record` leaves when it is cut off: no index
    tr, said = _read(other)
    assert any(f"{name} is truncated" in m and "record by record" in m for m in said), said
    np.testing.assert_array_equal(tr.positions, whole.positions[: len(tr)])


@pytest.mark.shared
@pytest.mark.parametrize(
    ("flips", "raised", "n_read", "n_skipped"),
    [
        ({9879: 13}, "AssertionError", 12765, 0),  # an index entry's time no longer its record's
        ({4836: 222, 6123: 58, 7319: 229}, "KeyError", 12764, 0),  # a record's connection id
        ({6056: 204, 9608: 96}, "Invalid string length", 6710, 1),  # a message's frame_id length
        ({9879: 13, 4337: ord("&")}, "AssertionError", 12765, 0),  # and the chunk's message definition
    ],
)
def test_ros1_bag_whose_records_break_rosbags_is_read_record_by_record(
    shared_dir, tmp_path, flips, raised, n_read, n_skipped
):
    src = shared_dir / "data" / "logs" / "ROS_example.bag"
    if not src.is_file():
        pytest.skip("ROS_example.bag is not in ../shared")
    whole = load_track(src, "groundtruth")
    data = bytearray(src.read_bytes())
    for at, value in flips.items():
        data[at] = value
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    tr, said = _read(bad, topic="groundtruth")
    (what,) = [m for m in said if "bad.bag cannot be read through its index" in m]
    assert f"(rosbags: {raised}" in what and f"read the {n_read} complete messages of groundtruth" in what
    assert ("skipped 1 that cannot be decoded" in what) == (n_skipped == 1)
    assert len(tr) >= n_read - n_skipped - 1  # less at most a repeated stamp
    common, a, b = np.intersect1d(whole.times, tr.times, return_indices=True)
    assert common.shape[0] == len(tr)  # every sample read is one of the whole bag's
    np.testing.assert_array_equal(whole.positions[a], tr.positions[b])


def _damage_root(f: Path) -> int:
    """Make the messages table's root page unreadable (so that rosbags fails and the salvage reads the bag);
    returns the page size."""
    with sqlite3.connect(f) as con:
        (root,) = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'messages'").fetchone()
    data = bytearray(f.read_bytes())
    (page,) = struct.unpack_from(">H", data, 16)
    data[(root - 1) * page] = 0x42
    f.write_bytes(bytes(data))
    return page


def test_a_damaged_cell_costs_its_row_alone_and_is_counted(tmp_path, msgs):
    """One cell of a messages leaf page with a reserved serial type: its page's 40-odd rows were all dropped,
    and the warning did not say so."""
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 3000))])
    f = _storage(bag, ".db3")
    with sqlite3.connect(f) as con:
        try:
            (leaf, cells) = con.execute(
                "SELECT pageno, ncell FROM dbstat WHERE name = 'messages' AND pagetype = 'leaf' LIMIT 1 OFFSET 20"
            ).fetchone()
        except sqlite3.OperationalError:
            pytest.skip("this sqlite3 has no dbstat table")
    page = _damage_root(f)
    data = bytearray(f.read_bytes())
    cell = (leaf - 1) * page + struct.unpack_from(">H", data, (leaf - 1) * page + 8)[0]  # the page's first cell
    data[cell + 4] = 10  # size (1 byte), rowid (2), header size (1), then the id column's serial type: reserved
    f.write_bytes(bytes(data))
    assert cells > 10
    tr, said = _read(bag)
    assert len(tr) == 2999
    assert any("(1 damaged rows of its messages table, of topics unknown, were left out)" in m for m in said), said


def test_rows_deleted_from_a_bag_stay_deleted(tmp_path, msgs):
    """Rows deleted without secure_delete stay on the pages SQLite freed: the salvage read them back (19,878
    of 20,000 where 10,000 remained); it now skips the freelist's pages."""
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 8000))])
    f = _storage(bag, ".db3")
    con = sqlite3.connect(f, isolation_level=None)
    con.execute("PRAGMA secure_delete=OFF")
    con.execute("DELETE FROM messages WHERE id > 2000 AND id <= 6000")
    con.close()
    whole = load_track(bag)
    assert len(whole) == 4000
    _damage_root(f)
    tr, said = _read(bag)
    assert any("cannot be read by rosbags" in m for m in said)
    np.testing.assert_array_equal(tr.times, whole.times)


def test_a_write_ahead_log_that_holds_data_is_named(tmp_path, msgs):
    bag = write_ros2_bag(tmp_path / "bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 50))])
    f = _storage(bag, ".db3")
    _, said = _read(bag)
    assert not any("write-ahead log" in m for m in said)
    f.with_name(f.name + "-wal").write_bytes(b"\0" * 4096)  # what an abrupt stop of a WAL-mode recording leaves
    _, said = _read(bag)
    assert any("its write-ahead log" in m and "are not read" in m for m in said), said


def test_an_mcap_record_shorter_than_its_fields_ends_the_salvage_cleanly(tmp_path, msgs):
    """A message record whose length is 12 bytes (its fixed fields take 22): a BufferError traceback (a
    struct.error under it) from the memory map the salvage reads."""
    from hybridtraj.io._mcap_salvage import salvage_mcap

    bag = write_ros2_bag(tmp_path / "bag", "mcap", [("/pose", "geometry_msgs/msg/PoseStamped", _poses(msgs, 50))])
    f = _storage(bag, ".mcap")
    data = bytearray(f.read_bytes())
    chunk = data.index(b"\x06", 8)
    (n,) = struct.unpack_from("<I", data, chunk + 9 + 28)
    pos = chunk + 9 + 28 + 4 + n + 8
    while data[pos] != 0x05:
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    old = struct.unpack_from("<Q", data, pos + 1)[0]
    data[pos + 1 : pos + 9] = struct.pack("<Q", 12)
    data[pos + 21] = 0x00
    data[pos + 22 : pos + 30] = struct.pack("<Q", old - 21)
    f.write_bytes(bytes(data))
    assert salvage_mcap(f).truncated
    with pytest.raises(ValidationError, match="no message is recoverable"):
        load_track(bag)


def test_only_errors_raised_in_rosbags_count_as_rosbags_errors(tmp_path):
    """The test looked for a directory named "rosbags" anywhere in a frame's path: installed under such a
    directory, every error of hybridtraj's own would have been taken for one of rosbags'."""
    import importlib.util

    pytest.importorskip("rosbags")
    from rosbags.typesys import get_types_from_msg

    from hybridtraj.io.rosbag import _inside_rosbags

    mod = tmp_path / "rosbags" / "elsewhere.py"
    mod.parent.mkdir()
    mod.write_text("def boom():\n    raise KeyError('not rosbags')\n")
    spec = importlib.util.spec_from_file_location("elsewhere", mod)
    elsewhere = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(elsewhere)
    with pytest.raises(KeyError) as mine:
        elsewhere.boom()
    assert not _inside_rosbags(mine.value)
    with pytest.raises(Exception) as theirs:  # noqa: PT011 - whatever rosbags raises
        get_types_from_msg("int32 x\n!!bad", "a/msg/B")
    assert _inside_rosbags(theirs.value)
