"""Edges of the public API found by review: empty batches, messages that name the right row, wrappers
that pass reset() on, forecasters that answer other times than asked, poly across a gap, covariance
checks per matrix, numbers beyond float's range."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Predictor, ValidationError
from hybridtraj._checks import forecast_ok
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.blend import BlendedForecaster, EnsembleForecaster, MirrorAveragedForecaster
from hybridtraj.types import Forecast

T = 0.1 * np.arange(21)
P = np.c_[3.0 * T, 0.5 * T, np.zeros_like(T)]


class _Counting:
    """cv, counting the reset() calls it gets."""

    name = "counting"
    min_samples = 5

    def __init__(self) -> None:
        self.resets = 0
        self._cv = KinematicForecaster("cv")

    def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
        return self._cv.predict(times, positions, future_times)

    def reset(self) -> None:
        self.resets += 1


def test_an_empty_batch_is_refused_by_name():
    with pytest.raises(ValidationError, match=r"times must hold at least one history \(B >= 1\); got shape \(0, 21\)"):
        Predictor("cv").predict_batch(np.zeros((0, 21)), np.zeros((0, 21, 3)))


@pytest.mark.parametrize(
    "wrap",
    [
        lambda a, b: MirrorAveragedForecaster(a),
        lambda a, b: BlendedForecaster(a, b),
        lambda a, b: EnsembleForecaster([a, b]),
        lambda a, b: EnsembleForecaster([MirrorAveragedForecaster(a), BlendedForecaster(b, KinematicForecaster("ca"))]),
    ],
)
def test_reset_reaches_the_forecasters_inside_wrappers(wrap):
    a, b = _Counting(), _Counting()
    pred = Predictor(forecaster=wrap(a, b))
    for k, t in enumerate(T):
        pred.update(t, P[k])
    pred.forecast()
    pred.reset()
    assert pred.stream_length == 0
    used = [f for f in (a, b) if f in _inner(pred.forecaster)]
    assert used and all(f.resets == 1 for f in used)


def _inner(f):
    out = [f]
    for attr in ("forecaster", "primary", "fallback"):
        if hasattr(f, attr):
            out += _inner(getattr(f, attr))
    for m in getattr(f, "members", ()):
        out += _inner(m)
    return out


def test_learned_forecaster_resets_its_baseline():
    from hybridtraj.learned import LearnedForecaster

    model = Predictor.load().forecaster.model  # the shipped model; here on the modular path
    learned = LearnedForecaster(model)
    pred = Predictor(forecaster=learned)
    pred.reset()  # no baseline built yet: nothing to reset, and no error
    learned._baseline = _Counting()  # what a model on the quadrotor baseline builds on first use
    pred.reset()
    assert learned._baseline.resets == 1


def test_a_forecaster_answering_other_times_is_refused():
    class Late(_Counting):
        name = "late"

        def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
            return self._cv.predict(times, positions, future_times + 5.0)

    with pytest.raises(ValidationError, match=r"forecaster 'late' answered at other times than it was asked"):
        Predictor(forecaster=Late()).predict(T, P)
    with pytest.raises(ValidationError, match=r"answered at other times"):
        Predictor(forecaster=Late()).predict_batch(np.stack([T, T + 1]), np.stack([P, P]))

    class NotAForecast(_Counting):
        name = "dict"

        def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
            return {"positions": positions}

    with pytest.raises(TypeError, match=r"forecaster 'dict' must return a Forecast from predict\(\); got dict"):
        Predictor(forecaster=NotAForecast()).predict(T, P)


def test_a_forecast_gone_bad_is_named_as_the_forecasters():
    class Wild(_Counting):
        name = "wild"

        def predict(self, times, positions, future_times):  # noqa: ANN001, ANN201
            f = self._cv.predict(times, positions, future_times)
            return Forecast(f.times, f.positions + 1.7e308, f.velocities, f.position_cov, "wild")

    # inputs that far out (whose offset overflowed the forecaster's answer, once named as the forecaster's) are
    # refused before any forecaster runs: within 1e9 m the offset cannot overflow a finite answer
    with pytest.raises(ValidationError, match=r"positions must lie within 1e\+09 m"):
        Predictor(forecaster=Wild()).predict(T, P + 1.7e308)
    f = Predictor(forecaster=Wild()).predict(T, P - 9e8)
    assert np.isfinite(f.positions).all()


# ------------------------------------------------------------------------------------------ poly and gaps
def test_poly_without_a_gap_is_unchanged_by_max_gap():
    rng = np.random.default_rng(0)
    t = np.tile(T, (4, 1)) - T[-1]
    p = P + rng.normal(0, 0.02, (4, 21, 3))
    fut = np.tile(0.1 * np.arange(1, 11), (4, 1))
    a = PolynomialForecaster(2).predict(t, p, fut)
    b = PolynomialForecaster(2, max_gap=1.0).predict(t, p, fut)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.position_cov, b.position_cov)


def test_poly_starts_over_after_a_gap():
    rng = np.random.default_rng(1)
    before = np.c_[3.0 * T[:12], np.zeros(12), np.zeros(12)]
    t_after = 500.0 + 0.1 * np.arange(9)
    after = np.c_[np.full(9, 40.0), 0.8 * (t_after - 500.0), np.ones(9)]  # another place, flying along y
    t = np.r_[T[:12], t_after]
    p = np.r_[before, after] + rng.normal(0, 0.01, (21, 3))
    fut = t[-1] + 0.1 * np.arange(1, 11)
    f = PolynomialForecaster(2, max_gap=1.0).predict(t[None] - t[-1], p[None], fut[None] - t[-1])
    # fitted on the 9 samples after the gap only: the motion along y at 0.8 m/s
    np.testing.assert_allclose(f.velocities[0, 0], [0.0, 0.8, 0.0], atol=0.15)
    across = PolynomialForecaster(2).predict(t[None] - t[-1], p[None], fut[None] - t[-1])
    assert np.abs(across.velocities[0, 0] - [0.0, 0.8, 0.0]).max() > 0.5  # what fitting across the gap gave


def test_poly_restarts_when_too_few_samples_follow_a_gap():
    t = np.r_[T[:18], 500.0 + 0.1 * np.arange(3)]
    p = np.r_[P[:18], np.tile([40.0, 0.0, 1.0], (3, 1))]
    pred = Predictor("poly")  # max_gap 1 s, min_samples 4: one stale sample before the gap is kept
    f = pred.predict(t, p)
    np.testing.assert_array_equal(f.positions, np.tile([40.0, 0.0, 1.0], (10, 1)))
    np.testing.assert_array_equal(f.velocities, 0.0)
    np.testing.assert_allclose(np.sqrt(f.position_cov[:, 0, 0]), 15.0 * 0.1 * np.arange(1, 11), rtol=1e-6)
    assert PolynomialForecaster(2, max_gap=1.0).max_gap == 1.0
    assert "max_gap=1.0" in repr(PolynomialForecaster(2, max_gap=1.0))
    with pytest.raises(ValidationError, match="max_gap must be a positive number; got 0"):
        PolynomialForecaster(2, max_gap=0)


# ------------------------------------------------------------------------------------------- covariances
_BAD = np.array([[1e-2, 0.02, 0.0], [0.02, 1e-2, 0.0], [0.0, 0.0, 1e-2]])  # an eigenvalue of -0.01


@pytest.mark.parametrize("big", [1.0, 1e4, 1e6, 1e12])
def test_a_bad_covariance_is_refused_beside_a_large_one(big):
    cov = np.stack([_BAD, np.eye(3) * big])
    with pytest.raises(
        ValidationError, match="position_cov must be positive semi-definite; got an eigenvalue of -0.01"
    ):
        Forecast([0.1, 0.2], np.zeros((2, 3)), np.zeros((2, 3)), cov, "x")
    assert not forecast_ok(np.array([[0.1, 0.2]]), np.zeros((2, 3)), np.zeros((2, 3)), cov, True)
    asym = np.eye(3) * 1e-2
    asym[0, 1] = 5e-3
    with pytest.raises(ValidationError, match="position_cov must be symmetric"):
        Forecast([0.1, 0.2], np.zeros((2, 3)), np.zeros((2, 3)), np.stack([asym, np.eye(3) * big]), "x")
    good = np.stack([np.eye(3) * 1e-2, np.eye(3) * big])
    assert Forecast([0.1, 0.2], np.zeros((2, 3)), np.zeros((2, 3)), good, "x").position_cov.shape == (2, 3, 3)
    assert forecast_ok(np.array([[0.1, 0.2]]), np.zeros((2, 3)), np.zeros((2, 3)), good, True)


# -------------------------------------------------------------------------------------- numbers and types
def test_integers_beyond_float_are_validation_errors():
    pred = Predictor("cv")
    with pytest.raises(ValidationError, match="t must be finite; got an integer of 401 digits"):
        pred.update(10**400, [0.0, 0.0, 0.0])
    assert pred.stream_length == 0
    with pytest.raises(ValidationError, match="dt must be a finite number; got an integer of 401 digits"):
        Predictor("cv", dt=10**400)


def test_a_zero_dimensional_time_is_a_number():
    pred = Predictor("cv")
    for k in range(6):
        pred.update(np.array(0.1 * k), P[k])
    assert pred.stream_length == 6
    with pytest.raises(TypeError, match="t must be a real number"):
        pred.update(np.array([1.0]), P[0])  # one element, but an array: not a time
    with pytest.raises(TypeError, match="t must be a real number"):
        pred.update(np.array("1.0"), P[0])


def test_a_mirror_named_as_a_string_is_one_mirror():
    m = MirrorAveragedForecaster(KinematicForecaster("cv"), mirrors="yz")
    assert m.mirrors == ("yz",)


def test_composites_report_the_history_their_fits_need():
    from hybridtraj.physics import QuadrotorForecaster

    q = QuadrotorForecaster(window=1.5)
    cv = KinematicForecaster("cv")
    for wrapped in (
        BlendedForecaster(q, cv),
        BlendedForecaster(cv, q),
        MirrorAveragedForecaster(q),
        EnsembleForecaster([cv, q]),
        MirrorAveragedForecaster(BlendedForecaster(q, cv)),
    ):
        assert wrapped.min_history == 1.5
        with pytest.raises(ValidationError, match=r"history must cover the 1.5 s that .* needs"):
            Predictor(forecaster=wrapped, history=1.0)
        assert Predictor(forecaster=wrapped, history=1.5).history == 1.5
    assert BlendedForecaster(cv, KinematicForecaster("ca")).min_history is None


def test_a_forecasters_min_history_may_be_an_integer():
    """A user's forecaster that says min_history = 2 (an int, or a numpy number) was not checked at all: only
    a float was."""

    class Wide(KinematicForecaster):
        pass

    for need in (2, np.int64(2), np.float32(2.0)):
        fc = Wide("cv")
        fc.min_history = need  # type: ignore[attr-defined]
        with pytest.raises(ValidationError, match=r"history must cover the 2 s that cv needs"):
            Predictor(forecaster=fc, history=1.0)
        assert Predictor(forecaster=fc, history=2.0).history == 2.0
    fc = Wide("cv")
    fc.min_history = True  # type: ignore[attr-defined]  # not a number of seconds: ignored, as None is
    assert Predictor(forecaster=fc, history=0.5).history == 0.5


def test_setting_history_trims_the_stream_at_once():
    pr = Predictor("cv")
    t = 0.1 * np.arange(40)
    p = np.c_[2.0 * t, np.sin(t), np.zeros_like(t)]
    for ti, pi in zip(t, p, strict=True):
        pr.update(ti, pi)
    assert pr.stream_length == 21
    pr.history = 1.0
    assert pr.stream_length == 11  # before, 21 until the next update
    np.testing.assert_array_equal(pr.forecast().positions, pr.predict(t[-21:], p[-21:]).positions)
    with pytest.raises(ValidationError, match="history"):
        pr.history = -1.0
    assert pr.history == 1.0 and pr.stream_length == 11
    from hybridtraj.physics import QuadrotorForecaster

    q = Predictor(forecaster=QuadrotorForecaster())
    with pytest.raises(ValidationError, match=r"history must cover the 1 s"):
        q.history = 0.5
    assert q.history == 2.0


def test_a_masked_sample_is_refused_not_read_through_its_mask():
    pr = Predictor("cv")
    with pytest.raises(ValidationError, match=r"position must be .*masked array with 1 of 3 entries masked"):
        pr.update(0.0, np.ma.masked_array([1.0, 2.0, 3.0], [0, 1, 0]))
    assert pr.stream_length == 0
    pr.update(0.0, np.ma.masked_array([1.0, 2.0, 3.0], [0, 0, 0]))  # nothing masked: an ordinary array
    assert pr.stream_length == 1
    t = np.ma.masked_array(T, np.arange(21) == 4)
    with pytest.raises(ValidationError, match=r"times must be .*masked array with 1 of 21 entries masked"):
        pr.predict(t, P)


def test_a_mirrored_quadrotor_warm_starts_each_image_from_its_own_stream():
    from hybridtraj.physics import QuadrotorForecaster

    rng = np.random.default_rng(0)
    t = 100.0 + 0.1 * np.arange(26)
    p = np.c_[8 * np.cos(0.4 * t), 8 * np.sin(0.4 * t), 5 + 0 * t] + rng.normal(0, 0.03, (26, 3))
    mirror = MirrorAveragedForecaster(QuadrotorForecaster())
    image = mirror._images[0]
    assert image is not mirror.forecaster  # a copy per image: the warm starts must not cross
    pr = Predictor(forecaster=mirror)
    for k in range(26):
        pr.update(t[k], p[k])
        if k >= 20:
            pr.forecast()
            # each fit knows where its (mirrored) history is in absolute terms: its warm start is shifted
            assert mirror.forecaster._last[0] == pytest.approx(t[k]) and image._last[0] == pytest.approx(t[k])
            np.testing.assert_allclose(mirror.forecaster._last[1], p[k])
            np.testing.assert_allclose(image._last[1], p[k] * [1.0, -1.0, 1.0])
    pr.reset()
    assert mirror.forecaster._last is None and image._last is None
    cv = MirrorAveragedForecaster(KinematicForecaster("cv"))
    assert cv._images[0] is cv.forecaster  # no warm start: no copy


def test_a_bad_forecast_time_is_named_at_the_callers_own_index():
    pr = Predictor("cv")
    with pytest.raises(ValidationError, match=r"at must be finite; got nan at index \(1,\)"):
        pr.predict(T, P, at=[T[-1] + 0.1, np.nan])  # before: (0, 1), an index into an array the caller never made
    with pytest.raises(ValidationError, match="at must be strictly increasing; got decreasing times at index 1 "):
        pr.predict_batch(np.stack([T, T]), np.stack([P, P]), at=[T[-1] + 0.2, T[-1] + 0.1])
    with pytest.raises(ValidationError, match=r"at index \(1, 1\)"):
        pr.predict_batch(np.stack([T, T]), np.stack([P, P]), at=[[2.1, 2.2], [2.1, np.nan]])


def test_only_a_forecaster_that_warm_starts_is_copied_per_mirror_image():
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.physics import QuadrotorForecaster

    fe = KalmanFrontEnd()
    plain = MirrorAveragedForecaster(BlendedForecaster(KinematicForecaster("cv", fe), KinematicForecaster("ca")))
    assert plain._images[0] is plain.forecaster and not plain.warm_starts  # before: a deep copy of the blend
    fe.max_gap = 0.5  # a setting changed later reaches the one forecaster there is
    assert plain._images[0].primary.frontend.max_gap == 0.5
    q = BlendedForecaster(QuadrotorForecaster(), KinematicForecaster("cv"))
    held = MirrorAveragedForecaster(EnsembleForecaster([KinematicForecaster("cv"), q]))
    assert held.warm_starts and held._images[0] is not held.forecaster


def test_poly_on_an_exact_polynomial_keeps_an_ellipsoid():
    """A parked vehicle, noise-free: the fit leaves no residual, and the covariance was exactly zero (no
    ellipsoid: nees raised, evaluate counted perfect forecasts as misses)."""
    t = np.arange(21) * 0.1
    f = Predictor("poly").predict(t, np.tile([1.0, 2.0, 3.0], (21, 1)))
    assert np.all(np.linalg.eigvalsh(f.position_cov) > 0)
    from hybridtraj import metrics

    assert metrics.coverage(f.positions[None], np.tile([1.0, 2.0, 3.0], (1, 10, 1)), f.position_cov[None]) == 1.0


def test_load_names_a_bad_path_and_dt_names_forecast_times_that_round_together():
    for bad in (123, "", ["a.npz", 5]):
        with pytest.raises(ValidationError, match="path must be a checkpoint's file name"):
            Predictor.load(bad)
    t = np.arange(21) * 0.1 + 1.7e9
    with pytest.raises(ValidationError, match=r"dt must be large enough .* 1700000002\.0 s"):
        Predictor("cv", dt=1e-8).predict(t, np.zeros((21, 3)))


def test_front_end_settings_are_read_from_the_front_end_and_not_set_on_the_predictor():
    """Setting max_gap or noise_std on a Predictor changed nothing in its filter (and took -3 or a string
    silently) while the stream's own gap logic read the new value; now they are read-only, and read live."""
    pr = Predictor("cv", max_gap=2.0, noise_std=0.05)
    assert (pr.max_gap, pr.noise_std) == (2.0, 0.05)
    with pytest.raises(AttributeError, match=r"max_gap configures the front end, .*Predictor\(\.\.\., max_gap=5\.0\)"):
        pr.max_gap = 5.0
    with pytest.raises(AttributeError, match=r"noise_std configures the front end, .*noise_std='loud'"):
        pr.noise_std = "loud"
    pr.forecaster.frontend.max_gap = 0.5  # changed where it acts: the predictor reports it
    assert pr.max_gap == 0.5
    assert Predictor("poly", max_gap=3.0).max_gap == 3.0
    assert Predictor.load(max_gap=4.0).max_gap == 4.0 and Predictor.load().noise_std is None
    ens = Predictor.load(ensemble=True, max_gap=2.5)
    assert ens.max_gap == 2.5
    from hybridtraj.blend import BlendedForecaster

    bare = Predictor(forecaster=BlendedForecaster(KinematicForecaster("cv"), KinematicForecaster("ca")))
    assert bare.max_gap is None and bare.noise_std is None
