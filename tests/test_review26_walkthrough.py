"""Review 26, the README walked through as a new user: the example scripts and the command line on plausible
input (a bag with several pose topics, a figure path that cannot be written, a log too short for one window).

Each test failed before its fix: see the docstrings.
"""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

from hybridtraj.cli import _parser, main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name=f"example_{name}")["main"]


def _log(folder: Path, name: str, duration: float) -> Path:
    """A slow circle at 20 Hz (t,x,y,z)."""
    t = np.arange(int(duration / 0.05)) * 0.05
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * t])
    path = folder / name
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    return path


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    torch = pytest.importorskip("torch")
    old = torch.get_num_threads()
    yield
    torch.set_num_threads(old)  # the examples set their own


def _bag(shared_dir: Path) -> Path:
    bag = shared_dir / "data" / "logs" / "ROS_example.bag"
    if not bag.is_file():
        pytest.skip(f"{bag} is absent")
    return bag


def test_noise_sweep_reads_the_pose_topic_of_a_bag(shared_dir, tmp_path, capsys):
    """The repository's ROS 1 bag holds three pose topics; the reader's message says "pass --topic", which
    noise_sweep.py refused (before: "unrecognized arguments: --topic", status 2; no bag of several topics
    could be swept)."""
    argv = [str(_bag(shared_dir)), "--topic", "groundtruth", "--noise", "0", "--stride", "50"]
    argv += ["--vector", str(tmp_path / "none.pth"), "--plot", str(tmp_path / "ns.png")]
    assert _main("noise_sweep")(argv) == 0
    assert "mean over 1 families of 1 logs" in capsys.readouterr().out
    assert (tmp_path / "ns.png").is_file()


def test_finetune_on_logs_reads_the_pose_topic_of_a_bag(shared_dir, tmp_path, capsys):
    """finetune_on_logs.py's docstring shows ``--test d.bag``; it had no --topic (before: status 2,
    "unrecognized arguments"). Here the bag is read and the script goes on to the (too short) training logs."""
    short = _log(tmp_path, "short_1.csv", 2.0)
    argv = ["--train", str(short), "--val", str(short), "--test", str(_bag(shared_dir)), "--topic", "groundtruth"]
    with pytest.raises(SystemExit) as exc:
        _main("finetune_on_logs")([*argv, "--out", str(tmp_path / "ft.npz"), "--plot", str(tmp_path / "ft.png")])
    assert "no log is long enough for one window" in str(exc.value.code)  # the training windows: past the bag


_TINY = ["--train", "{log}", "--val", "{log}", "--test", "{log}", "--epochs", "1"]  # (seconds on the old code)


@pytest.mark.parametrize(
    ("name", "argv", "message"),
    [
        ("compare_on_log", ["{log}", "--plot", "{tmp}/fig.xyz"], "argument --plot: expected a suffix matplotlib"),
        ("noise_sweep", ["{log}", "--plot", "{tmp}"], "argument --plot: expected a file to write; got a directory"),
        ("out_of_distribution", ["--plot", "{tmp}/fig.xyz"], "argument --plot: expected a suffix matplotlib"),
        ("finetune_on_logs", [*_TINY, "--out", "{tmp}"], "argument --out: expected a file to write; got a directory"),
        ("finetune_on_logs", [*_TINY, "--plot", ""], "argument --plot: expected a file to write; got an empty path"),
    ],
)
def test_the_examples_refuse_an_output_they_cannot_write_before_the_work(tmp_path, capsys, name, argv, message):
    """Before: the whole evaluation (or the training) ran, then matplotlib's ValueError or an IsADirectoryError
    ended it with a traceback."""
    log = _log(tmp_path, "simA_1.csv", 9.0)
    with pytest.raises(SystemExit) as exc:
        _main(name)([a.format(log=log, tmp=tmp_path) for a in argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "argv", "message"),
    [
        ("compare_on_log", ["{short}"], "no log is long enough for one window"),
        ("noise_sweep", ["{short}", "--noise", "0"], "no log is long enough for one window"),
        ("finetune_on_logs", ["--train", "{long}", "--val", "{long}", "--test", "{short}"], "no --test log is long"),
    ],
)
def test_the_examples_refuse_logs_too_short_for_one_window(tmp_path, capsys, name, argv, message):
    """Before: compare_on_log.py a ValidationError traceback from the plot after the evaluation; noise_sweep.py and
    finetune_on_logs.py (on its --test logs, after the training) a table of nan and an empty figure, status 0."""
    short, long = _log(tmp_path, "short_1.csv", 2.0), _log(tmp_path, "long_1.csv", 9.0)
    argv = [a.format(short=short, long=long) for a in argv] + ["--plot", str(tmp_path / "fig.png")]
    with pytest.raises(SystemExit) as exc:
        _main(name)(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "short_1.csv (1.95 s)" in err
    assert not (tmp_path / "fig.png").exists()


def test_out_of_distribution_refuses_an_infinite_duration(capsys):
    """Before: OverflowError (cannot convert float infinity to integer), a traceback."""
    with pytest.raises(SystemExit) as exc:
        _main("out_of_distribution")(["--duration", "inf"])
    assert exc.value.code == 2
    assert "--duration must be finite and at least 3.1 s" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "option"), [(["demo", "--plot", ""], "--plot"), (["predict", "missing.csv", "--out", ""], "--out")]
)
def test_an_empty_output_path_is_said_as_such(argv, option):
    """``--plot ''`` (as one might try to turn the demo's figure off): before, "expected a file to write; got a
    directory" (Path('') is the current folder), and ``grid --out ''`` trained into the current folder."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert str(exc.value.code).startswith(f"hybridtraj: {option}: expected a ") and "got an empty path" in str(
        exc.value.code
    )


def test_the_help_states_the_defaults_a_user_meets():
    """`hybridtraj demo` writes hybridtraj_demo.png unasked and adds 0.05 m of noise; compare scores every window;
    simulate writes 5,000 flights: the help said none of it."""
    sub = {a.dest: a for a in _parser()._actions if a.dest == "command"}["command"].choices

    def help_of(command: str, option: str) -> str:
        (action,) = [a for a in sub[command]._actions if option in a.option_strings]
        return action.help

    assert "(default hybridtraj_demo.png)" in help_of("demo", "--plot")
    assert "(default: no figures)" in help_of("compare", "--plot")
    assert "default 2" in help_of("demo", "--flights")
    assert "default 0.05" in help_of("demo", "--noise") and "default 0.05" in help_of("compare", "--noise")
    assert "default 1" in help_of("compare", "--stride")
    assert "default 5000" in help_of("simulate", "--flights") and "default 200" in help_of("train", "--epochs")
