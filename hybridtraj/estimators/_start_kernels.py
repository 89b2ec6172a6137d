"""Compiled kernels of the robust start and of the noise estimate (:mod:`hybridtraj._jit`).

:func:`robust_start` is :func:`~hybridtraj.estimators.robust.robust_initial_state` and :func:`noise_level`
the core of :func:`~hybridtraj.estimators.noise.estimate_noise_std`, run over a batch of histories one
history at a time. Both are called once or twice per forecast on a few histories of ~21 samples, where
the vectorised NumPy versions spend nearly all their time in per-call overhead; the NumPy versions stay,
as the reference the tests compare these kernels with.

The arithmetic is that of the NumPy code, expression by expression and sum by sum: the same slopes,
weights and residuals, the summed distances of a medoid added in NumPy's pairwise order and the squares
inside them in the order of its einsum, the same order statistics for the median, the same NaN
propagation (a NaN summed distance wins the medoid as it wins ``np.argmin``, a NaN residual makes the
median NaN). That matters: the medoid velocity is the slope of one pair, whose two positions carried
back along it coincide to rounding, so the position medoid often ties to the last bit and only NumPy's
sums break the tie as NumPy does. The results are NumPy's to the bit on this x86-64 NumPy; where NumPy
itself adds in another order (another SIMD width or fused multiply-adds in einsum; intermediates whose
memory layout puts the batch axis innermost, as a large gathered batch does) a tie can break the other
way, which moves the start by an ulp of the positions, or, when time steps out of order were clamped to
1e-12 and the slopes are 1e12 m/s, picks another of several slopes whose sums tie to rounding.
Divisions by a zero time step of degenerate input give infinities and NaNs as in NumPy
(``error_model="numpy"``), without NumPy's warnings.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit

__all__ = ["robust_start", "noise_level"]

SUPPORT_GATE = 21.108


@njit
def _medoid_line(p, t, k, v, t0, p0, dist, scratch):
    """p0: the medoid of the positions carried back along v (the start's own position), p untouched."""
    for s in range(k):
        h = t[s] - t0
        for a in range(3):
            scratch[s, a] = p[s, a] - v[a] * h
    _medoid(scratch, k, dist, p0)


@njit
def _block_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` for n <= 128 in NumPy's order: left to right below 8 terms, else eight
    partial sums combined as a tree."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        j = lo + i
        r0, r1, r2, r3 = r0 + a[j], r1 + a[j + 1], r2 + a[j + 2], r3 + a[j + 3]
        r4, r5, r6, r7 = r4 + a[j + 4], r5 + a[j + 5], r6 + a[j + 6], r7 + a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit
def _pairwise_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` added in NumPy's order (its pairwise summation), so NumPy's sum to the bit."""
    if n <= 128:
        return _block_sum(a, lo, n)
    return _tree_sum(a, lo, n)


@njit
def _tree_sum(a, lo, n):
    """:func:`_pairwise_sum` of a run longer than 128, which NumPy halves recursively (the first half a
    multiple of 8) down to blocks; here that tree is walked in post-order with explicit stacks, as numba's
    on-disk cache cannot hold a recursive function (and kept apart, so the common case stays inlined)."""
    los = np.empty(192, dtype=np.int64)  # pending nodes, ``ns < 0`` marking "add the last two sums"
    ns = np.empty(192, dtype=np.int64)
    vals = np.empty(64)
    los[0], ns[0] = lo, n
    top, nv = 1, 0
    while top > 0:
        top -= 1
        l, m = los[top], ns[top]
        if m < 0:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif m <= 128:
            vals[nv] = _block_sum(a, l, m)
            nv += 1
        else:
            h = m // 2
            h -= h % 8
            ns[top] = -1  # then add the two halves
            los[top + 1], ns[top + 1] = l + h, m - h  # the second half, summed second
            los[top + 2], ns[top + 2] = l, h  # the first half, summed first
            top += 3
    return vals[0]


@njit
def _medoid(x, K, dist, out):
    """The member of ``x[:K]`` (K >= 1, 3) with the least summed distance to the others, into ``out`` (3,).

    ``dist`` (>= K * K,) is scratch for the distance matrix (symmetric to the bit, so each distance is
    computed once). Each sum runs over all K members (itself included) in NumPy's order: the medoid slope
    is the slope of one pair, whose two positions carried back along it then coincide to rounding, so ties
    to the last bit are common and only NumPy's sums break them as NumPy does. The first of equal sums
    wins, and a NaN sum wins outright (as ``np.argmin``).
    """
    for i in range(K):
        a = x[i, 0] - x[i, 0]  # 0 but for an infinite or NaN member, whose sums are then NaN (as NumPy's)
        b = x[i, 1] - x[i, 1]
        c = x[i, 2] - x[i, 2]
        dist[i * K + i] = math.sqrt((a * a + c * c) + b * b)
        for j in range(i + 1, K):
            a = x[i, 0] - x[j, 0]
            b = x[i, 1] - x[j, 1]
            c = x[i, 2] - x[j, 2]
            d = math.sqrt((a * a + c * c) + b * b)  # the order of NumPy's einsum (two SIMD lanes)
            dist[i * K + j] = d
            dist[j * K + i] = d
    best = 0
    best_d = math.inf
    for i in range(K):
        d = _block_sum(dist, i * K, K) if K <= 128 else _tree_sum(dist, i * K, K)  # _pairwise_sum, inlined
        if math.isnan(d):
            best = i
            break
        if i == 0 or d < best_d:
            best = i
            best_d = d
    out[0], out[1], out[2] = x[best, 0], x[best, 1], x[best, 2]


@njit(error_model="numpy")
def robust_start(times, z, std, observed, use_observed, m, start_var, inflation, no_slope_var, max_gap, mean, cov):  # noqa: ANN001, ANN201, E501
    """Robust prior of B histories, written into ``mean`` (B, 3, order) and ``cov`` (B, order, order).

    ``times`` (B, N) and ``z`` (B, N, 3) with N >= 1; ``std`` (B,) the noise standard deviations;
    ``observed`` (B, N) booleans, read when ``use_observed``; ``m >= 1`` the samples of the line fit;
    ``start_var`` (order,) the squared START_STD (order 2 or 3); ``inflation`` and ``no_slope_var`` the
    line fit's error factor and the velocity variance of no slope (see
    :func:`~hybridtraj.estimators.robust.robust_initial_state`); ``max_gap`` ends the fitted samples at the
    first restart. ``mean`` and ``cov`` need not be zeroed.
    """
    B, N = times.shape
    order = start_var.shape[0]
    kmax = min(m, N)
    idx = np.empty(kmax, dtype=np.int64)
    t = np.empty(kmax)
    p = np.empty((kmax, 3))
    slopes = np.empty((max(kmax * (kmax - 1) // 2, 1), 3))
    dist = np.empty(max(kmax * (kmax - 1) // 2, kmax) ** 2)
    v = np.zeros(3)
    p0 = np.empty(3)
    for r in range(B):
        # the first kmax observed samples before a step longer than max_gap (the filter's first restart);
        # fewer where fewer are observed (an unobserved row's z is a placeholder, no position)
        n = 0
        for s in range(N):
            if n == kmax:
                break
            if use_observed and not observed[r, s]:
                continue
            if n > 0 and times[r, s] - times[r, idx[n - 1]] > max_gap:
                break
            idx[n] = s
            n += 1
        if n == 0:  # none observed (a filter's first sample must be): the first row, as the NumPy reference
            idx[0] = 0
            n = 1
        k = n
        for s in range(k):
            t[s] = times[r, idx[s]]
            for a in range(3):
                p[s, a] = z[r, idx[s], a]
        # the least-squares line's covariance over those times, per unit noise variance: its inverse
        # normal matrix [[S2, -S1], [-S1, S0]] / det, the offsets from the history's first time
        t0 = times[r, 0]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for s in range(k):
            h = t[s] - t0
            s0 += 1.0
            s1 += h
            s2 += h * h
        det = s0 * s2 - s1 * s1
        w = inflation * std[r] * std[r]
        vv = w * s0 / det if det > 0.0 else math.inf
        use_slope = k > 1 and vv <= no_slope_var
        for a in range(3):
            v[a] = 0.0
        # pairwise slopes, pairs (i, j > i) in the order of np.triu_indices
        if use_slope:
            npairs = k * (k - 1) // 2
            c = 0
            for i in range(k):
                for j in range(i + 1, k):
                    dt = t[j] - t[i]
                    if dt < 1e-12:  # np.maximum(dt, 1e-12): a NaN stays NaN
                        dt = 1e-12
                    for a in range(3):
                        slopes[c, a] = (p[j, a] - p[i, a]) / dt
                    c += 1
            _medoid(slopes, npairs, dist, v)
        if use_slope and k > 2:
            # the line must agree with most of its own samples (within the gate of the prior it gives):
            # two equal wrong samples among five (a stale fix repeated) make a medoid slope of hundreds of
            # m/s that no later sample can correct; such a start takes no slope instead
            _medoid_line(p, t, k, v, t0, p0, dist, slopes)
            c00 = std[r] * std[r] + start_var[0] + w * s2 / det
            c01 = -(w * s1 / det)
            c11 = start_var[1] + vv
            inside = 0
            for s in range(k):
                h = t[s] - t0
                e2 = 0.0
                for a in range(3):
                    e = p[s, a] - (p0[a] + v[a] * h)
                    e2 += e * e
                var = c00 + 2.0 * h * c01 + h * h * c11 + std[r] * std[r]
                if e2 <= SUPPORT_GATE * var:
                    inside += 1
            if 2 * inside <= k:
                use_slope = False
                for a in range(3):
                    v[a] = 0.0
        # the positions carried back to the history's first time along the medoid velocity
        for s in range(k):
            h = t[s] - t0
            for a in range(3):
                p[s, a] = p[s, a] - v[a] * h
        _medoid(p, k, dist, p0)
        for a in range(3):
            for d in range(order):
                mean[r, a, d] = 0.0
            mean[r, a, 0] = p0[a]
            mean[r, a, 1] = v[a]
        for d in range(order):
            for e in range(order):
                cov[r, d, e] = 0.0
        if use_slope:
            cov[r, 0, 0] = std[r] * std[r] + start_var[0] + w * s2 / det
            cov[r, 0, 1] = -(w * s1 / det)
            cov[r, 1, 0] = cov[r, 0, 1]
            cov[r, 1, 1] = start_var[1] + vv
        else:
            cov[r, 0, 0] = std[r] * std[r] + start_var[0] + no_slope_var * (s2 / s0)
            cov[r, 1, 1] = start_var[1] + no_slope_var
        for d in range(2, order):
            cov[r, d, d] = start_var[d]


@njit
def _sort(a):
    """Sort ``a`` in place (no NaN in it): insertion sort for the ~20 residuals of a short history."""
    n = a.shape[0]
    if n > 32:
        a.sort()
        return
    for i in range(1, n):
        x = a[i]
        j = i - 1
        while j >= 0 and a[j] > x:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x


@njit(error_model="numpy")
def _cubic_residual(times, positions, r, i0, i1, i2, i3, ik, w, nb):
    """Squared distance of sample ``ik`` of history ``r`` from the cubic through its samples i0 < i1 < i2 < i3
    (Lagrange weights from the timestamps into ``w``), and that cubic's gain 1 + sum w^2."""
    nb[0], nb[1], nb[2], nb[3] = times[r, i0], times[r, i1], times[r, i2], times[r, i3]
    tk = times[r, ik]
    for j in range(4):
        w[j] = 1.0
        for q in range(4):
            if q != j:
                w[j] *= (tk - nb[q]) / (nb[j] - nb[q])
    gain = 1.0 + (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3])
    e2 = 0.0
    for a in range(3):
        pred = w[0] * positions[r, i0, a] + w[1] * positions[r, i1, a] + w[2] * positions[r, i2, a]
        pred = pred + w[3] * positions[r, i3, a]
        e = positions[r, ik, a] - pred
        e2 += e * e
    return e2, gain


