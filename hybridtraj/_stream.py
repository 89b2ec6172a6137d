"""The stream of samples behind :meth:`~hybridtraj.Predictor.update`: each sample checked before it is
taken, a bounded memory of the last ``history`` seconds, and the undoing of one time stamp far ahead."""

from __future__ import annotations

import math
import warnings
from collections import deque
from typing import Any

import numpy as np

from ._predictor_inputs import precision_hint
from ._validation import (
    MAX_POSITION,
    FloatArray,
    as_float_array,
    check_finite,
    check_position_range,
    check_shape,
    datetime_hint,
    describe,
)
from .exceptions import ValidationError

__all__ = ["SampleStream", "TIME_TOL"]

#: Relative (and absolute, s) slack on the ``history`` span, so that a sample exactly ``history`` seconds
#: before the newest stays whatever the rounding of the times.
TIME_TOL = 1e-9


def checked_sample(t: Any, position: Any) -> tuple[float, tuple[float, float, float], object]:
    """One sample as (time, (x, y, z), the time's dtype for messages), or a ``TypeError`` /
    ``ValidationError`` that names what is wrong with it."""
    t_dtype = getattr(t, "dtype", None)  # (a float32 stamp's resolution, for the message)
    if isinstance(t, np.ndarray) and t.ndim == 0 and t.dtype.kind in "iuf":  # a 0-d array, as indexing gives
        t = t.item()
    if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)):
        raise TypeError(f"t must be a real number (seconds); got {describe(t)}{datetime_hint(t)}")
    try:
        tf = float(t)
    except OverflowError:  # an int beyond float's range
        raise ValidationError(f"t must be finite; got an integer of {len(str(abs(int(t))))} digits") from None
    if not math.isfinite(tf):
        raise ValidationError(f"t must be finite; got {tf}")
    p = as_float_array("position", position)
    check_shape("position", p, (3,))
    x, y, z = p.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        check_finite("position", p)  # names the bad coordinate
    if abs(x) > MAX_POSITION or abs(y) > MAX_POSITION or abs(z) > MAX_POSITION:
        check_position_range("position", p)
    return tf, (x, y, z), t_dtype


class SampleStream:
    """The samples of one stream, oldest first: strictly increasing finite times and finite positions.

    ``add`` checks a sample before it changes anything, so a refused sample leaves the stream exactly as it
    was. A sample that comes longer than ``max_gap`` (or ``history``) after the one before it is taken with
    a copy of the stream before it: if the next sample's time falls between the two, the jumped sample is
    taken for a wrong time stamp, dropped with a warning and the copy restored.
    """

    def __init__(self) -> None:
        self.times: deque[float] = deque()
        self.positions: deque[tuple[float, float, float]] = deque()
        # the stream before a sample that came long after the one before it, until a later sample confirms it
        self.before_jump: tuple[deque[float], deque[tuple[float, float, float]]] | None = None

    def __len__(self) -> int:
        return len(self.times)

    def add(self, t: Any, position: Any, history: float, max_gap: float | None, min_samples: int) -> None:
        """Check and append one sample, then drop those older than ``history`` before it (keeping
        ``min_samples``). Warnings point at the caller of the caller (``Predictor.update``'s)."""
        tf, xyz, t_dtype = checked_sample(t, position)
        if self.times and tf <= self.times[-1]:
            if not self._undo_jump(tf):
                raise ValidationError(
                    f"t must be later than the previous sample ({self.times[-1]} s); got {tf} s (the sample was "
                    f"ignored; the stream is unchanged; reset() starts it again){precision_hint('t', t_dtype, tf)}"
                )
        elif self.before_jump is not None:
            self.before_jump = None  # a later sample: the jump's time stamp was right
        if self.times:
            step = tf - self.times[-1]
            if step > history or (max_gap is not None and step > max_gap):  # a long step: keep the stream as it was
                self.before_jump = (self.times.copy(), self.positions.copy())  # (at most history's samples)
        self.times.append(tf)
        self.positions.append(xyz)
        self.trim(history, min_samples)

    def _undo_jump(self, tf: float) -> bool:
        """Whether the newest sample, which came longer than ``max_gap`` (or ``history``) after the one before
        it, was dropped because the sample at ``tf`` falls between the two: a time stamp far ahead (a clock
        glitch) would otherwise refuse every later sample until the clock reached it."""
        if self.before_jump is None:
            return False
        times, positions = self.before_jump
        t_bad = self.times[-1]
        if not times[-1] < tf < t_bad:  # (a repeat of the newest sample's time is a repeat: refused)
            return False
        warnings.warn(
            f"Predictor.update: dropped the sample at t={t_bad} s, which came {t_bad - times[-1]:.6g} s after the one "
            f"before it: the next sample (t={tf} s) falls between the two (a wrong time stamp?); the samples before "
            "it are back in the stream",
            stacklevel=4,  # the user's update() call: its caller, add(), this
        )
        self.times, self.positions = times, positions
        self.before_jump = None
        return True

    def trim(self, history: float, min_samples: int) -> None:
        """Drop the samples older than ``history`` before the newest (keeping ``min_samples``)."""
        if not self.times:
            return
        horizon = self.times[-1] - history * (1 + TIME_TOL) - TIME_TOL
        while len(self.times) > min_samples and self.times[0] < horizon:
            self.times.popleft()
            self.positions.popleft()

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        """The stream as times (N,) and positions (N, 3)."""
        return np.fromiter(self.times, float), np.array(self.positions, dtype=float).reshape(-1, 3)

    def clear(self) -> None:
        """Forget every sample (and any jump kept for undoing)."""
        self.times.clear()
        self.positions.clear()
        self.before_jump = None
