"""Review of the estimators and metrics: bad arguments get an error naming them, and the motion model's
closed forms against an independent discretisation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hybridtraj import Track, metrics
from hybridtraj.estimators import (
    KalmanFrontEnd,
    KinematicModel,
    estimate_noise_std,
    kalman_filter,
    process_noise,
    transition_matrix,
)
from hybridtraj.estimators.kalman import kalman_loglik
from hybridtraj.exceptions import ValidationError


def _track(N: int = 12, B: int = 1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)
    return t, np.cumsum(rng.normal(size=(B, N, 3)), axis=1)


def _van_loan(dt: float, n: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of an n-state integrator chain driven by white noise of density q, by Van Loan's matrix
    exponential (independent of the closed forms)."""
    A = np.diag(np.ones(n - 1), 1)
    G = np.zeros((n, 1))
    G[-1] = 1.0
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = q * G @ G.T
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * dt)
    F = E[n:, n:].T
    return F, F @ E[:n, n:]


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("dt", [0.013, 0.3, 2.7])
def test_transition_and_process_noise_match_van_loan(order, dt):
    F, Q = _van_loan(dt, order, 1.7)
    np.testing.assert_allclose(transition_matrix(dt, order), F, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(process_noise(dt, order, 1.7), Q, rtol=1e-12, atol=1e-18)


def test_kalman_filter_rejects_z_that_does_not_match_times():
    """Before: a z shorter than times ran silently (the compiled kernel read past the end of the array)."""
    t, z = _track()
    with pytest.raises(ValidationError, match=r"z must be an array of real numbers of shape \(1, 12, 3\) to match"):
        kalman_filter(t, z[:, :5], KinematicModel(3, 1.0), np.array([0.01]))
    with pytest.raises(ValidationError, match=r"z must be .* shape \(1, 12, 3\)"):
        kalman_loglik(t, z[..., :2], KinematicModel(2, 1.0), np.array([0.01]))
    with pytest.raises(ValidationError, match=r"times must be an array of shape \(B, N\)"):
        kalman_filter(t[0], z, KinematicModel(3, 1.0), np.array([0.01]))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(q_scale=np.array([-100.0])), "q_scale must hold positive finite numbers"),
        (dict(q_scale=np.array([np.nan])), "q_scale must hold positive finite numbers"),
        (dict(q_scale=np.ones(3)), r"q_scale must hold one positive finite number per track \(B=1\)"),
        (dict(gate=-1.0), "gate must be a positive number; got -1.0"),
        (dict(gate=np.nan), "gate must be a positive number; got nan"),
        (dict(max_rejections=-2), "max_rejections must be an integer >= 0; got -2"),
        (dict(max_gap=np.nan), "max_gap must be a non-negative number; got nan"),
        (dict(max_gap=-1.0), "max_gap must be a non-negative number; got -1.0"),
        (dict(min_outlier=-1.0), "min_outlier must be a non-negative finite number; got -1.0"),
        (dict(init_std=(-1.0, 15.0)), r"init_std\[0\] must be a positive finite number; got -1.0"),
        (dict(initial=(np.zeros((1, 3, 2)), np.eye(2)[None])), r"initial mean must be .* shape \(1, 3, 3\)"),
    ],
)
def test_kalman_filter_rejects_bad_arguments(kw, match):
    """Before: each of these ran silently (NaN states, or a negative process noise)."""
    t, z = _track()
    with pytest.raises(ValidationError, match=match):
        kalman_filter(t, z, KinematicModel(3, 1.0), np.array([0.01]), **kw)


def test_kalman_filter_requires_the_first_sample_observed():
    """The docstring says it must be; before, a placeholder there silently became the initial state."""
    t, z = _track()
    obs = np.ones(t.shape, dtype=bool)
    obs[0, 0] = False
    with pytest.raises(ValidationError, match="observed must be True at the first sample of each track"):
        kalman_filter(t, z, KinematicModel(3, 1.0), np.array([0.01]), observed=obs)
    with pytest.raises(ValidationError, match=r"observed must be a boolean array of shape \(1, 12\)"):
        kalman_filter(t, z, KinematicModel(3, 1.0), np.array([0.01]), observed=obs.astype(int))


