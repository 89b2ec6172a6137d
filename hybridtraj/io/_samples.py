"""Turn raw samples read from a log into a valid :class:`~hybridtraj.types.Track`.

Logs break the guarantees of a track in ordinary ways: a tracker publishes a sample twice, messages
arrive out of order, an estimator writes NaN before it converges. Every reader hands its samples to
:func:`make_track`, which repairs these in one documented way and says so with a warning:

1. samples whose time or position is not finite, or with a coordinate beyond
   :data:`~hybridtraj._validation.MAX_POSITION` (1e9 m: a receiver's "no fix" value such as FLT_MAX, which
   no Earth frame reaches), are dropped; if a kept sample's (recorded) velocity is not finite, the track
   keeps no velocities (positions are what a track is for);
2. samples stamped exactly 0 s before a clock's first stamp (all others past 10^6 s, an epoch clock; or
   several stamped 0 and all others at least :data:`UNSET_GAP` after it, a simulation clock that started
   late: a clock not yet set) are dropped;
3. the rest are sorted by time (a stable sort, so equal times keep their order in the file); the warning
   counts the fewest samples that had to move;
4. of samples with exactly the same time, the first one in the file is kept.

Times whose median step is :data:`MAX_MEDIAN_STEP` or more are refused, before any repair: no position
log samples that slowly, and nanoseconds or microseconds read as seconds look like that (microseconds at
1 kHz are steps of exactly 1,000). So are times whose median step is under :data:`MIN_MEDIAN_STEP` (1 us:
no position log samples that fast; seconds scaled as if they were nanoseconds look like that). A median
step of :data:`SLOW_MEDIAN_STEP` (10 s) or more is read, with a warning: milliseconds read as seconds
look like that (a 10 Hz log's steps of 100), though a slow tracker may log so.
"""

from __future__ import annotations

import bisect
import warnings
from typing import Any

import numpy as np

from .._validation import MAX_POSITION, FloatArray, as_float_array, check_shape
from ..exceptions import ValidationError
from ..types import Track

__all__ = ["make_track", "MAX_MEDIAN_STEP", "MIN_MEDIAN_STEP", "SLOW_MEDIAN_STEP"]

#: The median step between samples (s) from which a track is refused: a log in nanoseconds (or microseconds)
#: read as seconds has steps of 10^6-10^8 (10^3-10^5) "seconds".
MAX_MEDIAN_STEP = 1000.0
#: The median step (s) under which a track is refused: seconds scaled by 1e-9 have steps of nanoseconds.
MIN_MEDIAN_STEP = 1e-6
#: The median step (s) from which a track is read with a warning: milliseconds read as seconds?
SLOW_MEDIAN_STEP = 10.0
#: The remedy named when times are not in seconds, for the readers that take ``time_scale``.
TEXT_UNIT_HINT = "Pass time_scale= (1e-9 for ns, 1e-6 for us, 1e-3 for ms; on the command line, --time-scale)"
#: Stamps past this (s) are of an epoch clock (10^6 s is 11.6 days after its start).
_EPOCH_CLOCK = 1e6
#: Several samples stamped 0 s with every other stamp at least this late (s) are of a clock not yet set (a
#: clock that starts at 0 with its samples stamps one sample there and the next a sampling step later; one
#: sample at 0 s before a gap is kept: a 1 Hz log).
UNSET_GAP = 1.0


def _fewest_moved(t: FloatArray) -> int:
    """How many samples must move for the times to be in order: those outside the longest run of samples
    whose times do not decrease (in file order, not necessarily adjacent). One sample late in a log of
    1,001 counts 1, where counting the samples whose place changes would count 1,000."""
    if t.shape[0] < 2 or bool(np.all(np.diff(t) >= 0)):
        return 0
    tails: list[float] = []  # tails[k]: the least last time of a non-decreasing run of k + 1 samples
    for x in t.tolist():
        k = bisect.bisect_right(tails, x)
        if k == len(tails):
            tails.append(x)
        else:
            tails[k] = x
    return t.shape[0] - len(tails)


