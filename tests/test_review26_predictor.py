"""Review of the Predictor facade as a real-time tracker uses it (session 26): what a tracker can set on a
predictor, a batch of histories of several lengths and a forecaster that warm-starts, Unix times in float32
and in nanoseconds, ragged and NaN-padded batches, a Forecast handed to the metrics, and the frame a custom
forecaster is handed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hybridtraj import Forecast, Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.metrics import coverage, nees, rmse


def _track(n: int = 21, t0: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = t0 + 0.1 * np.arange(n)
    s = t - t0
    p = np.column_stack([2.0 * s, np.sin(s), 5.0 + 0.2 * s]) + rng.normal(0, 0.02, (n, 3))
    return t, p


# ---------------------------------------------------------------- what can be set on a predictor
def test_forecaster_and_method_are_read_only():
    """`pred.method = "ca"` relabelled the forecasts as ca and went on forecasting cv; `pred.forecaster = ...`
    kept the old front end's max_gap and the old method name on every forecast."""
    t, p = _track()
    pred = Predictor("cv")
    with pytest.raises(AttributeError, match=r"method is fixed when a Predictor is built .*Predictor\('ca'\)"):
        pred.method = "ca"  # type: ignore[misc]
    with pytest.raises(AttributeError, match=r"forecaster is fixed when a Predictor is built.*PolynomialForecaster"):
        pred.forecaster = PolynomialForecaster(2)  # type: ignore[misc]
    f = pred.predict(t, p)
    assert pred.method == f.method == "cv" and isinstance(pred.forecaster, KinematicForecaster)
    assert Predictor(forecaster=PolynomialForecaster(3)).method == "poly"


# ---------------------------------------------------------------- batches and warm starts
class _WarmStarting:
    """cv, with a warm start kept as the quadrotor's fit keeps one: a call of one history (B = 1) starts from
    the previous call's state and keeps its own; a batch neither uses nor keeps one."""

    name = "warm-cv"
    min_samples = 5
    warm_starts = True

    def __init__(self) -> None:
        self._inner = KinematicForecaster("cv", KalmanFrontEnd())
        self._last: object | None = None
        self.started_warm: list[bool] = []

    def reset(self) -> None:
        self._last = None

    def predict(self, times: np.ndarray, positions: np.ndarray, future_times: np.ndarray) -> Forecast:
        self.started_warm.append(times.shape[0] == 1 and self._last is not None)
        self._last = positions[0, -1].copy() if times.shape[0] == 1 else None
        return self._inner.predict(times, positions, future_times)


def test_a_batch_of_several_lengths_warm_starts_no_history_from_another():
    """Rows that keep different numbers of samples within ``history`` go to the forecaster one length at a
    time; with one row per length, each call was B = 1 and warm-started from the row before's fit (another
    history's) and the last kept its fit after the batch. Before: the quadrotor's second row started from the
    first's solution (its forecast 4e-10 m off the row's own) and a warm start was left behind."""
    t0, p0 = _track(21)
    t1, p1 = _track(41, seed=1)
    t1 = 0.05 * np.arange(41)  # the same 2 s at twice the rate: 41 samples kept, against 21
    t0 = np.r_[t0[0] - 0.1 * np.arange(20, 0, -1), t0]  # 20 more samples, older than history
    p0 = np.r_[np.repeat(p0[:1], 20, axis=0), p0]
    fc = _WarmStarting()
    pred = Predictor(forecaster=fc)
    assert np.unique(pred._trim(np.stack([t0, t1]))).size == 2
    fb = pred.predict_batch(np.stack([t0, t1]), np.stack([p0, p1]))
    assert fc.started_warm == [False, False]
    assert fc._last is None  # nothing kept for a stream to start from
    alone = Predictor(forecaster=_WarmStarting())
    for b, (t, p) in enumerate(((t0, p0), (t1, p1))):
        alone.reset()
        np.testing.assert_array_equal(alone.predict(t, p).positions, fb.positions[b])
    # a stream still warm-starts
    stream = Predictor(forecaster=_WarmStarting())
    for ti, pi in zip(t1, p1, strict=True):
        stream.update(ti, pi)
    stream.forecast()
    stream.forecast()
    assert stream.forecaster.started_warm == [False, True]


