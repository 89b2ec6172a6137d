"""The checks of :class:`~hybridtraj.Predictor`'s arguments: histories, batches of them, forecast times."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import (
    FloatArray,
    as_float_array,
    check_finite,
    check_position_range,
    check_shape,
    check_times,
)
from .exceptions import ValidationError

__all__ = ["check_history_input", "forecast_times", "not_rectangular", "precision_hint"]

#: What a batch that is not B histories of one length N, each sample real, is told to do instead.
_ONE_LENGTH = (
    "; predict_batch takes B histories of one length N with every sample real (a ragged or NaN-padded batch is "
    "refused): forecast histories of different lengths with predict(), or batch those of one length together"
)


def not_rectangular(value: Any) -> bool:
    """Whether ``value`` is no rectangular array: ragged nested lists, or a masked array (missing entries)."""
    if isinstance(value, np.ma.MaskedArray):
        return True
    try:
        np.asarray(value)
    except (ValueError, TypeError):
        return True
    return False


def precision_hint(name: str, dtype: object, t: Any) -> str:
    """What to add to the message about time stamps ``t`` (any shape) that repeat or go back, when they arrived
    in a float type too narrow for them (``dtype``: the caller's own, None for a Python number): float32 holds
    a Unix time to 128 s, so a stream's stamps repeat."""
    if not (isinstance(dtype, np.dtype) and dtype.kind == "f" and dtype.itemsize < 8):
        return ""
    a = np.abs(np.asarray(t, dtype=np.float64))
    a = a[np.isfinite(a)]
    far = float(a.max()) if a.size else 0.0
    return (
        f" ({name} arrived as {dtype}, which resolves {far:.3g} s only to {float(np.spacing(dtype.type(far))):.3g} s: "
        "pass float64 times, or times relative to the start)"
    )


def check_history_input(times: Any, positions: Any, batch: bool, min_samples: int) -> tuple[FloatArray, FloatArray]:
    """Histories as float arrays, checked: one ``times`` (N,) and ``positions`` (N, 3), or with ``batch`` B of
    them, (B, N) and (B, N, 3); every time finite and strictly increasing, N >= ``min_samples``, every position
    finite and within range. The messages name the argument, and say what to do where a batch is ragged or
    the times arrived in a float type too narrow for them."""
    try:
        t = as_float_array("times", times)
        p = as_float_array("positions", positions)
    except ValidationError as exc:
        if not (batch and (not_rectangular(times) or not_rectangular(positions))):
            raise
        raise ValidationError(f"{exc}{_ONE_LENGTH}") from None
    if batch:
        check_shape("times", t, (None, None))
        if t.shape[0] == 0:
            raise ValidationError(f"times must hold at least one history (B >= 1); got shape {t.shape}")
        check_shape("positions", p, (t.shape[0], t.shape[1], 3), f"to match times (B={t.shape[0]}, N={t.shape[1]})")
    else:
        check_shape("times", t, (None,))
        check_shape("positions", p, (t.shape[0], 3), f"to match times (N={t.shape[0]})")
    try:
        check_times("times", t, min_len=min_samples)
        check_finite("positions", p)
    except ValidationError as exc:
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            hint = _ONE_LENGTH if batch else ""
        elif t.shape[-1] >= max(2, min_samples) and not (np.diff(t, axis=-1) > 0).all():  # repeated/back
            hint = precision_hint("times", getattr(times, "dtype", None), t)
        else:
            hint = ""
        if not hint:
            raise
        raise ValidationError(f"{exc}{hint}") from None
    check_position_range("positions", p)
    return t, p


def forecast_times(t_last: FloatArray, at: Any, dt: float, steps: int, single: bool = False) -> FloatArray:
    """Forecast times (B, H) from the last sample times (B,): ``at`` checked, or ``steps`` of ``dt`` (s) after
    each; ``single``: the times of one history (``at`` (H,) or (1, H))."""
    if at is None:
        fut = t_last[:, None] + dt * np.arange(1, steps + 1)
        b = int(np.argmax(np.abs(t_last)))
        far = abs(float(t_last[b])) + steps * dt
        if not dt > 2.0 * float(np.spacing(far)):  # steps of dt then round together (or onto t_last)
            fix = (
                "times past 1e11 s are no seconds since 1970: nanoseconds or microseconds? convert them to seconds"
                if abs(float(t_last[b])) >= 1e11
                else "use times relative to the start"
            )
            raise ValidationError(
                "dt must be large enough for the forecast times to differ at the history's times; got "
                f"dt={dt!r} after a last sample at {float(t_last[b])!r} s, where t + dt rounds to t ({fix})"
            )
        return fut
    a = as_float_array("at", at)
    if a.ndim == 0:  # one forecast time
        a = a.reshape(1)
    if a.ndim == 1:
        check_times("at", a, forecast=True)  # the index in a message is then the caller's own (k, not (0, k))
        a = np.broadcast_to(a, (t_last.shape[0], a.shape[0]))
    elif single:
        check_shape("at", a, (1, None), "(forecast times: (H,) or (1, H))", "H")
        check_times("at", a, forecast=True)
    else:
        check_shape("at", a, (t_last.shape[0], None), "(forecast times: (H,) for every history, or (B, H))", "H")
        check_times("at", a, forecast=True)
    early = np.flatnonzero(a[:, 0] <= t_last)
    if early.size:
        b = int(early[0])
        row = "" if single else f" of history {b}"
        raise ValidationError(
            f"at must lie after the last sample time{row} ({float(t_last[b])} s); got {float(a[b, 0])} s"
        )
    return np.array(a, dtype=np.float64)
