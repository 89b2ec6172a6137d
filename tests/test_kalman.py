"""The batched Kalman filter and RTS smoother against filterpy, and their robustness features."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter, rts_smoother

from hybridtraj.estimators.kalman import DEFAULT_GATE, kalman_filter
from hybridtraj.estimators.motion import KinematicModel
from hybridtraj.estimators.smoother import rts_smooth

INIT_STD = 15.0  # the filter's default prior std of velocity and acceleration


def _irregular_track(rng: np.random.Generator, N: int, lo: float = 0.02, hi: float = 0.3, sigma: float = 0.1):
    t = np.cumsum(rng.uniform(lo, hi, N))
    t -= t[0]
    truth = np.column_stack([3.0 * np.sin(t), 0.2 * t**2, np.cos(2.0 * t) + 4.0])
    return t, truth + rng.normal(0.0, sigma, (N, 3))


def _filterpy_axis(t, z, order, q, r):
    """filterpy's filter and smoother on one axis, with our initialisation and timing conventions."""
    n = order
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.x = np.zeros(n)
    kf.x[0] = z[0]
    kf.P = np.diag([r] + [INIT_STD**2] * (n - 1))
    kf.R = np.array([[r]])
    kf.H = np.eye(1, n)
    xs, Ps, loglik = [], [], 0.0
    for k in range(len(t)):
        if k > 0:
            dt = t[k] - t[k - 1]
            kf.predict(F=KinematicModel(n, q).F(dt), Q=Q_continuous_white_noise(dim=n, dt=dt, spectral_density=q))
        if k > 0:  # the first sample is the prior (position z[0], variance r): it is not applied twice
            kf.update(np.array([z[k]]))
            loglik += kf.log_likelihood
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    xs, Ps = np.array(xs), np.array(Ps)
    # filterpy's rts_smoother wants Fs[k], Qs[k] as the step k -> k+1 (the last entry is unused)
    dts = np.diff(t)
    Fs = [KinematicModel(n, q).F(d) for d in dts] + [np.eye(n)]
    Qs = [Q_continuous_white_noise(dim=n, dt=d, spectral_density=q) for d in dts] + [np.zeros((n, n))]
    xsm, Psm, _, _ = rts_smoother(xs, Ps, Fs, Qs)
    return xs, Ps, xsm, Psm, loglik