@njit
def _kept(k, skip, skip2):
    """The index in the history of its k-th sample kept when samples ``skip`` < ``skip2`` are left out (-1:
    none)."""
    if 0 <= skip <= k:
        k += 1
    if 0 <= skip2 <= k:
        k += 1
    return k


@njit(error_model="numpy")
def _residuals(times, positions, r, skip, s2, w, nb):
    """Squared residuals over their gains of history ``r`` without its sample ``skip`` (-1: none) into
    ``s2[:M]`` (M = the samples kept less four, in order); returns whether one is NaN and the index (in
    ``s2``) of the first largest."""
    N = times.shape[1] - (1 if skip >= 0 else 0)
    has_nan = False
    top = 0
    for c in range(2, N - 2):
        # the kept samples c - 2 .. c + 2
        i0 = _kept(c - 2, skip, -1)
        i1 = _kept(c - 1, skip, -1)
        ik = _kept(c, skip, -1)
        i2 = _kept(c + 1, skip, -1)
        i3 = _kept(c + 2, skip, -1)
        e2, gain = _cubic_residual(times, positions, r, i0, i1, i2, i3, ik, w, nb)
        s = e2 / gain
        s2[c - 2] = s
        if math.isnan(s):
            has_nan = True
        elif s > s2[top]:
            top = c - 2
    return has_nan, top


