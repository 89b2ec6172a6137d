"""Measurement-noise estimation from the positions themselves."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj.estimators.noise import MIN_SAMPLES_FOR_NOISE, estimate_noise_std
from hybridtraj.exceptions import ValidationError


def _smooth_curves(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Smooth 3-D curves (B, N, 3) on times (B, N), a different one per track."""
    B = t.shape[0]
    amp = rng.uniform(1.0, 4.0, (B, 1, 3))
    w = rng.uniform(0.2, 0.6, (B, 1, 3))
    ph = rng.uniform(0, 2 * np.pi, (B, 1, 3))
    return amp * np.sin(w * t[..., None] + ph) + 0.5 * t[..., None]


@pytest.mark.parametrize("sigma", [0.05, 0.2])
@pytest.mark.parametrize("irregular", [False, True])
def test_recovers_sigma(sigma, irregular):
    rng = np.random.default_rng(int(sigma * 100) + 7 * irregular)
    B, N = 16, 200
    if irregular:
        t = np.cumsum(rng.uniform(0.05, 0.15, (B, N)), axis=1)  # 10 Hz on average, +-50 % spacing
    else:
        t = np.tile(0.1 * np.arange(N), (B, 1))
    p = _smooth_curves(t, rng) + rng.normal(0.0, sigma, (B, N, 3))
    est = estimate_noise_std(t, p)
    assert est.shape == (B,)
    # each 200-sample track within 25 % (~4 standard deviations of the estimator), the batch mean within 5 %
    assert np.all(np.abs(est / sigma - 1.0) < 0.25), est / sigma
    assert abs(np.mean(est) / sigma - 1.0) < 0.05


def test_single_track_within_15_percent():
    rng = np.random.default_rng(21)
    t = 0.1 * np.arange(200)
    for sigma in (0.05, 0.2):
        p = _smooth_curves(t[None], rng) + rng.normal(0.0, sigma, (1, 200, 3))
        est = estimate_noise_std(t[None], p)[0]
        assert abs(est / sigma - 1.0) < 0.15


def test_long_track_is_accurate():
    rng = np.random.default_rng(22)
    t = np.cumsum(rng.uniform(0.02, 0.08, 3000))[None]
    p = _smooth_curves(t, rng) + rng.normal(0.0, 0.1, (1, 3000, 3))
    assert estimate_noise_std(t, p)[0] == pytest.approx(0.1, rel=0.05)


def test_robust_to_outliers():
    rng = np.random.default_rng(23)
    t = 0.1 * np.arange(200)[None]
    clean = _smooth_curves(t, rng) + rng.normal(0.0, 0.05, (1, 200, 3))
    dirty = clean.copy()
    dirty[0, [20, 70, 120, 170]] += np.array([5.0, -3.0, 4.0])
    a, b = estimate_noise_std(t, clean)[0], estimate_noise_std(t, dirty)[0]
    # each outlier spoils its own residual and its four neighbours' (10 % of them here): a small upward bias
    assert 1.0 <= b / a < 1.15
    assert abs(b / 0.05 - 1.0) < 0.2
    # a plain RMS of the same residual would be ruined by them: the robustness is real
    assert np.std(np.diff(dirty[0], n=4, axis=0)) > 10 * np.std(np.diff(clean[0], n=4, axis=0))


def test_noise_free_straight_line_returns_floor(line_track):
    t, p = line_track(n=50, dt=0.1)
    assert estimate_noise_std(t[None], p[None])[0] == 1e-3
    assert estimate_noise_std(t[None], p[None], floor=0.02)[0] == 0.02
    # a cubic is also predicted exactly by the cubic through the neighbours
    rng = np.random.default_rng(24)
    ti = np.cumsum(rng.uniform(0.05, 0.15, 50))
    cubic = np.column_stack([ti**3 * 0.01, 1.0 - ti**2, 3.0 + 0 * ti])
    assert estimate_noise_std(ti[None], cubic[None], floor=1e-6)[0] < 1e-6 * 1.000001


