"""Figures (hybridtraj.plotting) and the per-window record of the evaluation they draw from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hybridtraj import Predictor, Track, ValidationError
from hybridtraj.evaluation import InputCorruption, evaluate, flight_windows
from hybridtraj.plotting import plot_evaluation, plot_horizon, plot_noise_sweep, time_figure_path

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _flight(seed: int, duration: float = 14.0, name: str = "") -> Track:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.04, 0.06, int(duration / 0.05)))
    p = np.column_stack([4 * np.cos(0.5 * t), 4 * np.sin(0.5 * t), 2 + 0.2 * t])
    return Track(t, p, name=name or f"flight-{seed}")


@pytest.fixture(scope="module")
def run():
    flights = [("a", _flight(0)), ("b", _flight(1, 20.0)), ("a", _flight(2, 9.0))]
    fcs = {m: Predictor(m).forecaster for m in ("cv", "poly")}
    ev = evaluate(fcs, flights, InputCorruption(noise_std=0.05), stride=2, seed=5)
    return ev, flights, fcs


def _png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 10_000


@pytest.mark.parametrize(("out", "expected"), [("out.png", "out_time.png"), ("a/b.c.pdf", "a/b.c_time.pdf")])
def test_time_figure_path(out, expected):
    assert time_figure_path(out) == Path(expected)


def test_evaluation_records_each_windows_time_and_flight(run):
    ev, flights, fcs = run
    s = ev.families["a"]["cv"]
    assert s.flight is not None and s.time is not None
    assert set(s.flight.tolist()) == {0, 2} and s.time.shape == s.fde.shape
    assert ev.seed == 5 and ev.stride == 2
    # flight_windows reproduces the inputs evaluate() gave the forecasters: the same per-window errors
    clean, noisy = flight_windows(flights[2][1], ev.corruption, seed=ev.seed + 2, stride=ev.stride)
    np.testing.assert_array_equal(s.time[s.flight == 2], clean.hist_t[:, -1])
    f = fcs["cv"].predict(noisy.hist_t, noisy.hist_p, noisy.fut_t)
    np.testing.assert_allclose(np.linalg.norm(f.positions[:, -1] - clean.fut_p[:, -1], axis=-1), s.fde[s.flight == 2])


def test_plot_evaluation_writes_both_figures(run, tmp_path):
    ev, flights, fcs = run
    first, second = plot_evaluation(ev, flights, fcs, tmp_path / "f.png", title="t")
    assert (first, second) == (tmp_path / "f.png", tmp_path / "f_time.png")
    _png(first)
    _png(second)
    first, _ = plot_evaluation(ev, flights, fcs, tmp_path / "g.svg", flight=0, segment=5.0, smooth=0.0)
    assert first.read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"flight": 3}, "flight must index flights"), ({"flight": -1}, "flight must index")]
)
def test_plot_evaluation_bad_flight(run, tmp_path, kwargs, match):
    ev, flights, fcs = run
    with pytest.raises(ValidationError, match=match):
        plot_evaluation(ev, flights, fcs, tmp_path / "x.png", **kwargs)
    assert not (tmp_path / "x.png").exists()


def test_plot_evaluation_needs_flights(run, tmp_path):
    ev, _, fcs = run
    with pytest.raises(ValidationError, match="flights must hold at least one"):
        plot_evaluation(ev, [], fcs, tmp_path / "x.png")


def test_plot_evaluation_too_short_a_flight(run, tmp_path):
    ev, flights, fcs = run
    short = [*flights, ("a", _flight(9, 2.0, "short"))]
    with pytest.raises(ValidationError, match="'short' is too short for one window"):
        plot_evaluation(ev, short, fcs, tmp_path / "x.png", flight=3)


def test_plot_horizon_and_noise_sweep(run, tmp_path):
    ev, _, _ = run
    _png(plot_horizon(ev, tmp_path / "h.png", title="horizon"))
    out = plot_noise_sweep([0.0, 0.1, 0.3], {"raw-cv": [0.5, 2.0, 5.0], "cv": [0.4, 0.6, 1.0]}, tmp_path / "n.png")
    _png(out)


def test_plot_noise_sweep_length_mismatch(tmp_path):
    with pytest.raises(ValidationError, match=r"rmse\['cv'\] must have 2 values to match noise; got 3"):
        plot_noise_sweep([0.0, 0.1], {"cv": [1.0, 2.0, 3.0]}, tmp_path / "n.png")
    assert not (tmp_path / "n.png").exists()


def test_plot_evaluation_names_a_method_without_its_forecaster(run, tmp_path):
    ev, flights, fcs = run
    with pytest.raises(ValidationError, match="forecasters must hold every method.*'poly'"):
        plot_evaluation(ev, flights, {"cv": fcs["cv"]}, tmp_path / "f.png")  # was a bare KeyError


def test_every_built_in_method_keeps_its_colour_and_no_method_is_drawn_in_black():
    """quadrotor, default+mirror and ensemble took the free colours in order, so they changed colour from figure
    to figure, and a third extra method was drawn solid black, the colour of the forecasts' starting points."""
    from hybridtraj.plotting._style import _styles
    from hybridtraj.predictor import METHODS

    for name in METHODS:
        alone = _styles([name])[name]
        beside = _styles(["mine", "cv", "other", name])[name]
        assert alone == beside, name
    many = _styles(["a", "b", "c", "d", "e", *METHODS])
    assert all(st["color"] != "#000000" for st in many.values())
    assert len({(st["color"], st["linestyle"]) for st in many.values()}) == len(many)  # all told apart
