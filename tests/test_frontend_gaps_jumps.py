"""The front end after a gap, through a persistent jump, with a measurement far more precise than its prior,
and its argument checks: each test fails on the code before the fix it guards."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Predictor
from hybridtraj.estimators import KalmanFrontEnd, KinematicModel, kalman_filter
from hybridtraj.estimators.kalman import DEFAULT_GATE
from hybridtraj.estimators.smoother import rts_smooth
from hybridtraj.exceptions import ValidationError
from hybridtraj.types import Track


def _gap_track(seed: int = 0):
    """A 2 m/s line sampled at 0.1 s with a 1.2 s gap, 2 cm of noise, and a 5 m outlier at the first sample
    after the gap."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([np.arange(0.0, 0.55, 0.1), np.arange(1.7, 2.51, 0.1)])
    p = np.column_stack([2.0 * t, 0.0 * t, 10.0 + 0.0 * t]) + rng.normal(0.0, 0.02, (t.size, 3))
    k = int(np.argmax(np.diff(t) > 1.0)) + 1
    p[k, 1] += 5.0
    return t, p, k


@pytest.mark.parametrize("method", ["cv", "ca", "default"])
def test_an_outlier_just_after_a_gap_is_rejected(method):
    """The restart after a gap starts from the robust start of the samples after it, so an outlier there is
    gated like one at the start (before: the state started on it; cv forecast y = -67 m, the truth 0)."""
    t, p, _ = _gap_track()
    f = Predictor(method).predict(t, p)
    truth = np.array([2.0 * (t[-1] + 1.0), 0.0, 10.0])
    assert np.linalg.norm(f.positions[-1] - truth) < 1.0  # ca extrapolates 9 noisy samples: ~0.6 m


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_smoothing_a_track_with_an_outlier_after_a_gap(model):
    rng = np.random.default_rng(1)
    t = np.concatenate([np.arange(0.0, 4.0, 0.1), np.arange(5.5, 10.0, 0.1)])
    p = np.column_stack([2.0 * t, 0.0 * t, 10.0 + 0.0 * t]) + rng.normal(0.0, 0.02, (t.size, 3))
    p[40, 1] += 5.0  # the first sample after the gap
    est = KalmanFrontEnd(model).smooth(Track(t, p))
    assert np.abs(est.velocity[-1] - [2.0, 0.0, 0.0]).max() < 0.5  # before: -50 m/s (cv), 173 m/s (ca)
    assert np.abs(est.position[41:, 1]).max() < 0.1


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_a_persistent_jump_is_not_smeared_over_the_samples_before_it(model):
    """A forced acceptance (a jump the gate rejected three times) is a break for the smoother: the samples
    accepted before the jump keep their place (before: up to 1.9 m off, with a 5 cm reported std)."""
    rng = np.random.default_rng(2)
    t = np.arange(60) * 0.1
    truth = np.column_stack([2.0 * t, 0.0 * t, 10.0 + 0.0 * t])
    truth[30:, 1] += 3.0
    est = KalmanFrontEnd(model).smooth(Track(t, truth + rng.normal(0.0, 0.05, truth.shape)))
    assert np.abs(est.position[:30, 1] - truth[:30, 1]).max() < 0.15
    assert np.abs(est.position[30:, 1] - truth[30:, 1]).max() < 0.15  # 30-33 too: refiltered, not 3 m off
    assert np.abs(est.velocity[:30, 1]).max() < 0.5  # before: 5.5 m/s


@pytest.mark.parametrize("order", [2, 3])
def test_forced_acceptance_is_flagged_and_puts_the_sample_on_the_gate(order):
    """Three rejections and a fourth sample outside the gate: the filter goes back to the first of them and
    accepts it by force, then filters the rest of the run again (before: forced at the fourth, 23, and the
    three samples between kept the prediction, 3 m off)."""
    t = np.arange(30) * 0.1
    z = np.column_stack([2.0 * t, 0.0 * t, 0.0 * t])
    z[20:, 1] += 3.0
    r = 0.1**2
    res = kalman_filter(t[None], z[None], KinematicModel(order, 1.0), np.array([r]))
    (k,) = np.flatnonzero(res.forced[0])
    assert k == 20 and res.accepted[0].all()
    assert res.breaks[0, k] and not res.reset[0, k]
    yy = float(np.sum((z[k] - res.x_pred[0, k, :, 0]) ** 2))
    p00 = yy / DEFAULT_GATE - r  # the inflated prior that puts d^2 on the gate
    np.testing.assert_allclose(res.P_filt[0, k, 0, 0], p00 * r / (p00 + r), rtol=1e-12)