def test_kalman_filter_valid_arguments_still_accepted():
    t, z = _track(B=2)
    init = (np.zeros((2, 3, 3)), np.tile(np.eye(3), (2, 1, 1)))
    res = kalman_filter(
        t, z, KinematicModel(3, 1.0), np.full(2, 0.01), q_scale=np.array([1.0, 10.0]), gate=None, max_rejections=0,
        max_gap=0.0, min_outlier=0.0, initial=init,
    )  # fmt: skip
    assert np.isfinite(res.x_filt).all()


@pytest.mark.parametrize(
    "name, value, match",
    [
        ("model", "ct", "model must be one of 'ca', 'cv'; got str 'ct'"),
        ("max_gap", -1.0, "max_gap must be a positive number; got -1.0"),
        ("process_density", -5.0, "process_density must be a positive finite number; got -5.0"),
        ("noise_std", -0.1, "noise_std must be a non-negative finite number; got -0.1"),
        ("min_outlier", np.nan, "min_outlier must be a non-negative finite number; got nan"),
        ("responsiveness", -1.0, "responsiveness must be a positive finite number; got -1.0"),
        ("noise_floor", -1.0, "noise_floor must be a positive finite number; got -1.0"),
    ],
)
def test_frontend_setting_changed_after_construction_is_checked(name, value, match):
    """Before: ``fe.model = "ct"`` ran a constant-velocity filter, ``fe.max_gap = -1`` restarted at every
    sample, a negative density was used as it was, ... all silently."""
    fe = KalmanFrontEnd()
    with pytest.raises(ValidationError, match=match):
        setattr(fe, name, value)


def test_frontend_settings_can_still_be_changed():
    fe = KalmanFrontEnd()
    fe.max_gap = 0.5
    fe.noise_std = 0.05
    fe.gate_probability = np.float32(0.999)  # (checked where it is used, as before)
    fe.process_density = 10
    assert (fe.max_gap, fe.noise_std, fe.gate, fe.process_density) == (0.5, 0.05, 16.266, 10)
    with pytest.raises(ValidationError, match="min_outlier must be"):
        KalmanFrontEnd(gate_probability=0.9, min_outlier=-1.0)  # the constructor's order of checks, as before


def test_noise_variance_and_select_density_check_their_arguments():
    """Before: unsorted times gave a number, repeated times NaN, a negative std a density, all silently."""
    fe = KalmanFrontEnd()
    t, p = _track(B=2)
    with pytest.raises(ValidationError, match="times must be strictly increasing; got decreasing times"):
        fe.noise_variance(t[:, ::-1].copy(), p)
    with pytest.raises(ValidationError, match="times must be strictly increasing; got repeated times"):
        fe.noise_variance(np.zeros_like(t), p)
    with pytest.raises(ValidationError, match="std must hold positive finite numbers"):
        fe.select_density(t, p, np.array([-1.0, 0.1]))
    with pytest.raises(ValidationError, match=r"std must have shape \(2,\) \(one per history; B=2\); got \(3,\)"):
        fe.select_density(t, p, np.full(3, 0.1))
    with pytest.raises(ValidationError, match="times must be strictly increasing"):
        fe.select_density(t[:, ::-1].copy(), p, np.full(2, 0.1))
    std = fe.noise_variance(t.tolist(), p.tolist())  # lists are arrays, as for filter_last
    np.testing.assert_array_equal(std, fe.noise_variance(t, p))
    np.testing.assert_array_equal(fe.select_density(t, p, std), fe.filter_last(t, p).process_density)


def test_estimate_noise_std_checks_times_and_floor():
    """Before: repeated times gave NaN, unsorted ones a number, a NaN floor NaN, a negative floor was used."""
    t, p = _track(N=8)
    with pytest.raises(ValidationError, match="times must be strictly increasing; got repeated times"):
        estimate_noise_std(np.r_[t[0, :3], t[0, 2:7]][None], p)
    with pytest.raises(ValidationError, match="times must be strictly increasing; got decreasing times"):
        estimate_noise_std(t[:, ::-1].copy(), p, compiled=False)
    with pytest.raises(ValidationError, match="floor must be a non-negative finite number; got nan"):
        estimate_noise_std(t, p, floor=np.nan)
    with pytest.raises(ValidationError, match="floor must be a non-negative finite number; got -1"):
        estimate_noise_std(t, p, floor=-1)
    with pytest.raises(ValidationError, match=r"times must have shape \(B, N\); got \(8,\)"):
        estimate_noise_std(t[0], p[0])
    with pytest.raises(ValidationError, match=r"positions must have shape \(1, 8, 3\) to match times"):
        estimate_noise_std(t, p[:, :, :2])


