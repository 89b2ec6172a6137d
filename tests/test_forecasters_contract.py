"""One contract, run against every forecaster: the built-in classes and the Predictor's methods."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Forecast, Predictor, ValidationError
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.forecaster import Forecaster
from hybridtraj.physics import QuadrotorForecaster


class _PredictorAdapter:
    """The Predictor's batch entry point behind the forecaster signature (it validates, then trims to 2 s)."""

    def __init__(self, method: str) -> None:
        self.predictor = Predictor(method)
        self.name = self.predictor.method
        self.min_samples = self.predictor.min_samples

    def predict(self, times, positions, future_times):
        return self.predictor.predict_batch(times, positions, at=future_times)


FACTORIES = {
    "KinematicForecaster-cv": (lambda: KinematicForecaster("cv"), "cv"),
    "KinematicForecaster-ca": (lambda: KinematicForecaster("ca"), "ca"),
    "KinematicForecaster-ct": (lambda: KinematicForecaster("ct"), "ct"),
    "PolynomialForecaster-2": (lambda: PolynomialForecaster(2), "poly"),
    "Predictor-cv": (lambda: _PredictorAdapter("cv"), "cv"),
    "Predictor-ca": (lambda: _PredictorAdapter("ca"), "ca"),
    "Predictor-ct": (lambda: _PredictorAdapter("ct"), "ct"),
    "Predictor-poly": (lambda: _PredictorAdapter("poly"), "poly"),
    "QuadrotorForecaster": (lambda: QuadrotorForecaster(), "quadrotor"),
    "Predictor-quadrotor": (lambda: _PredictorAdapter("quadrotor"), "quadrotor"),
}
IDS = list(FACTORIES)
KINEMATIC = {f"{who}-{kind}" for who in ("KinematicForecaster", "Predictor") for kind in ("cv", "ca", "ct")}


@pytest.fixture(params=IDS)
def case(request):
    make, name = FACTORIES[request.param]
    return request.param, make(), name


def _history(seed: int, B: int = 4, N: int = 21, H: int = 10, sigma: float = 0.05):
    """B irregular, noisy, curved histories at ~10 Hz and their 10 forecast times (0.1 s apart)."""
    rng = np.random.default_rng(seed)
    t = 100.0 + np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    t = t - (t[:, -1:] - t[:, -1:].round(1))  # last sample on a round time, like a live stream
    fut = t[:, -1:] + 0.1 * np.arange(1, H + 1)
    s = t[..., None]
    shape = np.concatenate([3 * np.sin(0.7 * s + 1), 2 * np.cos(0.4 * s), 0.3 * s], -1)
    p = shape * rng.uniform(0.5, 3.0, (B, 1, 1)) + rng.normal(0.0, sigma, (B, N, 3))
    p[1, 7] += np.array([4.0, 0.0, 0.0])  # one outlier in one history
    return t, p, fut


def _rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_classes_follow_the_protocol():
    for make, _ in FACTORIES.values():
        f = make()
        if not isinstance(f, _PredictorAdapter):
            assert isinstance(f, Forecaster)
        assert isinstance(f.name, str) and f.name and f.min_samples >= 2


def test_output_contract(case, assert_sym_psd):
    _, fc, name = case
    t, p, fut = _history(0)
    f = fc.predict(t, p, fut)
    assert isinstance(f, Forecast) and f.is_batch and f.method == name
    assert f.times.shape == (4, 10) and f.positions.shape == (4, 10, 3) and f.velocities.shape == (4, 10, 3)
    assert f.position_cov.shape == (4, 10, 3, 3)
    np.testing.assert_array_equal(f.times, fut)
    for a in (f.positions, f.velocities, f.position_cov):
        assert np.all(np.isfinite(a))
    assert_sym_psd(f.position_cov)
    # uncertainty is positive and grows along the horizon
    tr = np.trace(f.position_cov, axis1=-2, axis2=-1)
    assert np.all(tr > 0) and np.all(np.diff(tr, axis=1) > 0)
    # forecasts stay near the history (no blow-up): within 1 s at < 30 m/s of the last sample
    assert np.all(np.linalg.norm(f.positions - p[:, -1:], axis=-1) < 30.0)


