"""The command line refuses what it cannot do before doing the work, says so without a traceback, and keeps a
log's own frame; the quadrotor forecaster gates a wild last sample and refuses unstable rollout steps (each
test fails on the code before its fix)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import hybridtraj
from hybridtraj import Predictor
from hybridtraj.cli import main
from hybridtraj.exceptions import ValidationError
from hybridtraj.physics import QuadrotorForecaster


def _csv(path, duration=6.0, rate=20.0):
    t = np.arange(0.0, duration, 1.0 / rate)
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * t])
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    return path


def test_compare_without_a_single_window_fails(tmp_path, capsys):
    log = _csv(tmp_path / "short.csv", duration=2.0)
    assert main(["compare", str(log), "--methods", "cv", "--json", str(tmp_path / "s.json")]) == 1  # the log
    assert "no log is long enough for one window" in capsys.readouterr().err
    assert not (tmp_path / "s.json").exists()


def test_compare_names_the_logs_it_leaves_out(tmp_path, capsys):
    """A log too short for a window used to vanish from the tables without a word; a --time-scale meant for
    one log that would squeeze another into nanoseconds is refused."""
    long, short = _csv(tmp_path / "long_a.csv"), _csv(tmp_path / "short_b.csv", duration=2.0)
    with pytest.warns(UserWarning, match=r"1 of 2 logs are too short for one window .*: .*short_b.csv \(1.95 s\)"):
        assert main(["compare", str(long), str(short), "--methods", "cv"]) == 0
    assert "long" in capsys.readouterr().out
    ns = tmp_path / "ns_c.csv"
    t = np.arange(0, 6e9, 5e7)
    np.savetxt(ns, np.column_stack([t, np.zeros((t.size, 3))]), delimiter=",", header="t,x,y,z", comments="")
    with pytest.raises(SystemExit, match=r"cannot read .*long_a.csv: .*median step is 5e-11 s, no position log"):
        main(["compare", str(ns), str(long), "--methods", "cv", "--time-scale", "1e-9"])


def test_outputs_are_checked_before_the_work(tmp_path):
    log = _csv(tmp_path / "log.csv")
    with pytest.raises(SystemExit, match="--json .*: expected a file to write; got a directory"):
        main(["compare", str(log), "--methods", "cv", "--json", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"--plot .*out.xyz: expected a suffix matplotlib writes .*got '.xyz'"):
        main(["compare", str(log), "--methods", "cv", "--plot", str(tmp_path / "out.xyz")])
    (tmp_path / "afile").write_text("x")
    with pytest.raises(SystemExit, match="cannot create"):
        main(["predict", str(log), "--out", str(tmp_path / "afile" / "p.csv")])


def test_missing_output_folders_are_created(tmp_path, capsys):
    log = _csv(tmp_path / "log.csv")
    out = tmp_path / "new" / "deeper" / "s.json"
    assert main(["compare", str(log), "--methods", "cv", "--json", str(out)]) == 0
    assert out.is_file()
    pred = tmp_path / "also" / "new" / "p.csv"
    assert main(["predict", str(log), "--out", str(pred)]) == 0
    assert pred.is_file()


def test_a_plot_without_suffix_is_named_as_written(tmp_path, capsys):
    log = _csv(tmp_path / "log.csv")
    assert main(["compare", str(log), "--methods", "cv", "--plot", str(tmp_path / "noext")]) == 0
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'noext.png'}" in out and f"wrote {tmp_path / 'noext_time.png'}" in out
    assert (tmp_path / "noext.png").is_file() and (tmp_path / "noext_time.png").is_file()


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--duration", "0", "--out", "x.npz"],
        ["simulate", "--duration", "inf", "--out", "x.npz"],
        ["simulate", "--rate", "0", "--out", "x.npz"],
        ["demo", "--seed", "-1"],
        ["demo", "--noise", "inf"],
        ["demo", "--methods", "cv,cv"],
        ["train", "--out", "m.npz", "--max-minutes", "0"],
        ["train", "--out", "m.npz", "--max-minutes", "nan"],
    ],
)
def test_bad_numbers_are_refused_by_the_parser(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error: argument" in capsys.readouterr().err


def test_contradictory_options_are_refused(tmp_path, capsys):
    data = tmp_path / "f.npz"
    assert main(["train", "--data", str(data), "--flights", "9", "--out", str(tmp_path / "m.npz")]) == 2
    assert "--flights would simulate other flights and would be ignored" in capsys.readouterr().err
    args = ["simulate", "--ideal", "--vehicle", "pointmass", "--flights", "1", "--out", str(tmp_path / "s.npz")]
    assert main(args) == 2
    assert "--ideal writes the ideal curves, which no vehicle flies" in capsys.readouterr().err


def test_export_of_a_missing_model_says_so(tmp_path, capsys):
    args = ["export", "--model", str(tmp_path / "missing.npz"), "--onnx", str(tmp_path / "m.onnx")]
    assert main(args) == 2
    assert "hybridtraj export: path must name an existing checkpoint file" in capsys.readouterr().err


def test_predict_keeps_the_logs_own_frame(tmp_path, capsys):
    """The protocol's NED -> ENU rule for the ansfl family is the evaluation's, not a forecast's."""
    a = _csv(tmp_path / "myflight.csv")
    b = tmp_path / "ansfl_straight_3.csv"
    b.write_text(a.read_text())
    for log in (a, b):
        assert main(["predict", str(log), "--out", str(log.with_suffix(".out"))]) == 0
    ra = np.loadtxt(a.with_suffix(".out"), delimiter=",", skiprows=1)
    rb = np.loadtxt(b.with_suffix(".out"), delimiter=",", skiprows=1)
    np.testing.assert_array_equal(ra, rb)


