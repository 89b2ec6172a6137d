"""`hybridtraj predict` and `hybridtraj compare` on logs of every format, end to end on files written here."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _logs import ODOMETRY_FIELDS, Msgs, write_ros2_bag, write_ulog

from hybridtraj import Predictor, ValidationError
from hybridtraj.cli import PREDICT_COLUMNS, main

pytest.importorskip("rosbags")

RATE = 20.0  # Hz


def _helix(duration: float = 8.0, t0: float = 100.0):
    """A smooth climbing circle: times (N,) and positions (N, 3)."""
    t = t0 + np.arange(int(duration * RATE)) / RATE
    w = 0.6
    s = t - t0
    return t, np.column_stack([5.0 * np.cos(w * s), 5.0 * np.sin(w * s), 2.0 + 0.3 * s])


def _write_csv(path: Path, t, p) -> Path:
    rows = "\n".join(f"{ti:.6f},{a:.9f},{b:.9f},{c:.9f}" for ti, (a, b, c) in zip(t, p, strict=True))
    path.write_text("t,x,y,z\n" + rows + "\n")
    return path


def _write_tum(path: Path, t, p) -> Path:
    rows = "\n".join(f"{ti:.6f} {a:.9f} {b:.9f} {c:.9f} 0 0 0 1" for ti, (a, b, c) in zip(t, p, strict=True))
    path.write_text("# t x y z qx qy qz qw\n" + rows + "\n")
    return path


def _write_bag(path: Path, t, p) -> Path:
    msgs = Msgs()
    poses = [(int(round(ti * 1e9)), msgs.pose_stamped(int(round(ti * 1e9)), pi)) for ti, pi in zip(t, p, strict=True)]
    strings = [(int(t[0] * 1e9), msgs.T["std_msgs/msg/String"](data="x"))]
    return write_ros2_bag(
        path,
        "mcap",
        [
            ("/drone/pose", "geometry_msgs/msg/PoseStamped", poses),
            ("/other/pose", "geometry_msgs/msg/PoseStamped", poses[::2]),
            ("/chat", "std_msgs/msg/String", strings),
        ],
    )


def _read_forecasts(path: Path) -> np.ndarray:
    assert path.read_text().splitlines()[0] == ",".join(PREDICT_COLUMNS) == "t,k,t_forecast,x,y,z,sxx,syy,szz"
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


# ------------------------------------------------------------------------------------------------ predict
def test_predict_streams_a_forecast_at_every_sample(tmp_path, capsys):
    n = 40
    t = 10.0 + 0.1 * np.arange(n)
    p = np.column_stack([1.0 + 2.0 * (t - 10), -3.0 + 0.5 * (t - 10), np.full(n, 4.0)])  # constant velocity
    log = _write_csv(tmp_path / "line.csv", t, p)
    out = tmp_path / "f.csv"
    assert main(["predict", str(log), "--out", str(out)]) == 0
    rows = _read_forecasts(out)
    m = Predictor("cv").min_samples
    assert rows.shape == ((n - m + 1) * 10, 9)
    np.testing.assert_array_equal(np.unique(rows[:, 0]), np.round(t[m - 1 :], 6))
    np.testing.assert_array_equal(rows[:, 1], np.tile(np.arange(1, 11), n - m + 1))
    np.testing.assert_allclose(rows[:, 2], rows[:, 0] + 0.1 * rows[:, 1], rtol=0, atol=1e-9)
    # a noise-free constant-velocity track is forecast exactly, with a positive variance growing with k
    s = rows[:, 2] - 10.0
    truth = np.column_stack([1.0 + 2.0 * s, -3.0 + 0.5 * s, np.full_like(s, 4.0)])
    np.testing.assert_allclose(rows[:, 3:6], truth, rtol=0, atol=1e-6)
    var = rows[:, 6:9].reshape(-1, 10, 3)
    assert np.all(var > 0) and np.all(np.diff(var, axis=1) >= 0)
    # the last forecast equals the library's own streaming forecast on the same samples
    pred = Predictor("cv")
    for ti, pi in zip(t, p, strict=True):
        pred.update(float(np.round(ti, 6)), np.round(pi, 9))
    f = pred.forecast()
    np.testing.assert_allclose(rows[-10:, 3:6], f.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[-10:, 6:9], np.diagonal(f.position_cov, axis1=1, axis2=2), rtol=0, atol=1e-15)
    text = capsys.readouterr().out
    assert f"line: {n} samples, {n - m + 1} forecasts of 10 steps (cv), 0 samples rejected; wrote {out}" in text


def test_predict_on_a_ros2_bag_with_topic_and_method(tmp_path):
    t, p = _helix(3.0)
    bag = _write_bag(tmp_path / "tracker_bag", t, p)
    out = tmp_path / "f.csv"
    assert main(["predict", str(bag), "--out", str(out), "--method", "poly", "--topic", "/other/pose"]) == 0
    rows = _read_forecasts(out)
    m = Predictor("poly").min_samples
    n = len(t[::2])
    assert rows.shape == ((n - m + 1) * 10, 9)
    np.testing.assert_allclose(np.unique(rows[:, 0]), t[::2][m - 1 :], rtol=0, atol=1e-6)
    with pytest.raises(SystemExit, match=r"cannot read .*tracker_bag: topic must name one pose topic of tracker_bag"):
        main(["predict", str(bag), "--out", str(out)])  # two pose topics: --topic is needed


def test_predict_counts_samples_the_stream_rejects(tmp_path, monkeypatch, capsys):
    t, p = _helix(2.0)
    log = _write_tum(tmp_path / "walk.txt", t, p)
    original = Predictor.update
    calls = {"n": 0}

    def flaky(self, ti, pi):
        calls["n"] += 1
        if calls["n"] % 4 == 0:
            raise ValidationError("t must be later than the previous sample")
        return original(self, ti, pi)

    monkeypatch.setattr(Predictor, "update", flaky)
    out = tmp_path / "f.csv"
    with pytest.warns(UserWarning, match=rf"walk.txt: the stream rejected {len(t) // 4} of {len(t)} samples"):
        assert main(["predict", str(log), "--out", str(out)]) == 0
    rows = _read_forecasts(out)
    assert rows.shape[0] == (len(t) - len(t) // 4 - Predictor("cv").min_samples + 1) * 10
    assert f"{len(t) // 4} samples rejected" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [["predict", "x.csv"], ["predict", "x.csv", "--out", "f.csv", "--method", "kalman"], ["predict", "--out", "f.csv"]],
)
def test_predict_usage_errors_exit_2(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_predict_unreadable_log_is_a_clear_exit(tmp_path):
    with pytest.raises(SystemExit, match=r"hybridtraj: cannot read .*missing.ulg: path must name an existing log file"):
        main(["predict", str(tmp_path / "missing.ulg"), "--out", str(tmp_path / "f.csv")])
    assert not (tmp_path / "f.csv").exists()


# ------------------------------------------------------------------------------------------------ compare
def test_compare_reads_every_format(tmp_path, capsys):
    t, p = _helix(8.0)
    logs = [
        _write_tum(tmp_path / "walk_1.txt", t, p),
        _write_bag(tmp_path / "tracker_bag", t, p),
        _write_csv(tmp_path / "flight_1.csv", t - t[0], p),
    ]
    js = tmp_path / "c.json"
    argv = ["compare", *map(str, logs), "--topic", "/drone/pose", "--methods", "cv,poly", "--stride", "5"]
    assert main([*argv, "--noise", "0", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert set(data["methods"]) == {"cv", "poly"}
    assert set(data["windows_by_family"]) == {"walk", "tracker", "flight"}  # family = file-name prefix
    counts = set(data["windows_by_family"].values())
    assert len(counts) == 1 and counts.pop() > 5  # the same flight in three formats: the same windows
    for m in data["methods"].values():
        fams = m["families"]
        # the same samples give the same figures whatever the format
        assert fams["walk"]["rmse"] == pytest.approx(fams["tracker"]["rmse"], rel=1e-6)
        assert fams["walk"]["rmse"] == pytest.approx(fams["flight"]["rmse"], rel=1e-6)
        assert np.isfinite(m["rmse"]) and len(m["rmse_by_step"]) == 10
    assert "[rmse, sigma=0.0 m]" in capsys.readouterr().out


def test_compare_unknown_topic_lists_the_topics(tmp_path):
    t, p = _helix(4.0)
    bag = _write_bag(tmp_path / "tracker_bag", t, p)
    with pytest.raises(SystemExit, match=r"got '/gps'; topics present: /chat \(std_msgs/msg/String, 1 messages\)"):
        main(["compare", str(bag), "--topic", "/gps", "--methods", "cv"])


def _write_odometry_ulog(path: Path, t, p) -> Path:
    """vehicle_odometry in NED (x north = y_enu, y east = x_enu, z down = -z_enu)."""
    n = t.shape[0]
    us = np.round(t * 1e6).astype(np.uint64)
    ned = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])
    cols = {"timestamp": us, "timestamp_sample": us, "position": ned, "q": np.tile([1.0, 0, 0, 0], (n, 1))}
    cols.update(velocity=np.zeros((n, 3)), pose_frame=np.ones(n), velocity_frame=np.ones(n))
    return write_ulog(path, [("vehicle_odometry", ODOMETRY_FIELDS, cols)])


def test_compare_takes_a_ulog_topic_and_a_bag_topic(tmp_path, capsys):
    t, p = _helix(6.0)
    ulog = _write_odometry_ulog(tmp_path / "px4_1.ulg", t, p)
    bag = _write_bag(tmp_path / "tracker_bag", t, p)
    js = tmp_path / "c.json"
    argv = ["compare", str(ulog), str(bag), "--methods", "poly", "--stride", "5", "--noise", "0", "--json", str(js)]
    assert main([*argv, "--topic", "/drone/pose", "--topic", "vehicle_odometry"]) == 0
    fams = json.loads(js.read_text())["methods"]["poly"]["families"]
    assert set(fams) == {"px4", "tracker"}
    assert fams["px4"]["rmse"] == pytest.approx(fams["tracker"]["rmse"], rel=1e-3)  # float32 in the ULog
    capsys.readouterr()
    csv = _write_csv(tmp_path / "flight_1.csv", t, p)
    for bad, said in (
        (
            [*argv, "--topic", "/a", "--topic", "/b"],
            "--topic takes one ULog topic and one bag topic at most; got /a, /b",
        ),
        (["compare", str(csv), "--topic", "/drone/pose", "--methods", "cv"], "--topic /drone/pose applies to none"),
        (
            ["predict", str(csv), "--topic", "vehicle_odometry", "--out", str(tmp_path / "f.csv")],
            "--topic vehicle_odometry applies to none of the logs",
        ),
    ):
        with pytest.raises(SystemExit) as exc:  # options that do not fit the logs: status 2, as bad options
            main(bad)
        assert exc.value.code == 2 and said in capsys.readouterr().err


def test_a_bag_topic_named_like_a_ulog_topic_reaches_the_bag(tmp_path):
    t, p = _helix(4.0)
    msgs = Msgs()
    poses = [(int(round(ti * 1e9)), msgs.pose_stamped(int(round(ti * 1e9)), pi)) for ti, pi in zip(t, p, strict=True)]
    bag = write_ros2_bag(
        tmp_path / "named_bag",
        "sqlite3",
        [
            ("vehicle_odometry", "geometry_msgs/msg/PoseStamped", poses),
            ("/other", "geometry_msgs/msg/PoseStamped", poses[::2]),
        ],
    )
    js = tmp_path / "c.json"
    argv = ["compare", str(bag), "--topic", "vehicle_odometry", "--methods", "cv", "--stride", "5", "--noise", "0"]
    assert main([*argv, "--json", str(js)]) == 0  # no ULog among the logs: the name is the bag's topic
    assert json.loads(js.read_text())["windows_by_family"]["named"] >= 1  # before: "applies to none of the logs"


def test_predict_and_compare_take_the_index_of_a_pose_array(tmp_path, capsys):
    t, p = _helix(6.0)
    msgs = Msgs()
    arrays = [
        (int(round(ti * 1e9)), msgs.pose_array(int(round(ti * 1e9)), [pi, pi + 10.0]))
        for ti, pi in zip(t, p, strict=True)
    ]
    bag = write_ros2_bag(tmp_path / "targets_bag", "sqlite3", [("/targets", "geometry_msgs/msg/PoseArray", arrays)])
    out = tmp_path / "f.csv"
    with pytest.raises(SystemExit, match=r"index must choose a target of targets_bag, topic /targets"):
        main(["predict", str(bag), "--out", str(out)])  # two targets: --index is needed
    rows = {}
    for index in (0, 1):
        assert main(["predict", str(bag), "--out", str(out), "--index", str(index)]) == 0
        rows[index] = _read_forecasts(out)
    np.testing.assert_allclose(rows[1][:, 3:6] - rows[0][:, 3:6], 10.0, atol=1e-6)  # the second target, 10 m off
    js = tmp_path / "c.json"
    argv = ["compare", str(bag), "--index", "1", "--methods", "cv", "--stride", "5", "--noise", "0", "--json", str(js)]
    assert main(argv) == 0 and json.loads(js.read_text())["windows_by_family"]["targets"] >= 1
    capsys.readouterr()
    csv = _write_csv(tmp_path / "flight_1.csv", t, p)
    for bad, said in (
        (["predict", str(csv), "--index", "0", "--out", str(out)], "--index 0 applies to none of the logs (bags"),
        (["predict", str(bag), "--index", "-1", "--out", str(out)], "expected a non-negative integer; got -1"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(bad)
        assert exc.value.code == 2 and said in capsys.readouterr().err


def test_index_applies_to_the_bags_that_have_a_pose_array(tmp_path, capsys):
    """--index on a bag of PoseStamped is an option that does not fit the log: status 2 (it was 1, "cannot
    read"); beside a PoseArray bag it is that bag's, and compare reads both (it failed outright)."""
    t, p = _helix(6.0)
    msgs = Msgs()
    stamps = [int(round(ti * 1e9)) for ti in t]
    arrays = [(s, msgs.pose_array(s, [pi, pi + 10.0])) for s, pi in zip(stamps, p, strict=True)]
    poses = [(s, msgs.pose_stamped(s, pi)) for s, pi in zip(stamps, p, strict=True)]
    targets = write_ros2_bag(tmp_path / "targets_bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseArray", arrays)])
    single = write_ros2_bag(tmp_path / "single_bag", "sqlite3", [("/pose", "geometry_msgs/msg/PoseStamped", poses)])
    out = tmp_path / "f.csv"
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(single), "--index", "0", "--out", str(out)])
    assert exc.value.code == 2 and "--index 0 applies to none of the logs" in capsys.readouterr().err
    js = tmp_path / "c.json"
    argv = ["compare", str(targets), str(single), "--index", "1", "--methods", "cv", "--stride", "5", "--noise", "0"]
    assert main([*argv, "--json", str(js)]) == 0
    assert set(json.loads(js.read_text())["windows_by_family"]) == {"targets", "single"}


def test_an_unsupported_ulog_topic_is_named_as_such(tmp_path, capsys):
    t, p = _helix(3.0)
    ulog = _write_odometry_ulog(tmp_path / "px4_1.ulg", t, p)
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(ulog), "--topic", "vehicle_global_position", "--out", str(tmp_path / "f.csv")])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert (
        "--topic vehicle_global_position is not a ULog topic hybridtraj reads (and no log is a bag); ULog files give "
        "a track from vehicle_local_position or vehicle_odometry" in err
    ), err