@pytest.mark.parametrize("order, q", [(2, 2.0), (3, 5.0)])
def test_filter_and_smoother_match_filterpy(order, q):
    rng = np.random.default_rng(0)
    t, z = _irregular_track(rng, 80)
    r = 0.01
    res = kalman_filter(t[None], z[None], KinematicModel(order, q), np.array([r]), gate=None)
    xs, Ps = rts_smooth(res)
    assert res.x_filt.shape == (1, 80, 3, order) and res.P_filt.shape == (1, 80, order, order)
    assert xs.shape == (1, 80, 3, order) and Ps.shape == (1, 80, order, order)
    assert res.accepted.all() and res.reset[0, 0] and not res.reset[0, 1:].any()
    loglik = 0.0
    for a in range(3):
        fx, fP, sx, sP, ll = _filterpy_axis(t, z[:, a], order, q, r)
        loglik += ll
        np.testing.assert_allclose(res.x_filt[0, :, a], fx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.P_filt[0], fP, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(xs[0, :, a], sx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ps[0], sP, rtol=1e-9, atol=1e-12)
    # the 3-D Gaussian log-likelihood of the innovations is the sum of filterpy's per-axis ones
    np.testing.assert_allclose(res.loglik[0], loglik, rtol=1e-10)
    # first sample: the prior x = [z0, 0, ...], P = diag(r, 15^2, ...) goes through the update at z0
    np.testing.assert_array_equal(res.x_pred[0, 0, :, 0], z[0])
    np.testing.assert_array_equal(res.x_pred[0, 0, :, 1:], 0.0)
    np.testing.assert_allclose(res.P_pred[0, 0], np.diag([r] + [INIT_STD**2] * (order - 1)))


@pytest.mark.parametrize("order, q", [(2, 2.0), (3, 50.0)])
def test_long_track_smoother_matches_filterpy(order, q):
    rng = np.random.default_rng(1)
    t, z = _irregular_track(rng, 2000, lo=0.005, hi=0.05, sigma=0.05)
    r = 0.0025
    res = kalman_filter(t[None], z[None], KinematicModel(order, q), np.array([r]), gate=None)
    xs, Ps = rts_smooth(res)
    fx, fP, sx, sP, _ = _filterpy_axis(t, z[:, 1], order, q, r)
    np.testing.assert_allclose(res.x_filt[0, :, 1], fx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(xs[0, :, 1], sx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(Ps[0], sP, rtol=1e-8, atol=1e-12)


def _mixed_batch(rng: np.random.Generator, B: int = 5, N: int = 300):
    """Tracks that exercise every branch: outliers, gaps, a jump (forced acceptance), unobserved steps."""
    T, Z, O = [], [], []
    for b in range(B):
        t = np.cumsum(rng.uniform(0.01, 0.1, N))
        if b % 2:
            t[150:] += 2.0  # a gap longer than max_gap
        z = np.column_stack([(b + 1) * np.sin(t), 0.1 * t**2, np.cos(t)]) + rng.normal(0, 0.05, (N, 3))
        idx = rng.choice(N, 10, replace=False)
        z[idx] += rng.normal(0, 5.0, (10, 3))
        if b == 2:
            z[200:] += np.array([8.0, 0.0, 0.0])
        o = rng.random(N) > 0.2
        o[0] = True
        T.append(t)
        Z.append(z)
        O.append(o)
    return np.array(T), np.array(Z), np.array(O)


@pytest.mark.parametrize("order", [2, 3])
def test_batch_equals_single_tracks(order):
    """B > 1 runs on arrays, B = 1 on Python floats: the same arithmetic, the same numbers."""
    rng = np.random.default_rng(2)
    T, Z, O = _mixed_batch(rng)
    B = T.shape[0]
    r = rng.uniform(0.001, 0.01, B)
    qs = rng.uniform(0.5, 5.0, B)
    kw = dict(gate=DEFAULT_GATE, max_gap=1.0, min_outlier=0.5)
    model = KinematicModel(order, 3.0)
    rb = kalman_filter(T, Z, model, r, observed=O, q_scale=qs, **kw)
    xb, Pb = rts_smooth(rb)
    n_rejected = n_resets = 0
    for b in range(B):
        s = slice(b, b + 1)
        r1 = kalman_filter(T[s], Z[s], model, r[s], observed=O[s], q_scale=qs[s], **kw)
        x1, P1 = rts_smooth(r1)
        for f in ("x_filt", "P_filt", "x_pred", "P_pred", "dt", "accepted", "reset"):
            np.testing.assert_array_equal(getattr(rb, f)[b], getattr(r1, f)[0], err_msg=f)
        np.testing.assert_allclose(rb.loglik[b], r1.loglik[0], rtol=1e-12)
        np.testing.assert_allclose(xb[b], x1[0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(Pb[b], P1[0], rtol=1e-10, atol=1e-14)
        n_rejected += int((O[b] & ~r1.accepted[0]).sum())
        n_resets += int(r1.reset[0].sum())
    assert n_rejected > 10 and n_resets > B  # the branches were exercised


def _noisy_line(rng: np.random.Generator, N: int = 100, dt: float = 0.1, sigma: float = 0.05):
    t = dt * np.arange(N)
    truth = np.array([1.0, 2.0, 3.0]) + t[:, None] * np.array([2.0, -1.0, 0.5])
    return t, truth, truth + rng.normal(0.0, sigma, (N, 3))


def test_outlier_rejected_and_estimate_barely_affected():
    rng = np.random.default_rng(3)
    t, truth, z = _noisy_line(rng)
    zo = z.copy()
    k = 50
    zo[k] += np.array([3.0, 4.0, 0.0])  # 5 m away
    model, r = KinematicModel(3, 0.1), np.array([0.05**2])
    clean = kalman_filter(t[None], z[None], model, r)
    res = kalman_filter(t[None], zo[None], model, r)
    assert not res.accepted[0, k]
    assert res.accepted[0, :k].all() and res.accepted[0, k + 1 :].all()
    # a rejected sample leaves the prediction as it is
    np.testing.assert_array_equal(res.x_filt[0, k], res.x_pred[0, k])
    np.testing.assert_array_equal(res.P_filt[0, k], res.P_pred[0, k])
    assert np.abs(res.x_filt[0, :, :, 0] - clean.x_filt[0, :, :, 0]).max() < 0.02
    xs, _ = rts_smooth(res)
    assert np.abs(xs[0, :, :, 0] - truth).max() < 0.1
    # without the gate the same sample pulls the estimate far off
    ungated = kalman_filter(t[None], zo[None], model, r, gate=None)
    assert ungated.accepted[0].all()
    assert np.linalg.norm(ungated.x_filt[0, k, :, 0] - clean.x_filt[0, k, :, 0]) > 0.5


def _jump_track():
    rng = np.random.default_rng(4)
    t, truth, z = _noisy_line(rng)
    z[60:] += np.array([8.0, 0.0, 0.0])  # the target really moved (or the sensor re-referenced)
    return t, truth, z


def test_persistent_jump_accepted_after_max_rejections():
    """Three rejections and a fourth sample outside the gate: the filter goes back to the first rejected
    sample, accepts it by force and filters the three after it again, so none of them is lost."""
    t, _, z = _jump_track()
    res = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), np.array([0.05**2]), max_rejections=3)
    assert res.accepted[0].all()
    assert np.flatnonzero(res.forced[0]).tolist() == [60]
    # the forced sample was put on the gate: its position estimate moved most of the way to it
    assert abs(res.x_filt[0, 60, 0, 0] - z[60, 0]) < 1.0
    assert np.abs(res.x_filt[0, 63:, :, 0] - z[63:]).max() < 0.3
    assert np.abs(res.x_filt[0, -1, :, 0] - z[-1]).max() < 0.1
    # with one rejection allowed, the same: forced at the first, the second refiltered
    one = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), np.array([0.05**2]), max_rejections=1)
    assert one.accepted[0].all() and np.flatnonzero(one.forced[0]).tolist() == [60]
    # with none allowed there is no run to go back over: the first sample outside is forced at once
    zero = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), np.array([0.05**2]), max_rejections=0)
    assert zero.accepted[0].all() and zero.forced[0, 60]


