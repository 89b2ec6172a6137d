"""The compiled kernels of :class:`~hybridtraj.learned.fused.FusedForecaster`: the shipped forecaster's front
end, network, constant-velocity fallback and blend in one pass per batch (the steps are listed in
:mod:`hybridtraj.learned.fused`; :func:`~hybridtraj.learned._fused_front._front` runs steps 1-3 for one history,
:func:`_batch` the GRU of step 4 for blocks of histories, :func:`_back` the rest of 4 and 5 for one history,
and the training envelope's guard, :mod:`hybridtraj.learned._guard_kernels`, after it).

Nothing here checks its arguments: the class does, and hands the kernel arrays of the shapes it reads
(compiled code checks no bounds).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ._fused_front import _CTX, _front, _unpack
from ._guard_kernels import _guard
from .features import HISTORY_STEPS, STEP
from .forecaster import MIN_SPAN
from .numpy_rnn import TILE, _forward, _forward_tiled

_MIN_SPAN = float(MIN_SPAN)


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
    ``wts`` = the cv forecast's variance weights (4), the coordinated turn's (4) and the envelopes' bounds, the
    acceleration's low and high and the speed's (:class:`~hybridtraj.guard.EnvelopeGuard`); ``modes`` =
    (residual on cv, heading frame, mirror, anchor, guard: lean on the coordinated turn beyond the training
    envelope, after the mirror's average); ``alone``: the call forecasts one history (not a slice of a batch),
    whose network runs the matrix-vector kernel; decided by the caller, so that a batch slice of one row gives
    the numbers it gives on one core. (The flags travel as one tuple: numba 0.68's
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
                _guard(
                    ctx[b, 37],
                    ctx[b, 38],
                    ml,
                    Pl,
                    ctx[b, 14],
                    taus,
                    ctx[b, 2:5],
                    w_ct,
                    wts[8:12],
                    pos[r],
                    vel[r],
                    cov[r],
                )
