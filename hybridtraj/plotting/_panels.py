"""The panels of :func:`~hybridtraj.plotting.plot_evaluation`: which stretch of flight to draw, the 3-D view
with its forecasts, the error against the horizon and the error over the flight's time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..evaluation import Evaluation, resample
from ..types import Track
from ._style import _log_if_spread, _styles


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
