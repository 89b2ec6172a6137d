"""The command line as a package (hybridtraj/cli/): a refused command leaves no folder behind, `grid` takes
`--threads` as `train` does, and `--stamp-errors` takes every share the library takes (each test fails on
the code before its fix)."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from hybridtraj.cli import _parser, main


def _csv(path, duration=6.0, rate=20.0):
    t = np.arange(0.0, duration, 1.0 / rate)
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * t])
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    return path


def _status(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # a usage error (2) or an output or log that cannot be used (a message: 1)
        return exc.code if isinstance(exc.code, int) else 1


@pytest.mark.parametrize(
    ("argv", "status", "message"),
    [
        (["train", "--out", "new/m.npz", "--anneal-at", "0.5"], 2, "--anneal-at needs --max-minutes"),
        (["train", "--out", "new/deeper/m.npz", "--data", "missing.npz"], 2, "missing.npz', which does not exist"),
        (["train", "--out", "kept/m.npz", "--record", "new/r.json", "--seed", str(2**70)], 2, "--seed must be"),
        (["simulate", "--out", "new/f.npz", "--duration", "2", "--flights", "1"], 2, "duration must be at least"),
        (["predict", "log.csv", "--out", "new/p.csv", "--topic", "pose"], 2, "--topic pose applies to none"),
        (["compare", "log.csv", "--methods", "cv", "--json", "new/s.json", "--index", "1"], 2, "--index 1 applies"),
        (["compare", "short.csv", "--methods", "cv", "--json", "new/s.json"], 1, "no log is long enough"),
        (["grid", "--out", "new/grid", "--seed", str(2**70)], 2, "hybridtraj grid: --seed must be"),
        (["export", "--model", "missing.npz", "--onnx", "new/m.onnx"], 2, "an existing checkpoint file"),
    ],
)
def test_a_refused_command_leaves_no_folder_behind(argv, status, message, tmp_path, monkeypatch, capsys):
    """The output folders were created before the options were checked: every refusal here left new/ (or
    new/deeper/) behind, empty. A folder that was there before stays."""
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "log.csv")
    _csv(tmp_path / "short.csv", duration=2.0)
    (tmp_path / "kept").mkdir()
    before = sorted(os.listdir(tmp_path))
    assert _status(argv) == status
    assert message in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == before and not any((tmp_path / "kept").iterdir())


def test_a_refused_second_output_leaves_the_first_ones_folder_out(tmp_path):
    """Each output was checked, and its folder created, in turn: a --plot refused for its suffix came after
    --json's folder had been made."""
    log = _csv(tmp_path / "log.csv")
    argv = ["compare", str(log), "--methods", "cv", "--json", str(tmp_path / "j" / "s.json")]
    with pytest.raises(SystemExit, match=r"--plot .*out.xyz: expected a suffix matplotlib writes"):
        main([*argv, "--plot", str(tmp_path / "p" / "out.xyz")])
    assert sorted(os.listdir(tmp_path)) == ["log.csv"]


def test_a_command_that_succeeds_keeps_its_new_folders(tmp_path):
    log = _csv(tmp_path / "log.csv")
    out = tmp_path / "a" / "b" / "p.csv"
    assert main(["predict", str(log), "--out", str(out)]) == 0
    assert out.is_file()


@pytest.fixture
def grid_call(monkeypatch):
    """run_grid replaced by one that records its arguments (the grid itself takes hours)."""
    import hybridtraj.learned.pipeline as pipeline

    calls = []
    monkeypatch.setattr(pipeline, "run_grid", lambda out, **kw: calls.append((out, kw)) or [])
    return calls


def test_grid_takes_threads_as_train_does(tmp_path, grid_call, capsys):
    """`hybridtraj grid --threads 3` was refused ("unrecognized arguments"), where train takes it."""
    from hybridtraj.learned.train import TrainConfig

    assert main(["grid", "--out", str(tmp_path / "g"), "--threads", "3", "--quiet"]) == 0
    assert main(["grid", "--out", str(tmp_path / "g"), "--quiet"]) == 0
    assert [kw["train_config"].threads for _, kw in grid_call] == [3, TrainConfig().threads]
    for command in ("train", "grid"):  # the same validation, and the same default said in the help
        with pytest.raises(SystemExit) as exc:
            main([command, "--out", str(tmp_path / "x"), "--threads", "0"])
        assert exc.value.code == 2
        assert "argument --threads: expected a positive integer; got 0" in capsys.readouterr().err
        sub = {a.dest: a for a in _parser()._actions if a.dest == "command"}["command"].choices[command]
        (threads,) = (a for a in sub._actions if a.dest == "threads")
        assert re.search(r"\(default (\d+)\)", threads.help).group(1) == str(TrainConfig().threads)


def test_stamp_errors_takes_a_share_of_one(tmp_path, monkeypatch, capsys):
    """--stamp-errors 1 (every flight) was refused ("expected a number in [0, 1)") although train_model and
    the record take a share in [0, 1]."""
    import hybridtraj.learned.pipeline as pipeline
    from hybridtraj._validation import check_share
    from hybridtraj.exceptions import ValidationError

    seen = []

    def capture(cfg, **kw):
        seen.append(kw["stamp_error_share"])
        raise ValidationError("stopped before training")  # what the test needs was seen

    monkeypatch.setattr(pipeline, "train_model", capture)
    assert main(["train", "--out", str(tmp_path / "m.npz"), "--stamp-errors", "1", "--quiet"]) == 2
    assert seen == [check_share("stamp_error_share", 1.0, include_one=True)]
    assert "stopped before training" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", str(tmp_path / "m.npz"), "--stamp-errors", "1.5"])
    assert exc.value.code == 2
    assert "argument --stamp-errors: expected a share in [0, 1]; got 1.5" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == []


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["predict", "log.csv", "--out", "log.csv"], "--out log.csv"),
        (["compare", "log.csv", "--methods", "cv", "--json", "./log.csv"], "--json ./log.csv"),
        (["predict", "log.csv", "--out", "link.csv"], "--out link.csv"),  # the same file by another name
        (["train", "--data", "f.npz", "--out", "f.npz"], "--out f.npz"),
        (["train", "--teachers", "t.npz", "--distill", "0.5", "--out", "m.npz", "--record", "t.npz"], "--record t.npz"),
        (["export", "--model", "m.npz", "--onnx", "m.npz"], "--onnx m.npz"),
    ],
)
def test_an_output_that_names_an_input_is_refused(argv, option, tmp_path, monkeypatch, capsys):
    """`predict LOG --out LOG` replaced the log by its forecasts (status 0), `compare LOG --json LOG` by the
    figures; an output over a flights file, a teacher or the checkpoint to export was no better."""
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "log.csv")
    (tmp_path / "link.csv").symlink_to(tmp_path / "log.csv")
    for name in ("f.npz", "t.npz", "m.npz"):
        (tmp_path / name).write_bytes(b"an input")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{option}: expected a file other than " in err and "which it would overwrite" in err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