@njit
def _median(s2, M):
    """The median of ``s2[:M]``, which it sorts."""
    a = s2[:M]
    _sort(a)
    h = M // 2
    return a[h] if M % 2 == 1 else (a[h - 1] + a[h]) / 2.0


@njit(error_model="numpy")
def _outlier_residual(times, positions, r, j, skip, w, nb):
    """Squared distance of sample ``j`` of history ``r`` from the cubic through its four nearest others but
    ``skip`` (-1: none; the two before and after it, or the first or last four), and that cubic's gain
    1 + sum w^2."""
    n = times.shape[1] - (1 if skip >= 0 else 0)
    jk = j - (1 if 0 <= skip < j else 0)  # j among the samples kept
    lo = min(max(jk - 2, 0), n - 5)
    # the five kept samples lo .. lo + 4 less j
    i0 = _kept(lo + (1 if jk <= lo else 0), skip, -1)
    i1 = _kept(lo + 1 + (1 if jk <= lo + 1 else 0), skip, -1)
    i2 = _kept(lo + 2 + (1 if jk <= lo + 2 else 0), skip, -1)
    i3 = _kept(lo + 3 + (1 if jk <= lo + 3 else 0), skip, -1)
    return _cubic_residual(times, positions, r, i0, i1, i2, i3, j, w, nb)