def test_batch_of_one_and_rows_independent(case):
    cid, fc, _ = case
    t, p, fut = _history(1)
    f = fc.predict(t, p, fut)
    # an optimiser's answer is exact only to its tolerance (and a stream of one warm-starts it)
    tol, ctol = (1e-6, 1e-8) if "uadrotor" in cid else (1e-9, 1e-15)
    for b in range(t.shape[0]):
        g = fc.predict(t[b : b + 1], p[b : b + 1], fut[b : b + 1])
        np.testing.assert_allclose(g.positions[0], f.positions[b], rtol=0, atol=tol)
        np.testing.assert_allclose(g.position_cov[0], f.position_cov[b], rtol=tol, atol=ctol)


def test_translation_invariance(case):
    _, fc, _ = case
    t, p, fut = _history(2)
    shift = np.array([1e5, -1e5, 1e5])
    base = fc.predict(t, p, fut)
    moved = fc.predict(t, p + shift, fut)
    np.testing.assert_allclose(moved.positions - shift, base.positions, rtol=0, atol=1e-3)
    np.testing.assert_allclose(moved.velocities, base.velocities, rtol=0, atol=1e-3)
    np.testing.assert_allclose(moved.position_cov, base.position_cov, rtol=1e-3, atol=1e-9)


def test_time_shift_invariance(case):
    _, fc, _ = case
    t, p, fut = _history(3)
    T = 1.7e9  # Unix time
    base = fc.predict(t, p, fut)
    late = fc.predict(t + T, p, fut + T)
    np.testing.assert_array_equal(late.times, fut + T)
    np.testing.assert_allclose(late.positions, base.positions, rtol=0, atol=1e-3)
    np.testing.assert_allclose(late.position_cov, base.position_cov, rtol=1e-3, atol=1e-9)


