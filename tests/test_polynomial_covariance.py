"""The polynomial forecaster's calibrated covariance: each variance part against an independent reference (a loop
over histories with numpy.linalg.lstsq in plain time), the weights and their defaults, the backcast's edges, and
its coverage on simulated flights that took no part in the fit and on the recorded dev flights."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _helpers import per_step_coverage

from hybridtraj import Predictor, ValidationError
from hybridtraj.baselines import PolynomialForecaster
from hybridtraj.baselines.polynomial import DEFAULT_WEIGHTS, FIT_ONLY


def _fit(t, p, d):
    """Least squares of degree d in t (any origin), the residuals and (X^T X)^-1."""
    X = np.vander(t, d + 1, increasing=True)
    coef = np.linalg.lstsq(X, p, rcond=None)[0]
    return coef, p - X @ coef, np.linalg.inv(X.T @ X)


def _reference_parts(t, p, ft, d, sigma, max_gap):
    """The four parts of one history, written from the module docstring without its code."""
    gaps = np.flatnonzero(np.diff(t) > max_gap)
    s = gaps[-1] + 1 if gaps.size else 0
    tt, pp = t[s:] - t[-1], p[s:] - p[-1]
    tau = ft - t[-1]
    coef, res, inv = _fit(tt, pp, d)
    n = len(tt)
    s2 = (res**2).sum() / (3 * (n - d - 1)) if sigma is None else sigma**2
    Phi = np.vander(tau, d + 1, increasing=True)
    state = s2 * np.einsum("hi,ij,hj->h", Phi, inv, Phi)
    jerk = tau ** (2 * d + 1) / (math.factorial(d) ** 2 * (2 * d + 1))
    coef1 = _fit(tt, pp, d + 1)[0]
    u = np.vander(tau, d + 2, increasing=True) @ coef1 - Phi @ coef
    # the backcast: fit the first two thirds of the span, extrapolate over the last third
    first = tt <= tt[0] * (1.0 / 3.0)  # tt runs from -span to 0: the first two thirds end at -span / 3
    back = np.zeros_like(tau)
    if first.sum() >= d + 2:
        cb, rb, invb = _fit(tt[first], pp[first], d)
        s2b = (rb**2).sum() / (3 * (first.sum() - d - 1)) if sigma is None else sigma**2
        Xh = np.vander(tt[~first], d + 1, increasing=True)
        err2 = ((pp[~first] - Xh @ cb) ** 2).sum()
        explained = 3 * s2b * np.sum(1.0 + np.einsum("hi,ij,hj->h", Xh, invb, Xh))
        lead = tt[~first] - tt[first][-1]
        c2 = max(err2 - explained, 0.0) / (3 * np.sum(lead**2))
        back = c2 * tau**2
    return p[-1] + Phi @ coef, state, jerk, u, back


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_each_part_is_the_reference(degree):
    rng = np.random.default_rng(4400 + degree)
    for trial in range(10):
        n = int(rng.integers(degree + 5, 32))
        t = np.cumsum(rng.uniform(0.02, 0.2, n))
        gap = math.inf
        if trial % 3 == 2:  # a gap: only the samples after it are fitted
            t[int(rng.integers(1, n - degree - 2)) :] += 2.0
            gap = 1.0
        p = rng.normal(0, 0.05, (n, 3)) + np.outer(np.sin(t), [3, -2, 1]) + np.outer(t**2, [0.3, 0.1, -0.2])
        ft = t[-1] + np.sort(rng.uniform(0.01, 1.5, 6))
        sigma = None if trial % 2 else 0.05
        fc = PolynomialForecaster(degree, noise_std=sigma, max_gap=gap)
        pos, _, parts = fc.forecast_parts(t[None], p[None], ft[None])
        ref_pos, state, jerk, u, back = _reference_parts(t, p, ft, degree, sigma, gap)
        np.testing.assert_allclose(pos[0], ref_pos, rtol=0, atol=1e-8 * max(1.0, np.abs(ref_pos).max()))
        np.testing.assert_allclose(parts.state[0], state, rtol=1e-7, atol=1e-15)
        np.testing.assert_allclose(parts.jerk[0], jerk, rtol=1e-12, atol=0)
        np.testing.assert_allclose(parts.u[0], u, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(parts.acceleration_uncertainty[0], back, rtol=1e-6, atol=1e-12)


def test_predict_weights_the_parts_and_keeps_the_fit():
    rng = np.random.default_rng(45)
    t = np.tile(np.arange(21) * 0.1, (5, 1))
    p = np.cumsum(rng.normal(0, 0.3, (5, 21, 3)), axis=1)
    ft = t[:, -1:] + 0.1 * np.arange(1, 11)
    for weights in (None, (0.5, 2.0, 3.0, 4.0), FIT_ONLY):
        fc = PolynomialForecaster(2, weights=weights)
        f = fc.predict(t, p, ft)
        pos, vel, parts = fc.forecast_parts(t, p, ft)
        np.testing.assert_array_equal(f.positions, pos)
        np.testing.assert_array_equal(f.velocities, vel)
        np.testing.assert_allclose(f.position_cov, parts.combine(weights or DEFAULT_WEIGHTS[2]), rtol=1e-12)
    # the means do not depend on the weights
    a = PolynomialForecaster(2).predict(t, p, ft)
    b = PolynomialForecaster(2, weights=FIT_ONLY).predict(t, p, ft)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.all(np.trace(a.position_cov, axis1=-2, axis2=-1) > np.trace(b.position_cov, axis1=-2, axis2=-1))


def test_default_weights_follow_the_degree_and_other_degrees_get_the_fit_alone():
    rng = np.random.default_rng(46)
    t = (np.arange(21) * 0.1)[None]
    p = np.cumsum(rng.normal(0, 0.3, (1, 21, 3)), axis=1)
    ft = t[:, -1:] + 0.1 * np.arange(1, 11)
    assert set(DEFAULT_WEIGHTS) == {1, 2, 3, 4}
    for d in (1, 2, 3, 4, 5):
        got = PolynomialForecaster(d).predict(t, p, ft).position_cov
        want = PolynomialForecaster(d, weights=DEFAULT_WEIGHTS.get(d, FIT_ONLY)).predict(t, p, ft).position_cov
        np.testing.assert_array_equal(got, want)
    # a degree changed after construction takes its own weights
    fc = PolynomialForecaster(2)
    fc.degree = 1
    np.testing.assert_array_equal(
        fc.predict(t, p, ft).position_cov, PolynomialForecaster(1).predict(t, p, ft).position_cov
    )


def test_weights_are_checked_and_shown():
    with pytest.raises(ValidationError, match=r"weights must be four finite non-negative numbers; got \(1, 2\)"):
        PolynomialForecaster(2, weights=(1, 2))  # type: ignore[arg-type]
    fc = PolynomialForecaster(2)
    with pytest.raises(ValidationError, match=r"weights must be four finite non-negative numbers; got \[1, 2, 3, -1\]"):
        fc.weights = [1, 2, 3, -1]  # type: ignore[assignment]
    assert fc.weights is None and repr(fc) == "PolynomialForecaster(degree=2, noise_std=None)"
    fc.weights = np.array([1, 0, 0, 0])  # type: ignore[assignment]
    assert fc.weights == FIT_ONLY and repr(fc).endswith("weights=(1.0, 0.0, 0.0, 0.0))")


def rng_noise(n: int) -> np.ndarray:
    return np.random.default_rng(48).normal(0, 0.05, (n, 3))


def test_the_backcast_is_zero_on_an_exact_polynomial_and_on_a_short_history():
    t = np.arange(21) * 0.1
    p = np.c_[1 + 2 * t, -t + 0.4 * t**2, 0.1 * t**2]
    ft = t[-1] + 0.1 * np.arange(1, 11)
    parts = PolynomialForecaster(2).forecast_parts(t[None], p[None], ft[None])[2]
    assert np.abs(parts.acceleration_uncertainty).max() < 1e-18
    assert np.abs(parts.u).max() < 1e-9  # the cubic adds nothing to an exact parabola
    # five samples: the first two thirds hold three, fewer than the fit's four
    short = PolynomialForecaster(2).forecast_parts(t[None, -5:], p[None, -5:] + rng_noise(5), ft[None])[2]
    assert np.all(short.acceleration_uncertainty == 0.0)


def test_the_cone_widens_where_the_fit_loses_the_track():
    """Through the backcast and the next degree's term, a history that turns gets a wider cone than a steady one
    at the same noise; the fit's own variance alone gave both the same."""
    rng = np.random.default_rng(47)
    t = np.arange(21) * 0.1
    ft = t[-1] + 0.1 * np.arange(1, 11)
    line = np.c_[3 * t, 0 * t, 0 * t]
    turn = np.c_[3 * np.sin(1.5 * t), 3 * np.cos(1.5 * t), 0 * t] / 1.5
    noise = rng.normal(0, 0.05, (21, 3))
    cov = {
        (name, w): PolynomialForecaster(2, noise_std=0.05, weights=w)
        .predict(t[None], (track + noise)[None], ft[None])
        .position_cov[0, -1]
        for name, track in (("line", line), ("turn", turn))
        for w in (None, FIT_ONLY)
    }
    np.testing.assert_allclose(cov[("line", FIT_ONLY)], cov[("turn", FIT_ONLY)], rtol=1e-12)
    assert np.trace(cov[("turn", None)]) > 1.5 * np.trace(cov[("line", None)])