def _jumpy_batch(seed: int, B: int = 30, N: int = 60):
    """Random walks at irregular steps with persistent jumps and lone outliers: forced acceptances, runs
    that end in one, runs cut by a gap, and runs forced again after going back."""
    rng = np.random.default_rng(seed)
    T = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    T[: B // 3, N // 2 :] += 1.5  # a gap (restart) in a third of them
    Z = np.cumsum(rng.normal(0.0, 0.2, (B, N, 3)), axis=1) + rng.normal(0.0, 0.05, (B, N, 3))
    for b in range(B):
        for k in rng.integers(1, N, rng.integers(0, 4)):
            Z[b, k:] += rng.normal(0.0, 3.0, 3)
        for k in rng.integers(1, N, rng.integers(0, 4)):
            Z[b, k] += rng.normal(0.0, 5.0, 3)
    return T, Z


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("robust_restarts", [False, True])
def test_going_back_over_a_run_is_the_same_in_every_implementation(order, robust_restarts):
    """The compiled kernel, the generic code on one track (Python floats) and on a batch (arrays), and the
    likelihood-only pass agree bit for bit through forced acceptances and the runs they go back over."""
    from hybridtraj.estimators import kalman as kalman_mod
    from hybridtraj.estimators.kalman import kalman_loglik

    T, Z = _jumpy_batch(7 + order)
    B = T.shape[0]
    r = np.full(B, 0.05**2)
    q = np.geomspace(0.3, 30.0, B)
    model = KinematicModel(order, 1.0)
    kw = dict(q_scale=q, max_gap=1.0, min_outlier=0.0, robust_restarts=robust_restarts)
    res = kalman_filter(T, Z, model, r, **kw)
    assert res.forced.sum() > 20 and res.reset[:, 1:].sum() >= B // 3
    gen, _ = kalman_mod._run(
        T, Z, model, r, None, q, DEFAULT_GATE, 3, 1.0, 0.0, (15.0, 15.0), None, True, compiled=False,
        robust_restarts=robust_restarts,
    )  # fmt: skip
    ll = kalman_loglik(T, Z, model, r, **kw)
    np.testing.assert_array_equal(ll, res.loglik)
    for b in range(B):
        one, _ = kalman_mod._run(
            T[b : b + 1], Z[b : b + 1], model, r[b : b + 1], None, q[b : b + 1], DEFAULT_GATE, 3, 1.0, 0.0,
            (15.0, 15.0), None, True, compiled=False, robust_restarts=robust_restarts,
        )  # fmt: skip
        for f in ("x_filt", "P_filt", "x_pred", "P_pred", "accepted", "forced", "loglik"):
            np.testing.assert_array_equal(getattr(res, f)[b], getattr(one, f)[0], err_msg=f)
            if f != "loglik":  # (NumPy's log on an array may differ from math.log by a unit in the last place)
                np.testing.assert_array_equal(getattr(gen, f)[b], getattr(one, f)[0], err_msg=f)
        np.testing.assert_allclose(gen.loglik[b], one.loglik[0], rtol=1e-14, atol=0)
        # a forced sample comes after at most three rejections in a row
        acc, forced = res.accepted[b], res.forced[b]
        for k in np.flatnonzero(forced):
            assert k < 4 or acc[k - 4 : k].any() or res.reset[b, k - 3 : k + 1].any()


@pytest.mark.parametrize("method", ["cv", "default"])
def test_an_outlier_just_before_a_jump_is_not_taken_for_it(method):
    """A lone 8 m outlier, then a 3 m jump on the last three samples: going back to the run's first sample
    forced the outlier and rejected the jump's samples after it (the forecast 12 m off); the run's samples are
    tried in turn, each kept only if the sample after it fits, so the jump is followed from its first sample."""
    rng = np.random.default_rng(1)
    t = np.arange(21) * 0.1
    truth = np.column_stack([2.0 * t, np.zeros_like(t), np.full_like(t, 10.0)])
    p = truth + rng.normal(0.0, 0.05, truth.shape)
    p[-3:, 1] += 3.0
    p[-4] += [0.0, -8.0, 6.0]
    pred = Predictor.load() if method == "default" else Predictor(method)
    f = pred.predict(t, p)
    assert np.linalg.norm(f.positions[0] - [2.0 * (t[-1] + 0.1), 3.0, 10.0]) < 0.3
    res = kalman_filter(t[None], p[None], KinematicModel(3, 1.0), np.array([0.05**2]))
    assert not res.accepted[0, -4] and res.accepted[0, -3:].all() and res.forced[0, -3] and res.forced.sum() == 1
    est = KalmanFrontEnd().smooth(Track(t, p))
    assert np.abs(est.position[-4] - truth[-4]).max() < 0.3  # the outlier rejected, the track before kept


def test_the_samples_a_jump_hid_are_smoothed_onto_the_new_track():
    """After a persistent jump at sample 30, the smoother puts 30-32 on the new track (before: they kept
    the old track's prediction, 3 m off, with a reported std of a few centimetres)."""
    rng = np.random.default_rng(11)
    t = np.arange(50) * 0.1
    truth = np.column_stack([3.0 * t, np.sin(t), 10.0 + 0.0 * t])
    truth[30:] += np.array([0.0, 3.0, 1.0])
    for model in ("cv", "ca"):
        est = KalmanFrontEnd(model).smooth(Track(t, truth + rng.normal(0.0, 0.03, truth.shape)))
        err = np.linalg.norm(est.position - truth, axis=1)
        assert err.max() < 0.2, (model, err.round(2))
        std = np.sqrt(np.trace(est.position_cov, axis1=1, axis2=2))
        assert (err[28:34] < 4.0 * std[28:34]).all()


@pytest.mark.parametrize("order", [2, 3])
def test_a_fresh_start_counts_its_sample_once(order):
    """Without a robust start, the filter (re)starts from one sample: its position variance is r, not r / 2."""
    t = np.concatenate([np.arange(0.0, 1.0, 0.1), np.arange(6.0, 7.0, 0.1)])
    z = np.column_stack([t, 0.0 * t, 0.0 * t])
    r = 0.01
    res = kalman_filter(t[None], z[None], KinematicModel(order, 1.0), np.array([r]), gate=None, max_gap=1.0)
    restarts = np.flatnonzero(res.reset[0])
    assert restarts.tolist() == [0, 10]
    for k in restarts:
        assert res.P_filt[0, k, 0, 0] == pytest.approx(r, rel=1e-12)
        np.testing.assert_array_equal(res.x_filt[0, k, :, 0], z[k])


@pytest.mark.parametrize("order", [2, 3])
def test_a_precise_measurement_keeps_the_covariance_positive(order):
    """P00 = p00 r / S: no cancellation when r is 1e-12 against a prior of 1e5 (before: P00 = 0 or > r, and
    the smoother's solve failed on the singular matrix)."""
    t = np.array([0.0, 0.5, 1.0])
    res = kalman_filter(t[None], np.zeros((1, 3, 3)), KinematicModel(order, 1e6), np.array([1e-12]))
    P00 = res.P_filt[0, :, 0, 0]
    assert (P00 > 0).all() and (P00 <= 1e-12 * (1 + 1e-12)).all()
    assert (np.linalg.eigvalsh(res.P_filt[0]) > 0).all()
    xs, Ps = rts_smooth(res)
    assert np.isfinite(xs).all() and np.isfinite(Ps).all()


@pytest.mark.parametrize("model", ["cv", "ca"])
@pytest.mark.parametrize("dt, q", [(0.5, 1e6), (0.001, 1e-6)])
def test_noise_free_tracks_smooth_without_failure(model, dt, q):
    """noise_std=0 (floored to 1e-6 m) with extreme densities, at Unix times and UTM coordinates: finite
    states from both smoothers (before: LinAlgError, ZeroDivisionError, or NaN from the compiled one)."""
    rng = np.random.default_rng(3)
    N = 100
    t = np.arange(N) * dt + 1.7e9
    p = np.column_stack([3.0 * np.sin(t - t[0]), np.cos(t - t[0]), t - t[0]]) + 5e6 + rng.normal(0, 1e-5, (N, 3))
    fe = KalmanFrontEnd(model, noise_std=0.0, process_density=q)
    est = fe.smooth(Track(t, p), times=np.linspace(t[0], t[-1], 33))
    assert np.isfinite(est.position).all() and np.isfinite(est.velocity).all()
    res = fe._filter(t[None], p[None], np.array([1e-6]), np.array([q]))
    a, _ = rts_smooth(res)
    b, _ = rts_smooth(res, compiled=False)
    assert np.isfinite(a).all() and np.isfinite(b).all()
    np.testing.assert_allclose(a[..., 0], b[..., 0], rtol=0, atol=1e-6)


def test_filter_last_and_smooth_at_check_their_arguments():
    fe = KalmanFrontEnd()
    t = np.arange(21) * 0.1
    p = np.column_stack([t, 2 * t, 0 * t])
    assert fe.filter_last([t.tolist()], p[None].tolist()).mean.shape == (1, 3, 3)  # lists are arrays
    with pytest.raises(ValidationError, match=r"times must have shape \(B, N\); got \(21,\)"):
        fe.filter_last(t, p)
    bad = p[None].copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValidationError, match=r"positions must be finite; got nan at index \(0, 3, 1\)"):
        fe.filter_last(t[None], bad)
    with pytest.raises(ValidationError, match=r"times must be strictly increasing; got repeated times"):
        fe.filter_last(np.r_[t[:5], t[4:20]][None], p[None])
    with pytest.raises(ValidationError, match=r"positions must have shape \(1, 21, 3\)"):
        fe.filter_last(t[None], p[None, :, :2])
    with pytest.raises(ValidationError, match="noise_std must hold positive finite numbers"):
        fe.filter_last(t[None], p[None], noise_std=np.array([-1.0]))
    with pytest.raises(ValidationError, match="grid must not pass its history's last sample; got 2.5 s"):
        fe.smooth_at(t[None], p[None], np.array([[0.5, 2.5]]))
    with pytest.raises(ValidationError, match="grid must be non-decreasing"):
        fe.smooth_at(t[None], p[None], np.array([[1.5, 0.5]]))
    with pytest.raises(ValidationError, match="r must hold one positive finite measurement variance"):
        kalman_filter(t[None], p[None], KinematicModel(2, 1.0), np.array([0.0]))


