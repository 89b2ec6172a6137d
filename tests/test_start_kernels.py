"""The compiled robust start and noise estimate (hybridtraj.estimators._start_kernels) agree with the NumPy
reference they replace (``compiled=False``), through irregular timing, outliers and observation masks."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj.estimators import noise as noise_mod
from hybridtraj.estimators import robust as robust_mod
from hybridtraj.estimators._start_kernels import _pairwise_sum
from hybridtraj.estimators.noise import MIN_SAMPLES_FOR_NOISE, estimate_noise_std
from hybridtraj.estimators.robust import (
    START_NO_SLOPE_STD,
    START_SLOPE_INFLATION,
    START_STD,
    robust_initial_state,
)
from hybridtraj.exceptions import ValidationError

RTOL = 1e-12


def _histories(B: int, N: int, seed: int):
    """B curved noisy histories of N irregularly timed samples, about one in twelve an outlier."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.02, 0.2, (B, N)), axis=1) + rng.uniform(-50.0, 50.0, (B, 1))
    v = rng.normal(scale=3.0, size=(B, 1, 3))
    a = rng.normal(scale=2.0, size=(B, 1, 3))
    s = t - t[:, :1]
    p = rng.normal(scale=30.0, size=(B, 1, 3)) + v * s[..., None] + 0.5 * a * s[..., None] ** 2
    p = p + rng.normal(scale=0.05, size=p.shape)
    out = rng.random((B, N)) < 1 / 12
    p[out] += rng.normal(scale=4.0, size=(int(out.sum()), 3))
    std = rng.uniform(0.01, 0.3, B)
    return t, p, std, rng


def _mask(rng: np.random.Generator, B: int, N: int) -> np.ndarray:
    """Observation masks of every density, with rows of none, one, two and four observed samples."""
    obs = rng.random((B, N)) < rng.uniform(0.1, 1.0, (B, 1))
    for r, n in enumerate((0, 1, 2, 4)[:B]):
        obs[r] = False
        obs[r, rng.choice(N, size=min(n, N), replace=False)] = True
    return obs


def _assert_same_start(fast, ref, z):
    """Means and covariances within RTOL. The medoid velocity is the slope of one pair of samples, whose two
    positions carried back along it coincide to rounding; a tie between those two broken the other way (by
    a NumPy that adds in another order) moves the start by an ulp of the positions: the atol."""
    atol = 1e-14 * max(1.0, float(np.max(np.abs(z))))
    for f, r in zip(fast, ref, strict=True):
        assert f.shape == r.shape and f.dtype == r.dtype
        np.testing.assert_allclose(f, r, rtol=RTOL, atol=atol)


@pytest.mark.parametrize("B", [1, 5, 300])
@pytest.mark.parametrize("N", [5, 6, 21, 60])
@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("masked", [False, True])
def test_robust_start_equals_numpy(B, N, order, masked):
    t, p, std, rng = _histories(B, N, seed=B * 1000 + N * 10 + order + 5 * masked)
    obs = _mask(rng, B, N) if masked else None
    fast = robust_initial_state(t, p, std, order, obs)
    ref = robust_initial_state(t, p, std, order, obs, compiled=False)
    _assert_same_start(fast, ref, p)
    # the medoid velocity is the same pair's slope: pairs' slopes differ far beyond RTOL, so this is the choice
    np.testing.assert_allclose(fast[0][..., 1], ref[0][..., 1], rtol=RTOL, atol=0)


def _reference_by_history(t, p, std, order, obs, m):
    """The NumPy reference run one history at a time."""
    rows = [
        robust_initial_state(
            t[r : r + 1],
            p[r : r + 1],
            std[r : r + 1],
            order,
            None if obs is None else obs[r : r + 1],
            m,
            compiled=False,
        )
        for r in range(t.shape[0])
    ]
    return tuple(np.concatenate(a) for a in zip(*rows, strict=True))


