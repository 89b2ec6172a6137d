"""The Predictor facade: single, batch and streaming forecasts, and every error path."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import METHODS, Forecast, ModelNotAvailableError, Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.estimators import KalmanFrontEnd

CLASSICAL = ("cv", "ca", "ct", "poly")


def _history(seed: int = 0, N: int = 21, dt: float = 0.1, sigma: float = 0.05):
    rng = np.random.default_rng(seed)
    t = 5.0 + dt * np.arange(N)
    p = np.column_stack([3 * np.sin(0.5 * t), 2 * t, 10 + np.cos(t)]) + rng.normal(0, sigma, (N, 3))
    return t, p


# ---------------------------------------------------------------- construction
def test_defaults_and_methods():
    assert METHODS == ("cv", "ca", "ct", "poly", "quadrotor", "default", "default+mirror", "ensemble")
    assert Predictor("default+mirror").method == "default+mirror" and Predictor("default+mirror").forecaster.mirror
    with pytest.raises(ValidationError, match="noise_std cannot be given to the learned 'default\\+mirror' method"):
        Predictor("default+mirror", noise_std=0.1)
    p = Predictor()
    assert p.method == "cv" and p.dt == 0.1 and p.steps == 10 and p.history == 2.0
    assert isinstance(Predictor("ca").forecaster, KinematicForecaster)
    assert isinstance(Predictor("poly").forecaster, PolynomialForecaster)
    assert Predictor("poly").method == "poly"
    from hybridtraj.physics import QuadrotorForecaster

    assert isinstance(Predictor("quadrotor").forecaster, QuadrotorForecaster)
    assert repr(Predictor("ca", steps=5)) == "Predictor(method='ca', dt=0.1, steps=5, history=2.0)"


def test_custom_forecaster():
    fc = PolynomialForecaster(3)
    p = Predictor(forecaster=fc)
    assert p.forecaster is fc and p.method == "poly" and p.min_samples == 5
    t, x = _history()
    # the Predictor hands the forecaster times and positions relative to the last sample (rounding only)
    np.testing.assert_allclose(
        p.predict(t, x).positions,
        fc.predict(t[None], x[None], t[None, -1:] + 0.1 * np.arange(1, 11)).positions[0],
        rtol=0,
        atol=1e-9,
    )


def test_min_samples():
    assert Predictor("cv").min_samples == 5
    assert Predictor("cv", noise_std=0.1).min_samples == 2  # no noise estimate needed
    assert Predictor("poly").min_samples == 4
    t = np.array([0.0, 0.1])
    f = Predictor("cv", noise_std=0.05).predict(t, np.array([[0.0, 0, 0], [0.2, 0, 0]]))
    assert np.all(np.isfinite(f.positions))


@pytest.mark.parametrize("method", ["xx", "CV", None, 3, ""])
def test_bad_method(method):
    expect = (
        "method must be one of 'cv', 'ca', 'ct', 'poly', 'quadrotor', 'default', 'default\\+mirror', 'ensemble'; got"
    )
    with pytest.raises(ValidationError, match=expect):
        Predictor(method)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(dt=0), ValidationError, "dt must be a positive finite number; got 0"),
        (dict(dt=-0.1), ValidationError, "dt must be a positive finite number"),
        (dict(dt="0.1"), TypeError, "dt must be a real number; got str"),
        (dict(steps=0), ValidationError, "steps must be an integer >= 1; got 0"),
        (dict(steps=2.0), TypeError, "steps must be an integer; got float"),
        (dict(history=np.inf), ValidationError, "history must be a positive finite number; got inf"),
        (dict(history=True), TypeError, "history must be a real number; got bool"),
        (dict(noise_std=-1.0), ValidationError, "noise_std must be a non-negative finite number"),
        (dict(max_gap=0.0), ValidationError, "max_gap must be a positive number; got 0.0"),
        (
            dict(forecaster=object()),
            TypeError,
            r"forecaster must follow the Forecaster protocol \(name, min_samples, predict\); got object",
        ),
    ],
)
def test_bad_parameters(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        Predictor("cv", **kwargs)


def test_load_missing_checkpoint(tmp_path):
    missing = tmp_path / "model.npz"
    with pytest.raises(ModelNotAvailableError, match="path must name an existing checkpoint file; got .*model.npz"):
        Predictor.load(missing)
    with pytest.raises(FileNotFoundError):  # a built-in base class
        Predictor.load(missing)


# ---------------------------------------------------------------- single and batch
@pytest.mark.parametrize("method", CLASSICAL)
def test_predict_times_and_shapes(method):
    t, p = _history()
    f = Predictor(method).predict(t, p)
    assert isinstance(f, Forecast) and not f.is_batch and f.method == method
    np.testing.assert_allclose(f.times, t[-1] + 0.1 * np.arange(1, 11), rtol=0, atol=1e-12)
    assert f.positions.shape == (10, 3) and f.velocities.shape == (10, 3) and f.position_cov.shape == (10, 3, 3)


def test_predict_dt_steps_and_at():
    t, p = _history()
    f = Predictor("cv", dt=0.25, steps=4).predict(t, p)
    np.testing.assert_allclose(f.times, t[-1] + 0.25 * np.arange(1, 5), rtol=0, atol=1e-12)
    at = t[-1] + np.array([0.05, 0.5, 3.0])
    g = Predictor("cv").predict(t, p, at=at)
    np.testing.assert_array_equal(g.times, at)
    # the same forecast times by default or explicitly give the same forecast
    h = Predictor("cv").predict(t, p, at=t[-1] + 0.1 * np.arange(1, 11))
    np.testing.assert_allclose(h.positions, Predictor("cv").predict(t, p).positions, rtol=0, atol=1e-9)


def test_predict_uses_only_the_last_history_seconds():
    t, p = _history(N=60)
    pred = Predictor("cv")
    full = pred.predict(t, p)
    recent = pred.predict(t[-21:], p[-21:])  # the last 2 s: t[-21] is exactly 2 s before t[-1]
    np.testing.assert_array_equal(full.positions, recent.positions)
    np.testing.assert_array_equal(full.position_cov, recent.position_cov)
    longer = Predictor("cv", history=4.0).predict(t, p)
    assert not np.array_equal(longer.positions, full.positions)


@pytest.mark.parametrize("method", CLASSICAL)
def test_predict_batch_equals_loop(method):
    rng = np.random.default_rng(1)
    B, N = 6, 40
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    t[1, -10:] += 1.5  # a gap: fewer samples in the last 2 s, and a filter restart
    t[3, -3:] += 0.5
    t[4] += 1e4  # another clock
    p = np.stack([np.sin(t), np.cos(t), 0.3 * t], -1) * 5 + rng.normal(0, 0.05, (B, N, 3))
    pred = Predictor(method)
    assert len(np.unique(pred._trim(t))) > 1  # rows keep different numbers of samples
    fb = pred.predict_batch(t, p)
    assert fb.is_batch and fb.positions.shape == (B, 10, 3) and fb.method == method
    for b in range(B):
        f = pred.predict(t[b], p[b])
        np.testing.assert_array_equal(f.times, fb.times[b])
        np.testing.assert_array_equal(f.positions, fb.positions[b])
        np.testing.assert_array_equal(f.velocities, fb.velocities[b])
        np.testing.assert_array_equal(f.position_cov, fb.position_cov[b])


def test_predict_batch_at():
    rng = np.random.default_rng(2)
    t = np.tile(0.1 * np.arange(21), (3, 1)) + np.array([[0.0], [10.0], [20.0]])
    p = rng.normal(0, 0.05, (3, 21, 3))
    pred = Predictor("poly")
    f = pred.predict_batch(t, p, at=t[:, -1:] + np.array([0.1, 0.2]))
    assert f.times.shape == (3, 2)
    with pytest.raises(ValidationError, match=r"at must have shape \(3, H\)"):
        pred.predict_batch(t, p, at=np.zeros((2, 2)))
    # after row 0's last sample only: the message names the first row it is not after, and that row's time
    with pytest.raises(
        ValidationError, match=r"at must lie after the last sample time of history 1 \(12.0 s\); got 2.5"
    ):
        pred.predict_batch(t, p, at=np.array([2.5, 2.6]))
    with pytest.raises(ValidationError, match=r"of history 2 \(22.0 s\); got 15.0 s"):
        pred.predict_batch(t, p, at=np.array([[2.5], [12.5], [15.0]]))  # rows 0, 1 fine
    with pytest.raises(ValidationError, match=r"at must have shape \(1, H\) \(forecast times: \(H,\) or \(1, H\)\)"):
        pred.predict(t[0], p[0], at=np.zeros((2, 2)) + 5)
    with pytest.raises(ValidationError, match=r"at must lie after the last sample time \(2.0 s\); got 1.5 s"):
        pred.predict(t[0], p[0], at=[1.5, 2.5])
    assert pred.predict(t[0], p[0], at=2.5).times.tolist() == [2.5]  # one forecast time as a scalar


# ---------------------------------------------------------------- streaming
def _stream_samples(n: int, rate: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    t = 100.0 + np.arange(n) / rate
    p = np.column_stack([np.sin(t), 2 * t, np.cos(0.5 * t)]) + rng.normal(0, 0.01, (n, 3))
    return t, p


@pytest.mark.parametrize("method", CLASSICAL)
def test_stream_equals_predict(method):
    t, p = _stream_samples(15, 10.0)  # 1.4 s: nothing trimmed yet
    pred = Predictor(method)
    for ti, pi in zip(t, p, strict=True):
        pred.update(ti, pi)
    assert pred.stream_length == 15
    a, b = pred.forecast(), pred.predict(t, p)
    for f in ("times", "positions", "velocities", "position_cov"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@pytest.mark.parametrize("method", CLASSICAL)
def test_stream_equals_predict_after_trimming(method):
    t, p = _stream_samples(700, 100.0)  # 7 s at 100 Hz: the stream keeps the last 2 s
    pred = Predictor(method)
    for ti, pi in zip(t.tolist(), p, strict=True):
        pred.update(ti, pi)
    assert pred.stream_length == 201
    a, b = pred.forecast(), pred.predict(t, p)
    for f in ("times", "positions", "velocities", "position_cov"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    at = t[-1] + np.array([0.3, 0.6])
    assert np.array_equal(pred.forecast(at=at).positions, pred.predict(t, p, at=at).positions)


def test_stream_memory_is_bounded():
    pred = Predictor("cv")
    lengths = []
    for k in range(10_000):
        pred.update(k / 100.0, (0.01 * k, 0.0, 1.0))
        lengths.append(pred.stream_length)
    assert max(lengths) <= 201 and lengths[-1] == 201
    assert len(pred._stream.times) == len(pred._stream.positions) == 201


@pytest.mark.parametrize("method", ["default", "default+mirror", "ensemble", "cv"])
def test_forecasts_hold_no_memory_between_calls(method):
    # with the garbage collector off, nothing a forecast allocates may outlive it (numba 0.68's dispatcher
    # kept ~400 bytes per call of a kernel of exactly 20 arguments, for the collector to find later)
    import gc
    import tracemalloc

    pred = Predictor(method)
    t, p = _history(N=40, dt=0.05)
    for ti, pi in zip(t, p, strict=True):
        pred.update(float(ti), pi)
    gc.collect()
    gc.disable()
    tracemalloc.start()
    try:
        for _ in range(300):  # NumPy's and numba's caches warm up (a few kB, once)
            pred.forecast()
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(600):
            pred.forecast()
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
        gc.enable()
    assert grown < 600 * 20, f"{grown / 600:.0f} bytes kept per forecast"


def test_stream_keeps_min_samples_across_a_gap():
    pred = Predictor("cv")
    for k in range(30):
        pred.update(0.1 * k, (k, 0.0, 0.0))
    pred.update(100.0, (1.0, 2.0, 3.0))  # 97 s later: everything is older than 2 s
    assert pred.stream_length == pred.min_samples == 5
    t = np.r_[0.1 * np.arange(30), 100.0]
    p = np.vstack([np.column_stack([np.arange(30.0), np.zeros(30), np.zeros(30)]), [[1.0, 2.0, 3.0]]])
    assert np.array_equal(pred.forecast().positions, pred.predict(t, p).positions)


def test_stream_reset_and_too_few():
    pred = Predictor("cv")
    with pytest.raises(
        ValidationError, match=r"forecast needs at least 5 samples in the stream; got 0 \(call update\(\) with more"
    ):
        pred.forecast()
    for k in range(4):
        pred.update(float(k), [k, 0, 0])
    with pytest.raises(ValidationError, match="forecast needs at least 5 samples in the stream; got 4"):
        pred.forecast()
    pred.update(4, np.array([4, 0, 0]))  # ints are fine
    pred.forecast()
    pred.reset()
    assert pred.stream_length == 0
    pred.update(0.0, [0, 0, 0])  # any time after a reset


@pytest.mark.parametrize(
    "t, position, exc, match",
    [
        (np.nan, [1.0, 2.0, 3.0], ValidationError, "t must be finite; got nan"),
        (np.inf, [1.0, 2.0, 3.0], ValidationError, "t must be finite; got inf"),
        (3.0, [np.nan, 0.0, 0.0], ValidationError, r"position must be finite; got nan at index \(0,\)"),
        (3.0, [0.0, np.inf, 0.0], ValidationError, "position must be finite"),
        (3.0, [1.0, 2.0], ValidationError, r"position must have shape \(3,\); got \(2,\)"),
        (3.0, [[1.0, 2.0, 3.0]], ValidationError, r"position must have shape \(3,\); got \(1, 3\)"),
        (0.5, [1.0, 2.0, 3.0], ValidationError, r"t must be later than the previous sample \(0.9 s\); got 0.5 s"),
        (0.9, [1.0, 2.0, 3.0], ValidationError, r"t must be later than the previous sample \(0.9 s\); got 0.9 s"),
        (None, [1.0, 2.0, 3.0], TypeError, r"t must be a real number \(seconds\); got None"),
        ("3.0", [1.0, 2.0, 3.0], TypeError, r"t must be a real number \(seconds\); got str"),
        (True, [1.0, 2.0, 3.0], TypeError, "t must be a real number"),
        (3.0, None, TypeError, "position must be an array of real numbers; got None"),
        (3.0, "1,2,3", TypeError, "position must be an array of real numbers; got str"),
        (3.0, [True, False, True], TypeError, "position must hold real numbers, not booleans"),
        (3.0, ["1", "2", "3"], TypeError, "position must hold real numbers"),
    ],
)
def test_rejected_sample_leaves_stream_unchanged(t, position, exc, match):
    pred = Predictor("cv")
    for k in range(10):
        pred.update(0.1 * k, [k, 0.5 * k, 1.0])
    before_t, before_p = list(pred._stream.times), list(pred._stream.positions)
    before = pred.forecast()
    with pytest.raises(exc, match=match):
        pred.update(t, position)
    assert list(pred._stream.times) == before_t and list(pred._stream.positions) == before_p
    after = pred.forecast()
    assert np.array_equal(after.positions, before.positions) and np.array_equal(after.position_cov, before.position_cov)
    pred.update(1.0, [10.0, 5.0, 1.0])  # and the stream goes on
    assert pred.stream_length == 11


def test_stream_copies_the_sample():
    pred = Predictor("cv")
    buf = np.zeros(3)
    for k in range(6):
        buf[:] = (k, 0, 0)
        pred.update(0.1 * k, buf)
    assert [p[0] for p in pred._stream.positions] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]


# ---------------------------------------------------------------- predict error paths
_T, _P = _history()


def _with(arr, idx, value):
    a = np.array(arr, dtype=float)
    a[idx] = value
    return a


@pytest.mark.parametrize(
    "times, positions, exc, match",
    [
        (_T, _with(_P, (3, 1), np.nan), ValidationError, r"positions must be finite; got nan at index \(3, 1\)"),
        (_T, _with(_P, (0, 0), np.inf), ValidationError, r"positions must be finite; got inf at index \(0, 0\)"),
        (_T, _with(_P, (7, 2), -np.inf), ValidationError, "positions must be finite"),
        (_with(_T, 4, np.nan), _P, ValidationError, r"times must be finite; got nan at index \(4,\)"),
        (_with(_T, 20, np.inf), _P, ValidationError, "times must be finite"),
        (_T, _P[:, :2], ValidationError, r"positions must have shape \(21, 3\) to match times \(N=21\); got \(21, 2\)"),
        (_T, _P.T, ValidationError, r"positions must have shape \(21, 3\) to match times \(N=21\); got \(3, 21\)"),
        (_T, _P.ravel(), ValidationError, r"positions must have shape \(21, 3\).*got \(63,\)"),
        (_T, _P[None], ValidationError, r"positions must have shape \(21, 3\).*got \(1, 21, 3\)"),
        (_T[None], _P, ValidationError, r"times must have shape \(N,\); got \(1, 21\)"),
        (_T[::-1], _P, ValidationError, "times must be strictly increasing; got decreasing times at index 1"),
        (
            np.r_[_T[:10], _T[9], _T[11:]],
            _P,
            ValidationError,
            "times must be strictly increasing; got repeated times at index 10",
        ),
        (_T[:4], _P[:4], ValidationError, "times must hold at least 5 samples; got 4"),
        (_T[:1], _P[:1], ValidationError, "times must hold at least 5 samples; got 1"),
        (_T[:0], _P[:0], ValidationError, "times must hold at least 5 samples; got 0"),
        (_T, _P[:-1], ValidationError, r"positions must have shape \(21, 3\) to match times \(N=21\); got \(20, 3\)"),
        (_T[:-1], _P, ValidationError, r"positions must have shape \(20, 3\) to match times \(N=20\); got \(21, 3\)"),
        (None, _P, TypeError, "times must be an array of real numbers; got None"),
        (_T, None, TypeError, "positions must be an array of real numbers; got None"),
        ("0,1,2", _P, TypeError, "times must be an array of real numbers; got str"),
        (_T, "positions", TypeError, "positions must be an array of real numbers; got str"),
        (_T.astype(str), _P, TypeError, "times must hold real numbers; got array of shape"),
        (np.ones(21, dtype=bool), _P, TypeError, "times must hold real numbers, not booleans"),
        (_T, np.ones((21, 3), dtype=bool), TypeError, "positions must hold real numbers, not booleans"),
        (_T, _P + 1j, TypeError, "positions must hold real numbers"),
        ([0.0, [0.1, 0.2]], _P, ValidationError, "times must be a rectangular array"),
    ],
)
def test_predict_errors(times, positions, exc, match):
    with pytest.raises(exc, match=match):
        Predictor("cv").predict(times, positions)


@pytest.mark.parametrize(
    "at, match",
    [
        ([_T[-1] - 0.5, _T[-1] + 0.5], r"at must lie after the last sample time \(7.0 s\); got 6.5 s"),
        ([_T[-1], _T[-1] + 0.5], r"at must lie after the last sample time"),
        ([_T[-1] + 0.5, _T[-1] + 0.2], "at must be strictly increasing; got decreasing"),
        ([_T[-1] + 0.5, np.nan], "at must be finite"),
        ([[_T[-1] + 0.5], [_T[-1] + 0.7]], r"at must have shape \(1, H\)"),
    ],
)
def test_predict_at_errors(at, match):
    with pytest.raises(ValidationError, match=match):
        Predictor("cv").predict(_T, _P, at=at)


def test_predict_at_type_error():
    with pytest.raises(TypeError, match="at must be an array of real numbers; got str"):
        Predictor("cv").predict(_T, _P, at="soon")


@pytest.mark.parametrize(
    "times, positions, exc, match",
    [
        (
            np.tile(_T, (2, 1)),
            np.stack([_P, _P])[:, :, :2],
            ValidationError,
            r"positions must have shape \(2, 21, 3\) to match times \(B=2, N=21\); got \(2, 21, 2\)",
        ),
        (np.tile(_T, (2, 1)), _P, ValidationError, r"positions must have shape \(2, 21, 3\).*got \(21, 3\)"),
        (
            np.stack([_T, _T[::-1]]),
            np.stack([_P, _P]),
            ValidationError,
            r"times must be strictly increasing; got decreasing times at index \(1, 1\)",  # history 1, sample 1
        ),
        (
            np.tile(_T, (2, 1)),
            _with(np.stack([_P, _P]), (1, 5, 0), np.nan),
            ValidationError,
            r"positions must be finite; got nan at index \(1, 5, 0\)",
        ),
        (
            np.tile(_T[:3], (2, 1)),
            np.stack([_P[:3], _P[:3]]),
            ValidationError,
            "times must hold at least 5 samples; got 3",
        ),
        (None, _P, TypeError, "times must be an array of real numbers; got None"),
    ],
)
def test_predict_batch_errors(times, positions, exc, match):
    with pytest.raises(exc, match=match):
        Predictor("cv").predict_batch(times, positions)


def test_predict_batch_rejects_single_history():
    with pytest.raises(ValidationError, match=r"times must have shape .*; got \(21,\)"):
        Predictor("cv").predict_batch(_T, _P)


def test_predict_batch_shape_message_names_the_batch_axis():
    with pytest.raises(ValidationError, match=r"times must have shape \(B, N\)"):
        Predictor("cv").predict_batch(_T, _P)


def test_noise_std_with_custom_forecaster():
    """noise_std and max_gap configure a built-in method's front end: with a forecaster of one's own they
    were kept and reported while its front end used its own settings; they are refused, and the predictor
    reports the forecaster's."""
    for kw in ({"noise_std": 0.1}, {"max_gap": 0.05}):
        with pytest.raises(ValidationError, match=f"{next(iter(kw))}=.* configure the front end of a built-in"):
            Predictor(forecaster=KinematicForecaster("cv"), **kw)
    pred = Predictor(forecaster=KinematicForecaster("cv", KalmanFrontEnd(noise_std=0.02, max_gap=3.0)))
    assert (pred.noise_std, pred.max_gap) == (0.02, 3.0)
    pred = Predictor(forecaster=KinematicForecaster("cv"))
    assert (pred.noise_std, pred.max_gap) == (None, 1.0)
    with pytest.raises(ValidationError, match="times must hold at least 5 samples; got 3"):
        pred.predict(_T[:3], _P[:3])
    assert Predictor("cv", max_gap=np.inf).forecaster.frontend.max_gap == np.inf  # never restart


