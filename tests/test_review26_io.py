"""Review of the log readers (hybridtraj.io): header variants of CSV and EuRoC files, the C fast path that
reads a well-formed text file (its tracks equal the row-by-row path's), ROS 2 bag paths (a directory
without metadata.yaml, metadata.yaml itself), the choice of a bag's pose topic, TransformStamped and
PointStamped topics, what a binary file of another format's magic is told, and the real logs and flights
of ../shared read in seconds and metres as their manifests say."""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from _logs import Msgs, read_with_warnings, typestore, write_file, write_ros2_bag
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridtraj import ValidationError, load_track
from hybridtraj.io import csv as csv_module
from hybridtraj.io import detect_format, read_csv, read_euroc, read_rosbag, read_tum
from hybridtraj.io import tum as tum_module

BASE_NS = 1_700_000_000 * 10**9


_read = read_with_warnings
_write = write_file


ROWS = "0,1,2,3\n0.1,2,3,4\n0.2,3,4,5\n"


# ------------------------------------------------------------------------------------------ CSV headers
@pytest.mark.parametrize(
    "content",
    [
        "# t,x,y,z\n" + ROWS,  # numpy.savetxt(..., header="t,x,y,z") writes its header as a comment
        "#t,x,y,z\n" + ROWS,
        "# written by a logger\n# rate 10 Hz\nt,x,y,z\n" + ROWS,  # comments before the header
        "# columns: t x y z\nt,x,y,z\n" + ROWS,  # a comment that names the columns, then the header itself
        "\n\n  \nt,x,y,z\n" + ROWS,  # blank lines before the header (EuRoC's detection allows them too)
        "t,x,y,z\n# first segment\n" + ROWS + "# end of log\n",  # comment lines among the rows, and last
        '"t","x","y","z"\n' + ROWS,  # quoted names
        '"","t","x","y","z"\n' + "".join(f'"{k + 1}",{row}\n' for k, row in enumerate(ROWS.split())),  # R's write.csv
        '"t","x","y","z"\n' + "".join(",".join(f'"{v}"' for v in row.split(",")) + "\n" for row in ROWS.split()),
    ],
)
def test_csv_header_variants_read_alike_and_without_warnings(tmp_path, content):
    tr, said = _read(_write(tmp_path, "a.csv", content))
    assert said == []  # (a trailing comment row is no row cut off while written)
    np.testing.assert_array_equal(tr.times, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3], [2, 3, 4], [3, 4, 5]])


def test_numpy_savetxt_output_reads_back(tmp_path):
    t = np.arange(5) * 0.1
    p = np.column_stack([t, 2 * t, -t])
    path = tmp_path / "s.csv"
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z")
    assert path.read_text().startswith("# t,x,y,z\n")
    tr = read_csv(path)
    np.testing.assert_array_equal(tr.times, t)
    np.testing.assert_array_equal(tr.positions, p)


@pytest.mark.parametrize(
    "content, match",
    [
        (
            "0.0 1 2 3 0 0 0 1\n0.1 2 3 4 0 0 0 1\n",
            r"missing t, x, y, z \(header is '0.0 1 2 3 0 0 0 1'; it has no comma.*; it holds numbers, not column "
            r"names: the file has no header row \(a TUM trajectory, t x y z qx qy qz qw\? name it .txt\)",
        ),
        ("0,1,2,3\n0.1,2,3,4\n", r"it holds numbers, not column names: the file has no header row; pass time_column"),
        ("# nothing here\n\n", r"a CSV track needs a header row naming t, x, y, z; the file is empty but for comments"),
    ],
)
def test_csv_without_a_header_row_says_so(tmp_path, content, match):
    with pytest.raises(ValidationError, match=match):
        load_track(_write(tmp_path, "a.csv", content))


def test_csv_empty_file_names_the_columns_asked_for(tmp_path):
    with pytest.raises(ValidationError, match=r"needs a header row naming time, e, n, u; the file is empty$"):
        read_csv(_write(tmp_path, "a.csv", ""), time_column="time", position_columns=("e", "n", "u"))