@pytest.mark.parametrize("m", [1, 2, 3, 4, 8, 20])
def test_robust_start_other_sizes(m):
    """Other numbers of fitted samples (m = 20 gives 190 slopes: NumPy's pairwise sums past one block),
    fewer samples than m, a single sample (zero velocity).

    Against the reference history by history: when a row has fewer than m observed samples, the unobserved
    ones that complete the set come out of time order, their negative time steps are clamped to 1e-12 and
    their slopes reach 1e12 m/s, so the summed distances of the other slopes tie to rounding. NumPy then
    adds them in an order that follows the memory layout of its intermediates (a batch gathered by
    ``take_along_axis`` has the batch axis innermost), and its batch and per-history answers can pick
    different medoids; the kernel gives the per-history answer."""
    for N in (1, 2, 5, 21, 60):
        t, p, std, rng = _histories(7, N, seed=m * 100 + N)
        for obs in (None, _mask(rng, 7, N)):
            fast = robust_initial_state(t, p, std, 3, obs, m)
            _assert_same_start(fast, _reference_by_history(t, p, std, 3, obs, m), p)
            if obs is None:
                _assert_same_start(fast, robust_initial_state(t, p, std, 3, obs, m, compiled=False), p)
            if min(m, N) == 1 and obs is None:
                assert np.all(fast[0][..., 1:] == 0.0)


def test_robust_start_covariance_and_layout():
    """START_STD plus the least-squares line's covariance (inflated) where the slope is used; zero velocity
    with START_NO_SLOPE_STD where the samples are too close in time for their noise."""
    t, p, std, _ = _histories(4, 21, seed=1)
    std[3] = 0.3
    t[3] = t[3, 0] + 1e-3 * np.arange(21)  # 1 kHz: five samples span 4 ms, the slope's error ~ 30 m/s
    for compiled in (True, False):
        mean, cov = robust_initial_state(t, p, std, 3, compiled=compiled)
        assert mean.shape == (4, 3, 3) and cov.shape == (4, 3, 3)
        assert np.all(mean[..., 2] == 0.0)
        for r in range(3):
            X = np.column_stack([np.ones(5), t[r, :5] - t[r, 0]])
            line = START_SLOPE_INFLATION * std[r] ** 2 * np.linalg.inv(X.T @ X)
            want = np.diag([std[r] ** 2 + START_STD[0] ** 2, START_STD[1] ** 2, START_STD[2] ** 2])
            want[:2, :2] += line
            np.testing.assert_allclose(cov[r], want, rtol=1e-9, atol=0)
            assert np.any(mean[r, :, 1] != 0.0)
        h = t[3, :5] - t[3, 0]
        np.testing.assert_array_equal(mean[3, :, 1], 0.0)
        np.testing.assert_allclose(
            np.diag(cov[3]),
            [0.09 + START_STD[0] ** 2 + START_NO_SLOPE_STD**2 * np.mean(h**2), 3.0**2 + 15.0**2, 15.0**2],
            rtol=1e-12,
        )
        assert cov[3, 0, 1] == cov[3, 1, 0] == 0.0
        one = robust_initial_state(t[:1, :1], p[:1, :1], std[:1], 3, compiled=compiled)  # a single sample
        np.testing.assert_array_equal(one[0][0, :, 1], 0.0)
        assert one[1][0, 1, 1] == START_STD[1] ** 2 + START_NO_SLOPE_STD**2


def test_robust_start_ends_at_the_first_restart():
    """The line is fitted to the samples before the first step longer than max_gap, as the filter's first
    segment: a sample 5 s before a turn is not carried along the velocity after it."""
    t = np.r_[0.0, 5.0 + 0.1 * np.arange(10)][None]
    p = np.zeros((1, 11, 3))
    p[0, 1:, 1] = 10.0 + 3.0 * (t[0, 1:] - 5.0)  # after the gap: 10 m off, flying along y at 3 m/s
    std = np.array([0.01])
    for compiled in (True, False):
        mean, cov = robust_initial_state(t, p, std, 3, max_gap=1.0, compiled=compiled)
        np.testing.assert_array_equal(mean[0, :, 0], 0.0)  # the first sample alone: no slope
        np.testing.assert_array_equal(mean[0, :, 1], 0.0)
        assert cov[0, 1, 1] == START_STD[1] ** 2 + START_NO_SLOPE_STD**2
        mean_all, _ = robust_initial_state(t, p, std, 3, compiled=compiled)  # no max_gap: all five samples
        assert abs(mean_all[0, 1, 1] - 3.0) < 1e-9
    for masked in (False, True):  # with an unobserved sample in the first segment, kernel and reference agree
        obs = np.ones((1, 11), dtype=bool) if masked else None
        if masked:
            obs[0, 3] = False
        pair = [robust_initial_state(t, p, std, 3, obs, max_gap=1.0, compiled=c) for c in (True, False)]
        for f, r in zip(*pair, strict=True):
            np.testing.assert_array_equal(f, r)


