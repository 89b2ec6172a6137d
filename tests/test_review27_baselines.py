"""Review 27: the classical baselines (polynomial, cv / ca) against independent references, their input
checks, and the Track / Forecast types."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from hybridtraj import Track
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster
from hybridtraj.baselines.polynomial import FIT_ONLY
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.exceptions import ValidationError

T21 = np.arange(21) * 0.1
FUT = T21[-1] + 0.1 * np.arange(1, 11)


def _lstsq_reference(t, p, ft, d, sigma, max_gap):
    """Ordinary least squares in time relative to the last sample (numpy.linalg.lstsq), its forecast and the
    forecast variance s^2 phi^T (X^T X)^-1 phi, s^2 pooled over the axes with n - d - 1 dof each."""
    gaps = np.flatnonzero(np.diff(t) > max_gap)
    s = gaps[-1] + 1 if gaps.size else 0
    tt, pp = t[s:] - t[-1], p[s:]
    X = np.vander(tt, d + 1, increasing=True)
    coef = np.linalg.lstsq(X, pp, rcond=None)[0]
    Phi = np.vander(ft - t[-1], d + 1, increasing=True)
    vel = np.vander(ft - t[-1], d, increasing=True) @ (coef[1:] * np.arange(1, d + 1)[:, None])
    res = pp - X @ coef
    s2 = (res**2).sum() / (3 * (len(tt) - d - 1)) if sigma is None else sigma**2
    var = s2 * np.einsum("hi,ij,hj->h", Phi, np.linalg.inv(X.T @ X), Phi)
    return Phi @ coef, vel, var


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_polynomial_is_the_least_squares_fit(degree):
    rng = np.random.default_rng(270 + degree)
    for trial in range(12):
        n = int(rng.integers(degree + 5, 30))
        t = np.cumsum(rng.uniform(0.01, 0.3, n))
        gap = math.inf
        if trial % 3 == 0:  # a gap: only the samples after it are fitted (degree + 2 of them at least)
            t[int(rng.integers(1, n - degree - 2)) :] += 2.0
            gap = 1.0
        p = rng.normal(size=(n, 3)) + np.outer(t, [1, 2, 3]) + 0.3 * np.outer(t**2, [1, -1, 0.5])
        ft = t[-1] + np.sort(rng.uniform(0.01, 2.0, 7))
        sigma = None if trial % 2 else 0.1
        fc = PolynomialForecaster(degree, noise_std=sigma, max_gap=gap, weights=FIT_ONLY)
        f = fc.predict(t[None], p[None], ft[None])
        pos, vel, var = _lstsq_reference(t, p, ft, degree, sigma, gap)
        scale = max(1.0, float(np.abs(pos).max()))
        np.testing.assert_allclose(f.positions[0], pos, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(f.velocities[0], vel, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(f.position_cov[0], var[:, None, None] * np.eye(3), rtol=1e-8, atol=0)


def test_polynomial_exact_on_a_quartic_with_clustered_samples():
    # one sample a second before twenty close together: the old normal equations with a 1e-12 ridge were off
    # by 1e-4 m on a noise-free quartic
    t = np.r_[0.0, 1.0 + np.arange(20) * 0.005]
    c = np.array([[1, 2, 3], [0.5, -1, 2], [0.3, 0.2, -0.1], [0.05, -0.02, 0.03], [0.01, 0.01, -0.01]])
    poly = lambda x: np.vander(x, 5, increasing=True) @ c  # noqa: E731
    ft = t[-1] + 0.1 * np.arange(1, 11)
    f = PolynomialForecaster(4).predict(t[None], poly(t)[None], ft[None])
    np.testing.assert_allclose(f.positions[0], poly(ft), rtol=0, atol=1e-9)


@pytest.mark.parametrize("degree", [2, 4])
def test_polynomial_does_not_depend_on_the_origin_of_position(degree):
    rng = np.random.default_rng(27)
    p = np.c_[T21, 2 * T21, 0.5 * T21**2] + rng.normal(0, 0.05, (21, 3))
    f = PolynomialForecaster(degree)
    base = f.predict(T21[None], p[None], FUT[None])
    far = f.predict(T21[None], p[None] + 1e7, FUT[None])  # UTM-sized coordinates (was 1e-5 m to 2e-4 m off)
    np.testing.assert_allclose(far.positions - 1e7, base.positions, rtol=0, atol=1e-7)
    np.testing.assert_allclose(far.velocities, base.velocities, rtol=0, atol=1e-7)
    np.testing.assert_allclose(far.position_cov, base.position_cov, rtol=1e-7)


def test_polynomial_gap_before_the_last_sample_restarts():
    rng = np.random.default_rng(5)
    p = rng.normal(0, 1, (21, 3))
    t = T21.copy()
    t[-1] += 5.0
    f = PolynomialForecaster(2, max_gap=1.0).predict(t[None], p[None], (t[-1] + FUT - T21[-1])[None])
    np.testing.assert_array_equal(f.positions[0], np.broadcast_to(p[-1], (10, 3)))
    np.testing.assert_allclose(f.position_cov[0, :, 0, 0], (15.0 * (FUT - T21[-1])) ** 2)


def test_polynomial_fit_covariance_covers_95_percent_at_every_step_when_the_model_is_right():
    rng = np.random.default_rng(2027)
    W, sigma = 600, 0.05
    tall = np.r_[T21, FUT]
    v, a = rng.normal(0, 3, (W, 1, 3)), rng.normal(0, 2, (W, 1, 3))
    truth = v * tall[None, :, None] + 0.5 * a * tall[None, :, None] ** 2
    hist = truth[:, :21] + rng.normal(0, sigma, (W, 21, 3))
    for f in (PolynomialForecaster(2, noise_std=sigma, weights=FIT_ONLY), PolynomialForecaster(2, weights=FIT_ONLY)):
        out = f.predict(np.tile(T21, (W, 1)), hist, np.tile(FUT, (W, 1)))
        e = out.positions - truth[:, 21:]
        m = np.einsum("bhi,bhij,bhj->bh", e, np.linalg.inv(out.position_cov), e)
        cover = (m <= 7.815).mean(axis=0)
        assert ((cover > 0.92) & (cover < 0.98)).all(), cover


@pytest.mark.parametrize("call", ["poly", "cv", "ca"])
def test_direct_predict_checks_its_inputs(call):
    f = {"poly": PolynomialForecaster(2), "cv": KinematicForecaster("cv"), "ca": KinematicForecaster("ca")}[call]
    p = np.c_[T21, 2 * T21, 0.5 * T21**2]
    with pytest.raises(ValidationError, match=r"times must have shape \(B, N\); got \(21,\)"):
        f.predict(T21, p, FUT)
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValidationError, match=r"positions must be finite; got nan at index \(0, 3, 1\) \(drop or"):
        f.predict(T21[None], bad[None], FUT[None])
    with pytest.raises(ValidationError, match=r"times must be strictly increasing; got decreasing"):
        f.predict(T21[None, ::-1], p[None, ::-1], FUT[None])
    with pytest.raises(ValidationError, match=r"future_times must lie after each history's last sample time; got 1.0"):
        f.predict(T21[None], p[None], np.array([[1.0, 3.0]]))
    with pytest.raises(ValidationError, match=r"future_times must lie after .* got 2.0 s for history 0, whose last"):
        f.predict(T21[None], p[None], np.array([[2.0, 3.0]]))
    with pytest.raises(ValidationError, match=r"future_times must be strictly increasing; got decreasing"):
        f.predict(T21[None], p[None], np.array([[3.0, 2.5]]))
    with pytest.raises(ValidationError, match=r"future_times must have shape \(1, H\)"):
        f.predict(T21[None], p[None], np.array([3.0]))
    # lists and integers are converted; a single forecast time and an empty batch work
    g = f.predict(T21[None].tolist(), p[None].tolist(), [[3.0]])
    assert g.positions.shape == (1, 1, 3)
    assert f.predict(np.zeros((0, 21)), np.zeros((0, 21, 3)), np.zeros((0, 3))).positions.shape == (0, 3, 3)


def test_polynomial_settings_are_checked_and_min_samples_follows_the_degree():
    f = PolynomialForecaster(2)
    f.degree = 4
    assert f.min_samples == 6  # was left at 4: a degree-4 fit on 5 samples, no residual, a 1e-6 m cone
    with pytest.raises(ValidationError, match=r"degree must be an integer >= 1; got 0"):
        f.degree = 0
    with pytest.raises(ValidationError, match=r"noise_std must be a non-negative finite number; got -1"):
        f.noise_std = -1.0
    with pytest.raises(TypeError, match=r"max_gap must be a real number; got str"):
        f.max_gap = "1"
    with pytest.raises(AttributeError):
        f.min_samples = 3  # type: ignore[misc]
    assert f.degree == 4 and f.noise_std is None and f.max_gap == math.inf


def test_kinematic_settings_are_checked_after_construction():
    f = KinematicForecaster("cv")
    with pytest.raises(ValidationError, match=r"weights must be four finite non-negative numbers; got \(1, 2\)"):
        f.weights = (1, 2)  # type: ignore[assignment]
    f.weights = np.ones(4)  # type: ignore[assignment]
    assert f.weights == (1.0, 1.0, 1.0, 1.0)
    with pytest.raises(TypeError, match=r"frontend must be a KalmanFrontEnd; got None"):
        f.frontend = None  # type: ignore[assignment]
    with pytest.raises(AttributeError, match=r"kind is fixed when a KinematicForecaster is built"):
        f.kind = "xx"
    assert f.kind == "cv" and f.name == "cv"
    with pytest.raises(TypeError, match=r"frontend must be a KalmanFrontEnd or None; got str"):
        KinematicForecaster("cv", "frontend")  # type: ignore[arg-type]


def _filterpy_last(t, z, order, q, sigma):
    """x (3, order) and P (order, order) of a plain filterpy filter per axis at the last sample: the documented
    model (white-noise jerk / acceleration), started at the first sample with velocity (and acceleration)
    prior standard deviation 15."""
    xs = []
    for ax in range(3):
        kf = KalmanFilter(dim_x=order, dim_z=1)
        kf.x = np.zeros((order, 1))
        kf.x[0, 0] = z[0, ax]
        kf.P = np.diag([sigma**2] + [225.0] * (order - 1))
        kf.H = np.eye(1, order)
        kf.R = np.array([[sigma**2]])
        for k in range(1, len(t)):
            dt = t[k] - t[k - 1]
            if order == 3:
                F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
                Q = q * np.array(
                    [[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt]]
                )
            else:
                F = np.array([[1, dt], [0, 1]])
                Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            kf.predict(F=F, Q=Q)
            kf.update(z[k : k + 1, ax : ax + 1].T)
        xs.append(kf.x[:, 0].copy())
        P = kf.P.copy()
    return np.array(xs), P


@pytest.mark.parametrize(("model", "kind"), [("ca", "ca"), ("ca", "cv"), ("cv", "cv")])
def test_kinematic_matches_filterpy_with_unit_weights(model, kind):
    rng = np.random.default_rng(99)
    for trial in range(4):
        n = int(rng.integers(8, 30))
        t = np.cumsum(rng.uniform(0.02, 0.2, n))
        sigma, q = [0.01, 0.05, 0.2][trial % 3], 10.0 ** rng.uniform(-2, 2)
        z = np.outer(t, [1, -2, 0.5]) + 0.5 * np.outer(t**2, [0.3, 0.1, -0.2]) + rng.normal(0, sigma, (n, 3))
        fe = KalmanFrontEnd(model=model, process_density=q, noise_std=sigma, gate_probability=None, max_gap=math.inf)
        ft = t[-1] + np.sort(rng.uniform(0.01, 2.0, 5))
        out = KinematicForecaster(kind, fe, weights=(1, 1, 1, 1)).predict(t[None], z[None], ft[None])
        x, P = _filterpy_last(t, z, fe.order, q, sigma)
        tau = ft - t[-1]
        J = np.zeros((5, fe.order))
        J[:, 0], J[:, 1] = 1.0, tau
        if kind == "ca":
            J[:, 2] = tau**2 / 2
        pos = J @ x.T
        var = np.einsum("hi,ij,hj->h", J, P, J)
        cov = np.zeros((5, 3, 3))
        if model == "cv":
            var = var + q * tau**3 / 3
        else:
            var = var + q * tau**5 / 20
            if kind == "cv":  # the acceleration it ignores, and its uncertainty
                var = var + P[2, 2] * tau**4 / 4
                u = 0.5 * tau[:, None] ** 2 * x[:, 2]
                cov = u[:, :, None] * u[:, None, :]
        cov = cov + var[:, None, None] * np.eye(3)
        np.testing.assert_allclose(out.positions[0], pos, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(out.position_cov[0], cov, rtol=1e-9, atol=1e-12)


def test_track_slice_time_names_a_bad_bound():
    tr = Track(np.arange(5) * 0.1, np.zeros((5, 3)))
    with pytest.raises(TypeError, match=r"slice_time: start must be a real number \(s\); got str 'a'"):
        tr.slice_time("a", 1.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"slice_time: stop must be a real number \(s\); got None"):
        tr.slice_time(0.0, None)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match=r"slice_time: start must be a time \(s\), not NaN; got nan"):
        tr.slice_time(float("nan"), 1.0)
    assert len(tr.slice_time(-math.inf, math.inf)) == 5 and len(tr.slice_time(np.float64(0.1), np.int64(1))) == 4