def test_a_burst_of_outliers_shorter_than_the_run_is_still_rejected():
    """max_rejections outliers in a row, then the track again: nothing is forced, nothing refiltered."""
    rng = np.random.default_rng(5)
    t, truth, z = _noisy_line(rng)
    z[50:53] += np.array([4.0, -3.0, 2.0])
    res = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), np.array([0.05**2]), max_rejections=3)
    assert not res.accepted[0, 50:53].any() and res.accepted[0, 53:].all() and not res.forced.any()
    xs, _ = rts_smooth(res)
    assert np.abs(xs[0, :, :, 0] - truth).max() < 0.1


def test_persistent_jump_is_followed_without_overshoot():
    t, truth, z = _jump_track()
    res = kalman_filter(t[None], z[None], KinematicModel(3, 1.0), np.array([0.05**2]), max_rejections=3)
    assert res.accepted[0, 60:].all()
    v_true = np.array([2.0, -1.0, 0.5])
    assert np.abs(res.x_filt[0, 60:, :, 1] - v_true).max() < 10.0
    assert np.abs(res.x_filt[0, 60:, :, 0] - z[60:]).max() < 1.0


def test_min_outlier_protects_small_innovations():
    rng = np.random.default_rng(5)
    t, _, z = _noisy_line(rng, sigma=0.001)
    z[40] += np.array([0.3, 0.0, 0.0])  # 300 sigma, but shorter than min_outlier
    r = np.array([0.001**2])
    gated = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), r, min_outlier=0.0)
    kept = kalman_filter(t[None], z[None], KinematicModel(3, 0.1), r, min_outlier=0.5)
    assert not gated.accepted[0, 40] and gated.accepted[0, 41:].all()
    assert kept.accepted[0, :41].all()


def test_gap_resets_the_filter():
    rng = np.random.default_rng(6)
    t, _, z = _noisy_line(rng, N=60)
    t[30:] += 3.0
    z[30:] += np.array([50.0, 0.0, 0.0])  # far away after the gap: a restart, not a rejection
    res = kalman_filter(t[None], z[None], KinematicModel(3, 1.0), np.array([0.05**2]), max_gap=1.0)
    expected = np.zeros(60, dtype=bool)
    expected[[0, 30]] = True
    np.testing.assert_array_equal(res.reset[0], expected)
    assert res.accepted[0].all()
    # re-initialised from that sample: prior at the measurement, zero velocity, wide covariance
    np.testing.assert_array_equal(res.x_pred[0, 30, :, 0], z[30])
    np.testing.assert_array_equal(res.x_pred[0, 30, :, 1:], 0.0)
    np.testing.assert_allclose(res.P_pred[0, 30], np.diag([0.05**2, INIT_STD**2, INIT_STD**2]))
    # the smoother does not bridge the restart: before it, the smoothed states ignore what follows
    xs, _ = rts_smooth(res)
    head = kalman_filter(t[None, :30], z[None, :30], KinematicModel(3, 1.0), np.array([0.05**2]), max_gap=1.0)
    xs_head, _ = rts_smooth(head)
    np.testing.assert_allclose(xs[0, :30], xs_head[0], rtol=0, atol=1e-12)
    # without a max_gap the same data is one track
    one = kalman_filter(t[None], z[None], KinematicModel(3, 1.0), np.array([0.05**2]), gate=None)
    assert one.reset[0].sum() == 1