@pytest.mark.parametrize("offset", [5.0, 50.0])
def test_quadrotor_gates_a_wild_last_sample(offset):
    """In a stream every outlier is the last sample when it arrives (before: 18.9 m for a 5 m outlier on a
    1 m/s line whose truth is 3 m, with a 0.44 m standard deviation)."""
    t = np.arange(21) * 0.1
    p = np.column_stack([t, 0 * t, 5 + 0 * t])
    p[-1, 0] += offset
    f = Predictor("quadrotor").predict(t, p)
    assert abs(f.positions[-1, 0] - 3.0) < 0.3


def test_quadrotor_refuses_an_unstable_rollout_step():
    with pytest.raises(ValidationError, match=r"dt must be at most 0.1 s .*; got 0.2"):
        QuadrotorForecaster(dt=0.2)


def test_quadrotor_stream_warm_start_shifts_by_the_elapsed_intervals():
    """Through the Predictor (histories relative to their last sample) the warm start is shifted by one
    interval per 0.1 s sample (before: never shifted, the previous fit reused as if no time had passed)."""
    pred = Predictor("quadrotor")
    shifts = []
    mhe = pred.forecaster.mhe
    original = mhe.shift
    mhe.shift = lambda sol, k: (shifts.append(k), original(sol, k))[1]
    t = np.arange(40) * 0.1 + 1.7e9
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * (t - t[0])]) + 1e5
    last = None
    for ti, pi in zip(t, p, strict=True):
        pred.update(ti, pi)
        if pred.stream_length >= pred.min_samples:
            last = pred.forecast()
    assert shifts and set(shifts) == {1}
    cold = Predictor("quadrotor").predict(t[-21:], p[-21:])
    np.testing.assert_allclose(last.positions, cold.positions, atol=1e-3)


def test_quadrotor_window_that_cannot_fit_is_said():
    t = np.arange(21) * 0.1
    p = np.column_stack([t, 0 * t, 5 + 0 * t])
    with pytest.warns(UserWarning, match="only 6 of the 11 knots of the 0.5 s window hold samples"):
        f = Predictor(forecaster=QuadrotorForecaster(window=0.5)).predict(t, p)
    np.testing.assert_allclose(f.positions[-1], [3.0, 0.0, 5.0], atol=0.05)  # the front end's state stands in
    with pytest.raises(ValidationError, match=r"history must cover the 3 s that quadrotor needs"):
        Predictor(forecaster=QuadrotorForecaster(window=3.0))
    with pytest.raises(ValidationError, match="intervals must be at least 7"):
        QuadrotorForecaster(intervals=5)


def test_a_failed_fit_leaves_no_stale_warm_start(monkeypatch):
    fc = QuadrotorForecaster()
    t = np.arange(21) * 0.1
    p = np.column_stack([t, 0 * t, 5 + 0 * t])
    fc.fit(t[None], p[None])
    assert fc._last is not None
    real = fc.mhe.fit

    def failing(*args, **kw):  # IPOPT not converging
        sol, cov = real(*args, **kw)
        return dataclasses.replace(sol, success=False), cov

    monkeypatch.setattr(fc.mhe, "fit", failing)
    with pytest.warns(RuntimeWarning, match="IPOPT stopped without converging"):
        fc.fit(t[None], p[None])
    assert fc._last is None


