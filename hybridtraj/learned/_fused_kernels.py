"""The compiled kernels of :class:`~hybridtraj.learned.fused.FusedForecaster`: the shipped forecaster's front
end, network, constant-velocity fallback and blend in one pass per batch (the steps are listed in
:mod:`hybridtraj.learned.fused`; :func:`_front` runs steps 1-3 for one history, :func:`_batch` the GRU of step
4 for blocks of histories, :func:`_back` the rest of 4 and 5 for one history).

The front end's constants are frozen into the compiled code (the cache is keyed on the whole package's
source, :mod:`hybridtraj._jit`). Nothing here checks its arguments: the class does, and hands the kernel
arrays of the shapes it reads (compiled code checks no bounds).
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
from ..estimators.noise import _MEDIAN_CHI2_3
from ..estimators.robust import _NO_SLOPE_VAR, START_SAMPLES, START_SLOPE_INFLATION, START_STD
from ..guard import ENVELOPE_STEPS
from ._guard_kernels import _guard, _sustained
from .features import HISTORY_STEPS, MIN_HEADING_SPEED, STEP
from .forecaster import MIN_SPAN
from .numpy_rnn import TILE, _forward, _forward_tiled

# the front end's constants, frozen into the kernel (the cache is keyed on the whole package's source)
_BANK = np.asarray(BANK_LOG10[3], dtype=np.float64)  # log10 of the bank's densities
_START_STD = tuple(float(s) for s in START_STD)
_START_M = int(START_SAMPLES)
_MAX_REJ = int(DEFAULT_MAX_REJECTIONS)
_PV0 = float(DEFAULT_INIT_STD[0]) ** 2
_PA0 = float(DEFAULT_INIT_STD[1]) ** 2
_MIN_HEADING_SPEED = float(MIN_HEADING_SPEED)
_MIN_SPAN = float(MIN_SPAN)


@njit(error_model="numpy")
def _unpack(row, mean, cov):
    """A stored filter row (9 means, 9 covariance entries) into mean (3, 3) and cov (3, 3)."""
    for a in range(3):
        for i in range(3):
            mean[a, i] = row[3 * a + i]
            cov[a, i] = row[9 + 3 * a + i]


#: Length of the context a history's front end hands to its back end (:func:`_front`, :func:`_back`).
_CTX = 38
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
    sustained acceleration over the grid's last second (:func:`~hybridtraj.guard.sustained_acceleration`). ``fe`` =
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
    noise_level(t, z, floor, _MEDIAN_CHI2_3, std1)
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
    ctx[37] = _sustained(mean, G - ENVELOPE_STEPS)


@njit(error_model="numpy")
def _back(ctx, fut, y, lv, out_scale, var_scale, residual, w_cv, heading, anchor, out_pos, out_vel, out_cov):
    """The forecast of one history from its context (:func:`_front`) and the network's outputs y (K, 3)
    and log-variances lv (K, V), at the times fut (H,): positions, velocities (H, 3) and covariances
    (H, 3, 3), the network's forecast blended with constant velocity (``w_cv`` its variance weights);
    with ``anchor`` the network's mean and the mixture's second moment about it."""
    KH = y.shape[0]
    Hf = fut.shape[0]
    t_last0, tl, hc, hs, q = ctx[0], ctx[1], ctx[12], ctx[13], ctx[14]
    settling = ctx[33] < _MIN_SPAN - 1e-9 or ctx[36] > 0.0  # too little since a restart, or a jump, for the network
    p_off = ctx[2:5]
    v0 = ctx[5:8]
    origin = ctx[8:11]
    # ---- 4. the network's velocities integrated
    # the grid channels at tau = 0, 0.1, ..., 1: displacement (3), velocity (3), variance (2)
    fp = np.empty((KH + 1, 8))
    for a in range(3):
        fp[0, a] = 0.0
        fp[0, 3 + a] = v0[a]
    fp[0, 6] = ctx[11]
    fp[0, 7] = ctx[11]
    dv = np.empty(3)
    for k in range(KH):
        for a in range(3):
            dv[a] = out_scale * np.float64(y[k, a])
        if heading:  # the network's velocities (or residuals) back from the heading frame
            r0, r1 = dv[0], dv[1]
            dv[0] = hc * r0 - hs * r1
            dv[1] = hs * r0 + hc * r1
        for a in range(3):
            v = dv[a]
            if residual:
                v = v0[a] + v
            fp[k + 1, 3 + a] = v
            fp[k + 1, a] = fp[k, a] + 0.5 * STEP * (fp[k, 3 + a] + v)
        floor = ctx[11] + ctx[34] * (STEP * float(k + 1)) ** 2  # noisier than the training: LearnedForecaster
        for c in range(2):
            fp[k + 1, 6 + c] = math.exp(np.float64(lv[k, c])) * var_scale
            if ctx[35] > 0.0:
                fp[k + 1, 6 + c] = max(fp[k + 1, 6 + c], floor)
    tg = np.empty(KH + 1)
    for k in range(KH + 1):
        tg[k] = STEP * float(k)
    end = tg[KH]
    # ---- 5. constant velocity from the filtered last sample, and the blend
    ml = np.empty((3, 3))
    Pl = np.empty((3, 3))
    _unpack(ctx[15:33], ml, Pl)
    w0, w1, w2, w3 = w_cv[0], w_cv[1], w_cv[2], w_cv[3]
    both = np.empty(8)
    for h in range(Hf):
        tau = fut[h] - t_last0 - tl
        xq = min(tau, end)
        jj = 0
        while jj < KH - 1 and tg[jj + 1] <= xq:  # np.searchsorted(..., side="right") - 1, clipped
            jj += 1
        for c in range(8):
            if xq == tg[KH]:
                both[c] = fp[KH, c]
            else:
                slope = (fp[jj + 1, c] - fp[jj, c]) / (tg[jj + 1] - tg[jj])
                both[c] = slope * (xq - tg[jj]) + fp[jj, c]
        if tau > end:
            for a in range(3):
                both[a] = both[a] + (tau - end) * fp[KH, 3 + a]
            ratio = (max(tau, end) / end) ** 3
            both[6] = both[6] * ratio
            both[7] = both[7] * ratio
        ca_ = np.zeros((3, 3))
        ca_[0, 0] = both[6]
        ca_[1, 1] = both[6]
        ca_[2, 2] = both[7]
        # cv (KinematicForecaster.forecast_parts): the filtered state's time is the last sample's
        tc = fut[h] - t_last0 - tl
        state = Pl[0, 0] + tc * Pl[1, 0] + (Pl[0, 1] + tc * Pl[1, 1]) * tc
        jerk = q * tc**5 / 20.0
        a_unc = Pl[2, 2] * tc**4 / 4.0
        iso = max(w0 * state + w1 * jerk + w3 * a_unc, 1e-12)
        pb = np.empty(3)
        vb = np.empty(3)
        u = np.empty(3)
        pa = np.empty(3)
        for a in range(3):
            pb[a] = ml[a, 0] + ml[a, 1] * tc
            vb[a] = ml[a, 1]
            u[a] = 0.5 * ml[a, 2] * tc**2
            pa[a] = both[a] + origin[a]
        cb = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                cb[a, b] = (iso if a == b else 0.0) + w2 * u[a] * u[b]
        if settling:  # LearnedForecaster's restart fallback: the network's forecast is cv's
            for a in range(3):
                pa[a] = pb[a]
                both[3 + a] = vb[a]
                for b in range(3):
                    ca_[a, b] = cb[a, b]
        ta = ca_[0, 0] + ca_[1, 1] + ca_[2, 2]
        tb = cb[0, 0] + cb[1, 1] + cb[2, 2]
        w = tb / (ta + tb) if ta + tb > 0.0 else 0.5  # as BlendedForecaster
        if anchor:  # BlendedForecaster(anchor=True): the network's mean, the mixture's moment about it
            for a in range(3):
                out_pos[h, a] = pa[a] + p_off[a]
                out_vel[h, a] = both[3 + a]
            for a in range(3):
                da = pa[a] - pb[a]
                for b in range(3):
                    out_cov[h, a, b] = w * ca_[a, b] + (1 - w) * (cb[a, b] + da * (pa[b] - pb[b]))
            continue
        for a in range(3):
            out_pos[h, a] = w * pa[a] + (1 - w) * pb[a] + p_off[a]
            out_vel[h, a] = w * both[3 + a] + (1 - w) * vb[a]
        for a in range(3):
            da = pa[a] - pb[a]
            for b in range(3):
                db = pa[b] - pb[b]
                out_cov[h, a, b] = w * ca_[a, b] + (1 - w) * cb[a, b] + w * (1 - w) * da * db


#: Entries of the context (:func:`_front`) that change sign in the mirror y -> -y: the y of the frame's
#: offset, of the filtered velocity and position, the heading's sine and the y means of the filter's row.
_CTX_ODD = (3, 6, 9, 13, 18, 19, 20)


@njit(error_model="numpy")
def _mirror_back(pos, vel, cov):
    """A forecast of the mirrored history (H, 3), (H, 3), (H, 3, 3) mirrored back, in place."""
    for h in range(pos.shape[0]):
        pos[h, 1] = -pos[h, 1]
        vel[h, 1] = -vel[h, 1]
        for a in range(3):
            if a != 1:
                cov[h, a, 1] = -cov[h, a, 1]
                cov[h, 1, a] = -cov[h, 1, a]


@njit(error_model="numpy")
def _average(pos, vel, cov, pos_m, vel_m, cov_m):
    """The equal-weight mixture of two forecasts, into the first
    (:class:`~hybridtraj.blend.MirrorAveragedForecaster`): the mean, and the mean covariance plus the
    spread of the two about the mean."""
    for h in range(pos.shape[0]):
        m = np.empty(3)
        da = np.empty(3)
        db = np.empty(3)
        for a in range(3):
            m[a] = (pos[h, a] + pos_m[h, a]) / 2.0
            da[a] = pos[h, a] - m[a]
            db[a] = pos_m[h, a] - m[a]
        for a in range(3):
            for b in range(3):
                spread = (da[a] * da[b] + db[a] * db[b]) / 2.0
                cov[h, a, b] = (cov[h, a, b] + cov_m[h, a, b]) / 2.0 + spread
            pos[h, a] = m[a]
            vel[h, a] = (vel[h, a] + vel_m[h, a]) / 2.0


@njit(error_model="numpy")
def _batch(t, p, fut, fe, kind, net, KH, nm, nmat, ns, white, osc, vsc, wts, modes, alone, pos, vel, cov):
    """B histories, t (B, N), p (B, N, 3), at the times fut (B, H), into pos, vel (B, H, 3) and cov
    (B, H, 3, 3): each history's front end (:func:`_front`), the network (one history alone, with its
    mirror image if asked: :func:`~hybridtraj.learned.numpy_rnn._forward`; more: blocks of ``TILE`` in lockstep,
    :func:`~hybridtraj.learned.numpy_rnn._forward_tiled`) and its back end (:func:`_back`). ``net`` is the
    packed GRU (:class:`~hybridtraj.learned.numpy_rnn.NumpyGRUNet`), ``KH`` its horizon. With ``mirror``
    each history's mirror image runs beside it through the network (two rows per history) and the back
    end, and the two forecasts are averaged (:class:`~hybridtraj.blend.MirrorAveragedForecaster`).
    ``wts`` = the cv forecast's variance weights (4), the coordinated turn's (4) and the envelope's low and high
    (:class:`~hybridtraj.guard.EnvelopeGuard`); ``modes`` = (residual on cv, heading frame, mirror, anchor,
    guard: widen the covariance to cover the coordinated turn beyond the envelope, after the mirror's average);
    ``alone``: the call forecasts one history (not a
    slice of a batch), whose network runs the matrix-vector kernel; decided by the caller, so that a batch
    slice of one row gives the numbers it gives on one core. (The flags travel as one tuple: numba 0.68's
    dispatcher keeps ~400 bytes per call of a function of exactly 20 arguments until the garbage collector
    runs; this one has 19.)"""
    residual, heading, mirror, anchor, guard = modes
    w_cv = wts[:4]
    w_ct = wts[4:8]
    B = t.shape[0]
    G = HISTORY_STEPS
    F = net[0].shape[0]
    V = net[11].shape[1]
    R = 2 if mirror else 1
    Hf = fut.shape[1]
    pos_m = np.empty((Hf, 3))
    vel_m = np.empty((Hf, 3))
    cov_m = np.empty((Hf, 3, 3))
    ctx_m = np.empty(_CTX)
    ml = np.empty((3, 3))
    Pl = np.empty((3, 3))
    taus = np.empty(Hf)
    no_mirror = np.empty((G, F), dtype=np.float32)
    for b0 in range(0, B, TILE):
        nb = min(TILE, B - b0)
        xn = np.zeros((R * nb, G, F), dtype=np.float32)
        ctx = np.empty((nb, _CTX))
        for b in range(nb):
            xm = xn[R * b + 1] if mirror else no_mirror
            _front(t[b0 + b], p[b0 + b], fe, kind, nm, nmat, ns, white, heading, xn[R * b], ctx[b], mirror, xm)
        y = np.empty((R * nb, KH, 3), dtype=np.float32)
        lv = np.empty((R * nb, KH, V), dtype=np.float32)
        if alone:  # one history, or one and its mirror image: the matrix-vector kernel, row by row
            _forward(xn, *net, y, lv)
        else:
            _forward_tiled(xn, *net, y, lv)
        for b in range(nb):
            r = b0 + b
            _back(
                ctx[b], fut[r], y[R * b], lv[R * b], osc, vsc, residual, w_cv, heading, anchor, pos[r], vel[r], cov[r]
            )
            if mirror:
                for i in range(ctx_m.shape[0]):  # (not ctx_m[:] = ctx[b]: see _front)
                    ctx_m[i] = ctx[b, i]
                for i in _CTX_ODD:
                    ctx_m[i] = -ctx_m[i]
                _back(
                    ctx_m,
                    fut[r],
                    y[2 * b + 1],
                    lv[2 * b + 1],
                    osc,
                    vsc,
                    residual,
                    w_cv,
                    heading,
                    anchor,
                    pos_m,
                    vel_m,
                    cov_m,
                )
                _mirror_back(pos_m, vel_m, cov_m)
                _average(pos[r], vel[r], cov[r], pos_m, vel_m, cov_m)
            if guard:
                _unpack(ctx[b, 15:33], ml, Pl)
                for h in range(Hf):
                    taus[h] = fut[r, h] - ctx[b, 0] - ctx[b, 1]
                _guard(ctx[b, 37], ml, Pl, ctx[b, 14], taus, ctx[b, 2:5], w_ct, wts[8], wts[9], pos[r], cov[r])
