"""PX4 ULog reader, review 28: EKF2's position resets (vehicle_local_position's xy/z reset counters and
deltas) are undone by default, so that a track does not jump by metres that are no motion."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from _logs import ODOMETRY_FIELDS, read_with_warnings, write_ulog

from hybridtraj import ValidationError, load_track
from hybridtraj.io import read_ulog

pyulog = pytest.importorskip("pyulog")

#: vehicle_local_position with its reset fields, as PX4 logs them (delta_xy is float32[2]).
RESET_FIELDS = [
    ("uint64_t", "timestamp", 0),
    ("float", "x", 0),
    ("float", "y", 0),
    ("float", "z", 0),
    ("float", "delta_xy", 2),
    ("uint8_t", "xy_reset_counter", 0),
    ("float", "delta_z", 0),
    ("uint8_t", "z_reset_counter", 0),
    ("float", "vx", 0),
    ("float", "vy", 0),
    ("float", "vz", 0),
]

N = 50
DT_US = 100_000  # 10 Hz, as PX4's default logging profile writes vehicle_local_position


def _enu(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.column_stack([a[:, 1], a[:, 0], -a[:, 2]])


def _truth(n: int = N):
    """Times (us) and a smooth NED flight (north 2 m/s, east -1 m/s, climbing 0.5 m/s) with its velocity."""
    ts = (7_000_000 + DT_US * np.arange(n)).astype(np.uint64)
    s = DT_US * 1e-6 * np.arange(n)
    ned = np.column_stack([10 + 2.0 * s, -5 - 1.0 * s, -3 - 0.5 * s]).astype(np.float32)
    vel = np.tile(np.float32([2.0, -1.0, -0.5]), (n, 1))
    return ts, ned, vel


def _columns(ts, ned, vel, xy=None, z=None, counters=(0, 0), start_delta=((0.0, 0.0), 0.0), wrap_from=None):
    """Columns of a vehicle_local_position log whose estimate EKF2 reset: ``xy`` {sample: (dn, de)} and ``z``
    {sample: dd} are resets (new minus old estimate, NED) at those samples. The logged estimate jumps by the
    delta there, each counter steps by one and the delta fields hold the last reset's delta until the next one
    (from ``start_delta``, a reset before the log started). ``counters``: the counters at the first sample."""
    xy, z = xy or {}, z or {}
    n = ts.shape[0]
    logged = np.asarray(ned, dtype=np.float64).copy()
    d_xy = np.tile(np.asarray(start_delta[0], dtype=np.float64), (n, 1))
    d_z = np.full(n, float(start_delta[1]))
    c_xy = np.full(n, counters[0], dtype=np.int64)
    c_z = np.full(n, counters[1], dtype=np.int64)
    for k, (dn, de) in sorted(xy.items()):
        logged[k:, :2] += (dn, de)
        d_xy[k:] = (dn, de)
        c_xy[k:] += 1
    for k, dd in sorted(z.items()):
        logged[k:, 2] += dd
        d_z[k:] = dd
        c_z[k:] += 1
    cols = {"timestamp": ts, "delta_xy": d_xy, "xy_reset_counter": c_xy % 256, "delta_z": d_z}
    cols["z_reset_counter"] = c_z % 256
    cols.update({k: logged[:, i].astype(np.float32) for i, k in enumerate("xyz")})
    cols.update({f"v{k}": vel[:, i] for i, k in enumerate("xyz")})
    return cols


def _write(path: Path, cols, fields=RESET_FIELDS) -> Path:
    return write_ulog(path, [("vehicle_local_position", fields, cols)])


def _resets_said(said: list[str]) -> list[str]:
    return [m for m in said if "reset" in m]


# ------------------------------------------------------------------------------------- undone by default
def test_a_horizontal_reset_is_undone_in_enu_with_a_warning(tmp_path):
    """GNSS regained after dead reckoning: EKF2 moves its estimate 3 m north, 4 m west at sample 20. Before,
    the reader returned the 5 m jump as if the vehicle had flown it in 0.1 s (50 m/s)."""
    ts, ned, vel = _truth()
    path = _write(tmp_path / "gps.ulg", _columns(ts, ned, vel, xy={20: (3.0, -4.0)}))
    tr, said = read_with_warnings(path, read_ulog)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)  # continuous: the flight itself
    step = np.linalg.norm(np.diff(tr.positions, axis=0), axis=1)
    assert step.max() < 0.25  # 2.3 m/s at 10 Hz, no 5 m jump
    np.testing.assert_array_equal(tr.velocities, _enu(vel))  # velocities as logged
    assert said == [
        "gps.ulg, topic vehicle_local_position: undid 1 position reset of the estimator (1 horizontal at 2.000 s; "
        "the largest 5 m; times from the first sample): the positions are continuous, in the frame of the first "
        "sample, velocities as logged; resets='keep' keeps the jumps"
    ]


def test_keep_gives_the_estimate_as_logged_and_says_nothing(tmp_path):
    ts, ned, vel = _truth()
    path = _write(tmp_path / "gps.ulg", _columns(ts, ned, vel, xy={20: (3.0, -4.0)}, z={30: 1.5}))
    tr, said = read_with_warnings(path, read_ulog, resets="keep")
    d = pyulog.ULog(str(path)).get_dataset("vehicle_local_position").data
    np.testing.assert_array_equal(tr.positions, _enu(np.column_stack([d["x"], d["y"], d["z"]])))
    assert said == []
    assert np.linalg.norm(tr.positions[20] - tr.positions[19]) > 4.9  # the jump is there


def test_vertical_reset_sign_and_the_z_up_conversion(tmp_path):
    """A height-source switch: EKF2 moves z 2 m down (delta_z = +2, NED): the logged ENU height drops 2 m at
    sample 15; undone, the climb is continuous. A sign error would double the jump instead."""
    ts, ned, vel = _truth()
    path = _write(tmp_path / "baro.ulg", _columns(ts, ned, vel, z={15: 2.0}))
    raw = read_ulog(path, resets="keep")
    assert raw.positions[15, 2] - raw.positions[14, 2] == pytest.approx(0.05 - 2.0, abs=1e-5)
    with pytest.warns(UserWarning, match=r"undid 1 position reset of the estimator \(1 vertical at 1\.500 s; the "):
        tr = read_ulog(path)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)


def test_horizontal_and_vertical_resets_are_counted_and_undone_apart(tmp_path):
    """Each counter says which axes its delta moves. The delta fields keep the last reset's value on every
    later sample: a delta_z left from a reset before the log (counter unchanged) must not move z, and an xy
    reset must not apply delta_z."""
    ts, ned, vel = _truth()
    cols = _columns(
        ts, ned, vel, xy={10: (-1.0, 0.5), 35: (2.0, 2.0)}, z={25: -0.7}, counters=(4, 9), start_delta=((5, 5), 3)
    )
    tr, said = read_with_warnings(_write(tmp_path / "both.ulg", cols), read_ulog)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)
    (msg,) = _resets_said(said)
    assert "undid 3 position resets of the estimator (2 horizontal at 1.000 s, 3.500 s; 1 vertical at 2.500 s;" in msg
    assert "the largest 2.83 m;" in msg


def test_a_counter_that_wraps_from_255_to_0_is_one_reset(tmp_path):
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={12: (1.0, 1.0), 30: (-2.0, 0.0)}, counters=(254, 0))
    assert cols["xy_reset_counter"][29] == 255 and cols["xy_reset_counter"][30] == 0
    tr, said = read_with_warnings(_write(tmp_path / "wrap.ulg", cols), read_ulog)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)
    assert "undid 2 position resets of the estimator (2 horizontal at 1.200 s, 3.000 s;" in _resets_said(said)[0]


def test_resets_are_placed_in_time_order_whatever_the_file_order(tmp_path):
    """Two samples swapped in the file around a reset: the reset lies between them in time, not in the file."""
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={20: (3.0, -4.0)})
    order = np.arange(N)
    order[[19, 20]] = [20, 19]
    cols = {k: np.asarray(v)[order] for k, v in cols.items()}
    tr, said = read_with_warnings(_write(tmp_path / "swap.ulg", cols), read_ulog)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)
    assert any("1 of 50 samples was out of time order" in m for m in said)
    assert any("undid 1 position reset of the estimator (1 horizontal at 2.000 s;" in m for m in said)


def test_reset_at_a_sample_dropped_as_not_finite_still_moves_the_rest(tmp_path):
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={20: (3.0, -4.0)})
    cols["x"] = cols["x"].copy()
    cols["x"][20] = np.nan
    tr, said = read_with_warnings(_write(tmp_path / "nan.ulg", cols), read_ulog)
    keep = np.delete(np.arange(N), 20)
    np.testing.assert_allclose(tr.positions, _enu(ned[keep]), atol=1e-5)
    assert any("dropped 1 of 50 samples" in m for m in said)


# ----------------------------------------------------------------------------------- what cannot be undone
def test_counter_steps_by_two_between_logged_samples(tmp_path):
    """Two resets between two logged samples (the logger writes 10 Hz, EKF2 runs at 100+ Hz): the delta fields
    hold the last one only. That one is undone; the warning says that another one's jump may be left."""
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={20: (3.0, -4.0)})
    cols["xy_reset_counter"] = cols["xy_reset_counter"].copy()
    cols["xy_reset_counter"][20:] += 1  # two resets before sample 20; the logged delta is the last one's
    tr, said = read_with_warnings(_write(tmp_path / "two.ulg", cols), read_ulog)
    np.testing.assert_allclose(tr.positions, _enu(ned), atol=1e-5)
    assert any("undid 1 position reset of the estimator (1 horizontal at 2.000 s;" in m for m in said)
    assert any(
        "xy_reset_counter changes by more than 1 at 1 sample (several resets between two logged samples): only "
        "the last reset's delta is logged" in m
        for m in said
    ), said