def test_time_scale_reads_logs_stamped_in_nanoseconds(tmp_path, capsys):
    t = np.arange(0.0, 8.0, 0.05)
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * t])
    log = tmp_path / "ns.csv"
    np.savetxt(log, np.column_stack([t * 1e9 + 1.7e18, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    with pytest.raises(SystemExit, match="nanoseconds or microseconds read as seconds.*--time-scale"):
        main(["compare", str(log), "--methods", "cv"])
    assert main(["compare", str(log), "--methods", "cv", "--time-scale", "1e-9"]) == 0
    out = tmp_path / "p.csv"
    assert main(["predict", str(log), "--out", str(out), "--time-scale", "1e-9"]) == 0
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(np.unique(rows[:, 0]))[:5], 0.05, atol=1e-3)
    euroc = tmp_path / "data.csv"  # an EuRoC ground-truth file states its unit (ns) in its header
    euroc.write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m]\n"
        + "".join(f"{int(1.4e18 + k * 5e7)},{x:.4f},{y:.4f},{z:.4f}\n" for k, (x, y, z) in enumerate(p))
    )
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["compare", str(euroc), "--time-scale", "2", "--methods", "cv"])
    assert exc.value.code == 2 and "--time-scale 2 applies to none of the logs" in capsys.readouterr().err


def test_the_librarys_warnings_are_one_line_that_names_the_command(tmp_path, capsys):
    log = _csv(tmp_path / "log.csv")
    rows = log.read_text().splitlines()
    log.write_text("\n".join([*rows[:40], rows[40], *rows[40:]]) + "\n")  # one sample logged twice
    assert main(["compare", str(log), "--methods", "cv"], plain_warnings=True) == 0
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if "warning" in x]
    assert lines and all(x.startswith("hybridtraj compare: warning: ") for x in lines), err
    assert "UserWarning" not in err and ".py:" not in err  # no Python file, line or source line
    assert "dropped 1 of 121 sample that repeat" in err and "out of time order" not in err  # only what happened
    import warnings

    assert "cli" not in getattr(warnings.showwarning, "__module__", "")  # restored after the command
    from hybridtraj.cli import _warning_printer

    shown = []
    monkeypatch_show = warnings.showwarning
    try:
        warnings.showwarning = lambda *a, **k: shown.append(a[1])  # what the printer hands on
        show = _warning_printer("compare")
        package_file = str(Path(hybridtraj.__file__))
        show(RuntimeWarning("invalid value encountered in divide"), RuntimeWarning, package_file, 1)
        show(DeprecationWarning("x is deprecated"), DeprecationWarning, package_file, 1)
    finally:
        warnings.showwarning = monkeypatch_show
    assert shown == [RuntimeWarning, DeprecationWarning]  # numpy's and deprecations keep Python's format
    assert "invalid value" not in capsys.readouterr().err
    with pytest.warns(UserWarning, match="repeat an earlier sample.s time"):  # a caller's own machinery
        assert main(["compare", str(log), "--methods", "cv"]) == 0


def test_a_missing_shipped_model_is_a_library_error_in_every_command(tmp_path, capsys, monkeypatch):
    import hybridtraj._paths

    log = _csv(tmp_path / "log.csv")
    monkeypatch.setattr(hybridtraj._paths, "default_model_path", lambda: tmp_path / "absent.npz")
    for argv in (
        ["predict", str(log), "--method", "default", "--out", str(tmp_path / "f.csv")],
        ["compare", str(log), "--methods", "default"],
    ):
        assert main(argv) == 2  # predict exited 1 before, compare 2
        assert "ships no default model" in capsys.readouterr().err


def test_predict_on_a_log_too_short_for_one_forecast_fails(tmp_path, capsys):
    log = _csv(tmp_path / "short.csv", duration=0.2, rate=20.0)  # 4 samples: a forecast needs 5
    out = tmp_path / "f.csv"
    assert main(["predict", str(log), "--out", str(out)]) == 1  # before: 0, and an empty table
    assert "no forecast" in capsys.readouterr().err and not out.exists()


def test_the_left_out_logs_warning_names_the_command_once(tmp_path, capsys):
    """It read "hybridtraj compare: warning: hybridtraj compare: 1 of 2 logs are too short ..."."""
    long, short = _csv(tmp_path / "long_a.csv"), _csv(tmp_path / "short_b.csv", duration=2.0)
    assert main(["compare", str(long), str(short), "--methods", "cv"], plain_warnings=True) == 0
    line = next(x for x in capsys.readouterr().err.splitlines() if "too short for one window" in x)
    assert line.startswith("hybridtraj compare: warning: 1 of 2 logs are too short") and line.count("hybridtraj") == 1
