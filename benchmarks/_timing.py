"""Timing shared by the benchmarks (machines are noisy): the median of repeated runs after a warm-up, and
runs of several functions taking turns, for ratios that a burst of load on a shared machine does not bias."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping, Sequence


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` runs (s), after one warm-up run."""
    fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def interleaved_times(fns: Mapping[str, Callable[[], object]], rounds: int) -> dict[str, list[float]]:
    """Wall time (s) of every ``fn()`` in each of ``rounds`` rounds, after one warm-up run each.

    Within a round the functions run one after another, the order rotating from round to round, so that
    load that comes and goes on a shared machine falls on all of them alike; a ratio taken round by round
    (:func:`median_ratio`) then compares runs made under the same load."""
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    names = list(fns)
    for name in names:
        fns[name]()
    out: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            t0 = time.perf_counter()
            fns[name]()
            out[name].append(time.perf_counter() - t0)
    return out


def _ratios(reference: Sequence[float], other: Sequence[float]) -> list[float]:
    if len(reference) != len(other) or not reference:
        raise ValueError(f"expected two equal, non-empty series of times, got {len(reference)} and {len(other)}")
    return [a / b for a, b in zip(reference, other, strict=True)]


def median_ratio(reference: Sequence[float], other: Sequence[float]) -> float:
    """The median over rounds of ``reference[i] / other[i]``: how many times faster ``other`` ran."""
    return statistics.median(_ratios(reference, other))


def ratio_spread(reference: Sequence[float], other: Sequence[float]) -> tuple[float, float]:
    """The quartiles (25%, 75%) over rounds of ``reference[i] / other[i]``."""
    r = sorted(_ratios(reference, other))
    if len(r) < 2:
        return r[0], r[0]
    q = statistics.quantiles(r, n=4, method="inclusive")
    return q[0], q[2]
