"""The command line's outputs that cannot be written, the figures of an evaluation whose horizon is not 1 s, and
the examples' bad arguments (tests/test_examples.py; each test fails on the code before its fix)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hybridtraj import Predictor, Track
from hybridtraj.cli import main
from hybridtraj.evaluation import InputCorruption, evaluate


def _csv(path: Path, duration: float = 6.0, rate: float = 20.0) -> Path:
    t = np.arange(0.0, duration, 1.0 / rate)
    p = np.column_stack([3 * np.cos(0.4 * t), 3 * np.sin(0.4 * t), 1.5 + 0.1 * t])
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    return path


# ----------------------------------------------------------------------------------------- outputs
def test_a_plot_whose_second_figure_is_a_directory_is_refused_before_the_work(tmp_path):
    """--plot out.png also writes out_time.png; a directory there was found only after the work (a traceback)."""
    log = _csv(tmp_path / "log.csv")
    (tmp_path / "out_time.png").mkdir()
    with pytest.raises(SystemExit, match=r"--plot .*out.png: its second figure, .*out_time.png: expected a file"):
        main(["compare", str(log), "--methods", "cv", "--plot", str(tmp_path / "out.png")])
    assert not (tmp_path / "out.png").exists()


def test_an_output_that_fails_after_the_work_is_a_message_and_status_1(tmp_path, capsys):
    """A write that fails after the checks (here a link into a missing folder) ended in a traceback."""
    log = _csv(tmp_path / "log.csv")
    link = tmp_path / "s.json"
    link.symlink_to(tmp_path / "missing" / "s.json")
    assert main(["compare", str(log), "--methods", "cv", "--json", str(link)]) == 1
    err = capsys.readouterr().err
    assert "hybridtraj compare: " in err and "No such file or directory" in err and "Traceback" not in err


def test_an_output_name_the_file_system_refuses_is_said_before_the_work(tmp_path):
    """A file name over the file system's limit raised OSError (ENAMETOOLONG) from the output check itself."""
    log = _csv(tmp_path / "log.csv")
    with pytest.raises(SystemExit, match="cannot be written"):
        main(["predict", str(log), "--out", str(tmp_path / ("a" * 300 + ".csv"))])


def test_a_pgf_plot_without_its_tex_system_is_refused_before_the_work(tmp_path, monkeypatch):
    """matplotlib lists .pgf among its formats but writes it only through xelatex (by default): without it the
    figure failed after the work, with a traceback."""
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    log = _csv(tmp_path / "log.csv")
    with pytest.raises(SystemExit, match=r"a \.pgf figure needs xelatex"):
        main(["compare", str(log), "--methods", "cv", "--plot", str(tmp_path / "out.pgf")])
    assert not (tmp_path / "out.pgf").exists()


# ----------------------------------------------------------------------------------------- figures
class _Recorder:
    """A forecaster that records the future times it was asked for."""

    def __init__(self) -> None:
        self.inner = Predictor("cv").forecaster
        self.name, self.min_samples = "cv", self.inner.min_samples
        self.asked: list[tuple[int, ...]] = []

    def predict(self, times, positions, future_times):
        self.asked.append(np.shape(future_times))
        return self.inner.predict(times, positions, future_times)


@pytest.fixture(scope="module")
def two_second_run():
    t = np.arange(0.0, 16.0, 0.05)
    p = np.column_stack([4 * np.cos(0.5 * t), 4 * np.sin(0.5 * t), 2 + 0.2 * t])
    flights = [("a", Track(t, p, name="circle"))]
    fc = _Recorder()
    ev = evaluate({"cv": fc}, flights, InputCorruption(noise_std=0.05), stride=4, horizon=20)
    return ev, flights, fc


def test_the_horizon_panel_spans_the_evaluations_horizon(two_second_run):
    """A 2 s horizon (20 steps of 0.1 s) was drawn on a fixed 0-1.05 s axis: half the curve cut off."""
    from hybridtraj.plotting._panels import _draw_horizon
    from hybridtraj.plotting._style import _figure

    ev, *_ = two_second_run
    ax = _figure().subplots()
    (line,) = _draw_horizon(ax, ev)
    assert line.get_xdata()[-1] == pytest.approx(2.0)
    assert ax.get_xlim()[1] >= 2.0


def test_the_3d_panel_draws_the_windows_the_evaluation_scored(two_second_run, tmp_path):
    """The 3-D panel re-ran the forecasters on windows of the default 10 steps, not the evaluation's 20."""
    from hybridtraj.plotting import plot_evaluation

    ev, flights, fc = two_second_run
    fc.asked.clear()
    plot_evaluation(ev, flights, {"cv": fc}, tmp_path / "f.png")
    assert fc.asked and all(shape[-1] == 20 for shape in fc.asked)