def _velocity_nees(fe: KalmanFrontEnd, t: np.ndarray, z: np.ndarray, v: np.ndarray) -> np.ndarray:
    st = fe.filter_last(t, z)  # noise and density estimated, as the forecasters do
    e = st.mean[:, :, 1] - v
    return np.sum(e**2, axis=1) / st.cov[:, 1, 1]


def test_the_start_is_not_surer_of_the_velocity_than_its_samples():
    """At 200 Hz with 0.2 m of noise, 0.05 s of samples tell the velocity to ~10 m/s: the start said 3 m/s
    whatever the rate (velocity NEES 49, 91% outside the 95% ellipsoid); it now adds the line's own error."""
    rng = np.random.default_rng(12)
    B, rate, sigma = 400, 200, 0.2
    t = np.cumsum(rng.uniform(0.5, 1.5, (B, 11)), axis=1) / rate
    v = rng.normal(size=(B, 3)) * 3
    z = t[..., None] * v[:, None] + rng.normal(scale=sigma, size=(B, 11, 3))
    nees = _velocity_nees(KalmanFrontEnd(), t, z, v)
    assert nees.mean() < 5.0
    assert np.mean(nees > 7.815) < 0.15


def test_one_sample_after_a_gap_claims_no_velocity():
    """A restart from a single sample has no slope: its velocity starts at zero with START_NO_SLOPE_STD (it
    said 3 m/s, and a cv forecast at +0.1 s missed its 95% ellipsoid 98% of the time at 10 m/s)."""
    rng = np.random.default_rng(18)
    miss = []
    pred = Predictor("cv")
    for _ in range(100):
        t = np.r_[np.arange(0, 1.5, 0.05), 3.0]
        d = rng.normal(size=3)
        v = 10.0 * d / np.linalg.norm(d)
        z = np.outer(t, v) + rng.normal(scale=0.05, size=(t.size, 3))
        f = pred.predict(t, z)
        e = f.positions[0] - v * f.times[0]
        miss.append(e @ np.linalg.solve(f.position_cov[0], e) > 7.815)
    assert np.mean(miss) < 0.05
    # a track slower than 1 / max_gap restarts at every sample: each says it does not know the velocity
    t = np.arange(10) * 2.0
    z = np.outer(t, [10.0, 0.0, 0.0]) + np.random.default_rng(1).normal(scale=0.05, size=(10, 3))
    est = KalmanFrontEnd().smooth(Track(t, z))
    assert np.all(np.sqrt(est.covariance[1:, 3, 3]) >= 15.0)


def test_the_first_samples_before_a_gap_keep_their_own_start():
    """One sample, a 5 s gap, then a stream after a turn: the first start is fitted to the first segment
    alone, so the first sample is accepted and smoothed where it was (it was rejected, and smoothed 17 m
    away with a deviation of 0.5 m)."""
    rng = np.random.default_rng(4)
    t = np.r_[0.0, 5.0 + 0.1 * np.arange(30)]
    p = np.zeros((t.size, 3))
    p[1:] = [8.0, -15.0, 0.5] + np.outer(t[1:] - 5.0, [0.0, 3.0, 0.0])
    z = p + rng.normal(scale=0.01, size=p.shape)
    est = KalmanFrontEnd().smooth(Track(t, z))
    e = est.position[0] - p[0]
    assert e @ np.linalg.solve(est.covariance[0, :3, :3], e) < 16.0
    assert np.linalg.norm(e) < 0.1