def test_robust_start_on_views_and_degenerate_input():
    """Non-contiguous views, repeated and NaN times, NaN and infinite positions: the reference's numbers."""
    t, p, std, rng = _histories(12, 42, seed=3)
    t, p, std = t[::2, ::2], p[::2, ::2], std[::2]
    obs = _mask(rng, 6, 42)[:, ::2]
    t = t.copy()
    p = p.copy()
    t[0, 2] = t[0, 1]
    t[1, 3] = np.nan
    p[2, 1, 0] = np.nan
    p[3, 4, 2] = np.inf
    p[4, 0] = -np.inf
    with np.errstate(all="ignore"):
        for o in (None, obs):
            fast = robust_initial_state(t, p, std, 3, o)
            ref = robust_initial_state(t, p, std, 3, o, compiled=False)
            for f, r in zip(fast, ref, strict=True):
                np.testing.assert_array_equal(f, r)


def test_robust_start_runs_compiled(monkeypatch):
    """Float64 arrays take the kernel; anything else (here float32 times, a scalar noise level, an integer
    mask) the reference, with its numbers."""

    def reference_called(*args, **kwargs):
        raise AssertionError("the NumPy reference ran")

    t, p, std, rng = _histories(4, 21, seed=4)
    obs = _mask(rng, 4, 21)
    ref = robust_initial_state(t, p, std, 3, obs, compiled=False)
    with monkeypatch.context() as mp:
        mp.setattr(robust_mod, "_robust_initial_state_numpy", reference_called)
        robust_initial_state(t, p, std, 3, obs)
        robust_initial_state(t, p, std, 2)
    for args in ((t.astype(np.float32), p, std, 3), (t, p, 0.1, 3), (t, p, std, 3, obs.astype(int))):
        fast = robust_initial_state(*args)
        np.testing.assert_array_equal(fast[0], robust_initial_state(*args, compiled=False)[0])
    np.testing.assert_array_equal(robust_initial_state(t, p, std, 3, obs)[0], ref[0])


def _outcome(fn, *args, **kwargs):
    """What a call gives: its result, or the type of what it raised."""
    try:
        return fn(*args, **kwargs)
    except Exception as e:  # the exception is the outcome compared
        return type(e)


def test_robust_start_malformed_input_as_the_reference():
    """Malformed arguments go to the reference: the same exception, or the same (broadcast) result."""
    t, p, std, _ = _histories(2, 21, seed=6)
    cases = [
        (t, p, std, 4),  # START_STD has three entries
        (t, p, std, 1),
        (t, p[..., :2], std, 3),
        (t, p[:1], std, 3),  # broadcast by the reference
        (t, p, std[:1], 3),
        (t, p, std, 3, None, 0),
        (t, p, std, 3, None, -2),
        (t[:, :0], p[:, :0], std, 3),
        (t[0], p[0], std, 3),
    ]
    for args in cases:
        fast = _outcome(robust_initial_state, *args)
        ref = _outcome(robust_initial_state, *args, compiled=False)
        if isinstance(ref, type):
            assert fast is ref, args[3:]
        else:
            for f, r in zip(fast, ref, strict=True):
                np.testing.assert_array_equal(f, r)


def test_pairwise_sum_is_numpys():
    """The summed distances of the medoid are added in NumPy's order (what makes its ties break the same)."""
    rng = np.random.default_rng(7)
    for n in [*range(1, 300), 1000, 4097]:
        a = rng.uniform(0.0, 1.0, n) * 10.0 ** rng.uniform(-6.0, 6.0, n)
        assert _pairwise_sum(a, 0, n) == a.sum(), n
    a = rng.uniform(size=(40, 150))
    np.testing.assert_array_equal([_pairwise_sum(a.ravel(), 150 * i, 150) for i in range(40)], a.sum(axis=1))


@pytest.mark.parametrize("B", [1, 5, 300])
@pytest.mark.parametrize("N", [5, 6, 8, 11, 15, 21, 60])
def test_noise_estimate_equals_numpy(B, N):
    t, p, _, _ = _histories(B, N, seed=B + N)
    fast = estimate_noise_std(t, p)
    np.testing.assert_allclose(fast, estimate_noise_std(t, p, compiled=False), rtol=RTOL, atol=0)
    for floor in (0.0, 0.2, 1, np.float32(0.07)):
        ref = estimate_noise_std(t, p, floor, compiled=False)
        np.testing.assert_allclose(estimate_noise_std(t, p, floor), ref, rtol=RTOL, atol=0)
    # leaving one wild sample out, or a pair of 8-15 (the front end's gate): the histories hold one in twelve
    for floor, mo in ((1e-3, 1.0), (0.0, 0.0), (0.2, 0.5)):
        ref = estimate_noise_std(t, p, floor, gate=21.108, min_outlier=mo, compiled=False)
        np.testing.assert_allclose(estimate_noise_std(t, p, floor, gate=21.108, min_outlier=mo), ref, rtol=RTOL, atol=0)


