"""PX4 ULog reader: the real sample log of ../shared against pyulog itself, and small logs written here."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from _logs import LOCAL_POSITION_FIELDS, ODOMETRY_FIELDS, write_ulog

from hybridtraj import Track, ValidationError, load_track
from hybridtraj.io import read_ulog

pyulog = pytest.importorskip("pyulog")


@pytest.fixture(scope="module")
def ulog_path(shared_dir: Path) -> Path:
    path = shared_dir / "data" / "logs" / "sample_px4_events.ulg"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


def _pyulog_enu(path: Path, topic: str = "vehicle_local_position"):
    """Times (s), ENU positions and velocities straight from pyulog."""
    d = pyulog.ULog(str(path), [topic]).get_dataset(topic).data
    t = d["timestamp"] / 1e6
    ned = np.column_stack([d["x"], d["y"], d["z"]])
    vned = np.column_stack([d["vx"], d["vy"], d["vz"]])
    return t, _enu(ned), _enu(vned)


def _read_quietly(*args, **kwargs) -> Track:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_track(*args, **kwargs)


def _local_position(n: int = 40, seed: int = 0, t0_us: int = 5_000_000, dt_us: int = 20_000):
    rng = np.random.default_rng(seed)
    ned = rng.normal(size=(n, 3)).astype(np.float32)
    vel = rng.normal(size=(n, 3)).astype(np.float32)
    ts = (t0_us + dt_us * np.arange(n)).astype(np.uint64)
    return ts, ned, vel


def _local_columns(ts, ned, vel):
    cols = {"timestamp": ts}
    cols.update({k: ned[:, i] for i, k in enumerate("xyz")})
    cols.update({f"v{k}": vel[:, i] for i, k in enumerate("xyz")})
    return cols


def _write_lp(path: Path, ts, ned, vel) -> Path:
    return write_ulog(path, [("vehicle_local_position", LOCAL_POSITION_FIELDS, _local_columns(ts, ned, vel))])


def _enu(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.column_stack([a[:, 1], a[:, 0], -a[:, 2]])


# ---------------------------------------------------------------------------------------------- real log
@pytest.mark.shared
def test_real_ulog_equals_pyulog_in_enu(ulog_path):
    with pytest.warns(UserWarning, match=r"flags \d+ of 313 samples as invalid"):
        tr = read_ulog(ulog_path, resets="keep")  # the estimate as logged (by default its one reset is undone)
    t, p, v = _pyulog_enu(ulog_path)
    assert len(tr) == 313 and tr.frame == "ENU" and tr.name == "sample_px4_events"
    np.testing.assert_array_equal(tr.times, t)
    np.testing.assert_array_equal(tr.positions, p)
    np.testing.assert_array_equal(tr.velocities, v)
    # after take-off the vehicle is above the ground: z up is positive where NED z is negative
    assert tr.positions[:, 2].max() > 2.0


@pytest.mark.shared
def test_real_ulog_unknown_topic_lists_topics(ulog_path):
    with pytest.raises(ValidationError, match=r"got 'vehicle_odometry'.*topics present: .*vehicle_attitude.*"):
        load_track(ulog_path, "vehicle_odometry")
    with pytest.raises(ValidationError, match="topic must be one of 'vehicle_local_position', 'vehicle_odometry'"):
        load_track(ulog_path, "vehicle_attitude")


@pytest.mark.shared
@pytest.mark.filterwarnings("ignore:.*as invalid")
def test_real_ulog_truncated_reads_what_is_complete(ulog_path, tmp_path):
    data = ulog_path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2 + 7])  # mid-message
    with pytest.warns(UserWarning, match=r"cut.ulg is truncated \(\d+ bytes of its last message are missing\)"):
        tr = read_ulog(cut)
    full = _read_quietly(ulog_path)
    assert 0.3 * len(full) < len(tr) < len(full)
    np.testing.assert_array_equal(tr.times, full.times[: len(tr)])
    np.testing.assert_array_equal(tr.positions, full.positions[: len(tr)])


@pytest.mark.shared
def test_real_ulog_copy_with_another_suffix_is_read_by_magic(ulog_path, tmp_path):
    other = tmp_path / "flight.bin"
    shutil.copy(ulog_path, other)
    np.testing.assert_array_equal(_read_quietly(other).positions, _read_quietly(ulog_path).positions)


# ------------------------------------------------------------------------------------------ written logs
def test_local_position_round_trip(tmp_path):
    ts, ned, vel = _local_position()
    path = _write_lp(tmp_path / "lp.ulg", ts, ned, vel)
    tr = read_ulog(path)
    np.testing.assert_array_equal(tr.times, ts / 1e6)
    np.testing.assert_array_equal(tr.positions, _enu(ned))
    np.testing.assert_array_equal(tr.velocities, _enu(vel))


@pytest.mark.parametrize(
    ("pose_frame", "velocity_frame", "frame", "has_vel"),
    [(1, 1, "ENU", True), (2, 2, "RFU", True), (1, 3, "ENU", False), (2, 1, "RFU", False)],
)
def test_vehicle_odometry_position_array_fields(tmp_path, pose_frame, velocity_frame, frame, has_vel):
    ts, ned, vel = _local_position(seed=1)
    n = ts.shape[0]
    cols = {"timestamp": ts, "timestamp_sample": ts - 100, "position": ned, "q": np.tile([1.0, 0, 0, 0], (n, 1))}
    cols.update(velocity=vel, pose_frame=np.full(n, pose_frame), velocity_frame=np.full(n, velocity_frame))
    path = write_ulog(tmp_path / "odom.ulg", [("vehicle_odometry", ODOMETRY_FIELDS, cols)])
    d = pyulog.ULog(str(path)).get_dataset("vehicle_odometry").data
    assert "position[0]" in d and "x" not in d  # the naming the reader must handle
    tr = load_track(path, "vehicle_odometry")
    assert tr.frame == frame
    np.testing.assert_array_equal(tr.positions, _enu(np.column_stack([d[f"position[{i}]"] for i in range(3)])))
    np.testing.assert_array_equal(tr.times, d["timestamp_sample"] / 1e6)  # when the estimate is of
    if has_vel:
        np.testing.assert_array_equal(tr.velocities, _enu(vel))
    else:
        assert tr.velocities is None


def test_vehicle_odometry_before_px4_1_14(tmp_path):
    ts, ned, vel = _local_position(seed=2)
    n = ts.shape[0]
    fields = [*LOCAL_POSITION_FIELDS, ("uint8_t", "local_frame", 0), ("uint8_t", "velocity_frame", 0)]
    cols = {**_local_columns(ts, ned, vel), "local_frame": np.zeros(n), "velocity_frame": np.zeros(n)}
    tr = load_track(write_ulog(tmp_path / "old.ulg", [("vehicle_odometry", fields, cols)]), "vehicle_odometry")
    assert tr.frame == "ENU"
    np.testing.assert_array_equal(tr.positions, _enu(ned))
    np.testing.assert_array_equal(tr.velocities, _enu(vel))


def test_vehicle_odometry_mixed_frames_is_an_error(tmp_path):
    ts, ned, vel = _local_position(n=6)
    cols = {"timestamp": ts, "timestamp_sample": ts, "position": ned, "q": np.tile([1.0, 0, 0, 0], (6, 1))}
    cols.update(velocity=vel, pose_frame=[1, 1, 1, 2, 2, 2], velocity_frame=np.ones(6))
    path = write_ulog(tmp_path / "mixed.ulg", [("vehicle_odometry", ODOMETRY_FIELDS, cols)])
    with pytest.raises(
        ValidationError, match=r"pose_frame must be NED \(1\) or FRD \(2\) throughout; got the values \[1, 2\]"
    ):
        read_ulog(path, "vehicle_odometry")


def test_out_of_order_and_duplicated_timestamps_warn(tmp_path):
    ts, ned, vel = _local_position(n=10)
    order = np.array([0, 1, 2, 4, 3, 5, 5, 6, 7, 8, 9, 9])  # two swapped, two repeated
    cols = _local_columns(ts[order], ned[order], vel[order])
    cols["x"] = cols["x"].copy()
    cols["x"][6] = 99.0  # the repeat of sample 5 differs: the first one must be kept
    path = write_ulog(tmp_path / "dup.ulg", [("vehicle_local_position", LOCAL_POSITION_FIELDS, cols)])
    with pytest.warns(UserWarning, match=r"1 of 12 samples was out of time order.*dropped 2 of 12 samples that"):
        tr = read_ulog(path)
    np.testing.assert_array_equal(tr.times, ts / 1e6)
    np.testing.assert_array_equal(tr.positions[:, 1], ned[:, 0].astype(float))


def test_non_finite_samples_are_dropped_with_a_warning(tmp_path):
    ts, ned, vel = _local_position(n=8)
    ned[2, 1] = np.nan
    vel[5, 0] = np.inf
    path = _write_lp(tmp_path / "nan.ulg", ts, ned, vel)
    with pytest.warns(UserWarning) as record:
        tr = read_ulog(path)
    said = [str(w.message) for w in record]
    assert any("dropped 1 of 8 samples whose time or position is not finite" in m for m in said), said
    # a velocity that is not finite costs the velocities, not the sample's position
    assert any("1 of 7 samples have a velocity that is not finite; the track keeps their positions" in m for m in said)
    np.testing.assert_array_equal(tr.times, ts[[0, 1, 3, 4, 5, 6, 7]] / 1e6)
    assert tr.velocities is None


def test_no_valid_sample_is_an_error(tmp_path):
    ts, ned, vel = _local_position(n=3)
    ned[:] = np.nan
    path = _write_lp(tmp_path / "nan.ulg", ts, ned, vel)
    with pytest.warns(UserWarning), pytest.raises(ValidationError, match="needs at least 1 valid sample; got none"):
        read_ulog(path)


def test_unknown_topic_in_written_log_lists_topics(tmp_path):
    ts, ned, vel = _local_position(n=3)
    path = _write_lp(tmp_path / "lp.ulg", ts, ned, vel)
    with pytest.raises(
        ValidationError, match=r"got 'vehicle_odometry' \(instance 0\); topics present: vehicle_local_position$"
    ):
        read_ulog(path, "vehicle_odometry")
    with pytest.raises(ValidationError, match=r"\(instance 1\); topics present: vehicle_local_position"):
        read_ulog(path, instance=1)


def test_truncated_written_log(tmp_path):
    ts, ned, vel = _local_position(n=30)
    path = _write_lp(tmp_path / "lp.ulg", ts, ned, vel)
    data = path.read_bytes()
    path.write_bytes(data[:-10])
    with pytest.warns(UserWarning, match="lp.ulg is truncated"):
        tr = read_ulog(path)
    np.testing.assert_array_equal(tr.times, ts[:29] / 1e6)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        (
            {"topic": "gps"},
            ValidationError,
            "topic must be one of 'vehicle_local_position', 'vehicle_odometry'; got str 'gps'",
        ),
        ({"instance": -1}, ValidationError, "instance must be an integer >= 0; got -1"),
        ({"instance": 1.5}, TypeError, "instance must be an integer; got float 1.5"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, exc, match):
    ts, ned, vel = _local_position(n=3)
    path = _write_lp(tmp_path / "lp.ulg", ts, ned, vel)
    with pytest.raises(exc, match=match):
        read_ulog(path, **kwargs)


def test_not_a_ulog_file(tmp_path):
    bad = tmp_path / "x.ulg"
    bad.write_bytes(b"not a log at all")
    with pytest.raises(ValidationError, match=r"x.ulg: not a ULog file \(it starts with b'not a lo'"):
        read_ulog(bad)
    with pytest.raises(ValidationError, match=r"x.ulg: a .ulg file must start with b'ULog"):
        load_track(bad)
    with pytest.raises(FileNotFoundError, match="path must name an existing ULog file; got .*missing.ulg"):
        read_ulog(tmp_path / "missing.ulg")


@pytest.mark.parametrize("into", [0, 5])  # cut just before the first data message, or inside it
def test_ulog_cut_before_any_data_blames_the_file_and_prints_nothing(tmp_path, capsys, into):
    import struct

    path = _write_lp(tmp_path / "a.ulg", *_local_position(n=5))
    data = path.read_bytes()
    pos = 16
    while data[pos + 2] != ord("D"):  # messages: uint16 size, uint8 type, payload
        pos += 3 + struct.unpack_from("<H", data, pos)[0]
    path.write_bytes(data[: pos + into])
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        with pytest.raises(ValidationError) as exc:
            read_ulog(path)
    said = str(exc.value)
    if into:
        assert said.startswith("a.ulg: a track needs logged samples; the file is truncated (") and "ends before" in said
    else:
        assert said == (
            "a.ulg: a track needs logged samples; the file holds none (a recording stopped, or cut off, before "
            "its first sample?)"
        )
    assert "topic must" not in said and record == []  # neither the argument blamed nor "reading the samples"
    assert capsys.readouterr().out == ""  # pyulog's "File corruption detected" stays out of stdout