def _rotation_check(fc, t, p, fut):
    R = _rot_z(0.7)
    base = fc.predict(t, p, fut)
    rot = fc.predict(t, p @ R.T, fut)
    np.testing.assert_allclose(rot.positions, base.positions @ R.T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rot.velocities, base.velocities @ R.T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rot.position_cov, R @ base.position_cov @ R.T, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("cid", IDS)
def test_rotation_equivariance_about_z(cid):
    make, _ = FACTORIES[cid]
    t, p, fut = _history(4)
    _rotation_check(make(), t, p, fut)


@pytest.mark.parametrize("kind", ["cv", "ca"])
def test_rotation_equivariance_with_known_noise(kind):
    """Told the noise level, the Kalman forecasters' positions are exactly equivariant."""
    t, p, fut = _history(4)
    fc = KinematicForecaster(kind, KalmanFrontEnd(noise_std=0.05))
    R = _rot_z(0.7)
    base, rot = fc.predict(t, p, fut), fc.predict(t, p @ R.T, fut)
    np.testing.assert_allclose(rot.positions, base.positions @ R.T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rot.velocities, base.velocities @ R.T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rot.position_cov, R @ base.position_cov @ R.T, rtol=1e-6, atol=1e-12)


def test_cv_covariance_rotation_equivariance_with_known_noise():
    t, p, fut = _history(4)
    fc = KinematicForecaster("cv", KalmanFrontEnd(noise_std=0.05))
    R = _rot_z(0.7)
    base, rot = fc.predict(t, p, fut), fc.predict(t, p @ R.T, fut)
    np.testing.assert_allclose(rot.position_cov, R @ base.position_cov @ R.T, rtol=1e-6, atol=1e-12)


def _exact_track(accel: bool, N: int = 21, H: int = 10):
    rng = np.random.default_rng(5)
    B = 3
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    t[0] = 0.1 * np.arange(N)  # one regular row
    fut = t[:, -1:] + 0.1 * np.arange(1, H + 1)
    p0 = np.array([[10.0, 20.0, 5.0], [0.0, 0.0, 0.0], [-100.0, 50.0, 30.0]])
    v = np.array([[2.0, -1.0, 0.5], [0.0, 0.0, 0.0], [8.0, 3.0, -2.0]])
    a = np.array([[1.0, -0.5, 0.2], [0.0, 0.0, 0.0], [-3.0, 2.0, 1.0]]) if accel else np.zeros((3, 3))

    def pos(tt):
        return p0[:, None] + v[:, None] * tt[..., None] + 0.5 * a[:, None] * tt[..., None] ** 2

    def vel(tt):
        return v[:, None] + a[:, None] * tt[..., None]

    return t, pos(t), fut, pos(fut), vel(fut)


def test_constant_velocity_line_is_exact(case):
    _, fc, _ = case
    t, p, fut, truth, vtrue = _exact_track(accel=False)
    f = fc.predict(t, p, fut)
    np.testing.assert_allclose(f.positions, truth, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f.velocities, vtrue, rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    "cid",
    ["KinematicForecaster-ca", "PolynomialForecaster-2", "Predictor-ca", "Predictor-poly"],
)
def test_constant_acceleration_is_exact(cid):
    make, _ = FACTORIES[cid]
    t, p, fut, truth, vtrue = _exact_track(accel=True)
    f = make().predict(t, p, fut)
    # a 2 s history suffices: the filter's prior (zero velocity and acceleration) has decayed to ~1e-10 m
    np.testing.assert_allclose(f.positions, truth, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f.velocities, vtrue, rtol=0, atol=1e-6)


@pytest.mark.parametrize("cid", ["KinematicForecaster-cv", "Predictor-cv"])
def test_cv_on_constant_acceleration_lags_by_half_a_tau_squared(cid):
    """cv drops the acceleration: its error is exactly a tau^2 / 2 on a noise-free parabola."""
    make, _ = FACTORIES[cid]
    t, p, fut, truth, _ = _exact_track(accel=True)
    a = np.array([[1.0, -0.5, 0.2], [0.0, 0.0, 0.0], [-3.0, 2.0, 1.0]])
    tau = fut - t[:, -1:]
    f = make().predict(t, p, fut)
    np.testing.assert_allclose(truth - f.positions, 0.5 * a[:, None] * tau[..., None] ** 2, rtol=0, atol=1e-6)


def test_kinematic_frontend_model_cv():
    """A constant-velocity front end is exact on lines too, and has no acceleration to extrapolate."""
    t, p, fut, truth, _ = _exact_track(accel=False)
    f = KinematicForecaster("cv", KalmanFrontEnd(model="cv")).predict(t, p, fut)
    np.testing.assert_allclose(f.positions, truth, rtol=0, atol=1e-6)


def test_ca_holds_its_front_end_to_constant_acceleration_at_every_forecast():
    """Refused at construction, and also when a constant-velocity front end is swapped in later (it
    forecast then, from a state with no acceleration in it)."""
    t, p, fut, _, _ = _exact_track(accel=True)
    with pytest.raises(ValidationError, match=r"kind 'ca' needs a constant-acceleration front end.*got model='cv'"):
        KinematicForecaster("ca", KalmanFrontEnd(model="cv"))
    f = KinematicForecaster("ca")
    f.frontend = KalmanFrontEnd(model="cv")
    with pytest.raises(ValidationError, match=r"kind 'ca' needs a constant-acceleration front end.*got model='cv'"):
        f.predict(t, p, fut)
    f.frontend = KalmanFrontEnd()
    assert np.all(np.isfinite(f.predict(t, p, fut).positions))


def test_polynomial_degrees():
    t, p, fut, truth, _ = _exact_track(accel=True)
    np.testing.assert_allclose(PolynomialForecaster(3).predict(t, p, fut).positions, truth, rtol=0, atol=1e-6)
    line = PolynomialForecaster(1).predict(t, p, fut).positions
    assert np.abs(line - truth).max() > 0.1  # a line cannot follow a parabola
    assert PolynomialForecaster(1).min_samples == 3 and PolynomialForecaster(3).min_samples == 5


def test_polynomial_known_noise_sets_the_covariance():
    from hybridtraj.baselines.polynomial import FIT_ONLY

    t, p, fut, _, _ = _exact_track(accel=False)
    f1 = PolynomialForecaster(2, noise_std=0.1, weights=FIT_ONLY).predict(t, p, fut)
    f2 = PolynomialForecaster(2, noise_std=0.2, weights=FIT_ONLY).predict(t, p, fut)
    np.testing.assert_allclose(f2.position_cov, 4.0 * f1.position_cov, rtol=1e-12)
    # the calibrated covariance adds manoeuvres to come, which no noise level scales: wider with more noise told
    g1 = PolynomialForecaster(2, noise_std=0.1).predict(t, p, fut).position_cov
    g2 = PolynomialForecaster(2, noise_std=0.2).predict(t, p, fut).position_cov
    assert np.all(np.diagonal(g2, axis1=-2, axis2=-1) > np.diagonal(g1, axis1=-2, axis2=-1))
    assert np.all(np.diagonal(g2, axis1=-2, axis2=-1) < 4.0 * np.diagonal(g1, axis1=-2, axis2=-1))


@pytest.mark.parametrize("kind", ["cv", "ca"])
def test_variance_is_the_weighted_sum_of_its_parts(kind):
    t, p, fut = _history(6)
    q = 10.0
    fe = KalmanFrontEnd(noise_std=0.05, process_density=q)
    w = (0.5, 2.0, 3.0, 4.0)
    fc = KinematicForecaster(kind, fe, weights=w)
    f = fc.predict(t, p, fut)
    pos, vel, parts = fc.forecast_parts(t, p, fut)
    np.testing.assert_array_equal(pos, f.positions)
    np.testing.assert_array_equal(vel, f.velocities)
    iso = w[0] * parts.state + w[1] * parts.jerk + w[3] * parts.acceleration_uncertainty
    expect = iso[..., None, None] * np.eye(3) + w[2] * parts.u[..., :, None] * parts.u[..., None, :]
    np.testing.assert_allclose(f.position_cov, expect, rtol=1e-12)
    np.testing.assert_allclose(parts.combine(w), expect, rtol=1e-12)
    # the analytic parts: future white jerk q tau^5 / 20; J P J^T with J = (1, tau[, tau^2 / 2])
    tau = fut - t[:, -1:]
    np.testing.assert_allclose(parts.jerk, q * tau**5 / 20.0, rtol=1e-12)
    st = fe.filter_last(t, p)
    J = np.stack([np.ones_like(tau), tau, 0.5 * tau**2 if kind == "ca" else 0 * tau], -1)
    jpj = np.einsum("bhi,bij,bhj->bh", J, st.cov, J)
    np.testing.assert_allclose(parts.state, jpj, rtol=1e-12)
    if kind == "cv":
        a = st.mean[..., 2]  # (B, 3)
        np.testing.assert_allclose(parts.u, 0.5 * a[:, None] * tau[..., None] ** 2, rtol=1e-12)
        np.testing.assert_allclose(parts.acceleration_uncertainty, st.cov[:, None, 2, 2] * tau**4 / 4.0, rtol=1e-12)
        # Sherman-Morrison Mahalanobis distance agrees with the explicit inverse
        e = np.random.default_rng(3).normal(size=f.positions.shape)
        m, logdet = parts.mahalanobis(e, w)
        np.testing.assert_allclose(m, np.einsum("bhi,bhij,bhj->bh", e, np.linalg.inv(expect), e), rtol=1e-9)
        np.testing.assert_allclose(logdet, np.linalg.slogdet(expect)[1], rtol=1e-9)
    else:
        np.testing.assert_array_equal(parts.u, 0.0)
        np.testing.assert_array_equal(parts.acceleration_uncertainty, 0.0)


def test_default_weights_are_used():
    from hybridtraj.baselines.kinematic import DEFAULT_WEIGHTS

    for kind in ("cv", "ca"):
        assert KinematicForecaster(kind).weights == DEFAULT_WEIGHTS[kind]
    t, p, fut = _history(7)
    fe = KalmanFrontEnd(noise_std=0.05)
    a = KinematicForecaster("ca", fe).predict(t, p, fut)
    b = KinematicForecaster("ca", fe, weights=DEFAULT_WEIGHTS["ca"]).predict(t, p, fut)
    np.testing.assert_array_equal(a.position_cov, b.position_cov)


@pytest.mark.parametrize(
    "make, exc, match",
    [
        (lambda: KinematicForecaster("kf"), ValidationError, "kind must be one of 'cv', 'ca', 'ct'; got str 'kf'"),
        (
            lambda: KinematicForecaster("cv", frontend="kalman"),
            TypeError,
            "frontend must be a KalmanFrontEnd or None; got str",
        ),
        (lambda: PolynomialForecaster(0), ValidationError, "degree must be an integer >= 1; got 0"),
        (lambda: PolynomialForecaster(2.0), TypeError, "degree must be an integer; got float 2.0"),
        (
            lambda: PolynomialForecaster(2, noise_std=-1.0),
            ValidationError,
            "noise_std must be a non-negative finite number",
        ),
    ],
)
def test_invalid_constructor_arguments(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


@pytest.mark.parametrize(
    "weights",
    [(1.0, 1.0, 1.0), (1.0, -1.0, 0.0, 0.0), (1.0, np.nan, 0.0, 0.0), (1.0, np.inf, 0, 0), "abcd", 3, (1, "x", 2, 3)],
)
def test_invalid_weights(weights):
    with pytest.raises(ValidationError, match="weights must be four finite non-negative numbers; got"):
        KinematicForecaster("cv", weights=weights)