def test_a_ragged_or_nan_padded_batch_is_told_what_to_do():
    """A tracker's histories of different lengths, padded with NaN or passed as ragged lists, were refused with
    'drop or repair that sample' or numpy's 'inhomogeneous shape' alone: the message now says what
    predict_batch takes and what to do with such histories."""
    t, p = _track(21)
    T, P = np.stack([t, t]), np.stack([p, p + 1.0])
    T[1, :5] = P[1, :5] = np.nan  # the second history is 5 samples shorter
    hint = r"predict_batch takes B histories of one length N .*NaN-padded batch is refused.*predict\(\)"
    pred = Predictor("cv")
    with pytest.raises(ValidationError, match=r"times must be finite; got nan at index \(1, 0\).*" + hint):
        pred.predict_batch(T, P)
    with pytest.raises(ValidationError, match=r"positions must be finite.*" + hint):
        pred.predict_batch(np.stack([t, t]), P)
    with pytest.raises(ValidationError, match=r"times must be a rectangular array.*" + hint):
        pred.predict_batch([t.tolist(), t[5:].tolist()], [p.tolist(), p[5:].tolist()])
    # a single history is no batch: its message does not speak of one
    q = p.copy()
    q[3, 1] = np.nan
    with pytest.raises(ValidationError, match=r"drop or repair that sample\)$"):
        pred.predict(t, q)
    # the histories of one length, without the padding, are forecast as the doc says
    f = pred.predict(t[5:], p[5:] + 1.0)
    np.testing.assert_array_equal(f.positions, pred.predict_batch(T[1:, 5:], P[1:, 5:]).positions[0])


# ---------------------------------------------------------------- time stamps
def test_float32_unix_times_are_named_as_float32():
    """float32 holds a Unix time only to 128 s, so the samples' times repeat: the refusal said 'sort the samples
    and drop duplicates' (or, in a stream, refused every sample) without saying why."""
    t, p = _track(21, t0=1.7e9)
    pred = Predictor("cv")
    with pytest.raises(ValidationError, match=r"repeated times.*times arrived as float32, which resolves 1.7e\+09 s "):
        pred.predict(t.astype(np.float32), p)
    with pytest.raises(ValidationError, match=r"only to 128 s: pass float64 times"):
        pred.predict_batch(t[None].astype(np.float32), p[None])
    pred.update(np.float32(t[0]), p[0])
    with pytest.raises(ValidationError, match=r"stream is unchanged.*t arrived as float32, which resolves"):
        pred.update(np.float32(t[1]), p[1])
    with pytest.raises(ValidationError, match=r"arrived as float32"):
        pred.update(np.array(t[1], dtype=np.float32), p[1])  # a 0-d array, as indexing one gives
    assert pred.stream_length == 1
    # float64 (and float32 relative times) are unchanged, and a float64 refusal gets no such hint
    assert np.isfinite(pred.predict((t - t[0]).astype(np.float32), p).positions).all()
    with pytest.raises(ValidationError, match=r"reset\(\) starts it again\)$"):
        pred.update(t[0] - 1.0, p[1])
    with pytest.raises(ValidationError, match=r"sort the samples and drop duplicates$"):
        pred.predict(t[::-1].copy(), p)