def test_a_commented_header_counts_only_when_the_first_line_is_none(tmp_path):
    # the line that is no comment is the header when it names the columns, whatever a comment before it says
    tr, _ = _read(_write(tmp_path, "a.csv", "# t,z,y,x\nt,x,y,z\n0,1,2,3\n"))
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3]])
    # and a comment row with a '#' inside a row is still a fault, not a comment
    with pytest.raises(ValidationError, match=r"column 'z' must hold numbers"):
        read_csv(_write(tmp_path, "b.csv", "t,x,y,z\n0,1,2,3 # note\n0.1,2,3,4\n"))


def test_a_row_whose_unread_first_column_starts_with_a_hash_is_a_row_not_a_comment(tmp_path):
    tr, said = _read(_write(tmp_path, "a.csv", "id,t,x,y,z\n#1,0,1,2,3\n# a comment\n#2,0.1,2,3,4\n"))
    assert said == []
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3], [2, 3, 4]])


# ---------------------------------------------------------------------------------------------- EuRoC
@pytest.mark.parametrize("head_end", ["", ","])
@pytest.mark.parametrize("row_end", ["", ","])
def test_euroc_separator_after_the_last_name_or_value(tmp_path, head_end, row_end):
    head = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]" + head_end + "\n"
    rows = "".join(f"{1403636580838555648 + k * 5_000_000},{k},{2 * k},{3 * k}{row_end}\n" for k in range(3))
    tr, said = _read(_write(tmp_path, "data.csv", head + rows))
    assert said == []
    np.testing.assert_array_equal(tr.positions[:, 1], [0, 2, 4])


# ----------------------------------------------------------------------- the fast path equals the careful
_floats = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
_formats = st.sampled_from(["{!r}", "{:.6f}", "{:.3e}", "{:g}", "{:.17g}"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(st.tuples(_floats, _floats, _floats), min_size=1, max_size=30),
    _formats,
    st.sampled_from([",", " ", "\t", ", "]),
    st.sampled_from(["\n", "\r\n"]),
)
def test_csv_fast_path_equals_the_row_by_row_path(tmp_path, xyz, fmt, sep, end):
    # the same numbers with a text column the reader does not use, which only the row-by-row path reads
    t = 0.01 * np.arange(len(xyz))
    cells = [[fmt.format(float(v)) for v in (tk, *p)] for tk, p in zip(t, xyz, strict=True)]
    plain = sep.join(["t", "x", "y", "z"]) + end + "".join(sep.join(r) + end for r in cells)
    noted = sep.join(["t", "x", "y", "z", "note"]) + end + "".join(sep.join([*r, "a"]) + end for r in cells)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = read_csv(_write(tmp_path, "fast.csv", plain))
        slow = read_csv(_write(tmp_path, "slow.csv", noted))
    np.testing.assert_array_equal(fast.times, slow.times)
    np.testing.assert_array_equal(fast.positions, slow.positions)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(_floats, _floats, _floats), min_size=1, max_size=30), _formats)
