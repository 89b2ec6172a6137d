"""Inputs of the learned forecaster: ``window_features`` (hybridtraj.learned.features)."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.learned.features import FEATURE_KINDS, HISTORY_STEPS, STEP, feature_size, window_features

V = np.array([2.0, -1.0, 0.5])
P0 = np.array([10.0, -20.0, 5.0])


def _line_rows(seed: int = 0, N: int = 31):
    """Four noise-free constant-velocity histories of N samples: regular 0.1 s over 3 s, irregular
    (0.05-0.15 s steps), 1.2 s long (shorter than the 2 s grid), and 2.5 s starting at t = 3 s."""
    rng = np.random.default_rng(seed)
    rows = [
        0.1 * np.arange(N),
        np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.15, N - 1))]),
        np.linspace(0.0, 1.2, N),
        3.0 + np.linspace(0.0, 2.5, N),
    ]
    T = np.array(rows)
    P = P0 + T[..., None] * V
    return T, P


def test_feature_sizes():
    assert FEATURE_KINDS == ("vel", "pos", "vel+acc", "vel+acc+levels", "bank", "raw")
    assert [feature_size(k) for k in FEATURE_KINDS] == [3, 3, 9, 11, 29, 14]
    assert HISTORY_STEPS == 21 and STEP == 0.1


@pytest.mark.parametrize("kind", FEATURE_KINDS)
def test_shapes(kind):
    T, P = _line_rows()
    f = window_features(KalmanFrontEnd(), T, P, kind)
    B = T.shape[0]
    assert f.x.shape == (B, 21, feature_size(kind))
    assert f.origin.shape == f.velocity.shape == (B, 3)
    assert f.time.shape == f.origin_var.shape == f.velocity_var.shape == (B,)
    assert np.all(np.isfinite(f.x))
    np.testing.assert_array_equal(f.time, T[:, -1])
    assert np.all(f.origin_var > 0) and np.all(f.velocity_var > 0)


def test_constant_velocity_line_is_recovered():
    T, P = _line_rows()
    fe = KalmanFrontEnd()
    f = window_features(fe, T, P, "vel+acc+levels")
    grid_rel = -STEP * np.arange(20, -1, -1)  # grid times relative to the last sample
    rel_true = grid_rel[None, :, None] * V  # (1, 21, 3)
    vel, acc, rel = f.x[..., 0:3], f.x[..., 3:6], f.x[..., 6:9]
    np.testing.assert_allclose(vel, np.broadcast_to(V, vel.shape), rtol=0, atol=1e-3)
    np.testing.assert_allclose(acc, 0.0, rtol=0, atol=1e-3)
    np.testing.assert_allclose(rel, np.broadcast_to(rel_true, rel.shape), rtol=0, atol=1e-3)
    np.testing.assert_array_equal(rel[:, -1], 0.0)  # relative to the last smoothed position itself
    np.testing.assert_allclose(f.origin, P[:, -1], rtol=0, atol=1e-3)  # origin = last position
    np.testing.assert_allclose(f.velocity, np.broadcast_to(V, (4, 3)), rtol=0, atol=1e-3)
    # the other kinds are the matching slices
    np.testing.assert_array_equal(window_features(fe, T, P, "vel").x, vel)
    np.testing.assert_array_equal(window_features(fe, T, P, "pos").x, rel)
    np.testing.assert_array_equal(window_features(fe, T, P, "vel+acc").x, f.x[..., :9])


def test_rows_are_independent():
    T, P = _line_rows()
    fe = KalmanFrontEnd()
    all_rows = window_features(fe, T, P, "vel+acc")
    one = window_features(fe, T[1:2], P[1:2], "vel+acc")
    np.testing.assert_allclose(one.x[0], all_rows.x[1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(one.origin[0], all_rows.origin[1], rtol=0, atol=1e-9)


def test_levels_are_the_front_end_estimates():
    rng = np.random.default_rng(1)
    T, P = _line_rows(seed=2)
    P = P + rng.normal(scale=0.05, size=P.shape)
    fe = KalmanFrontEnd()
    f = window_features(fe, T, P, "vel+acc+levels")
    std = fe.noise_variance(T, P)
    q = fe.select_density(T, P, std)
    lv = f.x[..., 9:]
    np.testing.assert_allclose(lv[..., 0], np.broadcast_to(np.log10(std)[:, None], (4, 21)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lv[..., 1], np.broadcast_to(np.log10(q)[:, None], (4, 21)), rtol=0, atol=1e-12)
    # the noise estimate sees the 5 cm the histories were given (not the floor)
    assert np.all((std > 0.025) & (std < 0.1)), std
    # noise-free histories sit at the noise floor instead
    T0, P0_ = _line_rows(seed=2)
    lv0 = window_features(fe, T0, P0_, "vel+acc+levels").x[..., 9]
    np.testing.assert_allclose(lv0, np.log10(fe.noise_floor), rtol=0, atol=1e-12)


def test_bank_holds_three_smoothers_and_the_levels():
    """The "bank" features: the selected smoother's nine, a tenth and ten times its density, the levels."""
    rng = np.random.default_rng(3)
    T, P = _line_rows(seed=4)
    P = P + np.sin(3.0 * T)[..., None] * np.array([1.0, -0.5, 0.2]) + rng.normal(scale=0.05, size=P.shape)
    fe = KalmanFrontEnd()
    f = window_features(fe, T, P, "bank")
    ref = window_features(fe, T, P, "vel+acc+levels")
    np.testing.assert_array_equal(f.x[..., :9], ref.x[..., :9])
    np.testing.assert_array_equal(f.x[..., 27:], ref.x[..., 9:])
    np.testing.assert_array_equal(f.origin, ref.origin)
    std = fe.noise_variance(T, P)
    q = fe.select_density(T, P, std)
    grid = T[:, -1:] - STEP * np.arange(20, -1, -1)[None, :]
    for j, factor in ((1, 0.1), (2, 10.0)):
        mean, _ = fe.smooth_at(T, P, grid, std, q * factor)
        block = f.x[..., 9 * j : 9 * j + 9]
        np.testing.assert_allclose(block[..., 0:3], mean[..., 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(block[..., 3:6], mean[..., 2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(block[..., 6:9], mean[..., 0] - mean[:, -1:, :, 0], rtol=0, atol=1e-12)
    # into the heading frame: all nine 3-vectors turn, the two levels do not
    from hybridtraj.learned.features import heading, rotate_features, to_heading

    c, s = heading(f.velocity)
    turned = rotate_features(f.x, "bank", c, s)
    for lo in range(0, 27, 3):
        np.testing.assert_allclose(turned[..., lo : lo + 3], to_heading(f.x[..., lo : lo + 3], c, s), atol=1e-12)
    np.testing.assert_array_equal(turned[..., 27:], f.x[..., 27:])
    # the three views differ on a manoeuvring, noisy history: the slow one lags, the fast one follows noise
    assert np.abs(f.x[..., 9:12] - f.x[..., 0:3]).max() > 1e-2
    assert np.abs(f.x[..., 18:21] - f.x[..., 0:3]).max() > 1e-2


def test_raw_holds_the_clipped_residuals_of_the_samples_about_the_smoothed_track():
    """The "raw" features: the nine smoothed ones, the samples' residual on the grid, the levels."""
    rng = np.random.default_rng(5)
    T, P = _line_rows(seed=6)
    P = P + np.sin(3.0 * T)[..., None] * np.array([1.0, -0.5, 0.2]) + rng.normal(scale=0.05, size=P.shape)
    P[0, -3] += np.array([5.0, 0.0, 0.0])  # an outlier of 5 m, two samples before the end of a 0.1 s row
    fe = KalmanFrontEnd()
    f = window_features(fe, T, P, "raw")
    ref = window_features(fe, T, P, "vel+acc+levels")
    np.testing.assert_array_equal(f.x[..., :9], ref.x[..., :9])
    np.testing.assert_array_equal(f.x[..., 12:], ref.x[..., 9:])
    std = fe.noise_variance(T, P)
    grid = T[:, -1:] - STEP * np.arange(20, -1, -1)[None, :]
    mean, _ = fe.smooth_at(T, P, grid, std, fe.select_density(T, P, std))
    # an independent interpolation: np.interp row by row and axis by axis
    samples = np.stack([np.stack([np.interp(grid[b], T[b], P[b, :, a]) for a in range(3)], -1) for b in range(4)])
    lim = 4.0 * np.maximum(std, fe.noise_floor)[:, None, None]
    want = np.clip(samples - mean[..., 0], -lim, lim)
    want[grid < T[:, :1] - 1e-9] = 0.0  # before the first sample (the 1.2 s row): no residual
    assert (grid < T[:, :1]).sum() > 0
    np.testing.assert_allclose(f.x[..., 9:12], want, rtol=0, atol=1e-12)
    # the outlier sits on a grid point of the regular row: its residual is held at the clip, the others are not
    assert f.x[0, -3, 9] == pytest.approx(lim[0, 0, 0])
    assert np.abs(f.x[1:, :, 9:12]).max() < lim[1:].min()
    # residuals of a noisy history are of the noise's size, not of the motion's
    assert 0.01 < np.std(f.x[1:, :, 9:12]) < 0.1
    # into the heading frame: the four 3-vectors turn, the levels do not
    from hybridtraj.learned.features import heading, rotate_features, to_heading

    c, s = heading(f.velocity)
    turned = rotate_features(f.x, "raw", c, s)
    for lo in range(0, 12, 3):
        np.testing.assert_allclose(turned[..., lo : lo + 3], to_heading(f.x[..., lo : lo + 3], c, s), atol=1e-12)
    np.testing.assert_array_equal(turned[..., 12:], f.x[..., 12:])


def test_raw_residuals_vanish_on_a_noise_free_line():
    T, P = _line_rows()
    f = window_features(KalmanFrontEnd(), T, P, "raw")
    np.testing.assert_allclose(f.x[..., 9:12], 0.0, rtol=0, atol=1e-3)


def test_features_depend_on_the_history_not_the_absolute_frame():
    """Shifting times changes nothing; shifting positions changes only the origin."""
    T, P = _line_rows()
    fe = KalmanFrontEnd()
    a = window_features(fe, T, P, "vel+acc+levels")
    b = window_features(fe, T + 100.0, P + np.array([50.0, -30.0, 2.0]), "vel+acc+levels")
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.origin - a.origin, np.broadcast_to([50.0, -30.0, 2.0], (4, 3)), rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.time - a.time, 100.0, rtol=0, atol=1e-9)


def test_unknown_kind():
    T, P = _line_rows()
    with pytest.raises(ValueError, match="kind must be one of"):
        window_features(KalmanFrontEnd(), T, P, "acc")
