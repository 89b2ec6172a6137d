"""Property-based tests (hypothesis) of the Predictor: any valid history gives a finite forecast with a
symmetric positive semi-definite covariance; forecasts are invariant to translation in space and time,
and equivariant to rotation about the vertical axis for the classical methods (whose models are)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridtraj import Predictor

SETTINGS = settings(
    max_examples=40, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)
PREDICTORS = {m: Predictor(m) for m in ("cv", "ca", "ct", "poly")}


@st.composite
def histories(draw):  # noqa: ANN001, ANN201
    n = draw(st.integers(5, 40))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    dt = (
        rng.uniform(0.005, 0.3, n - 1)
        if draw(st.booleans())
        else np.full(n - 1, draw(st.sampled_from([0.01, 0.05, 0.1])))
    )
    t = np.concatenate([[0.0], np.cumsum(dt)]) + draw(st.sampled_from([0.0, 1.7e9]))
    speed = draw(st.floats(0.0, 15.0))
    accel = draw(st.floats(0.0, 10.0))
    tt = t - t[0]
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    a = rng.normal(size=3)
    p = speed * tt[:, None] * d + 0.5 * accel * tt[:, None] ** 2 * a / np.linalg.norm(a)
    p = p + rng.normal(0, draw(st.sampled_from([0.0, 0.01, 0.05, 0.3])), p.shape)
    if draw(st.booleans()):  # an outlier somewhere
        p[rng.integers(n)] += rng.normal(0, 5.0, 3)
    p = p + rng.uniform(-1e5, 1e5, 3)
    return t, p


@SETTINGS
@given(histories(), st.sampled_from(sorted(PREDICTORS)))
def test_any_valid_history_gives_a_finite_forecast_with_psd_covariance(hist, method):
    t, p = hist
    f = PREDICTORS[method].predict(t, p)
    assert np.all(np.isfinite(f.positions)) and np.all(np.isfinite(f.velocities))
    c = f.position_cov
    np.testing.assert_allclose(c, np.swapaxes(c, -1, -2), rtol=0, atol=1e-9 * max(1.0, np.abs(c).max()))
    assert np.linalg.eigvalsh(c).min() >= -1e-9 * max(1.0, np.abs(c).max())


@SETTINGS
@given(histories(), st.sampled_from(sorted(PREDICTORS)), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))
def test_translation_invariance(hist, method, dx, dt):
    t, p = hist
    off = np.array([dx, -dx / 2, 100.0])
    a = PREDICTORS[method].predict(t, p)
    b = PREDICTORS[method].predict(t + dt, p + off)
    np.testing.assert_allclose(b.positions - off, a.positions, rtol=0, atol=1e-3)
    np.testing.assert_allclose(b.times - dt, a.times, rtol=0, atol=1e-6)


@SETTINGS
@given(histories(), st.sampled_from(sorted(PREDICTORS)), st.floats(0.0, 2 * np.pi))
def test_rotation_equivariance_about_z(hist, method, angle):
    t, p = hist
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = p[-1]
    a = PREDICTORS[method].predict(t, p)
    b = PREDICTORS[method].predict(t, (p - centre) @ R.T + centre)
    scale = 1e-6 * max(1.0, np.abs(a.positions - centre).max())
    np.testing.assert_allclose(b.positions - centre, (a.positions - centre) @ R.T, rtol=0, atol=max(1e-4, scale))


QUAD = Predictor("quadrotor")
QUAD_SETTINGS = settings(
    max_examples=15, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)


@QUAD_SETTINGS
@given(histories())
def test_quadrotor_any_valid_history_gives_a_finite_forecast_with_psd_covariance(hist):
    t, p = hist
    f = QUAD.predict(t, p)
    assert np.all(np.isfinite(f.positions)) and np.all(np.isfinite(f.position_cov))
    c = f.position_cov
    np.testing.assert_allclose(c, np.swapaxes(c, -1, -2), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(c) > -1e-12)
    assert np.all(np.linalg.norm(f.positions - p[-1], axis=-1) < 100.0)


@QUAD_SETTINGS
@given(histories(), st.floats(-1e6, 1e6))
def test_quadrotor_translation_invariance(hist, dx):
    t, p = hist
    off = np.array([dx, -dx, 0.5 * dx])
    QUAD.reset()
    a = QUAD.predict(t, p)
    QUAD.reset()
    b = QUAD.predict(t, p + off)
    np.testing.assert_allclose(b.positions - off, a.positions, rtol=0, atol=1e-3)


@QUAD_SETTINGS
@given(histories(), st.floats(0.0, 1e9))
def test_quadrotor_time_shift_invariance(hist, dt):
    """Up to 1 cm: beyond 2e9 s a double resolves 0.5 us, which moves samples 10 ms apart by 5e-5 of
    their spacing; the front end's noise and density estimates (and so the fit's prior) follow that.
    Shifts to Unix time itself hold to 1 mm (the forecaster contract)."""
    t, p = hist
    QUAD.reset()
    a = QUAD.predict(t, p)
    QUAD.reset()
    b = QUAD.predict(t + dt, p)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-2)