def test_tum_and_euroc_fast_paths_equal_the_row_by_row_paths(tmp_path, xyz, fmt):
    n = len(xyz)
    t = 1403636580.0 + 0.005 * np.arange(n)
    tum = [" ".join(fmt.format(float(v)) for v in (tk, *p, 0.0, 0.0, 0.0, 1.0)) for tk, p in zip(t, xyz, strict=True)]
    odd = [line.rsplit(" ", 1)[0] + " w" for line in tum]  # an orientation the reader does not use: not a number
    ns = 1403636580838555648 + 5_000_012 * np.arange(n, dtype=np.int64)
    head = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w []\n"
    euroc = [f"{k}," + ",".join(fmt.format(v) for v in p) for k, p in zip(ns.tolist(), xyz, strict=True)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pairs = [
            (
                read_tum(_write(tmp_path, "a.txt", "\n".join(tum) + "\n")),
                read_tum(_write(tmp_path, "b.txt", "\n".join(odd) + "\n")),
            ),
            (
                read_euroc(_write(tmp_path, "a.csv", head + "".join(e + ",1\n" for e in euroc))),
                read_euroc(_write(tmp_path, "b.csv", head + "".join(e + ",one\n" for e in euroc))),
            ),
        ]
    for fast, slow in pairs:
        np.testing.assert_array_equal(fast.times, slow.times)
        np.testing.assert_array_equal(fast.positions, slow.positions)
    # the stamps are converted from exact integers, not from floats (which hold 1e18 ns only to 256 ns)
    expected = (ns // 10**9).astype(np.float64) + (ns % 10**9).astype(np.float64) * 1e-9
    np.testing.assert_array_equal(pairs[1][0].times, expected)


def test_a_well_formed_text_log_is_read_without_the_row_by_row_path(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the row-by-row path read a well-formed file")

    monkeypatch.setattr(csv_module, "_careful", refuse)
    monkeypatch.setattr(tum_module, "_cells", refuse)
    n = 2000
    t = 0.01 * np.arange(n)
    pos = np.column_stack([np.sin(t), np.cos(t), t])
    rows = "".join(f"{a:.2f},{b:.6f},{c:.6f},{d:.6f}\n" for a, b, c, d in zip(t, *pos.T, strict=True))
    assert len(read_csv(_write(tmp_path, "a.csv", "t,x,y,z\n" + rows))) == n
    tum = "# t x y z qx qy qz qw\n" + rows.replace("\n", ",0,0,0,1\n").replace(",", " ")
    assert len(read_tum(_write(tmp_path, "a.txt", tum))) == n
    head = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n"
    euroc = "".join(f"{1403636580838555648 + k * 10_000_000},{b},{c},{d}\n" for k, (b, c, d) in enumerate(pos))
    assert len(read_euroc(_write(tmp_path, "data.csv", head + euroc))) == n
    # a fault still reaches the careful path (refused here), which finds and names it
    with pytest.raises(AssertionError, match="row-by-row"):
        read_csv(_write(tmp_path, "b.csv", "t,x,y,z\n0,1,,3\n"))


# -------------------------------------------------------------------------------------------- ROS bags
def _stamps(n: int, step: int = 10**8) -> list[tuple[int, int]]:
    return [(k, BASE_NS + k * step) for k in range(n)]


def _pose_bag(path: Path, storage: str, topics=(("/pose", 5),)) -> Path:
    m = Msgs()
    return write_ros2_bag(
        path,
        storage,
        [
            (name, "geometry_msgs/msg/PoseStamped", [(ns, m.pose_stamped(ns, [k, 0, 0])) for k, ns in _stamps(n)])
            for name, n in topics
        ],
    )


@pytest.mark.parametrize("storage, suffix", [("sqlite3", ".db3"), ("mcap", ".mcap")])
def test_ros2_directory_without_metadata_is_read_from_its_storage_file_not_salvaged(tmp_path, storage, suffix):
    bag = _pose_bag(tmp_path / "bag", storage)
    whole = read_rosbag(bag)
    (bag / "metadata.yaml").unlink()
    for reader in (read_rosbag, load_track):
        tr, said = _read(bag, reader)
        assert said == []  # it was read as the whole file it is, not as a damaged one
        np.testing.assert_array_equal(tr.times, whole.times)
        np.testing.assert_array_equal(tr.positions, whole.positions)
    shutil.copy(next(bag.glob("*" + suffix)), bag / ("other" + suffix))
    for reader in (read_rosbag, load_track):
        with pytest.raises(
            ValidationError, match=r"hold exactly one .db3 or .mcap file; it holds bag.*, other.* and no"
        ):
            reader(bag)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_bags_metadata_yaml_stands_for_its_directory(tmp_path, storage):
    bag = _pose_bag(tmp_path / "bag", storage)
    assert detect_format(bag / "metadata.yaml") == "ros2"
    tr, said = _read(bag / "metadata.yaml")
    assert said == [] and len(tr) == 5 and tr.name == "bag"
    other = _write(tmp_path, "metadata.yaml", "name: not a bag\n")
    with pytest.raises(ValidationError, match=r"cannot tell the format from the suffix '.yaml'"):
        load_track(other)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_the_only_pose_topic_with_messages_is_chosen(tmp_path, storage):
    bag = _pose_bag(tmp_path / "bag", storage, (("/pose", 5), ("/never", 0)))
    tr, said = _read(bag)
    assert said == [] and len(tr) == 5
    bag2 = _pose_bag(tmp_path / "bag2", storage, (("/a", 3), ("/b", 4), ("/never", 0)))
    with pytest.raises(ValidationError, match=r"got None and it has several; .*/a \(.*3 messages\), /b"):
        load_track(bag2)


def _ros2_position_messages(m: Msgs, n: int):
    T = m.T
    vec, quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    tf = [
        T["geometry_msgs/msg/TransformStamped"](
            header=m.header(BASE_NS + k * 10**7, "world"),
            child_frame_id="drone",
            transform=T["geometry_msgs/msg/Transform"](
                translation=vec(x=float(k), y=2.0 * k, z=1.0), rotation=quat(x=0.0, y=0.0, z=0.0, w=1.0)
            ),
        )
        for k in range(n)
    ]
    pt = [
        T["geometry_msgs/msg/PointStamped"](
            header=m.header(BASE_NS + k * 10**7, "map"), point=T["geometry_msgs/msg/Point"](x=float(k), y=-1.0, z=3.0)
        )
        for k in range(n)
    ]
    return tf, pt


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_transform_and_point_topics(tmp_path, storage):
    m = Msgs()
    tf, pt = _ros2_position_messages(m, 40)
    bag = write_ros2_bag(
        tmp_path / "bag",
        storage,
        [
            ("/vicon/drone", "geometry_msgs/msg/TransformStamped", [(ns, tf[k]) for k, ns in _stamps(40, 10**7)]),
            ("/target", "geometry_msgs/msg/PointStamped", [(ns, pt[k]) for k, ns in _stamps(40, 10**7)]),
        ],
    )
    a = load_track(bag, "/vicon/drone")
    assert a.frame == "world" and a.velocities is None
    np.testing.assert_array_equal(a.positions, np.column_stack([np.arange(40), 2 * np.arange(40), np.ones(40)]))
    np.testing.assert_allclose(a.times - a.times[0], 0.01 * np.arange(40), atol=1e-6)
    b = load_track(bag, "target")
    assert b.frame == "map"
    np.testing.assert_array_equal(b.positions[:, 0], np.arange(40))
    # a cut-off MCAP / sqlite3 file reaches the same decoding through the salvage readers
    store = next(bag.glob("*.mcap" if storage == "mcap" else "*.db3"))
    data = store.read_bytes()
    cut = _write(tmp_path, "cut" + store.suffix, data[: len(data) * 3 // 4])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            c = load_track(cut, "/vicon/drone")
        except ValidationError as exc:  # a cut that leaves no complete message of the topic is a fault of the file
            assert "recoverable" in str(exc) or "no messages" in str(exc)
        else:
            np.testing.assert_array_equal(c.positions, a.positions[: len(c)])


def test_ros1_transform_and_point_topics_whole_and_cut(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    bag = tmp_path / "mocap.bag"
    with Writer(bag) as w:
        c_tf = w.add_connection("/vicon/drone/drone", "geometry_msgs/msg/TransformStamped", typestore=ts)
        c_pt = w.add_connection("/pt", "geometry_msgs/msg/PointStamped", typestore=ts)
        for k in range(60):
            ns = BASE_NS + k * 10**7
            stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            hdr = T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="world")
            tr = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(k), y=0.0, z=1.0),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            msg = T["geometry_msgs/msg/TransformStamped"](header=hdr, child_frame_id="drone", transform=tr)
            w.write(c_tf, ns, ts.serialize_ros1(msg, "geometry_msgs/msg/TransformStamped"))
            pt = T["geometry_msgs/msg/PointStamped"](
                header=hdr, point=T["geometry_msgs/msg/Point"](x=float(k), y=5.0, z=1.0)
            )
            w.write(c_pt, ns, ts.serialize_ros1(pt, "geometry_msgs/msg/PointStamped"))
    a, said = _read(bag, topic="/vicon/drone/drone")
    assert said == [] and len(a) == 60 and a.frame == "world"
    np.testing.assert_array_equal(a.positions[:, 0], np.arange(60))
    b, said = _read(bag, topic="pt")
    assert said == [] and np.all(b.positions[:, 1] == 5.0)
    data = bag.read_bytes()
    cut = _write(tmp_path, "cut.bag", data[: len(data) * 2 // 3])
    c, said = _read(cut, topic="/vicon/drone/drone")
    assert 0 < len(c) < 60 and "record by record" in said[0]
    np.testing.assert_array_equal(c.positions, a.positions[: len(c)])


def test_a_px4_msgs_topic_is_pointed_to_the_ulog(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    store = typestore()
    store.register(get_types_from_msg("uint64 timestamp\nfloat32[3] position\n", "px4_msgs/msg/VehicleOdometry"))
    Odo = store.types["px4_msgs/msg/VehicleOdometry"]
    bag = tmp_path / "px4"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/fmu/out/vehicle_odometry", "px4_msgs/msg/VehicleOdometry", typestore=store)
        for k in range(3):
            msg = Odo(timestamp=k * 10_000, position=np.array([k, 0, 0], dtype=np.float32))
            w.write(c, BASE_NS + k, store.serialize_cdr(msg, "px4_msgs/msg/VehicleOdometry"))
    with pytest.raises(ValidationError, match=r"holds px4_msgs/msg/VehicleOdometry; .*read the flight's ULog instead"):
        load_track(bag, "/fmu/out/vehicle_odometry")


# ------------------------------------------------------------------------------------ the wrong format
@pytest.mark.parametrize(
    "name, content, match",
    [
        (
            "x.bag",
            b"\x89MCAP0\r\n" + bytes(32),
            r"starts with b'\\x89MCAP0\\r\\n' \(it is an MCAP file .*: name it .mcap",
        ),
        ("x.ulg", b"#ROSBAG V2.0\n" + bytes(32), r"\(it is a ROS 1 bag: name it .bag\)"),
        ("x.mcap", b"ULog\x01\x12\x35" + bytes(32), r"\(it is a PX4 ULog: name it .ulg\)"),
        ("x.db3", b"1,2,3\n", r"\(the file is damaged or not of that format\)"),
    ],
)
def test_a_binary_suffix_on_another_formats_bytes_names_that_format(tmp_path, name, content, match):
    with pytest.raises(ValidationError, match=match):
        load_track(_write(tmp_path, name, content))


# --------------------------------------------------------------------------------------- ../shared logs
def test_real_flights_read_in_seconds_at_their_manifest_rates(flights_dir):
    """Every flight CSV reads without a warning, at the rate and over the duration its manifest states (so
    its times are seconds, not a unit the reader would have to be told)."""
    rows = re.findall(
        r"^\| `(.+?\.csv)` \|[^|]*\| ([\d.]+) \| ([\d.]+) \|", (flights_dir / "MANIFEST.md").read_text(), re.M
    )
    assert len(rows) >= 20
    for name, rate, duration in rows:
        tr, said = _read(flights_dir / name)
        assert said == [], name
        assert tr.times[0] == 0.0
        assert 1.0 / np.median(np.diff(tr.times)) == pytest.approx(float(rate), rel=0.01), name
        assert tr.times[-1] == pytest.approx(float(duration), abs=0.011), name


def test_real_ulog_takeoff_is_up_and_in_seconds(shared_dir):
    """The PX4 SITL flight: 313 samples over 31 s at 10 Hz, climbing (NED z down becomes ENU z up) to 2.16 m."""
    path = shared_dir / "data" / "logs" / "sample_px4_events.ulg"
    tr, said = _read(path)
    assert len(said) == 2 and "flags 98 of 313 samples as invalid" in said[0]
    assert "undid 2 position resets of the estimator (1 horizontal at 9.704 s; 1 vertical at 9.704 s;" in said[1]
    assert tr.frame == "ENU" and len(tr) == 313
    assert tr.times[-1] - tr.times[0] == pytest.approx(31.104, abs=1e-5)
    assert np.median(np.diff(tr.times)) == pytest.approx(0.1, abs=0.01)
    assert tr.positions[:, 2].max() == pytest.approx(2.159, abs=1e-3)  # up
    z_ned = -tr.positions[:, 2]
    up = int(np.argmax(tr.positions[:, 2]))
    assert tr.velocities is not None and np.all(np.isfinite(tr.velocities))
    # the velocity's vertical part rises with the height, as ENU's does: before the top, climbing is positive
    climbing = np.flatnonzero(np.diff(tr.positions[:up, 2]) > 0.05)
    assert np.all(tr.velocities[climbing, 2] > 0) and z_ned.min() < 0


def test_real_ros1_bag_topics(shared_dir):
    path = shared_dir / "data" / "logs" / "ROS_example.bag"
    with pytest.raises(ValidationError, match=r"got None and it has several"):
        load_track(path)
    for topic, n in (("groundtruth", 12765), ("/ORB-SLAM", 8362), ("S-PTAM", 5439)):
        tr, said = _read(path, topic=topic)
        assert said == [] and len(tr) == n and tr.frame == topic.lstrip("/")
        assert 0.05 < np.median(np.diff(tr.times)) < 0.14  # header stamps in seconds
