"""Review 27: a live stream fed bad samples (the streaming path of Predictor and the front end behind it)."""

from __future__ import annotations

import datetime
import warnings

import numpy as np
import pytest

from hybridtraj import Predictor, Track
from hybridtraj.estimators import KalmanFrontEnd


def _circle(rate: float = 20.0, duration: float = 4.0, noise: float = 0.05, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    p = np.column_stack([5 * np.cos(0.5 * t), 5 * np.sin(0.5 * t), 10 + 0.3 * t])
    return t, p + noise * rng.standard_normal(p.shape)


def _psd(cov: np.ndarray) -> bool:
    return bool(np.isfinite(cov).all() and (np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, -1, -2))) > -1e-9).all())


@pytest.mark.parametrize(
    "stamp",
    [np.datetime64("2026-01-01T00:00:00"), datetime.datetime(2026, 1, 1), np.array(np.datetime64(0, "s"))],
    ids=["datetime64", "datetime", "0-d datetime64 array"],
)
def test_a_date_and_time_stamp_is_told_how_to_give_seconds(stamp):
    t, p = _circle()
    pred = Predictor("cv")
    for ti, pi in zip(t[:20], p[:20], strict=True):
        pred.update(ti, pi)
    before = pred.forecast()
    with pytest.raises(TypeError, match=r"t must be a real number \(seconds\); got .*give seconds.*timedelta64"):
        pred.update(stamp, p[20])
    assert pred.stream_length == 20
    after = pred.forecast()
    np.testing.assert_array_equal(after.positions, before.positions)


def test_a_number_that_is_no_time_is_told_no_date_hint():
    with pytest.raises(TypeError, match=r"t must be a real number \(seconds\); got str '1.0'$"):
        Predictor("cv").update("1.0", [0.0, 0.0, 0.0])


def test_non_finite_times_asked_of_the_front_end_are_not_called_samples():
    t, p = _circle(duration=2.0)
    fe = KalmanFrontEnd()
    grid = t[None, ::4].copy()
    grid[0, 2] = np.nan
    with pytest.raises(ValueError, match=r"grid must be finite; got nan at index \(0, 2\) \(the times asked for"):
        fe.smooth_at(t[None], p[None], grid)
    with pytest.raises(ValueError, match=r"times must be finite; got nan at index \(1,\) \(the times asked for"):
        fe.smooth(Track(t, p), times=[0.1, np.nan, 0.5])


@pytest.mark.parametrize("method", ["cv", "ca", "default"])
def test_bad_samples_leave_the_stream_and_its_forecasts_exactly_as_they_were(method):
    t, p = _circle()
    clean = Predictor(method)
    for ti, pi in zip(t, p, strict=True):
        clean.update(ti, pi)
    want = clean.forecast()
    assert _psd(want.position_cov)
    n = 60
    bad = [
        (t[n], [np.nan, 0.0, 0.0]),
        (t[n], [np.inf, 0.0, 0.0]),
        (t[n], [1.0, 2.0]),
        (t[n], [1.0, 2.0, 3.0, 4.0]),
        (t[n], [[1.0, 2.0, 3.0]]),
        (t[n], "1 2 3"),
        (t[n], [1e10, 0.0, 0.0]),
        (t[n - 1], p[n]),  # the same time as the last sample
        (t[n - 2], p[n]),  # a time going back
        (np.nan, p[n]),
        (None, p[n]),
        (np.datetime64("2026-01-01"), p[n]),
    ]
    pred = Predictor(method)
    for ti, pi in zip(t[:n], p[:n], strict=True):
        pred.update(ti, pi)
    for ti, pi in bad:
        with pytest.raises((ValueError, TypeError), match=r"^(t|position) must"):
            pred.update(ti, pi)
    for ti, pi in zip(t[n:], p[n:], strict=True):
        pred.update(ti, pi)
    got = pred.forecast()
    np.testing.assert_array_equal(got.positions, want.positions)
    np.testing.assert_array_equal(got.position_cov, want.position_cov)
    # ints, lists, numpy scalars and 0-d arrays are the same samples
    other = Predictor(method)
    for ti, pi in zip(t, p, strict=True):
        other.update(np.array(ti), [np.float64(x) for x in pi])
    np.testing.assert_array_equal(other.forecast().positions, want.positions)
    other.reset()
    for ti, pi in zip(t, p, strict=True):
        other.update(ti, pi)
    np.testing.assert_array_equal(other.forecast().positions, want.positions)


def test_a_long_glitchy_stream_keeps_its_buffers_bounded():
    t, p = _circle(rate=50.0, duration=400.0)
    rng = np.random.default_rng(1)
    pred = Predictor("cv")
    longest = 0
    last_glitch = -10
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (ti, pi) in enumerate(zip(t, p, strict=True)):
            r = rng.random()
            if r < 0.01:
                with pytest.raises(ValueError):
                    pred.update(ti - 0.5, pi)
            elif r < 0.015 and i - last_glitch > 2:  # a stamp an hour ahead, dropped at the next sample
                last_glitch = i
                pred.update(ti + 3600.0, pi)
                continue
            pred.update(ti, pi + (rng.random() < 0.01) * 100.0)
            held = pred._stream.before_jump
            longest = max(longest, pred.stream_length, 0 if held is None else len(held[0]))
    assert longest <= 101  # 2 s of 50 Hz samples
    assert pred._stream.times[-1] == t[-1]
    assert _psd(pred.forecast().position_cov)


def test_a_stream_that_starts_with_a_stale_fix_twice_recovers():
    """Two equal wrong samples among the first five (a stale fix repeated) gave the robust start a medoid
    slope of ~500 m/s that no later sample corrected (each forced acceptance keeps the velocity): forecasts
    were ~550 m off for the whole history. A line that most of its own samples disagree with now starts
    with no slope."""
    t, p = _circle(duration=1.5)  # (the two stale samples stay within the 2 s history)
    p = p + [100.0, 50.0, 0.0]
    pred, clean = Predictor("cv"), Predictor("cv")
    for i, (ti, pi) in enumerate(zip(t, p, strict=True)):
        pred.update(ti, [0.0, 0.0, 0.0] if i < 2 else pi)
        if i >= 2:
            clean.update(ti, pi)
    assert np.abs(pred.forecast().positions - clean.forecast().positions).max() < 1.0