@pytest.mark.parametrize("scale", [1e9, 1e6])
def test_unix_times_in_nanoseconds_or_microseconds_are_named(scale):
    """Integer Unix nanoseconds (or microseconds) were refused with 'use times relative to the start', which
    leaves them in nanoseconds: the message now says they are no seconds."""
    t, p = _track(21, t0=1.7e9)
    stamps = np.round(t * scale).astype(np.int64)
    pred = Predictor("cv")
    with pytest.raises(ValidationError, match=r"times past 1e11 s are no seconds since 1970: nanoseconds or micro"):
        pred.predict(stamps, p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (every step is longer than max_gap, in these units)
        for ti, pi in zip(stamps.tolist(), p, strict=True):
            pred.update(ti, pi)
    with pytest.raises(ValidationError, match=r"nanoseconds or microseconds\? convert them to seconds"):
        pred.forecast()
    assert pred.stream_length == pred.min_samples  # (every step is longer than history, in these units)
    with pytest.raises(ValidationError, match=r"\(use times relative to the start\)$"):
        Predictor("cv", dt=1e-9).predict(t, p)  # seconds, but a dt that rounds away at 1.7e9 s


# ---------------------------------------------------------------- metrics
def test_metrics_name_a_forecast_passed_for_its_positions():
    """rmse(forecast, truth) took the Forecast apart as a sequence and answered with its whole repr under
    'must be a rectangular array'."""
    t, p = _track()
    f = Predictor("cv").predict(t, p)
    truth = f.positions + 0.01
    for call in (lambda: rmse(f, truth), lambda: rmse(truth, f), lambda: nees(f, truth, f.position_cov)):
        with pytest.raises(TypeError, match=r"must be an array of positions \(\.\.\., H, 3\); got a Forecast: pass "):
            call()
    assert rmse(f.positions, truth) == pytest.approx(0.01 * np.sqrt(3))
    assert coverage(f.positions, truth, f.position_cov) == 1.0


# ---------------------------------------------------------------- the frame a forecaster is handed (documented)
def test_a_custom_forecaster_is_handed_each_history_relative_to_its_last_sample():
    """The protocol now says so: a forecaster that read absolute positions (a ground plane at z = 0) would be
    wrong without knowing it."""
    seen: dict[str, np.ndarray] = {}

    class Spy(KinematicForecaster):
        def predict(self, times: np.ndarray, positions: np.ndarray, future_times: np.ndarray) -> Forecast:
            seen.update(t=times.copy(), p=positions.copy(), f=future_times.copy())
            return super().predict(times, positions, future_times)

    t, p = _track(21, t0=1.7e9)
    p = p + [3e5, -4e5, 120.0]
    f = Predictor(forecaster=Spy("cv", KalmanFrontEnd())).predict(t, p)
    assert seen["t"][0, -1] == 0.0 and np.all(seen["p"][0, -1] == 0.0)
    np.testing.assert_array_equal(seen["t"][0], t - t[-1])
    np.testing.assert_array_equal(seen["p"][0], p - p[-1])
    np.testing.assert_array_equal(seen["f"][0], f.times - t[-1])


# ---------------------------------------------------------------- a tracker's stream, glitches and all
@pytest.mark.parametrize("method", ["cv", "default"])
def test_a_glitchy_unix_time_stream_forecasts_as_predict_on_the_samples_it_kept(method, assert_sym_psd):
    """Duplicates, a stamp from the past, a NaN, a wrong shape and a 'no fix' value among float32 / list samples
    at Unix times: each is refused by name, nothing else is lost, and the forecast is predict's on the rest."""
    t, p = _track(40, t0=1.7e9, seed=3)
    pred = Predictor(method)
    kept: list[int] = []
    bad = {
        5: (lambda i: t[i - 1], ValidationError, "later than the previous sample"),
        9: (lambda i: t[i - 4], ValidationError, "later than the previous sample"),
    }
    shapes = {
        13: ([np.nan, 0.0, 0.0], ValidationError, r"position must be finite; got nan at index \(0,\)"),
        17: ([1.0, 2.0], ValidationError, r"position must have shape \(3,\); got \(2,\)"),
        21: ([[1.0, 2.0, 3.0]], ValidationError, r"position must have shape \(3,\); got \(1, 3\)"),
        25: ([0.0, 3.4e38, 0.0], ValidationError, "within 1e\\+09 m"),
    }
    for i in range(len(t)):
        if i in bad:
            when, exc, match = bad[i]
            with pytest.raises(exc, match=match):
                pred.update(when(i), p[i])
        if i in shapes:
            value, exc, match = shapes[i]
            with pytest.raises(exc, match=match):
                pred.update(t[i], value)
        sample = p[i].astype(np.float32) if i % 2 else p[i].tolist()
        pred.update(t[i], sample)
        kept.append(i)
    assert kept == list(range(len(t)))
    q = np.array([p[i].astype(np.float32) if i % 2 else p[i] for i in kept], dtype=np.float64)
    a, b = pred.forecast(), pred.predict(t[kept], q)
    for name in ("times", "positions", "velocities", "position_cov"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert_sym_psd(a.position_cov, rtol=1e-12)  # (m^2: a few cm at 0.1 s, growing along the horizon)
    sd = np.sqrt(np.diagonal(a.position_cov, axis1=-2, axis2=-1))
    assert 0.005 < sd[0].min() and sd[0].max() < 0.2 and np.all(np.diff(sd, axis=0) > 0)