def test_counters_without_delta_fields_keep_the_positions_and_say_so(tmp_path):
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={20: (3.0, -4.0)}, z={30: 1.0})
    fields = [f for f in RESET_FIELDS if not f[1].startswith("delta")]
    path = _write(tmp_path / "nodelta.ulg", {k: v for k, v in cols.items() if not k.startswith("delta")}, fields)
    tr, said = read_with_warnings(path, read_ulog)
    np.testing.assert_array_equal(tr.positions, read_ulog(path, resets="keep").positions)
    assert said == [
        "nodelta.ulg, topic vehicle_local_position: 1 horizontal reset (at 2.000 s) kept as logged: "
        "xy_reset_counter changes but the topic has no delta_xy[0], delta_xy[1]; 1 vertical reset (at 3.000 s) "
        "kept as logged: z_reset_counter changes but the topic has no delta_z"
    ]


def test_a_delta_that_is_not_finite_is_not_applied(tmp_path):
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, xy={20: (3.0, -4.0)}, z={30: 1.0})
    cols["delta_z"] = cols["delta_z"].copy()
    cols["delta_z"][30:] = np.nan
    tr, said = read_with_warnings(_write(tmp_path / "nand.ulg", cols), read_ulog)
    expect = _enu(ned)
    expect[30:, 2] -= 1.0  # the vertical jump stays
    np.testing.assert_allclose(tr.positions, expect, atol=1e-5)
    assert any("1 vertical reset (at 3.000 s) kept as logged: the delta logged is not finite" in m for m in said)


