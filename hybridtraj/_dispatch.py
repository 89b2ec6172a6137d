"""How :class:`~hybridtraj.Predictor` calls its forecaster: one vectorised call per history length, the
fused forecaster's arrays without a :class:`~hybridtraj.Forecast` between, every answer checked, and the
forecasts moved back from each history's last sample to where it flew."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import FloatArray, describe
from .exceptions import ValidationError
from .forecaster import Forecaster, reset_forecasters, warm_starts
from .types import Forecast

__all__ = ["assemble", "check_answer", "run_forecaster"]


def check_answer(forecaster: Forecaster, f: Any, asked: FloatArray) -> None:
    """Refuse a forecaster's answer at other times than it was asked (relative to the last sample)."""
    got = getattr(f, "times", None)
    if not isinstance(f, Forecast) or got is None:
        raise TypeError(f"forecaster {forecaster.name!r} must return a Forecast from predict(); got {describe(f)}")
    tol = 1e-9 * np.maximum(1.0, np.abs(asked))
    if got.shape != asked.shape or not bool(np.all(np.abs(got - asked) <= tol)):
        shown = got.shape if got.shape != asked.shape else f"{got.ravel()[:3].tolist()}..."
        raise ValidationError(
            f"forecaster {forecaster.name!r} answered at other times than it was asked: asked for "
            f"{asked.shape} times {asked.ravel()[:3].tolist()}... (s after the last sample), got {shown}"
        )


def run_forecaster(
    forecaster: Forecaster, tr: FloatArray, pr: FloatArray, fr: FloatArray, n_keep: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Positions (B, H, 3), velocities (B, H, 3) and covariances (B, H, 3, 3) or None of the histories
    ``tr`` (B, N), ``pr`` (B, N, 3) at the times ``fr`` (B, H), all relative to each history's last sample;
    history b uses its last ``n_keep[b]`` samples (``n_keep`` of one entry: all use that many)."""
    n = int(n_keep[0])
    one_length = n_keep.shape[0] == 1 or bool((n_keep == n).all())  # one call (a stream, most batches)
    raw = getattr(forecaster, "_predict_arrays", None)  # the fused forecaster: no Forecast between
    out = raw(tr[:, -n:], pr[:, -n:], fr) if one_length and raw is not None else None
    if out is not None:
        pos, vel, cov = out
        return pos, vel, cov
    if one_length:
        f = forecaster.predict(tr[:, -n:], pr[:, -n:], fr)
        check_answer(forecaster, f, fr)
        return f.positions, f.velocities, f.position_cov
    # one vectorised call per history length within ``history``
    B, H = fr.shape
    pos = np.empty((B, H, 3))
    vel = np.empty_like(pos)
    cov = np.empty((B, H, 3, 3))
    has_cov = True
    # a batch is no stream: a call of one row would warm-start a forecaster that does so (the quadrotor's
    # fit) from the row before's fit, another history's, and keep one after the batch
    warm = warm_starts(forecaster)
    for n in np.unique(n_keep):
        rows = np.flatnonzero(n_keep == n)
        if warm:
            reset_forecasters(forecaster)
        f = forecaster.predict(tr[rows, -n:], pr[rows, -n:], fr[rows])
        check_answer(forecaster, f, fr[rows])
        pos[rows], vel[rows] = f.positions, f.velocities
        if f.position_cov is None:
            has_cov = False
        else:
            cov[rows] = f.position_cov
    if warm:
        reset_forecasters(forecaster)
    return pos, vel, cov if has_cov else None


def assemble(
    forecaster: Forecaster,
    method: str,
    fut: FloatArray,
    pos: FloatArray,
    vel: FloatArray,
    cov: FloatArray | None,
    p_ref: FloatArray,
    single: bool,
) -> Forecast:
    """The forecast at the times ``fut`` (B, H) of the relative positions ``pos`` moved back by each
    history's last position ``p_ref`` (B, 1, 3); ``single``: the one forecast of B = 1."""
    # every row comes from a validated Forecast, at the times asked (check_answer); the offset keeps them
    # finite unless it overflows
    with np.errstate(over="ignore"):  # an overflow is found and named just below
        out_pos = pos + p_ref
    if pos.shape != fut.shape + (3,) or not np.isfinite(out_pos).all():
        try:
            f = Forecast(fut, out_pos, vel, cov, method)  # names the problem
        except ValueError as exc:  # the inputs were checked: this is the forecaster's output
            raise ValidationError(
                f"forecaster {forecaster.name!r} produced a forecast that is not valid from valid "
                f"input (positions far from the history's, or an overflow): {exc}"
            ) from None
        return f[0] if single else f
    if single:
        return Forecast._derived(fut[0], out_pos[0], vel[0], None if cov is None else cov[0], method)
    return Forecast._derived(fut, out_pos, vel, cov, method)