def test_the_default_ellipsoid_holds_on_simulated_flights_that_fitted_nothing():
    """20 calibration flights under another seed (the weights were fitted on seed 123): 1 s ahead at 0.05 m the
    95% ellipsoid holds the truth in 90-99% of windows (mean over kinds; measured 95.2%), where the fit's own
    covariance held it in fewer than half (measured 37.4%)."""
    from hybridtraj.calibration import calibration_flights

    tracks = calibration_flights(20, seed=2027)
    calibrated = per_step_coverage(PolynomialForecaster(2), tracks, 0.05)[-1]
    fit_only = per_step_coverage(PolynomialForecaster(2, weights=FIT_ONLY), tracks, 0.05)[-1]
    assert 0.90 <= calibrated <= 0.99, calibrated
    assert fit_only < 0.5, fit_only


def test_calibration_flights_carry_the_training_windows_truth_jitter():
    from hybridtraj.calibration import MIX_KINDS, TRUTH_JITTER, calibration_flights
    from hybridtraj.evaluation import resample
    from hybridtraj.synth import simulate_flights

    a = calibration_flights(6, seed=9)
    b = calibration_flights(6, seed=9)
    plain = calibration_flights(6, seed=9, truth_jitter=0.0)
    sim = simulate_flights(6, seed=9, vehicle="pointmass", kinds=MIX_KINDS)
    assert [k for k, _ in a] == [str(k) for k in sim.kinds]
    stds = []
    for (_, ta), (_, tb), (_, tp), i in zip(a, b, plain, range(6), strict=True):
        np.testing.assert_array_equal(ta.positions, tb.positions)  # seeded
        gt, gp = resample(sim.track(i))
        np.testing.assert_array_equal(tp.times, gt)
        np.testing.assert_array_equal(tp.positions, gp)  # no jitter: the resampled flight itself
        np.testing.assert_array_equal(ta.times, gt)
        stds.append(np.std(ta.positions - gp))
    assert 0.0 < max(stds) < TRUTH_JITTER * 1.2 and len(set(np.round(stds, 6))) == 6  # a level per flight
    with pytest.raises(ValidationError, match=r"truth_jitter must be a non-negative finite number; got -0.1"):
        calibration_flights(2, truth_jitter=-0.1)
    with pytest.raises(ValidationError, match=r"n must be an integer >= 1; got 0"):
        calibration_flights(0)
    with pytest.raises(TypeError, match=r"kinds must be a sequence of simulated kinds.*got str 'circle'"):
        calibration_flights(2, kinds="circle")


