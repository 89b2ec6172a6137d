"""The front end of the fused pass (:mod:`hybridtraj.learned._fused_kernels`): for one history, the noise
level, the robust start, the density bank, the filter over the samples merged with the network's grid, the
smoother, the network's normalised inputs and the context the back end reads (steps 1-3 of
:mod:`hybridtraj.learned.fused`).

The front end's constants are frozen into the compiled code (the cache is keyed on the whole package's
source, :mod:`hybridtraj._jit`). Nothing here checks its arguments (see :mod:`hybridtraj.learned._fused_kernels`).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..estimators._ca_kernels import filter_track, smooth_track
from ..estimators._start_kernels import noise_level, robust_start
from ..estimators.density import BANK_LOG10
from ..estimators.frontend import COINCIDE
from ..estimators.kalman import DEFAULT_INIT_STD, DEFAULT_MAX_REJECTIONS
from ..estimators.noise import (
    _MEDIAN_CHI2_3,
    LEAVE_OUT_RATIO,
    LEAVE_OUT_RATIO_SIX,
    LEAVE_PAIR_RATIO,
    PAIR_MAX_SAMPLES,
    PAIR_MIN_SAMPLES,
)
from ..estimators.robust import _NO_SLOPE_VAR, START_SAMPLES, START_SLOPE_INFLATION, START_STD
from ..guard import ENVELOPE_STEPS
from ._guard_kernels import _sustained
from .features import HISTORY_STEPS, MIN_HEADING_SPEED, STEP

_BANK = np.asarray(BANK_LOG10[3], dtype=np.float64)  # log10 of the bank's densities
_START_STD = tuple(float(s) for s in START_STD)
_START_M = int(START_SAMPLES)
_MAX_REJ = int(DEFAULT_MAX_REJECTIONS)
_PV0 = float(DEFAULT_INIT_STD[0]) ** 2
_PA0 = float(DEFAULT_INIT_STD[1]) ** 2
_MIN_HEADING_SPEED = float(MIN_HEADING_SPEED)


@njit(error_model="numpy")
def _unpack(row, mean, cov):
    """A stored filter row (9 means, 9 covariance entries) into mean (3, 3) and cov (3, 3)."""
    for a in range(3):
        for i in range(3):
            mean[a, i] = row[3 * a + i]
            cov[a, i] = row[9 + 3 * a + i]


#: Length of the context a history's front end hands to its back end (:func:`_front`, :func:`_back`).
_CTX = 39
#: Seconds within which a grid point is the sample before it (:func:`_front`'s merge), as in
#: ``KalmanFrontEnd.smooth_at``: far below any sampling step, far above the rounding of times relative to the
#: last sample (~1e-16 s for times of seconds; times of 10^9 s, epoch stamps, round to ~1e-7 s and then keep a
#: row per grid point).
_COINCIDE = COINCIDE


@njit(error_model="numpy")
def _normalise(x, norm_mean, norm_mat, norm_scale, white, xn):
    """The network's normalised inputs xn (G, F) of the features x (G, F)."""
    G, F = x.shape
    for k in range(G):
        if white:
            for f in range(F):
                s = np.float32(0.0)
                for e in range(F):
                    s += (np.float32(x[k, e]) - norm_mean[e]) * norm_mat[e, f]
                xn[k, f] = s
        else:
            for f in range(F):
                xn[k, f] = np.float32(x[k, f]) / norm_scale