def test_metrics_reject_an_empty_horizon_and_no_windows():
    """Before: fde raised an IndexError, rmse_by_step a reshape ValueError, rmse and coverage returned NaN
    with a RuntimeWarning."""
    e = np.zeros((0, 3))
    for f in (metrics.fde, metrics.rmse, metrics.ade, metrics.mae, metrics.step_errors):
        with pytest.raises(ValidationError, match=r"pred must hold at least one forecast step \(H >= 1\)"):
            f(e, e)
    with pytest.raises(ValidationError, match=r"pred must hold at least one forecast step"):
        metrics.coverage(e, e, np.zeros((0, 3, 3)))
    none = np.zeros((0, 4, 3))
    with pytest.raises(ValidationError, match="pred must hold at least one window"):
        metrics.rmse_by_step(none, none)
    with pytest.raises(ValidationError, match="pred must hold at least one point"):
        metrics.coverage(none, none, np.zeros((0, 4, 3, 3)))
    assert metrics.nees(none, none, np.zeros((0, 4, 3, 3))).shape == (0, 4)  # an empty stack stays a stack


def test_kinematic_model_rejects_a_float_order():
    """Before: KinematicModel(3.0, q) was built, and its F() then failed with a TypeError about range()."""
    with pytest.raises(ValueError, match="order must be 2 .* or 3 .*; got 3.0"):
        KinematicModel(3.0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="order must be 2"):
        KinematicModel(True, 1.0)  # type: ignore[arg-type]
    assert KinematicModel(np.int64(3), 1.0).F(0.1).shape == (3, 3)


def test_smoothing_a_short_track_on_its_own_times_matches_smoothing_it_alone():
    """The robust start of a history with fewer than 5 observed samples filled its line fit with the placeholder
    positions (0) of the requested times' rows: a 3-sample track at x = 100-102 smoothed on its own times gave
    [100, 0, -100] and a velocity of -1000 m/s, alone [100, 101, 102] and 10 m/s. Both paths fit only observed
    samples now (histories of 5 or more observed samples, all the learned and physics forecasters take, are
    unchanged)."""
    fe = KalmanFrontEnd(noise_std=0.05, process_density=10.0)
    t = np.array([0.0, 0.1, 0.2])
    p = np.array([[100.0, 50, 10], [101, 50, 10], [102, 50, 10]])
    alone = fe.smooth(Track(t, p))
    on_grid = fe.smooth(Track(t, p), times=t)
    np.testing.assert_allclose(on_grid.position, alone.position, atol=1e-6)


def test_the_robust_start_fits_only_observed_samples_in_both_paths():
    """With fewer observed samples than the fit takes (or none), the compiled kernel and the NumPy reference
    agree, and the start is the line through the observed samples only: the placeholder z of the unobserved
    rows (here 1e6, as far from the track as can be) moves nothing."""
    from hybridtraj.estimators.robust import robust_initial_state

    rng = np.random.default_rng(5)
    B, N = 6, 8
    times = np.sort(rng.uniform(0.0, 1.0, (B, N)), axis=1)
    times[:, 0] = 0.0
    z = np.full((B, N, 3), 1e6)
    obs = np.zeros((B, N), dtype=bool)
    for r, n in enumerate((0, 1, 2, 3, 4, 8)):
        obs[r, rng.choice(np.arange(1, N), n - 1, replace=False) if n > 1 else []] = True
        if n:
            obs[r, 0] = True
    truth = lambda t: np.stack([2.0 + 3.0 * t, -1.0 + 0.5 * t, 4.0 + 0 * t], axis=-1)  # noqa: E731
    z[obs] = truth(times[obs])
    std = np.full(B, 0.01)
    for order in (2, 3):
        a = robust_initial_state(times, z, std, order, obs, compiled=True)
        b = robust_initial_state(times, z, std, order, obs, compiled=False)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-12)
        for r in range(1, B):  # a row with an observed sample starts on the observed track
            np.testing.assert_allclose(a[0][r, :, 0], truth(np.array(0.0)), atol=1e-9)
        for r in range(2, B):  # two or more observed: the line's velocity
            np.testing.assert_allclose(a[0][r, :, 1], [3.0, 0.5, 0.0], atol=1e-6)