def test_batch_rows_independent():
    rng = np.random.default_rng(25)
    t = np.cumsum(rng.uniform(0.05, 0.15, (3, 60)), axis=1)
    p = _smooth_curves(t, rng) + rng.normal(0.0, 1.0, (3, 60, 3)) * np.array([0.01, 0.1, 0.3])[:, None, None]
    batch = estimate_noise_std(t, p)
    for b in range(3):
        np.testing.assert_array_equal(batch[b], estimate_noise_std(t[b : b + 1], p[b : b + 1])[0])
    assert batch[0] < batch[1] < batch[2]


def test_invariant_to_translation_and_time_shift():
    rng = np.random.default_rng(26)
    t = np.cumsum(rng.uniform(0.05, 0.15, (1, 100)), axis=1)
    p = _smooth_curves(t, rng) + rng.normal(0.0, 0.05, (1, 100, 3))
    a = estimate_noise_std(t, p)[0]
    assert estimate_noise_std(t + 1000.0, p + np.array([1e3, -1e3, 50.0]))[0] == pytest.approx(a, rel=1e-6)


def test_invariant_to_rotation_about_z():
    rng = np.random.default_rng(27)
    t = 0.1 * np.arange(21)[None]
    p = _smooth_curves(t, rng) + rng.normal(0.0, 0.05, (1, 21, 3))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
    a = estimate_noise_std(t, p)[0]
    b = estimate_noise_std(t, p @ R.T)[0]
    assert b == pytest.approx(a, rel=1e-6)


@pytest.mark.parametrize("n", [1, 2, MIN_SAMPLES_FOR_NOISE - 1])
def test_too_few_samples(n):
    t = 0.1 * np.arange(n)[None]
    with pytest.raises(ValueError, match=rf"estimating the noise needs at least 5 samples per track; got {n}"):
        estimate_noise_std(t, np.zeros((1, n, 3)))


def test_five_samples_is_enough():
    rng = np.random.default_rng(28)
    t = 0.1 * np.arange(5)[None]
    est = estimate_noise_std(t, rng.normal(0, 0.1, (1, 5, 3)))
    assert est.shape == (1,) and np.isfinite(est[0]) and est[0] > 1e-3