@pytest.mark.shared
def test_the_default_ellipsoid_holds_on_the_dev_flights(flights_dir: Path):
    """``Predictor("poly")`` on the recorded dev flights: 90-98% 1 s ahead at 0 / 0.05 / 0.2 m (mean over
    families; measured 95.0 / 95.1 / 96.5%), where the fit's own covariance held 5 / 12 / 40%, and at least 90% at
    every step (measured 95.0-100%: wide in the first steps)."""
    files = sorted(flights_dir.glob("*.csv"))
    if not files:
        pytest.skip("no recorded flights")
    fc = Predictor("poly").forecaster
    for sigma in (0.0, 0.05, 0.2):
        per_step = per_step_coverage(fc, files, sigma)
        assert 0.90 <= per_step[-1] <= 0.98 and per_step.min() >= 0.90, (sigma, np.round(100 * per_step, 1))


def test_fit_weights_fits_a_polynomial_and_names_an_unknown_kind():
    from hybridtraj.calibration import _collect, _coverage, fit_weights
    from hybridtraj.synth import simulate_flights

    sim = simulate_flights(4, duration=8.0, seed=5, vehicle="pointmass", kinds=("circle", "agile"))
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(len(sim))]
    w = fit_weights("poly", flights, noise_levels=(0.05,), degree=1)
    assert len(w) == 4 and all(x >= 0 for x in w)
    at05 = _collect(PolynomialForecaster(1, weights=(1.0, 1.0, 1.0, 1.0)), flights, 0.05, 0)
    assert _coverage(at05, w) >= 0.95
    with pytest.raises(ValidationError, match=r"kind must be one of 'cv', 'ca', 'ct', 'poly'; got str 'quad'"):
        fit_weights("quad", flights)