@njit(error_model="numpy")
def noise_level(
    times, positions, floor, median_chi2, gate, min_outlier2, ratio, ratio_six, ratio_pair, pair_min, pair_max, out
):  # noqa: ANN001, ANN201
    """Noise standard deviation of B tracks, ``times`` (B, N >= 5), ``positions`` (B, N, 3), into ``out`` (B,).

    Each interior sample against the cubic through its four neighbours (Lagrange weights from the
    timestamps), the squared residual over its gain 1 + sum w^2, the median of those over ``median_chi2``,
    its square root, at least ``floor`` (NaN when the median or the floor is NaN, as ``np.maximum``).
    With ``gate`` > 0 and N >= 6, one sample may be left out
    (:func:`~hybridtraj.estimators.noise.estimate_noise_std`): of the candidates (the sample of the largest
    residual, then the first two and the last two), the one whose leaving out gives the smallest median, if
    the median without it is below the full one over ``ratio`` (``ratio_six`` for N = 6) and its squared
    distance from the cubic through its four nearest others exceeds both ``gate`` times that level
    (floored) times the cubic's gain and ``min_outlier2``. Then, with ``gate`` > 0 and ``pair_min`` <= N <=
    ``pair_max``, a pair of samples may be left out likewise (:func:`_leave_pair_out`, ``ratio_pair``).
    """
    B, N = times.shape
    M = N - 4
    s2 = np.empty(M)
    nb = np.empty(4)
    w = np.empty(4)
    cand = np.empty(5, dtype=np.int64)
    floor2 = floor * floor
    for r in range(B):
        has_nan, top = _residuals(times, positions, r, -1, s2, w, nb)
        if has_nan:
            out[r] = math.nan
            continue
        med = _median(s2, M)
        if gate > 0.0 and N >= 6:
            lift = ratio_six if N == 6 else ratio
            cand[0], cand[1], cand[2], cand[3], cand[4] = top + 2, 0, 1, N - 2, N - 1
            best = math.inf
            drop = -1
            for q in range(5):
                _, _ = _residuals(times, positions, r, cand[q], s2, w, nb)
                m = _median(s2, M - 1)
                if m < best:
                    best = m
                    drop = cand[q]
            if drop >= 0:
                e2, gain = _outlier_residual(times, positions, r, drop, -1, w, nb)
                level = best / median_chi2
                if level < floor2:
                    level = floor2
                if med > lift * best and e2 > gate * level * gain and e2 > min_outlier2:
                    med = best
        if gate > 0.0 and pair_min <= N <= pair_max and not math.isnan(med):
            med = _leave_pair_out(
                times, positions, r, med, floor2, median_chi2, gate, min_outlier2, ratio_pair, s2, w, nb
            )
        sd = math.sqrt(med / median_chi2)
        if math.isnan(sd) or math.isnan(floor):
            out[r] = math.nan
        else:
            out[r] = sd if sd >= floor else floor