@njit(error_model="numpy")
def _front(t_in, p_in, fe, kind, norm_mean, norm_mat, norm_scale, white, heading, xn, ctx, mirror, xn_m):
    """The front end of one history, times (N,) and positions (N, 3): writes the network's normalised
    inputs xn (G, F) and the context ``_back`` needs, ctx (_CTX,): the last sample's time, the time of the
    last sample in its own frame, the offset of that frame (3), the filtered velocity (3) and position (3)
    at the last grid point, its position variance, the heading's cosine and sine, the process density, the
    filter's packed row at the last sample (18), the seconds since the last (re)start, the velocity's
    variance at the last grid point, 1 where the noise estimate is above the model's training range (0
    otherwise), 1 where a sample accepted by force (a jump) lies within the grid (0 otherwise) and the
    sustained acceleration and speed over the grid's last second (:func:`~hybridtraj.guard.sustained_acceleration`,
    :func:`~hybridtraj.guard.sustained_speed`). ``fe`` =
    (noise floor, gate, gated, squared min outlier, max gap, responsiveness, the highest noise level of the
    training windows); ``kind`` the index of the feature kind in FEATURE_KINDS. With ``mirror``, also the
    inputs of the history mirrored in the plane y = 0, xn_m (G, F): the same features with their y components
    negated, in either frame (the front end is odd in y, and the mirror's heading is the heading mirrored),
    normalised."""
    floor, gate, gated, mo2, max_gap, resp = fe[0], fe[1], fe[2] > 0.0, fe[3], fe[4], fe[5]
    N = t_in.shape[0]
    G = HISTORY_STEPS
    # the frame of the last sample, as LearnedForecaster.predict (in the Predictor's frame: a no-op)
    t_last0 = t_in[N - 1]
    t = np.empty((1, N))
    z = np.empty((1, N, 3))
    for k in range(N):
        t[0, k] = t_in[k] - t_last0
        for a in range(3):
            z[0, k, a] = p_in[k, a] - p_in[N - 1, a]
    p_off = p_in[N - 1]
    # ---- 1. noise, robust start, density bank
    std1 = np.empty(1)
    noise_level(
        t,
        z,
        floor,
        _MEDIAN_CHI2_3,
        gate if gated else -1.0,
        mo2,
        LEAVE_OUT_RATIO,
        LEAVE_OUT_RATIO_SIX,
        LEAVE_PAIR_RATIO,
        np.int64(PAIR_MIN_SAMPLES),  # int64 as from Python, not a literal: one compilation of the kernel
        np.int64(PAIR_MAX_SAMPLES),
        std1,
    )
    std = std1[0]
    rv = std * std
    m0 = np.empty((1, 3, 3))
    c0 = np.empty((1, 3, 3))
    start_var = np.empty(3)
    for d in range(3):
        start_var[d] = _START_STD[d] ** 2
    if gated:  # the robust start exists to gate outliers among the first samples (KalmanFrontEnd._filter)
        robust_start(
            t, z, std1, np.ones((1, N), dtype=np.bool_), np.bool_(False), np.int64(_START_M), start_var,
            START_SLOPE_INFLATION, _NO_SLOPE_VAR, max_gap, m0, c0,
        )  # fmt: skip
    obs = np.ones(N, dtype=np.bool_)
    res = np.zeros(N, dtype=np.bool_)
    res[0] = True
    start = 0  # the last (re)start: the network needs MIN_SPAN of samples since (LearnedForecaster)
    for k in range(1, N):
        res[k] = t[0, k] - t[0, k - 1] > max_gap
        if res[k]:
            start = k
    empty = np.empty((0, 18))
    no_acc = np.empty(0, dtype=np.int8)
    # typed, not literal: filter_track is compiled once for this kernel and ca_filter (a literal argument
    # would compile it again for each value)
    max_rej = np.int64(_MAX_REJ)
    no_store = np.bool_(False)
    K = _BANK.shape[0]
    ll = np.empty(K)
    for i in range(K):
        qi = 1.0 * 10.0 ** _BANK[i]
        ll[i] = filter_track(
            t[0], z[0], obs, res, qi, rv, gate, gated, max_rej, mo2, _PV0, _PA0, gated, gated, m0[0], c0[0],
            no_store, empty, empty, no_acc,
        )  # fmt: skip
    best = 0
    for i in range(1, K):
        if ll[i] > ll[best]:
            best = i
    best = min(max(best, 1), K - 2)
    lm, l0, lp = ll[best - 1], ll[best], ll[best + 1]
    curv = lm - 2.0 * l0 + lp
    shift = 0.5 * (lm - lp) / curv if curv < 0 else 0.0  # no vertex: the inner point (see density.parabola_vertex)
    log_q = _BANK[best] + min(max(shift, -1.0), 1.0)
    q = 10.0 ** min(max(log_q, _BANK[0]), _BANK[K - 1]) * resp
    # ---- 2. the filter over the samples merged with the grid, and the smoother
    tl = t[0, N - 1]
    grid = np.empty(G)
    for k in range(G):
        grid[k] = tl - STEP * float(G - 1 - k)
    # A stable merge (a sample before a grid point at the same time), where a grid point within
    # _COINCIDE of the sample before it is that sample's row, not a row of its own: a zero step adds
    # nothing to filter or smoother (the smoothed state is continuous in time), and on the protocol's
    # grid, where every sample sits on a grid point, this halves the rows.
    mt = np.empty(N + G)
    mz = np.zeros((N + G, 3))
    mobs = np.zeros(N + G, dtype=np.bool_)
    gmap = np.empty(G, dtype=np.int64)  # the merged row of each grid point
    i = 0
    M = 0
    for j in range(G + 1):
        gj = max(grid[j], t[0, 0]) if j < G else math.inf
        while i < N and t[0, i] <= gj + _COINCIDE:
            mt[M] = t[0, i]
            mobs[M] = True
            for a in range(3):
                mz[M, a] = z[0, i, a]
            i += 1
            M += 1
        if j == G:
            break
        if M > 0 and mobs[M - 1] and abs(mt[M - 1] - gj) <= _COINCIDE:
            gmap[j] = M - 1
        else:
            mt[M] = gj
            gmap[j] = M
            M += 1
    mt = mt[:M]
    mz = mz[:M]
    mobs = mobs[:M]
    mdt = np.zeros(M)
    mres = np.zeros(M, dtype=np.bool_)
    mres[0] = True
    prev = -math.inf
    for r in range(M):
        if r > 0:
            mdt[r] = mt[r] - mt[r - 1]
            mres[r] = mobs[r] and (mt[r] - prev > max_gap)
        if mobs[r]:
            prev = max(prev, mt[r])
    sf = np.empty((M, 18))
    sp = np.empty((M, 18))
    acc = np.zeros(M, dtype=np.int8)
    filter_track(
        mt, mz, mobs, mres, 1.0 * q, rv, gate, gated, np.int64(_MAX_REJ), mo2, _PV0, _PA0, gated, gated, m0[0], c0[0],
        np.bool_(True), sf, sp, acc,
    )  # fmt: skip
    xf = np.empty((M, 3, 3))
    Pf = np.empty((M, 3, 3))
    xp = np.empty((M, 3, 3))
    Pp = np.empty((M, 3, 3))
    for r in range(M):
        _unpack(sf[r], xf[r], Pf[r])
        _unpack(sp[r], xp[r], Pp[r])
    xs = np.empty((M, 3, 3))
    Ps = np.empty((M, 3, 3))
    brk = mres.copy()  # the smoother starts over at a restart and at a forced acceptance (FilterResult.breaks)
    for r in range(M):
        if acc[r] == 2:
            brk[r] = True
    smooth_track(xf, Pf, xp, Pp, mdt, brk, xs, Ps)
    mean = np.empty((G, 3, 3))
    gcov = np.empty((G, 3, 3))
    for g in range(G):  # element by element: an array assigned to a slice costs seconds of compilation
        for i in range(3):
            for j in range(3):
                mean[g, i, j] = xs[gmap[g], i, j]
                gcov[g, i, j] = Ps[gmap[g], i, j]
    last = -1
    for r in range(M):
        if mobs[r]:
            last = r
    first = mean[0].copy()  # the state at the first sample (the grid is clipped to it)
    for k in range(G):  # grid points before the first sample: that state carried back by the model
        if grid[k] < t[0, 0]:
            h = grid[k] - t[0, 0]
            f01, f02, f12 = h, h**2 / 2.0, h
            for a in range(3):
                s0, s1, s2 = first[a, 0], first[a, 1], first[a, 2]
                mean[k, a, 0] = s0 + f01 * s1 + f02 * s2
                mean[k, a, 1] = s1 + f12 * s2
                mean[k, a, 2] = s2
    # ---- 3. the network's inputs
    F = xn.shape[1]
    x = np.zeros((G, F))
    for k in range(G):
        for a in range(3):
            rel = mean[k, a, 0] - mean[G - 1, a, 0]
            if kind == 0:  # vel
                x[k, a] = mean[k, a, 1]
            elif kind == 1:  # pos
                x[k, a] = rel
            else:  # vel+acc(+levels)
                x[k, a] = mean[k, a, 1]
                x[k, 3 + a] = mean[k, a, 2]
                x[k, 6 + a] = rel
        if kind == 3:
            x[k, 9] = math.log10(std)
            x[k, 10] = math.log10(q)
    # the heading frame (features.heading / rotate_features): yaw of the last filtered velocity
    hc, hs = 1.0, 0.0
    triples = 1 if kind < 2 else 3
    if heading:
        speed = math.hypot(mean[G - 1, 0, 1], mean[G - 1, 1, 1])
        if speed >= _MIN_HEADING_SPEED:
            hc, hs = mean[G - 1, 0, 1] / speed, mean[G - 1, 1, 1] / speed
        for k in range(G):
            for j in range(triples):
                xa, ya = x[k, 3 * j], x[k, 3 * j + 1]
                x[k, 3 * j] = hc * xa + hs * ya
                x[k, 3 * j + 1] = hc * ya - hs * xa
    _normalise(x, norm_mean, norm_mat, norm_scale, white, xn)
    if mirror:
        for k in range(G):
            for j in range(triples):
                x[k, 3 * j + 1] = -x[k, 3 * j + 1]
        _normalise(x, norm_mean, norm_mat, norm_scale, white, xn_m)
    ctx[0] = t_last0
    ctx[1] = t[0, N - 1]
    for a in range(3):
        ctx[2 + a] = p_off[a]
        ctx[5 + a] = mean[G - 1, a, 1]
        ctx[8 + a] = mean[G - 1, a, 0]
    ctx[11] = gcov[G - 1, 0, 0]
    ctx[12] = hc
    ctx[13] = hs
    ctx[14] = q
    for c in range(18):
        ctx[15 + c] = sf[last, c]
    ctx[33] = t[0, N - 1] - t[0, start]
    ctx[34] = gcov[G - 1, 1, 1]
    ctx[35] = 1.0 if std > fe[6] else 0.0
    jumped = False  # LearnedForecaster: a forced acceptance within the network's grid falls back to cv
    for r in range(M):
        if mobs[r] and acc[r] == 2 and mt[r] > grid[0] + _COINCIDE:
            jumped = True
    ctx[36] = 1.0 if jumped else 0.0
    ctx[37] = _sustained(mean, G - ENVELOPE_STEPS, 2)
    ctx[38] = _sustained(mean, G - ENVELOPE_STEPS, 1)
