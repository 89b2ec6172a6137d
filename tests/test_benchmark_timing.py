"""The benchmarks' timing helpers: turns taken in rotating order, ratios taken round by round."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from _timing import interleaved_times, median_ratio, ratio_spread  # noqa: E402


def test_interleaved_times_rotates_the_order_and_warms_up_each() -> None:
    calls: list[str] = []
    fns = {name: (lambda name=name: calls.append(name)) for name in ("a", "b", "c")}
    times = interleaved_times(fns, rounds=3)
    assert calls[:3] == ["a", "b", "c"]  # the warm-up runs
    assert calls[3:] == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]
    assert {k: len(v) for k, v in times.items()} == {"a": 3, "b": 3, "c": 3}
    assert all(t >= 0 for v in times.values() for t in v)


def test_interleaved_times_needs_a_round() -> None:
    with pytest.raises(ValueError, match="rounds must be at least 1, got 0"):
        interleaved_times({"a": lambda: None}, rounds=0)


def test_median_ratio_is_taken_round_by_round() -> None:
    # a burst of load slows both sides of round 2 alike: the ratio within each round stays 4
    ref = [4.0, 40.0, 4.0, 8.0]
    ours = [1.0, 10.0, 1.0, 2.0]
    assert median_ratio(ref, ours) == pytest.approx(4.0)
    assert ratio_spread(ref, ours) == pytest.approx((4.0, 4.0))
    assert ratio_spread([3.0, 1.0, 2.0], [1.0, 1.0, 1.0]) == pytest.approx((1.5, 2.5))


def test_median_ratio_rejects_series_of_different_lengths() -> None:
    with pytest.raises(ValueError, match="got 2 and 1"):
        median_ratio([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="got 0 and 0"):
        median_ratio([], [])
    with pytest.raises(ValueError, match="got 1 and 2"):
        ratio_spread([1.0], [1.0, 2.0])