def _short_circle(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A 20 Hz stretch of a 5 m circle (1 rad/s) with 2 cm of noise, n samples."""
    rng = np.random.default_rng(seed)
    t = 0.05 * np.arange(n)
    p = np.column_stack([5 * np.cos(t), 5 * np.sin(t), 2 + 0 * t]) + rng.normal(0.0, 0.02, (n, 3))
    return t[None], p[None]


@pytest.mark.parametrize("n", [6, 7, 8, 10, 14])
def test_one_wild_sample_of_a_short_history_is_left_out(n):
    """A 100 m sample spoils five residuals, most of a short history's: the median became its size. With the
    front end's gate the estimate leaves it out, wherever it lies."""
    t, clean = _short_circle(n, seed=n)
    truth = estimate_noise_std(t, clean)[0]
    assert 0.005 < truth < 0.06
    spoiled = 0
    for at in range(n):
        p = clean.copy()
        p[0, at, 0] += 100.0
        est = estimate_noise_std(t, p, gate=21.108)[0]
        assert est < 2.5 * truth + 0.01, (at, est)
        spoiled += estimate_noise_std(t, p)[0] > 1.0  # the plain median: metres
    assert spoiled >= 2  # the places where the plain median fails (the middle ones)


@pytest.mark.parametrize("n", [8, 10, 12, 15])
def test_two_wild_samples_of_a_short_history_are_left_out(n):
    """Two 100 m samples spoil up to ten residuals, and one left out does not restore the median: below 16
    samples the estimate leaves the pair out, wherever the two lie."""
    t, clean = _short_circle(n, seed=40 + n)
    truth = estimate_noise_std(t, clean)[0]
    assert 0.005 < truth < 0.06
    spoiled = 0
    for i in range(n):
        for j in range(i + 1, n):
            p = clean.copy()
            p[0, i, 0] += 100.0
            p[0, j, 1] -= 100.0
            est = estimate_noise_std(t, p, gate=21.108)[0]
            assert est < 2.5 * truth + 0.01, (i, j, est)
            spoiled += estimate_noise_std(t, p)[0] > 1.0
    assert spoiled >= n  # the plain median fails for many pairs


def test_leaving_out_changes_nothing_without_outliers():
    """On noisy smooth histories of every length the estimate with the gate is the plain median, but where
    chance makes one sample or a pair outliers by the test (rare: the median must fall to a ninth without the
    one, to a fiftieth without the pair; none from 14 samples on)."""
    rng = np.random.default_rng(31)
    changed = total = 0
    for n in (6, 7, 8, 9, 11, 14, 15, 21, 41):
        t = np.cumsum(rng.uniform(0.05, 0.15, (500, n)), axis=1)
        p = _smooth_curves(t, rng) + rng.normal(0.0, rng.uniform(0.001, 0.3, (500, 1, 1)), (500, n, 3))
        a, b = estimate_noise_std(t, p), estimate_noise_std(t, p, gate=21.108, min_outlier=0.0)
        if n >= 14:
            np.testing.assert_array_equal(a, b)
        changed += int(np.sum(a != b))
        total += 500
    assert changed <= 0.01 * total


def test_min_outlier_keeps_a_short_glitch_in():
    """A 0.6 m glitch on a precise track: shorter than the front end's 1 m it stays in (as the filter follows
    it), with a smaller ``min_outlier`` it is left out."""
    t, p = _short_circle(8, seed=3)
    p = p.copy()
    p[0, 4, 1] += 0.6
    plain = estimate_noise_std(t, p)[0]
    assert estimate_noise_std(t, p, gate=21.108, min_outlier=1.0)[0] == plain
    assert estimate_noise_std(t, p, gate=21.108, min_outlier=0.5)[0] < plain / 5


def test_a_sharp_turn_on_a_precise_track_stays_in():
    """A velocity reversal within one sample (a bounce) on a 1 mm track: large residuals at the kink, but
    they do not carry the median, so nothing is left out even with ``min_outlier=0``."""
    rng = np.random.default_rng(5)
    t = 0.1 * np.arange(21)
    x = np.where(t < 1.0, 4.0 * t, 8.0 - 4.0 * t)
    p = np.column_stack([x, 0.5 * t, 0 * t]) + rng.normal(0.0, 0.001, (21, 3))
    plain = estimate_noise_std(t[None], p[None])[0]
    assert estimate_noise_std(t[None], p[None], gate=21.108, min_outlier=0.0)[0] == plain


def test_leave_out_arguments_are_checked():
    t, p = _short_circle(8, seed=1)
    with pytest.raises(ValidationError, match="gate must be a positive finite number; got -1"):
        estimate_noise_std(t, p, gate=-1.0)
    with pytest.raises(TypeError, match="gate must be a real number"):
        estimate_noise_std(t, p, gate="21")
    with pytest.raises(ValidationError, match="min_outlier must be a non-negative finite number; got -0.5"):
        estimate_noise_std(t, p, gate=21.108, min_outlier=-0.5)


def test_leaving_out_turns_and_moves_with_the_frame():
    """The leave-out decides on 3-D distances: a short history with a wild sample, rotated in 3-D, translated
    and shifted in time, gives the same estimate (the sample left out each time)."""
    rng = np.random.default_rng(28)
    t, p = _short_circle(9, seed=4)
    p = p.copy()
    p[0, 3] += [3.0, -2.0, 1.0]
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    a = estimate_noise_std(t, p, gate=21.108)[0]
    b = estimate_noise_std(t + 500.0, p @ q.T + [100.0, -40.0, 7.0], gate=21.108)[0]
    assert a < 0.05 < estimate_noise_std(t, p)[0]
    assert b == pytest.approx(a, rel=1e-6)
