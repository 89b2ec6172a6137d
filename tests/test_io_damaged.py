"""Readers on the files users actually have: Excel's CSV, tab-separated exports, times in nanoseconds,
logs cut off or damaged while written, clocks not yet set. Each case either reads what is there (with a
warning that says what was repaired) or fails with a ValidationError that names the file and the fault."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _logs import LOCAL_POSITION_FIELDS, Msgs, read_with_warnings, write_file, write_ros2_bag, write_ulog

from hybridtraj import ValidationError, load_track
from hybridtraj.io import detect_format, read_csv, read_tum, read_ulog
from hybridtraj.io._samples import MAX_MEDIAN_STEP, make_track

_read = read_with_warnings
_write = write_file


# ------------------------------------------------------------------------------------------------- CSV
@pytest.mark.parametrize(
    "content",
    [
        b"\xef\xbb\xbft,x,y,z\n0,1,2,3\n0.1,2,3,4\n",  # Excel's "CSV UTF-8": a byte-order mark
        "t x y z\n0 1 2 3\n0.1 2 3 4\n",  # separated by spaces
        "t\tx\ty\tz\n0\t1\t2\t3\n0.1\t2\t3\t4\n",  # by tabs
        "T,X,Y,Z\n0,1,2,3\n0.1,2,3,4\n",  # names in capitals
        "t,x,y,z,\n0,1,2,3,\n0.1,2,3,4,\n",  # a separator after every row
        "t,x,y,z\r\n0,1,2,3\r\n0.1,2,3,4\r\n",  # Windows line ends
        "t,x,y,z,\n0,1,2,3\n0.1,2,3,4\n",  # a separator after the header's names only
        "t,x,y,z\n0,1,2,3\n0.1,2,3,4",  # no line end after the last row, which is whole
    ],
)
def test_csv_dialects_read_alike(tmp_path, content):
    tr, said = _read(_write(tmp_path, "a.csv", content))
    assert said == []
    np.testing.assert_array_equal(tr.times, [0.0, 0.1])
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3], [2, 3, 4]])


def test_csv_case_is_ignored_only_when_the_name_is_not_there(tmp_path):
    tr, _ = _read(_write(tmp_path, "a.csv", "t,x,y,z,Z\n0,1,2,3,9\n1,2,3,4,9\n"))
    np.testing.assert_array_equal(tr.positions[:, 2], [3, 4])  # the exact name wins
    with pytest.raises(ValidationError, match=r"missing z \(header is 't,x,y,Z1'"):
        read_csv(_write(tmp_path, "b.csv", "t,x,y,Z1\n0,1,2,3\n"))


def test_csv_cut_off_while_written_reads_the_complete_rows(tmp_path):
    tr, said = _read(_write(tmp_path, "a.csv", "t,x,y,z\n0,1,2,3\n1,2,3,4\n2,3"))
    assert len(tr) == 2
    assert said == [
        "a.csv: the last row holds 2 of the header's 4 fields (the file was cut off while written?); "
        "read the rows before it"
    ]


@pytest.mark.parametrize(
    "end, why",
    [
        ("0.2,1.25,2.5,", "has no line end and an empty field"),
        ("0.2,1.25,2.5,-", "has no line end and a field that is not a number"),
        ("0.2,1.25", "holds 2 of the header's 4 fields"),
    ],
)
def test_csv_cut_inside_its_last_row_reads_the_rows_before(tmp_path, end, why):
    tr, said = _read(_write(tmp_path, "a.csv", "t,x,y,z\n0,1,2,3\n0.1,1.25,2.5,-3.75\n" + end))
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3], [1.25, 2.5, -3.75]])
    assert said == [f"a.csv: the last row {why} (the file was cut off while written?); read the rows before it"]


def test_csv_cut_inside_its_last_number_is_kept_with_a_warning(tmp_path):
    # "-3" of "-3.75" reads as a number: no telling it from a whole row, but the field is shorter than before
    tr, said = _read(_write(tmp_path, "a.csv", "t,x,y,z\n0,1,2,-3.25\n0.1,1.25,2.5,-3.75\n0.2,1.25,2.5,-3"))
    assert len(tr) == 3 and tr.positions[-1, 2] == -3.0
    assert said == [
        "a.csv: the last row has no line end and its last field '-3' is shorter than the row before's '-3.75': if "
        "the file was cut off while written, that value is incomplete; it is kept as read"
    ]


def test_euroc_and_tum_cut_inside_their_last_row_read_the_rows_before(tmp_path):
    head = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w []\n"
    rows = "1403636579763555584,1,2,3,1\n1403636579768555520,1.5,2,3,1\n1403636579773555456,1.7,2"
    tr, said = _read(_write(tmp_path, "data.csv", head + rows))
    np.testing.assert_array_equal(tr.positions, [[1, 2, 3], [1.5, 2, 3]])
    assert said == [
        "data.csv: the last row holds 3 of the header's 5 fields (the file was cut off while written?); read the "
        "rows before it"
    ]
    tr, said = _read(_write(tmp_path, "t.txt", "0 1 2 3 0 0 0 1\n0.1 2 3 4 0 0 0 1\n0.2 3 4 5 0 0"))
    assert len(tr) == 2 and said == [
        "t.txt: the last row holds 6 of a row's 8 fields (the file was cut off while written?); read the rows before it"
    ]


def test_csv_column_arguments_and_encoding_are_checked(tmp_path):
    p = _write(tmp_path, "a.csv", "t,x,y,z\n0,1,2,3\n")
    with pytest.raises(TypeError, match=r"time_column must be a column name \(str\); got int 5"):
        read_csv(p, time_column=5)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match=r"position_columns must name 3 columns .*; got 2 names: \('x', 'y'\)"):
        read_csv(p, position_columns=("x", "y"))  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match=r"velocity_columns must name 3 columns .*; got str: 'v'"):
        read_csv(p, velocity_columns="v")  # type: ignore[arg-type]
    u16 = _write(tmp_path, "u.csv", "t,x,y,z\n0,1,2,3\n".encode("utf-16"))
    with pytest.raises(
        ValidationError,
        match=r"u.csv: a CSV file must be UTF-8 \(or ASCII\) text; it starts with the byte-order mark of UTF-16",
    ):
        read_csv(u16)


@pytest.mark.parametrize(
    "content, match",
    [
        ("t,x,y,z,x\n0,1,2,3,9\n", r"a.csv: every header name must be distinct; 'x' repeat"),
        ("t,x,y,z\n", r"a.csv: a track needs at least 1 valid sample; the file has no data rows"),
        ("", r"a.csv: a CSV track needs a header row naming t, x, y, z; the file is empty"),
        (
            "t,x,y,z\n0,1,zero,3\n1,2,3,4\n",
            r"a.csv: column 'y' must hold numbers \(an empty cell counts as missing\); row 0 \(counted from 0 after "
            r"the header\) holds 'zero'",
        ),
        (  # not the last row: no repair
            "t,x,y,z\n0,1,2\n1,2,3,4\n",
            r"a.csv: every data row must hold the header's 4 fields \('t,x,y,z'\); row 0 \(counted from 0 after the "
            r"header\) holds 3: '0,1,2'",
        ),
        (
            "t,x,y,z\n0,1,2,3\n1,2,3,4,5\n",
            r"a.csv: every data row must hold the header's 4 fields .*; row 1 .* holds 5",
        ),
        ("t;x;y;z\n0;1;2;3\n", r"missing t, x, y, z \(header is 't;x;y;z'; it has no comma, so it was split at white"),
    ],
)
def test_csv_faults_are_named(tmp_path, content, match):
    with pytest.raises(ValidationError, match=match):
        read_csv(_write(tmp_path, "a.csv", content))


def test_csv_reads_only_the_columns_it_uses(tmp_path):
    """Columns the reader does not use may hold text, gaps or repeated names; an empty cell of a column it does
    use (what pandas writes for NaN) is a missing value, repaired like a written nan."""
    rows = "".join(f"{0.1 * k:.1f},{k},2,3,POSCTL,{'' if k % 2 else 12.5},,\n" for k in range(5))
    tr, said = _read(_write(tmp_path, "a.csv", "t,x,y,z,mode,battery,,\n" + rows))
    np.testing.assert_array_equal(tr.positions[:, 0], np.arange(5))
    assert said == []
    tr, said = _read(_write(tmp_path, "b.csv", "t,x,y,z,n,n\n0,1,2,3,a,b\n0.1,,2,3,a,b\n0.2,2,3,4,a,b\n"))
    np.testing.assert_array_equal(tr.times, [0.0, 0.2])
    assert said == ["b.csv: dropped 1 of 3 samples whose time or position is not finite"]
    same, said_nan = _read(_write(tmp_path, "b2.csv", "t,x,y,z,n,n\n0,1,2,3,a,b\n0.1,nan,2,3,a,b\n0.2,2,3,4,a,b\n"))
    np.testing.assert_array_equal(same.positions, tr.positions)
    assert said_nan == ["b2.csv: dropped 1 of 3 samples whose time or position is not finite"]
    tr, said = _read(_write(tmp_path, "c.csv", "t,x,y,z,vx,vy,vz\n0,1,2,3,,,\n1,2,3,4,1,1,1\n"))
    assert len(tr) == 2 and tr.velocities is None
    assert said == [
        "c.csv: 1 of 2 samples have a velocity that is not finite; the track keeps their positions and no velocities"
    ]


def test_csv_repeats_of_a_used_name_regardless_of_case_and_a_last_row_with_text(tmp_path):
    """'T,X,Y,Z,X' read the second X as x (the case-blind match kept the last repeat); a last row without a
    line end was dropped as cut off for the text or gap of a column the reader does not use."""
    with pytest.raises(ValidationError, match=r"every header name must be distinct; 'X' repeat"):
        read_csv(_write(tmp_path, "a.csv", "T,X,Y,Z,X\n0,1,2,3,-100\n1,2,3,4,-101\n"))
    rows = "".join(f"{0.1 * k:.1f},{k},2,3,{'POSCTL' if k % 2 else ''}\n" for k in range(10)).rstrip("\n")
    tr, said = _read(_write(tmp_path, "b.csv", "t,x,y,z,mode\n" + rows))
    assert len(tr) == 10 and said == []


def test_csv_non_finite_velocities_keep_the_positions(tmp_path):
    tr, said = _read(_write(tmp_path, "a.csv", "t,x,y,z,vx,vy,vz\n0,1,2,3,nan,nan,nan\n1,2,3,4,1,1,1\n"))
    assert len(tr) == 2 and tr.velocities is None
    assert said == [
        "a.csv: 1 of 2 samples have a velocity that is not finite; the track keeps their positions and no velocities"
    ]
    tr, said = _read(_write(tmp_path, "b.csv", "t,x,y,z,vx,vy,vz\n0,1,2,3,0,0,0\n1,2,3,4,1,1,1\n"))
    assert said == [] and tr.velocities is not None


# ------------------------------------------------------------------------------------------- time units
def test_times_in_nanoseconds_are_refused_and_time_scale_reads_them(tmp_path):
    ns = 1_403_636_580_863_555_584 + 50_000_000 * np.arange(5)
    rows = "".join(f"{t}.000000 {k} 0 1 0 0 0 1\n" for k, t in enumerate(ns))  # ORB-SLAM3's EuRoC output
    p = _write(tmp_path, "orb.txt", rows)
    with pytest.raises(ValidationError, match=r"orb.txt: times must be in seconds; their median step is 5e\+07 s"):
        load_track(p)
    tr = read_tum(p, time_scale=1e-9)
    np.testing.assert_allclose(np.diff(tr.times), 0.05, atol=1e-6)
    np.testing.assert_allclose(load_track(p, time_scale=1e-9).times, tr.times)
    us = _write(
        tmp_path, "us.csv", "timestamp,x,y,z\n" + "".join(f"{5_000_000 + 20_000 * k},{k},0,0\n" for k in range(5))
    )
    with pytest.raises(ValidationError, match=r"median step is 20000 s"):
        read_csv(us, time_column="timestamp")
    np.testing.assert_allclose(np.diff(read_csv(us, time_column="timestamp", time_scale=1e-6).times), 0.02)
    with pytest.raises(ValidationError, match=r"time_scale must be"):
        read_csv(us, time_column="timestamp", time_scale=0)
    with pytest.raises(ValidationError, match=r"time_scale applies to CSV and TUM files; e.csv is a euroc file"):
        load_track(
            _write(tmp_path, "e.csv", "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n1,0,0,0\n"),
            time_scale=1e-9,
        )


@pytest.mark.parametrize(
    "order, n_moved",
    [
        ([*range(500), *range(501, 1001), 500], 1),  # one sample logged late
        ([0, 1000, *range(1, 1000)], 1),  # one stamped far ahead
        ([*range(498), 500, 499, 498, *range(501, 1001)], 2),  # three reversed
        ([*range(1000, -1, -1)], 1000),  # all reversed
    ],
)
def test_the_out_of_order_warning_counts_the_samples_that_had_to_move(order, n_moved):
    t = np.asarray(order, dtype=float) * 0.01
    p = np.column_stack([t, -t, 2 * t])
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        tr = make_track(t, p, frame="ENU", name="a", source="a.csv")
    was = "was" if n_moved == 1 else "were"
    assert [str(w.message) for w in record] == [
        f"a.csv: {n_moved} of 1001 samples {was} out of time order and {was} moved into place (the fewest moves "
        "that sort the stamps)"
    ]
    np.testing.assert_array_equal(tr.times, np.arange(1001) * 0.01)
    np.testing.assert_array_equal(tr.positions, np.column_stack([tr.times, -tr.times, 2 * tr.times]))


def test_the_median_step_bound_leaves_slow_logs_alone():
    t = np.array([0.0, 1.0, 2.0, 3.0]) * MAX_MEDIAN_STEP * 0.999  # steps just under the bound: allowed
    assert len(make_track(t, np.zeros((4, 3)), frame="ENU", name="slow", source="slow")) == 4
    with pytest.raises(ValidationError, match=r"median step is 1000 s, no position log's \(1000 s or more\)"):
        make_track(t / 0.999, np.zeros((4, 3)), frame="ENU", name="slower", source="slower")  # us at 1 kHz
    # one long gap among short steps is a gap, not a unit
    t = np.array([0.0, 0.1, 0.2, 5000.0, 5000.1])
    assert len(make_track(t, np.zeros((5, 3)), frame="ENU", name="gap", source="gap")) == 5


def test_times_not_in_seconds_are_refused_before_any_repair_with_the_remedy_of_their_format(tmp_path, msgs):
    # nanoseconds from t = 0: refused, without first being told that the 0 s stamp was dropped
    rows = "".join(f"{k * 10_000_000},{k},0,0\n" for k in range(20))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        with pytest.raises(ValidationError, match=r"a.csv: times must be in seconds; their median step is 1e\+07 s"):
            read_csv(_write(tmp_path, "a.csv", "t,x,y,z\n" + rows))
    assert [str(w.message) for w in record] == []
    us = "t,x,y,z\n" + "".join(f"{1_000 * k},{k},0,0\n" for k in range(20))  # microseconds at 1 kHz
    with pytest.raises(
        ValidationError, match=r"Pass time_scale= \(1e-9 for ns, 1e-6 for us, 1e-3 for ms; on the command line"
    ):
        read_csv(_write(tmp_path, "us.csv", us))
    assert len(read_csv(tmp_path / "us.csv", time_scale=1e-6)) == 20
    # the readers of formats that state their unit say what it is, not "pass time_scale", which they refuse
    head = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n"
    euroc = _write(tmp_path, "data.csv", head + "".join(f"{2 * 10**12 * k},{k},0,0\n" for k in range(5)))
    with pytest.raises(ValidationError, match="EuRoC timestamps are integer nanoseconds") as exc:
        load_track(euroc)
    assert "time_scale" not in str(exc.value)
    slow = [(10**9 + k * 10**7, msgs.pose_stamped(k * 20_000 * 10**9, (k, 0.0, 1.0))) for k in range(10)]
    bag = write_ros2_bag(tmp_path / "b", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", slow)])
    with pytest.raises(ValidationError, match="Header stamps are sec \\+ nanosec, which the reader converts") as exc:
        load_track(bag)
    assert "time_scale" not in str(exc.value)


def test_times_scaled_too_far_are_refused_and_slow_steps_warned_of(tmp_path):
    """Seconds scaled as if nanoseconds (a --time-scale meant for another log) are refused; milliseconds read
    as seconds (steps of 100 at 10 Hz) are read with a warning that names the remedy."""
    rows = "".join(f"{0.1 * k:.1f},{k},0,0\n" for k in range(40))
    p = _write(tmp_path, "s.csv", "t,x,y,z\n" + rows)
    with pytest.raises(ValidationError, match=r"s.csv: times must be in seconds; their median step is 1e-10 s, no "):
        read_csv(p, time_scale=1e-9)
    assert len(read_csv(p, time_scale=1e-5)) == 40  # 1 us steps: fast, but read
    ms = _write(tmp_path, "ms.csv", "t,x,y,z\n" + "".join(f"{100 * k},{k},0,0\n" for k in range(40)))
    with pytest.warns(UserWarning, match=r"ms.csv: the times' median step is 100 s \(10 s or more\): if they are "):
        tr = read_csv(ms)
    assert tr.times[-1] == 3900.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_csv(ms, time_scale=1e-3).times[-1] == pytest.approx(3.9)


def test_stamps_of_a_clock_not_yet_set_are_dropped():
    t = np.array([0.0, 0.0, 1.7e9, 1.7e9 + 0.1, 1.7e9 + 0.2])
    with pytest.warns(UserWarning, match=r"dropped 2 of 5 samples stamped 0 s among stamps of an epoch clock"):
        tr = make_track(t, np.arange(15.0).reshape(5, 3), frame="ENU", name="x", source="x")
    np.testing.assert_array_equal(tr.times, t[2:])
    np.testing.assert_array_equal(tr.positions[0], [6, 7, 8])
    with warnings.catch_warnings():  # a clock that starts at zero keeps its first sample
        warnings.simplefilter("error")
        assert len(make_track([0.0, 0.1, 0.2], np.zeros((3, 3)), frame="ENU", name="y", source="y")) == 3
    # a simulation clock set late (a bag's first stamps 0, the rest from 50 s): the zeros were kept, and the
    # track began with a 50 s gap from a stale position
    t = np.array([0.0, 0.0, 50.0, 50.1, 50.2])
    with pytest.warns(
        UserWarning, match=r"dropped 2 of 5 samples stamped 0 s among stamps of a clock whose first is 50 s"
    ):
        tr = make_track(t, np.arange(15.0).reshape(5, 3), frame="ENU", name="s", source="s")
    np.testing.assert_array_equal(tr.times, t[2:])


# ------------------------------------------------------------------------------------------------ ULog
def test_ulog_with_a_damaged_definitions_section_is_a_validation_error(tmp_path):
    ts = (5_000_000 + 20_000 * np.arange(20)).astype(np.uint64)
    cols = {"timestamp": ts, **{k: np.zeros(20, np.float32) for k in ("x", "y", "z", "vx", "vy", "vz")}}
    good = write_ulog(tmp_path / "good.ulg", [("vehicle_local_position", LOCAL_POSITION_FIELDS, cols)])
    data = good.read_bytes()
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(data[:16] + np.random.default_rng(0).bytes(5000))  # the header, then noise
    with pytest.raises(
        ValidationError, match=r"bad.ulg: pyulog cannot read this ULog file \(.*\); the file is damaged"
    ):
        read_ulog(bad)


def test_ulog_prefers_the_sample_time_when_the_message_has_it(tmp_path):
    fields = [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0), *LOCAL_POSITION_FIELDS[1:]]
    ts = (5_000_000 + 20_000 * np.arange(10)).astype(np.uint64)
    cols = {"timestamp": ts, "timestamp_sample": ts - 3_000, **{k: np.zeros(10, np.float32) for k in "xyz"}}
    cols.update({f"v{k}": np.zeros(10, np.float32) for k in "xyz"})
    tr = read_ulog(write_ulog(tmp_path / "s.ulg", [("vehicle_local_position", fields, cols)]))
    np.testing.assert_array_equal(tr.times, (ts - 3_000) / 1e6)
    cols["timestamp_sample"] = np.where(np.arange(10) == 4, 0, ts - 3_000).astype(np.uint64)  # not set on one
    tr = read_ulog(write_ulog(tmp_path / "z.ulg", [("vehicle_local_position", fields, cols)]))
    np.testing.assert_array_equal(tr.times, ts / 1e6)


# ------------------------------------------------------------------------------------------------ bags
@pytest.fixture(scope="module")
def msgs():
    pytest.importorskip("rosbags")
    return Msgs()


def _poses(msgs, n):
    return [(10**18 + i * 10**8, msgs.pose_stamped(10**18 + i * 10**8, (0.01 * i, 0.0, 1.0))) for i in range(n)]


def _zstd_mcap(tmp_path, msgs, n):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    bag = tmp_path / "z"
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # zstd chunks in the MCAP file
    with writer:
        conn = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=msgs.ts)
        for recv, m in _poses(msgs, n):
            writer.write(conn, recv, msgs.ts.serialize_cdr(m, "geometry_msgs/msg/PoseStamped"))
    (f,) = bag.glob("*.mcap")
    return bag, f


def test_cut_mcap_with_compressed_chunks_reads_its_complete_chunks(tmp_path, msgs):
    pytest.importorskip("lz4")
    from hybridtraj.io._mcap_salvage import salvage_mcap

    bag, f = _zstd_mcap(tmp_path, msgs, 20_000)  # several chunks (rosbags' chunk size: 1 MiB uncompressed)
    whole = load_track(bag)
    assert salvage_mcap(f).messages and not salvage_mcap(f).truncated  # the walk decompresses them
    data = f.read_bytes()
    f.write_bytes(data[: len(data) * 2 // 3])
    tr, said = _read(bag)
    assert any("is truncated" in m and "complete messages of /pose record by record" in m for m in said), said
    assert len(whole) // 3 < len(tr) < len(whole)  # whole chunks before the cut, nothing after it
    np.testing.assert_array_equal(tr.times, whole.times[: len(tr)])
    np.testing.assert_array_equal(tr.positions, whole.positions[: len(tr)])


def test_ros2_bag_with_some_stamps_not_set(tmp_path, msgs):
    poses = _poses(msgs, 10)
    poses[0] = (poses[0][0], msgs.pose_stamped(0, (5.0, 5.0, 5.0)))  # published before the clock was set
    bag = write_ros2_bag(tmp_path / "b", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    tr, said = _read(bag)
    assert len(tr) == 9 and tr.times[0] == pytest.approx(1e9 + 0.1)
    assert any("dropped 1 of 10 samples stamped 0 s among stamps of an epoch clock" in m for m in said), said


@pytest.mark.shared
def test_ros1_bag_with_a_damaged_chunk_reads_record_by_record(shared_dir, tmp_path):
    src = shared_dir / "data" / "logs" / "ROS_example.bag"
    if not src.is_file():
        pytest.skip("ROS_example.bag is not in ../shared")
    whole = load_track(src, "groundtruth")
    data = bytearray(src.read_bytes())
    data[1_500_000:1_500_064] = b"\xff" * 64  # inside a chunk; the index at the end is intact
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    tr, said = _read(bad, topic="groundtruth")
    assert any("bad.bag cannot be read through its index (rosbags: " in m for m in said), said
    # what the damage hides is lost; every sample read is one of the whole bag's
    assert 0.8 * len(whole) < len(tr) < len(whole)
    common, a, b = np.intersect1d(whole.times, tr.times, return_indices=True)
    assert common.shape[0] >= len(tr) - 1
    np.testing.assert_array_equal(whole.positions[a], tr.positions[b])


def test_load_track_passes_the_ulog_instance(tmp_path):
    ts = (5_000_000 + 20_000 * np.arange(10)).astype(np.uint64)
    cols = {"timestamp": ts, **{k: np.zeros(10, np.float32) for k in ("x", "y", "z", "vx", "vy", "vz")}}
    path = write_ulog(tmp_path / "a.ulg", [("vehicle_local_position", LOCAL_POSITION_FIELDS, cols)])
    assert len(load_track(path, instance=0)) == 10
    with pytest.raises(ValidationError, match=r"got 'vehicle_local_position' \(instance 1\)"):
        load_track(path, instance=1)
    with pytest.raises(ValidationError, match="instance applies to ULog files; b.csv is a csv file"):
        load_track(_write(tmp_path, "b.csv", "t,x,y,z\n0,0,0,0\n"), instance=0)


def test_euroc_headers_as_written_and_a_csv_named_txt(tmp_path):
    """A blank first line, or '# timestamp' with a space, is still EuRoC (it was detected as EuRoC and then
    refused, or read as a plain CSV asking for t, x, y, z); a comma-separated .txt file is told to be a CSV."""
    rows = "1403636579758555392,1,2,3\n1403636579808555392,1.1,2,3\n"
    for name, head in (
        ("blank.csv", "\n#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n"),
        ("space.csv", "# timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n"),
    ):
        p = _write(tmp_path, name, head + rows)
        assert detect_format(p) == "euroc"
        tr = load_track(p)
        np.testing.assert_allclose(tr.times - tr.times[0], [0.0, 0.05], atol=1e-6)
        np.testing.assert_array_equal(tr.positions[:, 0], [1.0, 1.1])
    txt = _write(tmp_path, "flight.txt", "t,x,y,z\n0,1,2,3\n0.1,1.1,2,3\n")
    with pytest.raises(ValidationError, match=r"got 1 \(its rows hold commas: a CSV file\? name it .csv, or read it"):
        load_track(txt)
    spaced = _write(tmp_path, "spaced.txt", "".join(f"{0.1 * k}, {k}, 0, 0, 0, 0, 0, 1\n" for k in range(5)))
    with pytest.raises(ValidationError, match=r"must hold numbers .*\(its fields hold commas: a CSV file\?"):
        load_track(spaced)