def test_unobserved_samples_are_prediction_only():
    rng = np.random.default_rng(7)
    t, _, z = _noisy_line(rng, N=50)
    obs = np.ones(50, dtype=bool)
    obs[[10, 11, 25, 49]] = False
    z_junk = z.copy()
    z_junk[~obs] = 1e6  # never looked at
    model, r = KinematicModel(3, 1.0), np.array([0.05**2])
    res = kalman_filter(t[None], z_junk[None], model, r, observed=obs[None])
    np.testing.assert_array_equal(res.accepted[0], obs)
    np.testing.assert_array_equal(res.x_filt[0, ~obs], res.x_pred[0, ~obs])
    np.testing.assert_array_equal(res.P_filt[0, ~obs], res.P_pred[0, ~obs])
    # an unobserved sample is one more prediction: same as skipping it, then predicting to its time
    kept = kalman_filter(t[None, obs], z[None, obs], model, r)
    np.testing.assert_allclose(res.x_filt[0, obs], kept.x_filt[0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.P_filt[0, obs], kept.P_filt[0], rtol=1e-10, atol=1e-14)
    k = 10  # predicted from sample 9
    F = model.F(t[k] - t[k - 1])
    np.testing.assert_allclose(res.x_pred[0, k], kept.x_filt[0, k - 1] @ F.T, rtol=0, atol=1e-10)
    # the prediction-only steps do not count in the likelihood
    np.testing.assert_allclose(res.loglik, kept.loglik, rtol=1e-10)


@pytest.mark.parametrize("order", [2, 3])
def test_covariances_symmetric_psd(order, assert_sym_psd):
    rng = np.random.default_rng(8)
    T, Z, O = _mixed_batch(rng, B=3, N=200)
    res = kalman_filter(T, Z, KinematicModel(order, 2.0), np.full(3, 0.003), observed=O, max_gap=1.0)
    xs, Ps = rts_smooth(res)
    for P in (res.P_filt, res.P_pred, Ps):
        assert_sym_psd(P, rtol=1e-9)
    # the smoother never adds uncertainty to the filter
    assert (Ps[..., 0, 0] <= res.P_filt[..., 0, 0] * (1 + 1e-9)).all()


def test_single_sample_and_loglik_sign():
    z = np.array([[[1.0, 2.0, 3.0]]])
    res = kalman_filter(np.zeros((1, 1)), z, KinematicModel(3, 1.0), np.array([0.01]))
    xs, Ps = rts_smooth(res)
    np.testing.assert_array_equal(xs, res.x_filt)
    np.testing.assert_array_equal(Ps, res.P_filt)
    assert res.loglik[0] == 0.0  # only innovations after a (re)start count


def test_loglik_prefers_the_right_noise_level():
    rng = np.random.default_rng(9)
    t, _, z = _noisy_line(rng, N=200, sigma=0.05)
    r = np.array([0.01**2, 0.05**2, 0.25**2])
    res = kalman_filter(np.repeat(t[None], 3, 0), np.repeat(z[None], 3, 0), KinematicModel(2, 1e-3), r, gate=None)
    assert np.argmax(res.loglik) == 1


def test_unobserved_sample_after_gap_does_not_initialise_from_placeholder():
    rng = np.random.default_rng(10)
    t, truth, z = _noisy_line(rng, N=40)
    t[20:] += 3.0
    obs = np.ones(40, dtype=bool)
    obs[20] = False  # a requested time in the gap, > max_gap after the last sample
    z[20] = 1e6  # "ignored" per the docstring
    res = kalman_filter(t[None], z[None], KinematicModel(3, 1.0), np.array([0.05**2]), observed=obs[None], max_gap=1.0)
    assert np.abs(res.x_filt[0, 20, :, 0]).max() < 1e3