def make_track(
    times: Any,
    positions: Any,
    velocities: Any = None,
    *,
    frame: str,
    name: str,
    source: str,
    unit_hint: str = TEXT_UNIT_HINT,
) -> Track:
    """Build a track from raw samples, dropping, sorting and de-duplicating them with a warning.

    Parameters
    ----------
    times : array_like, shape (N,)
        Sample times (s), in file order.
    positions : array_like, shape (N, 3)
        Positions (m).
    velocities : array_like, shape (N, 3), optional
        Velocities (m/s) where the log records them.
    frame : str
        Frame name stored on the track.
    name : str
        Track name (usually the file's stem).
    source : str
        What was read, for messages, for example ``"flight.ulg, topic vehicle_local_position"``.
    unit_hint : str
        What to do about times that are not in seconds, for the message: the text readers take
        ``time_scale`` (the default says so); the readers of formats that state their unit say what it is.

    Returns
    -------
    Track
        Finite samples with strictly increasing times.

    Raises
    ------
    ValidationError
        No valid sample is left, or the median time step is :data:`MAX_MEDIAN_STEP` or more or under
        :data:`MIN_MEDIAN_STEP` (times not in seconds; checked before any repair).
    """
    t = as_float_array("times", times)
    check_shape("times", t, (None,))
    p = as_float_array("positions", positions)
    check_shape("positions", p, (t.shape[0], 3), f"to match times (N={t.shape[0]})")
    v: FloatArray | None = None
    if velocities is not None:
        v = as_float_array("velocities", velocities)
        check_shape("velocities", v, (t.shape[0], 3), f"to match times (N={t.shape[0]})")

    with np.errstate(invalid="ignore"):
        finite = np.isfinite(t) & (np.abs(p) <= MAX_POSITION).all(axis=1)  # (False for NaN and infinity)
    n_bad = int((~finite).sum())
    if n_bad:
        n_far = int((np.isfinite(t) & np.isfinite(p).all(axis=1) & ~finite).sum())
        far = f" ({n_far} of them beyond {MAX_POSITION:g} m: a 'no fix' value?)" if n_far else ""
        warnings.warn(
            f"{source}: dropped {n_bad} of {t.shape[0]} samples whose time or position is not finite{far}",
            stacklevel=3,
        )
        t, p = t[finite], p[finite]
        v = None if v is None else v[finite]
    if t.shape[0] < 1:
        raise ValidationError(f"{source}: a track needs at least 1 valid sample; got none (of {finite.shape[0]} read)")
    unset = t == 0.0
    late = np.all(t[~unset] > _EPOCH_CLOCK) or (unset.sum() > 1 and np.all(t[~unset] >= UNSET_GAP))
    clock_not_set = bool(unset.any() and not unset.all() and late)
    # the unit check comes before the repairs, so that a log refused is not first said to be repaired
    distinct = np.unique(t[~unset] if clock_not_set else t)  # sorted, each time once
    if distinct.shape[0] > 1:
        step = float(np.median(np.diff(distinct)))
        if step >= MAX_MEDIAN_STEP:
            raise ValidationError(
                f"{source}: times must be in seconds; their median step is {step:.6g} s, no position log's "
                f"({MAX_MEDIAN_STEP:g} s or more): nanoseconds or microseconds read as seconds? {unit_hint}"
            )
        if step < MIN_MEDIAN_STEP:
            raise ValidationError(
                f"{source}: times must be in seconds; their median step is {step:.6g} s, no position log's "
                f"(under {MIN_MEDIAN_STEP:g} s): times already in seconds scaled as if in a smaller unit? "
                f"{unit_hint}"
            )
        if step >= SLOW_MEDIAN_STEP:
            warnings.warn(
                f"{source}: the times' median step is {step:.6g} s ({SLOW_MEDIAN_STEP:g} s or more): if they are "
                f"milliseconds read as seconds, the track is 1,000 times too slow. {unit_hint}",
                stacklevel=3,
            )
    if v is not None and not np.isfinite(v).all():
        n_v = int((~np.isfinite(v).all(axis=1)).sum())
        warnings.warn(
            f"{source}: {n_v} of {t.shape[0]} samples have a velocity that is not finite; the track keeps "
            "their positions and no velocities",
            stacklevel=3,
        )
        v = None
    if clock_not_set:
        warnings.warn(
            f"{source}: dropped {int(unset.sum())} of {t.shape[0]} samples stamped 0 s among stamps of "
            + (
                "an epoch clock"
                if np.all(t[~unset] > _EPOCH_CLOCK)
                else f"a clock whose first is {t[~unset].min():.6g} s"
            )
            + " (a clock not yet set)",
            stacklevel=3,
        )
        t, p = t[~unset], p[~unset]
        v = None if v is None else v[~unset]

    order = np.argsort(t, kind="stable")
    n_moved = _fewest_moved(t)
    t, p = t[order], p[order]
    v = None if v is None else v[order]
    keep = np.ones(t.shape[0], dtype=bool)
    keep[1:] = np.diff(t) != 0
    n_dup = int((~keep).sum())
    if n_moved or n_dup:
        was = "was" if n_moved == 1 else "were"
        done = (
            [
                f"{n_moved} of {t.shape[0]} samples {was} out of time order and {was} moved into place (the fewest "
                "moves that sort the stamps)"
            ]
            if n_moved
            else []
        )
        if n_dup:
            s = "" if n_dup == 1 else "s"
            n = t.shape[0]
            done.append(f"dropped {n_dup} of {n} sample{s} that repeat an earlier sample's time (the first is kept)")
        warnings.warn(f"{source}: " + "; ".join(done), stacklevel=3)
        t, p = t[keep], p[keep]
        v = None if v is None else v[keep]
    return Track(t, p, v, frame=frame, name=name)