def test_noise_estimate_degenerate_input():
    """Repeated and NaN times, NaN and infinite positions, a NaN floor, views: the reference's numbers (the
    kernel's parity, behind the front end's unchecked entry; estimate_noise_std itself refuses such input)."""
    from hybridtraj.estimators.noise import noise_std_checked as estimate_noise_std

    t, p, _, _ = _histories(16, 42, seed=8)
    t, p = t[::2, ::2].copy(), p[::2, ::2].copy()
    t[0, 2] = t[0, 1]
    t[1, 3] = np.nan
    p[2, 1, 0] = np.nan
    p[3, 4, 2] = np.inf
    p[4, 0] = -np.inf
    p[5] = 0.0  # exactly smooth: the floor
    with np.errstate(all="ignore"):
        for floor in (1e-3, np.nan):
            for gate in (None, 21.108):
                fast = estimate_noise_std(t, p, floor, gate=gate)
                np.testing.assert_array_equal(fast, estimate_noise_std(t, p, floor, gate=gate, compiled=False))
        assert np.isnan(estimate_noise_std(t, p, 1e-3)[:5]).sum() >= 3
        assert estimate_noise_std(t, p, 1e-3)[5] == 1e-3
        # 12 samples, where a pair may be left out, with two wild samples besides
        t12, p12 = t[:, :12].copy(), p[:, :12].copy()
        p12[6:, 3] += 50.0
        p12[6:, 8] -= 70.0
        for floor in (1e-3, np.nan):
            for gate in (None, 21.108):
                fast = estimate_noise_std(t12, p12, floor, gate=gate)
                np.testing.assert_array_equal(fast, estimate_noise_std(t12, p12, floor, gate=gate, compiled=False))
    with pytest.raises(ValidationError, match="times must be finite"):
        noise_mod.estimate_noise_std(t, p)
    with pytest.raises(ValidationError, match="floor must be non-negative"):
        noise_mod.estimate_noise_std(t[5:8], p[5:8], np.array([0.1, -0.2, 0.3]))


def test_noise_estimate_leaves_the_same_pairs_out_as_numpy():
    """Two wild samples at every pair of places in histories of 8-15 samples: the kernel's pair search (which
    stops a pair's residuals early) leaves out what the reference leaves out, to the bit, and it does leave
    them out."""
    for n in (8, 9, 12, 15):
        t, p, _, _ = _histories(1, n, seed=n)
        i, j = np.triu_indices(n, k=1)
        tb, pb = np.repeat(t, len(i), axis=0), np.repeat(p, len(i), axis=0)
        k = np.arange(len(i))
        pb[k, i] += [60.0, 0.0, 0.0]
        pb[k, j] += [0.0, -45.0, 20.0]
        for floor, mo in ((1e-3, 1.0), (0.0, 0.0), (0.2, 0.5)):
            ref = estimate_noise_std(tb, pb, floor, gate=21.108, min_outlier=mo, compiled=False)
            np.testing.assert_array_equal(estimate_noise_std(tb, pb, floor, gate=21.108, min_outlier=mo), ref)
            assert np.median(ref) < 1.0 < np.median(estimate_noise_std(tb, pb, floor))


def test_noise_estimate_runs_compiled(monkeypatch):
    def reference_called(*args, **kwargs):
        raise AssertionError("the NumPy reference ran")

    t, p, _, _ = _histories(3, 21, seed=9)
    with monkeypatch.context() as mp:
        mp.setattr(noise_mod, "_estimate_noise_std_numpy", reference_called)
        estimate_noise_std(t, p)
    for args in ((t.astype(np.float32), p), (t, p, np.array([0.1, 0.2, 0.3]))):
        np.testing.assert_array_equal(estimate_noise_std(*args), estimate_noise_std(*args, compiled=False))


@pytest.mark.parametrize("compiled", [True, False])
def test_noise_estimate_needs_five_samples(compiled):
    t, p, _, _ = _histories(2, MIN_SAMPLES_FOR_NOISE - 1, seed=10)
    with pytest.raises(ValueError, match="at least 5 samples per track; got 4"):
        estimate_noise_std(t, p, compiled=compiled)