@njit(error_model="numpy")
def _leave_pair_out(times, positions, r, med, floor2, median_chi2, gate, min_outlier2, ratio, s2, w, nb):
    """``med``, or the smallest median of history ``r`` without a pair of its samples both of which are
    outliers against the rest (the single sample's test, each against the cubic through its four nearest
    samples but the other) and whose leaving out gives a median below ``med`` over ``ratio``; the first such
    pair in lexicographic order where the medians tie.

    A pair's residuals stop as soon as M // 2 + 1 of them are at least ``med`` over ``ratio`` or the best
    median so far: its median cannot pass then (the result is the same as without stopping)."""
    N = times.shape[1]
    M = N - 6
    enough = M // 2 + 1
    out = med
    for i in range(N):
        for j in range(i + 1, N):
            has_nan = False
            large = 0
            for c in range(2, N - 4):
                e2, gain = _cubic_residual(
                    times,
                    positions,
                    r,
                    _kept(c - 2, i, j),
                    _kept(c - 1, i, j),
                    _kept(c + 1, i, j),
                    _kept(c + 2, i, j),
                    _kept(c, i, j),
                    w,
                    nb,
                )
                s = e2 / gain
                s2[c - 2] = s
                if math.isnan(s):
                    has_nan = True
                elif ratio * s >= med or s >= out:
                    large += 1
                    if large >= enough:
                        break
            if has_nan or large >= enough:
                continue
            m = _median(s2, M)
            if not (med > ratio * m and m < out):
                continue
            level = m / median_chi2
            if level < floor2:
                level = floor2
            e2, gain = _outlier_residual(times, positions, r, i, j, w, nb)
            if not (e2 > gate * level * gain and e2 > min_outlier2):
                continue
            e2, gain = _outlier_residual(times, positions, r, j, i, w, nb)
            if e2 > gate * level * gain and e2 > min_outlier2:
                out = m
    return out
