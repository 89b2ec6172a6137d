"""The figures themselves: the evaluation's pair, the error against the horizon, the error against noise."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..evaluation import Evaluation, flight_windows, resample
from ..exceptions import ValidationError
from ..forecaster import Forecaster
from ..types import Track
from ._panels import (
    _busiest_segment,
    _default_flight,
    _draw_forecasts_3d,
    _draw_horizon,
    _draw_time,
    _noise_note,
    _spread,
)
from ._style import _RC, _figure, _log_axis, _mpl, _ncol, _save, _styles, time_figure_path


def plot_evaluation(
    evaluation: Evaluation,
    flights: Sequence[tuple[str, Track]],
    forecasters: Mapping[str, Forecaster],
    out: str | Path,
    *,
    flight: int | None = None,
    title: str = "",
    segment: float = 12.0,
    spacing: float = 1.5,
    smooth: float = 2.0,
) -> tuple[Path, Path]:
    """Write the comparison figure to ``out`` and the error-over-time figure to :func:`time_figure_path`.

    Parameters
    ----------
    evaluation : Evaluation
        The result of :func:`~hybridtraj.evaluation.evaluate` on ``flights``.
    flights : sequence of (family, Track)
        The flights that were evaluated, in the same order.
    forecasters : mapping of name to Forecaster
        The forecasters that were evaluated; the 3-D panel re-runs them on the same corrupted inputs
        (:func:`~hybridtraj.evaluation.flight_windows`), so the forecasts drawn are evaluated ones.
    out : path
        The image file to write (PNG, PDF or SVG by its suffix).
    flight : int, optional
        Index into ``flights`` of the flight to draw in 3-D and over time; default the longest (of
        flights as long, the one whose speed varies most).
    title : str
        A title over both figures.
    segment : float
        Seconds of flight in the 3-D panel: the stretch with the highest median speed (shaded in the
        time figure).
    spacing : float
        Seconds between the forecasts drawn in the 3-D panel (more with many methods, so that at most
        about 27 forecasts are drawn).
    smooth : float
        Width (s) of the running mean drawn over the per-window errors of a dense series (150 windows
        or more); the raw errors stay visible behind it. 0 draws the raw errors only.

    Returns
    -------
    (Path, Path)
        The comparison figure and the error-over-time figure.

    Notes
    -----
    An error axis turns logarithmic (and says so) when the methods' errors differ more than sixfold.
    """
    if not flights:
        raise ValidationError("flights must hold at least one (family, Track); got none")
    i = _default_flight(flights) if flight is None else int(flight)
    if not 0 <= i < len(flights):
        raise ValidationError(f"flight must index flights (0..{len(flights) - 1}); got {flight}")
    missing = [m for m in evaluation.methods if m not in forecasters]
    if missing:
        raise ValidationError(
            f"forecasters must hold every method of the evaluation ({', '.join(evaluation.methods)}); got none for "
            f"{', '.join(repr(m) for m in missing)}"
        )
    family, track = flights[i]
    # the windows as the evaluation cut them: its grid, history and horizon as well as its seed and stride
    clean, noisy = flight_windows(
        track,
        evaluation.corruption,
        seed=evaluation.seed + i,
        stride=evaluation.stride,
        dt=evaluation.dt,
        history=evaluation.history,
        horizon=evaluation.horizon,
    )
    if len(clean) == 0 or family not in evaluation.families:
        raise ValidationError(
            f"flight {track.name!r} is too short for one window ({evaluation.history + evaluation.horizon} samples "
            f"at {evaluation.dt:g} s); pick another"
        )
    gt, gp = resample(track, evaluation.dt)
    speed = np.linalg.norm(np.gradient(gp, gt, axis=0), axis=1)
    origin_t = clean.hist_t[:, -1]
    horizon = float(clean.fut_t[0, -1] - origin_t[0])
    a, b = _busiest_segment(gt, speed, origin_t, segment, horizon)
    n = len(evaluation.methods)
    spacing = max(spacing, (b - a - horizon) / max(2, min(8, 27 // max(n, 1) - 1)))
    rows = _spread(origin_t, a, b - horizon, spacing)
    forecasts = {
        m: forecasters[m].predict(noisy.hist_t[rows], noisy.hist_p[rows], noisy.fut_t[rows]).positions
        for m in evaluation.methods
    }
    inside = (gt >= a - 1e-9) & (gt <= b + 1e-9)
    name = track.name or f"flight {i}"
    key_rows = max(-(-(n + 4) // 4), -(-n // 2)) + 1  # legend rows under (a) and (b), about
    with _mpl().rc_context(_RC):
        fig = _figure(figsize=(11.0, 4.6 + 0.17 * key_rows), layout="constrained")
        gs = fig.add_gridspec(2, 2, width_ratios=[1.15, 1.0], height_ratios=[1.0, 0.045 * key_rows + 0.03])
        ax3 = fig.add_subplot(gs[0, 0], projection="3d")
        handles = _draw_forecasts_3d(ax3, gp[inside], (a, b), clean.hist_p[rows, -1], forecasts)
        t0 = float(gt[0])  # times in the flight: a log's stamps may be Unix times (1.7e9 s)
        ax3.set_title(
            f"(a) {name}: {horizon:.3g} s forecasts every {spacing:.3g} s, "
            f"t = {a - t0:.1f}-{b - t0:.1f} s in the flight"
        )
        ax = fig.add_subplot(gs[0, 1])
        lines = _draw_horizon(ax, evaluation)
        ax.set_title(f"(b) error against horizon\n{_noise_note(evaluation)}")
        keys = ((gs[1, 0], handles, 5.6, None), (gs[1, 1], lines, 4.8, "mean RMSE over windows and families"))
        for cell, hs, width, head in keys:
            key = fig.add_subplot(cell)  # each legend in its own cell, so that nothing overlaps the data
            key.axis("off")
            key.legend(handles=hs, loc="upper center", ncol=_ncol(hs, width), frameon=False, title=head)
        if title:
            fig.suptitle(title)
        first = _save(fig, out)

        fig = _figure(figsize=(10.0, 5.6), layout="constrained")
        axes = fig.subplots(2, 1, sharex=True, height_ratios=[2.2, 1.0])
        _draw_time(axes, evaluation, family, i, (gt, speed), (a, b), smooth, t0)
        fig.suptitle(
            (f"{title}\n" if title else "")
            + f"{name}: {horizon:.3g} s forecasts over the flight (input noise {evaluation.corruption.noise_std:g} m)"
        )
        second = _save(fig, time_figure_path(out))
    return first, second


def plot_horizon(evaluation: Evaluation, out: str | Path, *, title: str = "") -> Path:
    """Write the error against horizon (RMSE over windows per grid step, 0.1 s in the protocol, mean over
    families) to ``out``."""
    with _mpl().rc_context(_RC):
        fig = _figure(figsize=(6.0, 4.2), layout="constrained")
        ax = fig.subplots()
        _draw_horizon(ax, evaluation)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False, title="mean RMSE")
        ax.set_title(title + ("\n" if title else "") + _noise_note(evaluation))
        return _save(fig, out)


def plot_noise_sweep(
    noise: Sequence[float],
    rmse: Mapping[str, Sequence[float]],
    out: str | Path,
    *,
    title: str = "",
    ylabel: str = "RMSE of the 1 s forecast (m)",
) -> Path:
    """Write the error of each method against the input noise (both in metres, log error axis) to ``out``.

    Parameters
    ----------
    noise : sequence of float (K,)
        Standard deviation of the input noise (m).
    rmse : mapping of method name to sequence of float (K,)
        The error at each noise level (m); NaN for a level a method was not run at.
    out : path
        The image file to write.
    """
    x = np.asarray(noise, dtype=float)
    with _mpl().rc_context(_RC):
        fig = _figure(figsize=(7.0, 4.6), layout="constrained")
        ax = fig.subplots()
        styles = _styles(list(rmse))
        for name, values in rmse.items():
            y = np.asarray(values, dtype=float)
            if y.shape != x.shape:
                raise ValidationError(f"rmse[{name!r}] must have {x.shape[0]} values to match noise; got {y.shape[0]}")
            ax.plot(x, y, marker="o", ms=4, lw=1.5, label=name, **styles[name])
        _log_axis(ax, np.concatenate([np.asarray(v, dtype=float) for v in rmse.values()]))
        ax.set_xlabel("standard deviation of the input noise (m)")
        ax.set_ylabel(f"{ylabel}, log scale")
        ax.set_xticks(x)
        ax.set_xticklabels([f"{v:g}" for v in x])
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False, title="mean RMSE")
        if title:
            ax.set_title(title)
        return _save(fig, out)