def test_quadrotor_through_the_predictor():
    """The quadrotor method behind the facade: shapes, batch = loop, a stream (warm-started fits) = predict,
    and a bad sample rejected without touching the stream (all to the optimiser's tolerance)."""
    t, p = _stream_samples(40, 10.0)
    pred = Predictor("quadrotor")
    f = pred.predict(t, p)
    assert f.method == "quadrotor" and f.positions.shape == (10, 3) and f.position_cov.shape == (10, 3, 3)
    T = np.stack([t[-21:], t[-21:] + 0.0])
    P = np.stack([p[-21:], p[-21:] + [5.0, -3.0, 1.0]])
    fb = pred.predict_batch(T, P)
    np.testing.assert_allclose(fb.positions[0], f.positions, atol=1e-6)
    np.testing.assert_allclose(fb.positions[1], f.positions + [5.0, -3.0, 1.0], atol=1e-6)
    pred.reset()
    for ti, pi in zip(t, p, strict=True):
        pred.update(ti, pi)
        if pred.stream_length >= pred.min_samples:
            pred.forecast()  # each fit warm-starts the next
    with pytest.raises(ValidationError, match="position"):
        pred.update(t[-1] + 0.1, [np.nan, 0.0, 0.0])
    assert pred.stream_length == 21
    np.testing.assert_allclose(pred.forecast().positions, f.positions, atol=1e-4)