def test_no_reset_no_warning_and_the_positions_as_logged(tmp_path):
    ts, ned, vel = _truth()
    cols = _columns(ts, ned, vel, counters=(7, 3), start_delta=((1.0, -2.0), 0.5))  # resets before the log only
    tr, said = read_with_warnings(_write(tmp_path / "calm.ulg", cols), read_ulog)
    np.testing.assert_array_equal(tr.positions, _enu(ned))
    assert said == []


def test_vehicle_odometry_resets_are_named_not_undone(tmp_path):
    """vehicle_odometry's reset_counter sums EKF2's attitude, velocity and position resets and the topic has no
    deltas: the reader cannot undo them and says so (before: silently kept)."""
    ts, ned, vel = _truth()
    n = ts.shape[0]
    fields = [*ODOMETRY_FIELDS, ("uint8_t", "reset_counter", 0)]
    cols = {"timestamp": ts, "timestamp_sample": ts, "position": ned, "q": np.tile([1.0, 0, 0, 0], (n, 1))}
    counter = np.where(np.arange(n) >= 20, 0, 255)  # (wraps)
    cols.update(velocity=vel, pose_frame=np.ones(n), velocity_frame=np.ones(n), reset_counter=counter)
    path = write_ulog(tmp_path / "odom.ulg", [("vehicle_odometry", fields, cols)])
    tr, said = read_with_warnings(path, read_ulog, topic="vehicle_odometry")
    np.testing.assert_array_equal(tr.positions, _enu(ned))
    assert said == [
        "odom.ulg, topic vehicle_odometry: reset_counter changes at 1 sample (2.000 s from the first), the "
        "estimator's resets of attitude, velocity or position; vehicle_odometry logs no deltas, so any jump in "
        "position is kept as logged (topic vehicle_local_position has the deltas, and read_ulog undoes them)"
    ]
    assert read_with_warnings(path, read_ulog, topic="vehicle_odometry", resets="keep")[1] == []


@pytest.mark.parametrize(
    ("value", "exc", "match"),
    [
        ("drop", ValidationError, "resets must be one of 'undo', 'keep'; got str 'drop'"),
        (True, ValidationError, "resets must be one of 'undo', 'keep'; got bool True"),
    ],
)
def test_bad_resets_argument(tmp_path, value, exc, match):
    ts, ned, vel = _truth(5)
    path = _write(tmp_path / "a.ulg", _columns(ts, ned, vel))
    with pytest.raises(exc, match=match):
        read_ulog(path, resets=value)


