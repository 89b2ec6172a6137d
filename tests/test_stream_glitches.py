"""The stream and the histories against a receiver's sentinel values and clock glitches: each test fails on
the code before the fix it guards (a review's findings)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hybridtraj import Predictor
from hybridtraj.exceptions import ValidationError
from hybridtraj.io import load_track

FLT_MAX = float(np.finfo(np.float32).max)


def _utm_track(n: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = 1.7e9 + 0.1 * np.arange(n)
    p = np.array([4.5e5, 5.2e6, 30.0]) + np.column_stack([3.0 * (t - t[0]), np.sin(t - t[0]), 0.0 * t])
    return t, p + rng.normal(0.0, 0.03, p.shape)


@pytest.mark.parametrize("method", ["cv", "default"])
def test_a_no_fix_sentinel_is_refused_and_the_stream_goes_on(method):
    """FLT_MAX as the newest sample was accepted, and the forecast came out at the origin with a 0.1-0.3 m
    std (the history's digits cancelled against it); it is refused like any bad sample."""
    t, p = _utm_track()
    pred = Predictor.load() if method == "default" else Predictor(method)
    twin = Predictor.load() if method == "default" else Predictor(method)
    for tk, pk in zip(t[:-1], p[:-1], strict=True):
        pred.update(tk, pk)
        twin.update(tk, pk)
    with pytest.raises(ValidationError, match=r"position must lie within 1e\+09 m .*no fix"):
        pred.update(t[-1], [FLT_MAX, FLT_MAX, FLT_MAX])
    with pytest.raises(ValidationError, match="position must lie within"):
        pred.update(t[-1], [4.5e5, -2e9, 30.0])
    pred.update(t[-1], p[-1])
    twin.update(t[-1], p[-1])
    a, b = pred.forecast(), twin.forecast()
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.linalg.norm(a.positions[-1] - p[-1]) < 10.0
    bad = p.copy()
    bad[-1] = FLT_MAX
    with pytest.raises(ValidationError, match=r"positions must lie within .* at index \(39, 0\)"):
        Predictor("cv").predict(t, bad)
    with pytest.raises(ValidationError, match=r"positions must lie within .* at index \(1, 39, 0\)"):
        Predictor("cv").predict_batch(np.stack([t, t]), np.stack([p, bad]))


def test_a_log_drops_its_sentinel_samples_with_a_warning(tmp_path):
    t, p = _utm_track()
    p[10] = FLT_MAX
    p[20, 2] = np.nan
    f = tmp_path / "log.csv"
    np.savetxt(f, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.17g")
    with pytest.warns(UserWarning, match=r"dropped 2 of 40 samples .*not finite \(1 of them beyond 1e\+09 m"):
        track = load_track(f)
    assert len(track) == 38 and np.abs(track.positions).max() < 1e7


def _stream(pred: Predictor, t, p) -> None:
    for tk, pk in zip(t, p, strict=True):
        pred.update(tk, pk)


@pytest.mark.parametrize("method", ["cv", "default"])
def test_a_time_stamp_far_ahead_does_not_wedge_the_stream(method):
    """One stamp a million times too large was accepted, the history trimmed to it, and every later sample
    refused as earlier than it. Now the next sample, between the two, drops it (with a warning) and brings the
    samples before it back: the stream goes on as if the bad sample had never come."""
    t, p = _utm_track(60)
    pred = Predictor.load() if method == "default" else Predictor(method)
    twin = Predictor.load() if method == "default" else Predictor(method)
    _stream(pred, t[:40], p[:40])
    _stream(twin, t[:40], p[:40])
    pred.update(t[39] * 1e6, p[39])  # microseconds among seconds
    with pytest.warns(UserWarning, match=r"dropped the sample at t=1700000003900000\.0 s, .*falls between the two"):
        pred.update(t[40], p[40])
    twin.update(t[40], p[40])
    _stream(pred, t[41:], p[41:])
    _stream(twin, t[41:], p[41:])
    assert pred.stream_length == twin.stream_length
    np.testing.assert_array_equal(pred.forecast().positions, twin.forecast().positions)


def test_a_real_pause_is_kept_and_an_old_sample_still_refused():
    t, p = _utm_track(60)
    pred = Predictor("cv")
    _stream(pred, t[:30], p[:30])
    pred.update(t[30] + 5.0, p[30])  # a pause of 5 s
    with pytest.raises(ValidationError, match="reset\\(\\) starts it again"):
        pred.update(t[28], p[28])  # before the sample before the pause: a bad sample, refused
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _stream(pred, t[31:] + 5.0, p[31:])  # the pause confirmed: no warning
    assert pred.stream_length == 21


def test_a_repeat_of_the_sample_after_a_pause_is_refused_as_a_repeat():
    t, p = _utm_track(40)
    pred = Predictor("cv")
    _stream(pred, t[:30], p[:30])
    pred.update(t[29] + 5.0, p[30])
    before = pred.forecast().positions
    with pytest.raises(ValidationError, match="t must be later than the previous sample"):
        pred.update(t[29] + 5.0, p[31])  # the same time again: a repeat, not a sign the stamp was wrong
    np.testing.assert_array_equal(pred.forecast().positions, before)  # (before: the pause's sample dropped)


def test_dt_and_steps_are_checked_when_set():
    pred = Predictor("cv")
    for name, value, match in (
        ("steps", 2.5, "steps must be an integer"),
        ("steps", 0, "steps must be"),
        ("dt", -0.1, "dt must be"),
        ("dt", float("nan"), "dt must be"),
        ("dt", "0.1", "dt must be"),
    ):
        with pytest.raises((ValidationError, TypeError), match=match):
            setattr(pred, name, value)
    assert pred.dt == 0.1 and pred.steps == 10
    pred.steps = 5
    t, p = _utm_track()
    assert Predictor("cv").predict(t, p).times.shape == (10,) and pred.predict(t, p).times.shape == (5,)


def test_load_takes_max_gap_none_as_predictor_does():
    assert Predictor.load(max_gap=None).max_gap == 1.0 == Predictor("cv", max_gap=None).max_gap


def test_steps_all_longer_than_max_gap_are_named_once():
    """Times in milliseconds read as seconds (or a 0.5 Hz log): every step restarts the filter and the
    forecast stands still with a wide ellipsoid; that is now said, once per predictor."""
    t, p = _utm_track()
    ms = (t - t[0]) * 1000.0
    pred = Predictor("cv")
    with pytest.warns(UserWarning, match=r"every step of the history is longer than max_gap \(1 s\)"):
        pred.predict(ms, p)
    with pytest.warns(UserWarning, match=r"every step of history 1 of the batch is longer than max_gap"):
        Predictor("cv").predict_batch(np.stack([t, ms]), np.stack([p, p]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pred.predict(ms, p)  # once
        Predictor("cv").predict(t, p)  # seconds: nothing to say
        Predictor("cv", max_gap=np.inf).predict(ms, p)
    pred.reset()  # a new stream (another log, another vehicle) is warned afresh
    with pytest.warns(UserWarning, match=r"every step of the history is longer than max_gap"):
        pred.predict(ms, p)


def test_bad_forecast_times_are_named_as_forecast_times():
    """NaN in ``at`` was told "(drop or repair that sample)", an empty one "at least 1 samples"."""
    t, p = _utm_track()
    pred = Predictor("cv")
    last = t[-1]
    with pytest.raises(ValidationError, match=r"at must be finite; got nan at index \(1,\) \(forecast times must be"):
        pred.predict(t, p, at=[last + 0.1, np.nan])
    with pytest.raises(ValidationError, match=r"^at must hold at least 1 forecast time; got 0$"):
        pred.predict(t, p, at=np.zeros(0))
    with pytest.raises(ValidationError, match=r"at must be strictly increasing; .*sort them$"):
        pred.predict(t, p, at=[last + 0.2, last + 0.1])
    with pytest.raises(ValidationError, match=r"times must be finite; .*\(drop or repair that sample\)"):
        pred.predict(np.r_[t[:-1], np.nan], p)


def _circle_stream_forecasts(min_outlier: float | None, glitch: float, method: str = "ca") -> np.ndarray:
    """1 s-ahead forecasts made in the 2 s after a glitch at t = 4 s of a 100 Hz circle with 1 mm of noise."""
    t = np.arange(0.0, 7.0, 0.01)
    truth = np.column_stack([2.0 * np.cos(t), 2.0 * np.sin(t), np.ones_like(t)])
    p = truth + np.random.default_rng(1).normal(0.0, 0.001, truth.shape)
    p[400, 0] += glitch
    pred = Predictor(method)
    if min_outlier is not None:
        pred.forecaster.frontend.min_outlier = min_outlier  # type: ignore[attr-defined]
    out = []
    for i in range(t.shape[0]):
        pred.update(t[i], p[i])
        if 400 <= i < 600 and i % 10 == 0:
            out.append(pred.forecast().positions[-1])
    return np.asarray(out)


@pytest.mark.parametrize("method", ["cv", "ca"])
def test_min_outlier_zero_keeps_a_precise_stream_through_a_mid_size_glitch(method):
    """README, Known limitations: a 0.5 m glitch on a 1 mm track is shorter than the front end's default
    min_outlier (1 m), so it is followed, and ca's forecasts in the 2 s after it were up to 1.3 km off
    (benchmarks/stream_glitch.py). The advice given there, min_outlier=0 on the kinematic front end, must hold:
    the forecasts stay within a few centimetres of those of the stream without the glitch. "ca" now takes it by
    default (CA_MIN_OUTLIER); "cv" keeps 1 m, and follows the glitch."""
    clean = _circle_stream_forecasts(0.0, 0.0, method)
    glitched = _circle_stream_forecasts(0.0, 0.5, method)
    assert np.max(np.linalg.norm(glitched - clean, axis=1)) < 0.05  # (ca: 0.027 m, its error 1 s ahead ~0.45 m)
    followed = _circle_stream_forecasts(1.0, 0.5, method)  # the front end's default: the limitation stated
    assert np.max(np.linalg.norm(followed - clean, axis=1)) > 1.0
    by_default = _circle_stream_forecasts(None, 0.5, method)
    if method == "ca":
        np.testing.assert_array_equal(by_default, glitched)
    else:
        np.testing.assert_array_equal(by_default, followed)


def test_ca_rejects_outliers_of_any_size_by_default_and_cv_keeps_the_front_ends_1_m():
    """The "ca" method's default front end takes min_outlier=0 (CA_MIN_OUTLIER) wherever it is built, with
    the noise and gap a Predictor is given; "cv" keeps the front end's own 1 m; a front end given is kept."""
    from hybridtraj.baselines import KinematicForecaster
    from hybridtraj.baselines.kinematic import CA_MIN_OUTLIER
    from hybridtraj.estimators import KalmanFrontEnd

    assert CA_MIN_OUTLIER == 0.0
    assert KinematicForecaster("ca").frontend.min_outlier == 0.0
    assert KinematicForecaster("cv").frontend.min_outlier == KalmanFrontEnd().min_outlier == 1.0
    fe = Predictor("ca", noise_std=0.02, max_gap=0.5).forecaster.frontend  # type: ignore[attr-defined]
    assert (fe.min_outlier, fe.noise_std, fe.max_gap) == (0.0, 0.02, 0.5)
    assert Predictor("cv").forecaster.frontend.min_outlier == 1.0  # type: ignore[attr-defined]
    assert KinematicForecaster("ca", KalmanFrontEnd(min_outlier=0.3)).frontend.min_outlier == 0.3


def test_the_predictors_warnings_point_at_the_callers_line():
    """A warning names the user's call (``update``, ``predict``, ``forecast``), not a line inside the
    library: the stream's warning is raised two calls below ``update``."""
    t, p = _utm_track(60)
    pred = Predictor("cv")
    _stream(pred, t[:40], p[:40])
    pred.update(t[39] * 1e6, p[39])
    with pytest.warns(UserWarning, match="falls between the two") as caught:
        pred.update(t[40], p[40])
    assert [w.filename for w in caught] == [__file__]
    ms = (t - t[0]) * 1000.0
    for call in (
        lambda: Predictor("cv").predict(ms, p),
        lambda: Predictor("cv").predict_batch(ms[None], p[None]),
    ):
        with pytest.warns(UserWarning, match="longer than max_gap") as caught:
            call()
        assert [w.filename for w in caught] == [__file__]
    streamed = Predictor("cv", max_gap=1.0, history=1e5)
    _stream(streamed, ms[:25], p[:25])
    with pytest.warns(UserWarning, match="longer than max_gap") as caught:
        streamed.forecast()
    assert [w.filename for w in caught] == [__file__]


def _stream_start_gap(method: str, seed: int, n: int, wild: dict[int, list[float]]) -> float:
    """The largest difference of the forecasts after the first n samples of a 20 Hz circle (5 m, 1 rad/s, 2 cm of
    noise) with the samples ``wild`` moved off by their offsets and without them."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1.0, 0.05)
    p = np.column_stack([5 * np.cos(t), 5 * np.sin(t), 2 + 0 * t]) + rng.normal(scale=0.02, size=(len(t), 3))
    spoiled, clean = (
        (Predictor.load(), Predictor.load()) if method == "default" else (Predictor(method), Predictor(method))
    )
    for i in range(n):
        if i in wild:
            spoiled.update(t[i], p[i] + wild[i])
        else:
            spoiled.update(t[i], p[i])
            clean.update(t[i], p[i])
    return float(np.abs(spoiled.forecast().positions - clean.forecast().positions).max())


@pytest.mark.parametrize("method", ["cv", "default"])
def test_a_wild_sample_among_the_first_of_a_stream_is_not_followed(method):
    """One sample 100 m off among a stream's first 6-14 samples spoiled most of the noise estimate's residuals:
    the estimated noise became metres, the gate let the sample through and the forecast followed it (16.7 /
    13.9 / 14.1 m at 6 / 8 / 10 samples for cv). The estimate now leaves it out, and the stream forecasts as if
    it had never come (benchmarks/stream_start_outlier.py). Not ``ca``: its density bank picks densities
    three decades apart from 9 and 10 clean samples, so its short histories differ by metres without any
    outlier."""
    for n in (6, 8, 10, 14):
        gap = _stream_start_gap(method, 11, n, {n // 2: [100.0, 0.0, 0.0]})
        assert gap < 0.2, (n, gap)


@pytest.mark.parametrize("method", ["cv", "default"])
def test_two_wild_samples_among_the_first_of_a_stream_are_not_followed(method):
    """Two samples 100 m off, at a third and two thirds of a stream's first 8-15 samples: one left out of the
    noise estimate left the other spoiling the median, and the forecast followed them (cv 18.2 / 17.2 / 2.1 m
    at 8 / 10 / 14 samples in benchmarks/stream_start_outlier.py). The estimate now leaves the pair out
    (hybridtraj.estimators.noise)."""
    for n in (8, 10, 12, 15):
        gap = _stream_start_gap(method, 12, n, {n // 3: [100.0, 0.0, 0.0], 2 * n // 3: [0.0, -100.0, 0.0]})
        assert gap < 0.2, (n, gap)
