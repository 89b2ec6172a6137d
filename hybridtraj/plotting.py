"""Figures. The only module that imports matplotlib (with the non-interactive Agg backend).

:func:`plot_evaluation` writes the two figures of ``hybridtraj compare --plot PATH``:

- ``PATH``: (a) a segment of one flight in 3-D with 1 s forecasts drawn along it (equal scaling on the
  three axes, one colour per method, start and end marked) and (b) the error against the forecast
  horizon (RMSE over windows at each 0.1 s step, mean over families);
- ``PATH`` with ``_time`` before the suffix (``out.png`` -> ``out_time.png``, see
  :func:`time_figure_path`): (c) the 3-D error of each method's 1 s forecast against the time it was
  made, above the true speed, on one time axis (as in the VECTOR paper's real-flight figure).

:func:`plot_horizon` draws (b) alone and :func:`plot_noise_sweep` the error against input noise.
Every figure is in metres and seconds. The horizon and the step drawn are the evaluation's own
(``Evaluation.horizon`` samples of ``Evaluation.dt`` s: 1 s at 0.1 s in the protocol).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import FloatArray
from .evaluation import Evaluation, flight_windows, resample
from .exceptions import ValidationError
from .forecaster import Forecaster
from .types import Track

__all__ = ["plot_evaluation", "plot_horizon", "plot_noise_sweep", "time_figure_path"]

#: Okabe-Ito colours (distinguishable with the common colour-vision deficiencies), then line styles.
_COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#999999"]
_DASHES = ["-", "--", "-.", ":"]
_RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "savefig.dpi": 200,
}


def _mpl() -> Any:
    """matplotlib, for figures made without pyplot: no backend is chosen or switched (a notebook's or an
    application's stays as it is), no figure is registered anywhere, and savefig renders with Agg."""
    import matplotlib
    import matplotlib.figure

    return matplotlib


def _figure(**kw: Any) -> Any:
    """A figure outside pyplot's registry (see :func:`_mpl`)."""
    return _mpl().figure.Figure(**kw)


#: The built-in methods keep their colour and line style in every figure (k: colour k % 8, dashes k // 8; ct is
#: cv's colour dashed); other methods take the remaining pairs in order (not black, the colour of the forecasts'
#: starting points), then the pairs again.
_FIXED = {
    "cv": 0,
    "ca": 1,
    "poly": 2,
    "default": 3,
    "learned": 3,
    "quadrotor": 4,
    "default+mirror": 5,
    "ensemble": 7,
    "ct": 8,
}
_BLACK = 6


def _styles(names: Sequence[str]) -> dict[str, dict[str, str]]:
    """Colour and line style of each method, the same in every panel of a figure."""
    pairs = len(_COLOURS) * len(_DASHES)
    free = [k for k in range(pairs) if k not in _FIXED.values() and k % len(_COLOURS) != _BLACK]
    out: dict[str, dict[str, str]] = {}
    n = 0
    for name in names:
        if name in _FIXED:
            k = _FIXED[name]
        else:
            k = free[n % len(free)]
            n += 1
        out[name] = {"color": _COLOURS[k % len(_COLOURS)], "linestyle": _DASHES[(k // len(_COLOURS)) % len(_DASHES)]}
    return out


def _save(fig: Any, out: str | Path) -> Path:
    out = Path(out)
    if not out.suffix:  # what matplotlib would write, named so
        out = out.with_name(out.name + ".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def time_figure_path(out: str | Path) -> Path:
    """Where :func:`plot_evaluation` writes the error-over-time figure: ``out.png`` -> ``out_time.png``."""
    p = Path(out)
    return p.with_name(f"{p.stem}_time{p.suffix}")


# ----------------------------------------------------------------------------------------- choosing data
def _busiest_segment(times: FloatArray, speed: FloatArray, origins: FloatArray, length: float, horizon: float):
    """(start, end) of the ``length`` s of flight with the highest median speed (robust to a glitch in the
    truth), starting at a forecast origin."""
    first, last = float(origins.min()), float(origins.max()) + horizon
    if last - first <= length:
        return first, last
    starts = np.unique(origins[origins + length <= last + 1e-9])
    n = max(1, int(round(length / float(np.median(np.diff(times))))))
    i0 = np.clip(np.searchsorted(times, starts - 1e-9), 0, max(0, times.shape[0] - n))
    windows = np.lib.stride_tricks.sliding_window_view(speed, min(n, speed.shape[0]))
    a = float(starts[int(np.argmax(np.median(windows[i0], axis=1)))])
    return a, a + length


def _ncol(handles: Sequence[Any], width: float, most: int = 4) -> int:
    """Legend columns that fit ``width`` inches at the figures' 8 pt legend font."""
    longest = max(len(str(h.get_label())) for h in handles)
    return int(max(1, min(most, width // (0.058 * longest + 0.55))))


def _running_mean(t: FloatArray, e: FloatArray, width: float) -> FloatArray:
    """Centred running mean of ``e`` over ``width`` s, or ``e`` itself when the series is sparse enough to read."""
    if width <= 0 or t.shape[0] < 150:
        return e
    step = float(np.median(np.diff(t)))
    n = int(round(width / step))
    if n < 2:
        return e
    kernel = np.ones(n)
    return np.convolve(e, kernel, mode="same") / np.convolve(np.ones_like(e), kernel, mode="same")


def _spread(origins: FloatArray, lo: float, hi: float, spacing: float) -> np.ndarray:
    """Window rows whose origins lie nearest to lo, lo + spacing, ... <= hi."""
    targets = np.arange(lo, hi + 1e-9, spacing)
    rows = np.unique(np.argmin(np.abs(origins[None, :] - targets[:, None]), axis=1))
    return rows[(origins[rows] >= lo - 1e-9) & (origins[rows] <= hi + 1e-9)]


def _default_flight(flights: Sequence[tuple[str, Track]]) -> int:
    """The longest flight; among flights as long (within 1%), the one whose speed varies most."""
    durations = np.array([tr.duration for _, tr in flights])
    longest = np.flatnonzero(durations >= 0.99 * durations.max())
    if longest.shape[0] == 1:
        return int(longest[0])
    spread = []
    for k in longest:
        gt, gp = resample(flights[int(k)][1])
        spread.append(float(np.std(np.linalg.norm(np.gradient(gp, gt, axis=0), axis=1))) if gt.shape[0] > 1 else 0.0)
    return int(longest[int(np.argmax(spread))])


# ----------------------------------------------------------------------------------------- panels
def _equal_limits(ax: Any, path: FloatArray, extra: FloatArray) -> tuple[float, FloatArray, FloatArray]:
    """Limits around ``path`` (and ``extra`` up to half the path's size beyond it), 1 m the same on every axis;
    returns the height of the box over its largest side, and the lower and upper limits (3,)."""
    lo, hi = path.min(axis=0), path.max(axis=0)
    size = float(np.max(hi - lo)) or 1.0
    if extra.size:
        lo = np.maximum(np.minimum(lo, extra.min(axis=0)), lo - 0.5 * size)
        hi = np.minimum(np.maximum(hi, extra.max(axis=0)), hi + 0.5 * size)
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    half = np.maximum(half, 0.3 * float(half.max()) or 0.5) * 1.05  # a flat flight keeps a readable z axis
    for setter, c, h in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, half, strict=True):
        setter(c - h, c + h)
    tall = float(half[2] / half.max())
    ax.set_box_aspect(tuple(half), zoom=0.98 - 0.15 * tall)  # sides proportional to the spans: equal scaling
    return tall, centre - half, centre + half


def _draw_forecasts_3d(
    ax: Any, path: FloatArray, span: tuple[float, float], origins: FloatArray, forecasts: Mapping[str, FloatArray]
) -> list[Any]:
    handles = []
    handles += ax.plot(*path.T, color="0.25", lw=1.3, label="true path", zorder=1)
    styles = _styles(list(forecasts))
    for name, fpos in forecasts.items():
        st = styles[name]
        for k in range(fpos.shape[0]):
            seg = np.vstack([origins[k], fpos[k]])
            (h,) = ax.plot(*seg.T, lw=1.5, label=name, axlim_clip=True, **st)
            ax.plot(*fpos[k, -1], marker="o", ms=3, color=st["color"], axlim_clip=True)
        handles.append(h)
    handles.append(ax.scatter(*origins.T, s=10, color="k", depthshade=False, label="forecast made here", zorder=5))
    handles.append(
        ax.scatter(
            *path[0], s=60, marker="^", color="w", edgecolors="k", depthshade=False, label=f"start, {span[0]:.1f} s"
        )
    )
    handles.append(ax.scatter(*path[-1], s=50, marker="s", color="k", depthshade=False, label=f"end, {span[1]:.1f} s"))
    tall, lo, hi = _equal_limits(
        ax, path, np.concatenate([f.reshape(-1, 3) for f in forecasts.values()]) if forecasts else path
    )
    for h, fpos in zip(handles[1:], forecasts.values(), strict=False):
        if not np.any(np.all((fpos >= lo) & (fpos <= hi), axis=-1)):
            h.set_label(f"{h.get_label()} (off the view)")  # say so rather than leave the reader looking
    xy = path[:, :2] - path[:, :2].mean(axis=0)
    major = np.linalg.eigh(xy.T @ xy)[1][:, -1]  # the path's main horizontal direction
    turn = (float(np.degrees(np.arctan2(major[1], major[0]))) + 45.0) % 90.0 - 45.0
    # at most 25 degrees from the default view, so that the y and z axes keep to their own sides
    # a flat flight is seen more from above
    ax.view_init(elev=35.0 - 13.0 * tall, azim=-60.0 + float(np.clip(turn, -25.0, 25.0)))
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_rotate_label(False)  # upright labels from any viewing angle
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x (m)", labelpad=4)
    ax.set_ylabel("y (m)", labelpad=7)
    ax.set_zlabel("z (m)", labelpad=1, rotation=90)
    ax.tick_params(pad=0)
    return handles


def _log_if_spread(ax: Any, values: Sequence[float], ratio: float = 6.0) -> bool:
    """A log error axis when the methods differ by more than ``ratio`` (one bad method would flatten the rest)."""
    v = np.asarray([x for x in values if np.isfinite(x) and x > 0])
    if v.size > 1 and v.max() / v.min() > ratio:
        _log_axis(ax, v)
        return True
    return False


def _log_axis(ax: Any, values: Any) -> None:
    """A log y axis labelled in plain numbers (0.2, 0.5, 1, 2, ...), more densely over a narrow range."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    decades = float(np.log10(v.max() / v.min())) if v.size else 3.0
    ax.set_yscale("log")
    subs = (1.0, 2.0, 5.0) if decades > 1.5 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=subs))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _draw_horizon(ax: Any, evaluation: Evaluation) -> list[Any]:
    handles, ends = [], []
    styles = _styles(evaluation.methods)
    for name in evaluation.methods:
        steps = [np.asarray(evaluation.families[f][name].summary["rmse_by_step"]) for f in evaluation.families]
        curve = np.mean(steps, axis=0)
        h = np.arange(1, curve.shape[0] + 1) * evaluation.dt  # the evaluation's grid, not always 0.1 s
        label = f"{name}: {evaluation.score(name):.3f} m"
        handles += ax.plot(h, curve, marker="o", ms=3.5, lw=1.5, label=label, **styles[name])
        ends.append(float(curve[-1]))
    ax.set_xlabel("forecast horizon (s)")
    ax.set_ylabel("RMSE of the 3-D position error (m)" + (", log scale" if _log_if_spread(ax, ends) else ""))
    if ax.get_yscale() == "linear":
        ax.set_ylim(bottom=0)
    lead = _lead(evaluation)
    ax.set_xlim(0, 1.05 * lead)
    ax.set_xticks(np.arange(0, lead * (1 + 1e-9), lead / 5))
    ax.grid(True, which="major", alpha=0.3)
    return handles


def _lead(evaluation: Evaluation) -> float:
    """How far ahead the evaluation forecast (s): its horizon in grid samples times the grid's spacing."""
    return float(evaluation.horizon * evaluation.dt)


def _noise_note(evaluation: Evaluation) -> str:
    fams = len(evaluation.families)
    return (
        f"input noise {evaluation.corruption.noise_std:g} m, {sum(evaluation.windows.values())} windows, "
        f"mean over {fams} famil{'y' if fams == 1 else 'ies'}"
    )


def _draw_time(
    axes: tuple[Any, Any],
    evaluation: Evaluation,
    family: str,
    i: int,
    truth: tuple[FloatArray, FloatArray],
    span: tuple[float, float],
    smooth: float,
    t0: float = 0.0,
) -> None:
    """(c): each method's error at the horizon against the time the forecast was made, and the true speed below;
    times from ``t0``, the flight's first sample (a log's stamps may be Unix times)."""
    ax_e, ax_v = axes
    span = (span[0] - t0, span[1] - t0)
    methods = evaluation.methods
    score = evaluation.families[family]
    series = {}
    for m in methods:
        s = score[m]
        mask = s.flight == i if s.flight is not None else np.ones(s.fde.shape[0], dtype=bool)
        t = np.asarray(
            s.time[mask] - t0 if s.time is not None else np.arange(int(mask.sum())) * evaluation.dt * evaluation.stride,
            float,
        )
        e = s.fde[mask]
        series[m] = (t, e, _running_mean(t, e, smooth))
    log = _log_if_spread(ax_e, [float(np.mean(e)) for _, e, _ in series.values()])
    lines = {}
    styles = _styles(methods)
    for k in sorted(range(len(methods)), key=lambda k: -float(np.mean(series[methods[k]][1]))):
        t, e, run = series[methods[k]]  # the best method drawn last, on top
        st = styles[methods[k]]
        if run is not e:
            ax_e.plot(t, e, lw=0.6, alpha=0.25, color=st["color"])
        (lines[k],) = ax_e.plot(t, run, lw=1.4, label=f"{methods[k]} (mean {np.mean(e):.3f} m)", zorder=3, **st)
    runs = np.concatenate([r for *_, r in series.values()])
    raws = np.concatenate([e for _, e, _ in series.values()])
    if log:
        ax_e.set_ylim(max(float(np.quantile(raws, 0.005)), 1e-3), 1.6 * float(np.quantile(raws, 0.999)))
    else:
        ax_e.set_ylim(0, max(1.25 * float(runs.max()), float(np.quantile(raws, 0.995))))
    band = ax_e.axvspan(*span, color="0.88", zorder=0, label="segment of the 3-D view")
    ax_e.set_ylabel(f"3-D error of the {_lead(evaluation):g} s\nforecast (m" + (", log scale)" if log else ")"))
    ax_e.grid(True, which="major", alpha=0.3)
    smoothed = any(r is not e for _, e, r in series.values())
    longest = max(len(h.get_label()) for h in lines.values())
    ax_e.legend(
        handles=[lines[k] for k in range(len(methods))] + [band],
        loc="lower left",
        bbox_to_anchor=(0.0, 1.01),
        ncol=min(4 if longest < 24 else 3, len(methods) + 1),
        frameon=False,
        title=f"lines: {smooth:g} s running mean of the errors; faint: every window" if smoothed else None,
        alignment="left",
    )
    gt, speed = truth
    gt = gt - t0
    ax_v.plot(gt, speed, color="k", lw=1.0)
    ax_v.axvspan(*span, color="0.88", zorder=0)
    ax_v.set_ylabel("true speed (m/s)")
    ax_v.set_xlabel("time in the flight (s); errors at the time the forecast is made")
    ax_v.set_ylim(0, 1.12 * float(np.max(speed)) or 1.0)
    ax_v.set_xlim(gt[0], gt[-1])
    ax_v.grid(True, alpha=0.3)


# ----------------------------------------------------------------------------------------- figures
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