# ------------------------------------------------------------------------------------------------ real log
@pytest.mark.shared
def test_real_ulog_reset_when_the_estimator_becomes_valid(shared_dir):
    """The SITL log: all of EKF2's counters step once, at sample 98 (9.704 s, when its position becomes valid),
    by under a millimetre. Undone: pyulog's positions less those deltas from sample 98 on; kept: pyulog's."""
    path = shared_dir / "data" / "logs" / "sample_px4_events.ulg"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    d = pyulog.ULog(str(path), ["vehicle_local_position"]).get_dataset("vehicle_local_position").data
    raw = _enu(np.column_stack([d["x"], d["y"], d["z"]]))
    assert np.flatnonzero(np.diff(d["xy_reset_counter"].astype(int))).tolist() == [97]
    assert np.flatnonzero(np.diff(d["z_reset_counter"].astype(int))).tolist() == [97]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kept = load_track(path)  # load_track reads with the default
        np.testing.assert_array_equal(read_ulog(path, resets="keep").positions, raw)
    tr, said = read_with_warnings(path, read_ulog)
    delta = _enu(np.column_stack([d["delta_xy[0]"], d["delta_xy[1]"], d["delta_z"]])[98:99])[0]
    expect = raw.copy()
    expect[98:] -= delta
    np.testing.assert_allclose(tr.positions, expect, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(kept.positions, tr.positions)
    assert np.abs(delta).max() > 0  # (the test sees the reset)
    assert any(
        "undid 2 position resets of the estimator (1 horizontal at 9.704 s; 1 vertical at 9.704 s; the largest "
        "0.000883 m;" in m
        for m in said
    ), said


# ------------------------------------------------------------------------------------- through load_track
def test_load_track_passes_resets_to_the_ulog_reader_and_refuses_it_elsewhere(tmp_path):
    """load_track (and through it the command line and the examples) reached only the default before."""
    ts, ned, vel = _truth()
    path = _write(tmp_path / "gps.ulg", _columns(ts, ned, vel, xy={20: (3.0, -4.0)}))
    with pytest.warns(UserWarning, match="undid 1 position reset"):
        undone = load_track(path)
    np.testing.assert_allclose(undone.positions, _enu(ned), atol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        kept = load_track(path, resets="keep")
    assert np.linalg.norm(kept.positions[20] - kept.positions[19]) > 4.9
    with pytest.raises(ValidationError, match="resets must be one of 'undo', 'keep'"):
        load_track(path, resets="drop")
    csv = tmp_path / "a.csv"
    csv.write_text("t,x,y,z\n0,0,0,0\n0.1,1,0,0\n")
    with pytest.raises(ValidationError, match="resets applies to ULog files; a.csv is a csv file"):
        load_track(csv, resets="keep")


def test_the_command_line_undoes_resets_unless_told_to_keep_them(tmp_path, capsys):
    """`hybridtraj predict` and `compare` read ULog files through load_track: --keep-resets reaches the reader,
    and is refused where no log is a ULog file."""
    from hybridtraj.cli import main

    ts, ned, vel = _truth(60)
    path = _write(tmp_path / "gps.ulg", _columns(ts, ned, vel, xy={40: (3.0, -4.0)}))
    rows = {}
    for keep in (False, True):
        out = tmp_path / f"keep{keep}.csv"
        argv = ["predict", str(path), "--out", str(out), "--method", "cv"] + (["--keep-resets"] if keep else [])
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            assert main(argv) == 0
        assert any("undid 1 position reset" in str(w.message) for w in said) is not keep
        rows[keep] = np.loadtxt(out, delimiter=",", skiprows=1)
    # the last forecast, 1 s past the last sample: on the flight's line, or 3 m north and 4 m west of it (ENU
    # x east, y north) where the jump is kept
    last = {k: r[-1] for k, r in rows.items()}
    ahead = _enu(ned)[-1] + _enu(vel)[-1] * (last[False][2] - last[False][0])
    assert np.linalg.norm(last[False][3:6] - ahead) < 0.05
    assert np.linalg.norm(last[True][3:6] - ahead - np.array([-4.0, 3.0, 0.0])) < 0.05
    csv = tmp_path / "a.csv"
    csv.write_text("t,x,y,z\n" + "".join(f"{0.1 * i:.1f},{i},0,0\n" for i in range(40)))
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(csv), "--out", str(tmp_path / "b.csv"), "--keep-resets"])
    assert exc.value.code == 2
    assert "--keep-resets applies to none of the logs" in capsys.readouterr().err
