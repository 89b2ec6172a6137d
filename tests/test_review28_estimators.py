"""Review of the Kalman front end's batch path (2026-12-24): the filter and smoother against independent
references (filterpy, segment by segment, with restarts, prediction-only steps, repeated and near-repeated
stamps, tiny and huge steps), the compiled kernels against their generic reference, long histories, float32
input, NaN where the API allows it, covariance honesty (NEES) on simulated tracks, and three defects found:

- a single ``q_scale`` for a batch (accepted, like a single ``r``) made the compiled kernels read past the end
  of a one-element array: every track but the first was filtered with whatever lay in memory after it;
- float32 (or integer) times: the result's ``dt`` (which the smoother reads) were differences taken in the
  input dtype, not the float64 steps the compiled filter had used, and the generic reference filtered in
  float32 arithmetic, so the two paths no longer gave the same numbers;
- :meth:`KalmanFrontEnd.smooth` on a grid did not snap a time within ``COINCIDE`` of a sample to it, as
  :meth:`~KalmanFrontEnd.smooth_at` does: a grid time a picosecond before a restart or a forced acceptance got
  the state from before the break, metres away.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter, rts_smoother
from scipy import stats

from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.estimators.kalman import DEFAULT_GATE, _run, kalman_filter, kalman_loglik
from hybridtraj.estimators.motion import KinematicModel, process_noise, transition_matrix
from hybridtraj.estimators.robust import robust_initial_state
from hybridtraj.estimators.smoother import rts_smooth
from hybridtraj.types import Track

INIT_STD = 15.0  # the filter's default prior std of velocity and acceleration


def _reference(t, z, obs, n, q, r, max_gap):
    """filterpy's KalmanFilter and rts_smoother on one axis: a new filter (prior z, diag(r, 15^2, ...)) at each
    observed sample more than ``max_gap`` after the previous observed one, unobserved samples predicted only,
    each segment smoothed on its own. Returns filtered and smoothed means (N, n) and covariances (N, n, n)."""
    N = len(t)
    xf, Pf = np.zeros((N, n)), np.zeros((N, n, n))
    xs, Ps = np.zeros((N, n)), np.zeros((N, n, n))
    starts, last_obs = [0], t[0]
    for k in range(1, N):
        if obs[k] and t[k] - last_obs > max_gap:
            starts.append(k)
        if obs[k]:
            last_obs = t[k]
    for a, b in zip(starts, starts[1:] + [N], strict=True):
        kf = KalmanFilter(dim_x=n, dim_z=1)
        kf.x = np.eye(n)[0] * z[a]
        kf.P = np.diag([r] + [INIT_STD**2] * (n - 1))
        kf.R = np.array([[r]])
        kf.H = np.eye(1, n)
        xf[a], Pf[a] = kf.x, kf.P
        Fs, Qs = [], []
        for k in range(a + 1, b):
            h = t[k] - t[k - 1]
            Fs.append(transition_matrix(h, n))
            Qs.append(Q_continuous_white_noise(dim=n, dt=h, spectral_density=q))
            kf.predict(F=Fs[-1], Q=Qs[-1])
            if obs[k]:
                kf.update(np.array([z[k]]))
            xf[k], Pf[k] = kf.x, kf.P
        if b - a > 1:  # rts_smoother wants Fs[k] as the step k -> k+1 (the last one unused)
            xs[a:b], Ps[a:b], _, _ = rts_smoother(xf[a:b], Pf[a:b], Fs + [np.eye(n)], Qs + [np.zeros((n, n))])
        else:
            xs[a], Ps[a] = xf[a], Pf[a]
    return xf, Pf, xs, Ps


def _awkward_times(rng, kind, N):
    """Steps with gaps, repeated and near-repeated stamps ("mixed"), or tiny and huge steps ("extreme")."""
    if kind == "mixed":
        d = rng.uniform(0.01, 0.1, N)
        d[rng.choice(np.arange(1, N), 4, replace=False)] = 2.5  # gaps: restarts
        d[rng.choice(np.arange(1, N), 10, replace=False)] = 0.0  # repeated stamps
        d[rng.choice(np.arange(1, N), 10, replace=False)] = 1e-9  # near-repeated stamps
    else:
        d = rng.choice([1e-9, 1e-4, 0.05, 3.0], N)  # (with 50 s steps filterpy's smoothed covariance is 15% off)
    d[0] = 0.0
    return np.cumsum(d)


@pytest.mark.parametrize("kind, max_gap", [("mixed", 1.0), ("extreme", math.inf)])
@pytest.mark.parametrize("order, q", [(3, 5.0), (2, 2.0)])
def test_filter_and_smoother_match_filterpy_with_restarts_and_awkward_steps(kind, max_gap, order, q):
    rng = np.random.default_rng(5)
    N, r = 300, 0.0025
    t = _awkward_times(rng, kind, N)
    z = np.column_stack([3 * np.sin(t), 0.2 * t, np.cos(2 * t)]) + rng.normal(0, 0.05, (N, 3))
    obs = rng.random(N) > 0.2
    obs[0] = True
    res = kalman_filter(
        t[None], z[None], KinematicModel(order, q), np.array([r]), observed=obs[None], gate=None, max_gap=max_gap
    )
    xs, Ps = rts_smooth(res)
    xn, Pn = rts_smooth(res, compiled=False)
    if kind == "mixed":
        assert res.reset[0].sum() == 5  # the four gaps restarted it
    for a in range(3):
        fx, fP, sx, sP = _reference(t, z[:, a], obs, order, q, r, max_gap)
        for got, want in ((res.x_filt[0, :, a], fx), (xs[0, :, a], sx), (xn[0, :, a], sx)):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        for got, want in ((res.P_filt[0], fP), (Ps[0], sP), (Pn[0], sP)):
            d = np.sqrt(np.diagonal(want, axis1=-2, axis2=-1))
            err = np.abs(got - want) / (d[:, :, None] * d[:, None, :])  # relative to the correlation scale
            assert err.max() < 1e-7, err.max()


def test_compiled_kernels_match_the_generic_reference_bit_for_bit():
    """Random tracks through every branch (gaps, repeated stamps, outliers, jumps, unobserved steps, robust
    restarts, a prior): the compiled kernels give the generic one-track code's numbers exactly."""
    for seed in range(24):
        rng = np.random.default_rng(seed)
        N = int(rng.integers(2, 90))
        d = rng.uniform(0.01, 0.1, N)
        d = np.where(rng.random(N) < 0.08, rng.choice([0.0, 1e-12, 2.0]), d)
        t = np.cumsum(d) - d[0]
        z = np.column_stack([3 * np.sin(t), 0.2 * t**2, np.cos(2 * t)]) + rng.normal(0, 0.05, (N, 3))
        bad = rng.choice(N, max(1, N // 15), replace=False)
        z[bad] += rng.normal(0, 5, (bad.size, 3))
        z[N // 2 :] += np.array([4.0, 0.0, 0.0]) * (seed % 2)
        obs = rng.random(N) > 0.2
        obs[0] = True
        order = 3 if seed % 3 else 2
        max_gap = 1.0 if seed % 4 else math.inf
        init = None
        if seed % 5 < 2:
            init = robust_initial_state(t[None], z[None], np.array([0.05]), order, obs[None], max_gap=max_gap)
        args = (
            t[None], z[None], KinematicModel(order, 1.0), np.array([0.0025]), obs[None], np.array([10 ** (seed % 4)]),
            DEFAULT_GATE if seed % 7 else None, int(seed % 5), max_gap, 0.5 * (seed % 2), (15.0, 15.0), init, True,
        )  # fmt: skip
        a, _ = _run(*args, compiled=True, robust_restarts=bool(seed % 2))
        b, _ = _run(*args, compiled=False, robust_restarts=bool(seed % 2))
        for f in ("x_filt", "P_filt", "x_pred", "P_pred", "accepted", "reset", "forced"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"seed {seed}: {f}")
        np.testing.assert_allclose(a.loglik, b.loglik, rtol=1e-12, err_msg=f"seed {seed}")


@pytest.mark.parametrize("order", [3, 2])
def test_one_q_scale_is_every_tracks_in_the_compiled_kernels(order):
    """Before: the kernels read q[b] from a one-element array for every b (no bounds checks), so tracks 1..B-1
    were filtered with whatever memory followed it (their log-likelihoods 72-87 instead of 52-66)."""
    rng = np.random.default_rng(0)
    B, N = 4, 50
    t = np.tile(np.arange(N) * 0.1, (B, 1))
    z = rng.normal(0, 0.1, (B, N, 3)) + t[..., None]
    model = KinematicModel(order, 1.0)
    each = kalman_filter(t, z, model, np.array([0.01]), q_scale=np.full(B, 5.0), gate=None)
    for one in (np.array([5.0]), 5.0):
        res = kalman_filter(t, z, model, np.array([0.01]), q_scale=one, gate=None)
        for f in ("x_filt", "P_filt", "x_pred", "P_pred", "loglik"):
            np.testing.assert_array_equal(getattr(res, f), getattr(each, f), err_msg=f)
        ll = kalman_loglik(t, z, model, np.array([0.01]), q_scale=one, gate=DEFAULT_GATE)
        np.testing.assert_array_equal(ll, kalman_loglik(t, z, model, 0.01, q_scale=np.full(B, 5.0), gate=DEFAULT_GATE))


def test_float32_input_is_filtered_with_the_steps_the_result_reports():
    """Before: ``dt`` held float32 differences (2.8e-9 s off the float64 steps the kernel used, so the
    smoother read other steps than the filter's) and the generic reference filtered in float32 (1e-7 m off)."""
    rng = np.random.default_rng(3)
    N = 200
    t = np.cumsum(rng.uniform(0.01, 0.1, N)) - 3.0  # times of both signs: float32 differences round
    z = np.column_stack([np.sin(t), t, t**2]) + rng.normal(0, 0.01, (N, 3))
    t32, z32 = t.astype(np.float32)[None], z.astype(np.float32)[None]
    t64, z64 = t32.astype(np.float64), z32.astype(np.float64)
    model, r = KinematicModel(3, 5.0), np.array([1e-4])
    got = kalman_filter(t32, z32, model, r)
    want = kalman_filter(t64, z64, model, r)
    np.testing.assert_array_equal(got.dt[0, 1:], np.diff(t64[0]))
    for f in ("x_filt", "P_filt", "x_pred", "P_pred", "dt", "accepted", "loglik"):
        np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
    for a, b in zip(rts_smooth(got), rts_smooth(want), strict=True):
        np.testing.assert_array_equal(a, b)
    ref, _ = _run(t32, z32, model, r, None, None, DEFAULT_GATE, 3, math.inf, 0.0, (15.0, 15.0), None, True, False)
    np.testing.assert_array_equal(ref.x_filt, got.x_filt)
    ti = (np.arange(N) * 2)[None]  # integer times
    np.testing.assert_array_equal(
        kalman_filter(ti, z64, model, r).x_filt, kalman_filter(ti.astype(float), z64, model, r).x_filt
    )


@pytest.mark.parametrize("order", [3, 2])
def test_nan_where_unobserved_is_ignored(order):
    """``z`` need only be finite where observed: NaN placeholders give the numbers zeros give, in both paths,
    with robust restarts after gaps."""
    rng = np.random.default_rng(4)
    N = 150
    t = np.cumsum(rng.uniform(0.01, 0.1, N))
    t[75:] += 2.0
    z = np.column_stack([np.sin(t), t, t**2]) + rng.normal(0, 0.01, (N, 3))
    obs = rng.random(N) > 0.3
    obs[0] = True
    model = KinematicModel(order, 5.0)
    init = robust_initial_state(t[None], z[None], np.array([0.01]), order, obs[None], max_gap=1.0)
    for compiled in (True, False):
        out = []
        for fill in (np.nan, 0.0):
            zz = np.where(obs[:, None], z, fill)[None]
            res, _ = _run(
                t[None], zz, model, np.array([1e-4]), obs[None], None, DEFAULT_GATE, 3, 1.0, 0.0, (15.0, 15.0), init,
                True, compiled, robust_restarts=True,
            )  # fmt: skip
            out.append((res, rts_smooth(res)))
        (a, (xa, Pa)), (b, (xb, Pb)) = out
        assert a.reset[0].sum() == 2 and np.isfinite(xa).all() and np.isfinite(Pa).all()
        np.testing.assert_array_equal(a.x_filt, b.x_filt)
        np.testing.assert_array_equal(a.loglik, b.loglik)
        np.testing.assert_array_equal(xa, xb)


def test_long_history_covariances_stay_symmetric_and_positive_definite():
    """10^5 steps at 1 kHz with 1 mm of noise (the ill-conditioned case of the textbook update), constant
    acceleration through the compiled kernels."""
    rng = np.random.default_rng(0)
    N = 100_000
    t = np.arange(N) * 1e-3
    z = np.column_stack([np.sin(t), np.cos(t), 0.1 * t]) + rng.normal(0, 1e-3, (N, 3))
    for order, q, n_steps in ((3, 1e-4, N), (2, 1e-3, N // 5)):  # (order 2 smooths in NumPy: 3 s at 10^5)
        res = kalman_filter(t[None, :n_steps], z[None, :n_steps], KinematicModel(order, q), np.array([1e-6]), gate=None)
        xs, Ps = rts_smooth(res)
        for P in (res.P_filt[0], res.P_pred[0], Ps[0]):
            np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
            d = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))
            assert (d > 0).all()
            corr = P / (d[:, :, None] * d[:, None, :])  # scale-free: the variances span 12 decades
            assert np.isfinite(corr).all() and np.linalg.eigvalsh(corr).min() > 1e-3
        assert np.isfinite(xs).all()


def _simulate(rng, B, N, order, q, r):
    """B tracks of the model itself (white-noise jerk or acceleration of density q on irregular steps, the
    initial velocity and acceleration drawn from the filter's prior), measured with variance r."""
    d = rng.uniform(0.02, 0.2, (B, N))
    d[:, 0] = 0.0
    x = np.zeros((B, 3, order))
    x[:, :, 1:] = rng.normal(0, INIT_STD, (B, 3, order - 1))
    X = np.empty((B, N, 3, order))
    X[:, 0] = x
    for k in range(1, N):
        L = np.linalg.cholesky(process_noise(d[:, k], order, q))
        x = np.einsum("bij,baj->bai", transition_matrix(d[:, k], order), x)
        x = x + np.einsum("bij,baj->bai", L, rng.normal(size=(B, 3, order)))
        X[:, k] = x
    return np.cumsum(d, axis=1), X, X[..., 0] + rng.normal(0, math.sqrt(r), (B, N, 3))


def _nees(mean, cov, X, n):
    """Normalised estimation error squared of the first n states of each axis, summed over the axes."""
    e = mean[..., :n] - X[..., :n]
    return np.einsum("bkai,bkij,bkaj->bk", e, np.linalg.inv(cov[..., :n, :n]), e)


@pytest.mark.parametrize("order, q, r", [(3, 5.0, 0.01), (2, 2.0, 0.01), (3, 50.0, 1e-4)])
def test_smoothed_covariance_is_honest_on_simulated_tracks(order, q, r):
    """NEES of the smoothed position and position+velocity at fixed samples, summed over B independent tracks:
    chi-square with 3B / 6B degrees of freedom when the covariance is honest (two-sided 99.9% bounds). The
    filter given the truth's model and prior exactly; the front end told the noise and density (its robust
    start and gate are its own) at the middle and the last sample."""
    rng = np.random.default_rng(order * 100 + int(q))
    B, N = 150, 60
    t, X, z = _simulate(rng, B, N, order, q, r)
    res = kalman_filter(t, z, KinematicModel(order, q), np.full(B, r), gate=None)
    xs, Ps = rts_smooth(res)
    fe = KalmanFrontEnd(model="ca" if order == 3 else "cv", process_density=q, noise_std=math.sqrt(r))
    xe, Pe = fe.smooth_at(t, z, t)
    for mean, cov, ks in ((xs, Ps, (0, N // 2, N - 1)), (res.x_filt, res.P_filt, (N - 1,)), (xe, Pe, (N // 2, N - 1))):
        for n in (1, 2):
            total = _nees(mean, cov, X, n)[:, list(ks)].sum(axis=0)
            lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * n * B)
            assert ((total > lo) & (total < hi)).all(), (n, ks, total / (3 * n * B))


def test_smooth_on_a_grid_takes_a_time_within_coincide_of_a_sample_as_the_samples():
    """Before: a grid time 1e-12 s before the sample that restarts the filter after a gap got the prediction
    across the gap (10 m off), and one before a forced acceptance the state before the jump (3 m off)."""
    rng = np.random.default_rng(1)
    N = 120
    t = np.arange(N) * 0.05
    t[60:] += 3.0  # a gap: the filter restarts at sample 60
    z = np.column_stack([2 * t, np.sin(t), 0 * t]) + rng.normal(0, 0.02, (N, 3))
    z[60:] += 5.0
    z[90:, 0] += 3.0  # a persistent jump: accepted by force at sample 90
    fe = KalmanFrontEnd()
    track = Track(t, z)
    grid = t.copy()
    grid[[60, 90, 100]] -= 1e-12
    _, _, forced_at = fe.smooth_at_forced(t[None], z[None], grid[None])
    assert forced_at[0] == t[90]  # the jump was accepted by force there
    own = fe.smooth(track)
    on_grid = fe.smooth(track, times=grid)
    np.testing.assert_array_equal(on_grid.times, grid)  # the times asked for, as asked
    np.testing.assert_allclose(on_grid.position, own.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(on_grid.velocity, own.velocity, rtol=0, atol=1e-10)
    np.testing.assert_allclose(on_grid.covariance, own.covariance, rtol=1e-9, atol=1e-15)
    mean, cov = fe.smooth_at(t[None], z[None], grid[None])
    np.testing.assert_allclose(on_grid.position, mean[0, :, :, 0], rtol=0, atol=1e-12)
    # a time between samples (more than COINCIDE away) is still its own
    mid = fe.smooth(track, times=np.array([t[59] + 0.01, t[60] - 1e-6]))
    assert np.abs(mid.position[1] - own.position[60]).max() > 1.0
