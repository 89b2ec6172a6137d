"""Compiled kernels of the constant-acceleration filter and smoother (:mod:`hybridtraj._jit`).

:func:`ca_filter` is the forward filter of :func:`~hybridtraj.estimators.kalman.kalman_filter` for
``n = 3`` written out entry by entry: the same equations in the same order of operations as the generic
path (so the same numbers, bit for bit, as that path on Python floats; the tests check it), run over a
batch of tracks one track at a time. :func:`ca_smooth` is the textbook RTS recursion over its result.

The state per axis is (position, velocity, acceleration); the covariance, shared by the axes, is held by
its upper triangle ``p00 p01 p02 p11 p12 p22``. Stored rows have the layout of the generic path: the 9
means (axis by axis) then the 9 covariance entries row by row.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ._start_kernels import robust_start
from .robust import _NO_SLOPE_VAR, START_SAMPLES, START_SLOPE_INFLATION, START_STD

__all__ = ["ca_filter", "ca_smooth", "filter_track", "smooth_track"]

_LOG2PI = math.log(2.0 * math.pi)
#: The robust start's squared prior standard deviations (constant acceleration, constant velocity).
_START_VAR3 = np.array([s**2 for s in START_STD])
_START_VAR2 = np.array([s**2 for s in START_STD[:2]])


@njit
def _store(out, k, x0, x1, x2, y0, y1, y2, w0, w1, w2, p00, p01, p02, p11, p12, p22):
    out[k, 0], out[k, 1], out[k, 2] = x0, x1, x2
    out[k, 3], out[k, 4], out[k, 5] = y0, y1, y2
    out[k, 6], out[k, 7], out[k, 8] = w0, w1, w2
    out[k, 9], out[k, 10], out[k, 11] = p00, p01, p02
    out[k, 12], out[k, 13], out[k, 14] = p01, p11, p12
    out[k, 15], out[k, 16], out[k, 17] = p02, p12, p22


@njit
def segment_start(T, Z, OBS, RES, k, std, start_var, mean, cov):
    """The robust start of a restart at ``k`` (``_kalman_reference._restart_priors``): the prior of
    :func:`~hybridtraj.estimators._start_kernels.robust_start` fitted to the first START_SAMPLES observed
    samples from ``k`` on, before the next restart (``kalman.restart_samples``), written into ``mean``
    (1, 3, n) and ``cov`` (1, n, n) for the ``n`` of ``start_var`` (the squared START_STD of the model)."""
    N = T.shape[0]
    idx = np.empty(START_SAMPLES, dtype=np.int64)
    n = 0
    for j in range(k, N):
        if j > k and RES[j]:
            break
        if OBS[j]:
            idx[n] = j
            n += 1
            if n == START_SAMPLES:
                break
    ts = np.empty((1, n))
    zs = np.empty((1, n, 3))
    for i in range(n):
        ts[0, i] = T[idx[i]]
        for a in range(3):
            zs[0, i, a] = Z[idx[i], a]
    sd = np.empty(1)
    sd[0] = std
    # arguments typed as robust.robust_initial_state passes them (writable arrays, no literals): one compilation
    no_mask = np.zeros((0, 0), dtype=np.bool_)
    robust_start(
        ts, zs, sd, no_mask, np.bool_(False), n, start_var.copy(), START_SLOPE_INFLATION, _NO_SLOPE_VAR, math.inf,
        mean, cov,
    )  # fmt: skip


@njit
def run_trial(obs, fresh, inside, rejections, max_rejections, snap_k, cand, seen, check):
    """One sample's step of the trials of a run of rejections that ended outside the gate (see
    :func:`filter_track`; ``_kalman_reference.run_reference`` is the reference): returns ``back`` (go back
    to the run's first sample, ``snap_k``, and filter again), ``forced`` (accept this sample by force) and
    the new ``snap_k``, ``cand`` (the run's sample on trial, -1: none), ``seen`` (the run's samples seen
    since going back) and ``check`` (this sample's successor decides the trial)."""
    trial_here = False
    back = False
    if obs and check and not fresh:
        # the sample after the one on trial: the trial holds if this one is inside the gate it gives
        check = False
        if inside:
            cand = -1
            snap_k = -1
        else:  # the run's next sample on trial (the one that ended the run comes last)
            cand = cand + 1
            back = True
    elif obs and cand >= 0:
        trial_here = seen == cand
        seen = seen + 1
    forced = rejections >= max_rejections or trial_here
    if obs and forced and not (inside or fresh) and snap_k >= 0 and cand < 0:
        cand = 0  # a run ended outside the gate: back to its first sample, the first on trial
        back = True
    if trial_here:
        if cand < max_rejections:
            check = True  # the next observed sample decides
        else:  # the sample that ended the run: forced, as no earlier one fitted the sample after it
            cand = -1
            snap_k = -1
    return back, forced, snap_k, cand, seen, check


@njit
def filter_track(
    T, Z, OBS, RES, q, rv, g, gated, max_rejections, mo2, pv0, pa0, robust, has_init, m0, c0, store, sf, sp, acc
):
    """One track (see :func:`ca_filter`: the arguments without the batch axis, the prior variances and the
    robust-restart flag apart); returns its log-likelihood."""
    N = T.shape[0]
    r_init = max(rv, 1e-12)
    if not has_init:
        x0, x1, x2 = Z[0, 0], 0.0, 0.0
        y0, y1, y2 = Z[0, 1], 0.0, 0.0
        w0, w1, w2 = Z[0, 2], 0.0, 0.0
        p00, p01, p02 = r_init, 0.0, 0.0
        p11, p12, p22 = pv0, 0.0, pa0
        fresh0 = RES[0]
    else:
        x0, x1, x2 = m0[0, 0], m0[0, 1], m0[0, 2]
        y0, y1, y2 = m0[1, 0], m0[1, 1], m0[1, 2]
        w0, w1, w2 = m0[2, 0], m0[2, 1], m0[2, 2]
        p00, p01, p02 = c0[0, 0], c0[0, 1], c0[0, 2]
        p11, p12, p22 = c0[1, 1], c0[1, 2], c0[2, 2]
        fresh0 = False
    rejections = 0
    loglik = 0.0
    # a run of rejections that ends outside the gate goes back to its first sample and tries its samples in
    # turn (_kalman_reference.run_reference): the prior of the run's first sample (snap_k: its index, -1
    # outside a run), the log-likelihood then, the sample on trial (cand: its place in the run, -1: none),
    # the run's samples seen since going back, and whether the next sample decides the trial (check)
    snap_k = -1
    s0 = s1 = s2 = t0 = t1 = t2 = u0 = u1 = u2 = 0.0
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    snap_ll = 0.0
    cand = -1
    seen = 0
    check = False
    replay = False
    k = 0
    while k < N:
        a_z, b_z, c_z = Z[k, 0], Z[k, 1], Z[k, 2]
        if replay:  # the run's first sample again, from its restored prior (already predicted)
            fresh = False
        elif k > 0:
            fresh = RES[k]
            h = T[k] - T[k - 1]
            # F(h) x per axis, then F P F^T + Q(h) (see _kalman_reference._predict_mean / _predict_cov)
            x0, x1 = x0 + h * x1 + 0.5 * h * h * x2, x1 + h * x2
            y0, y1 = y0 + h * y1 + 0.5 * h * h * y2, y1 + h * y2
            w0, w1 = w0 + h * w1 + 0.5 * h * h * w2, w1 + h * w2
            b = 0.5 * h * h
            m00 = p00 + h * p01 + b * p02
            m01 = p01 + h * p11 + b * p12
            m02 = p02 + h * p12 + b * p22
            m11 = p11 + h * p12
            m12 = p12 + h * p22
            h2 = h * h
            h3 = h2 * h
            p00 = m00 + h * m01 + b * m02 + q * h3 * h2 / 20.0
            p01 = m01 + h * m02 + q * h2 * h2 / 8.0
            p02 = m02 + q * h3 / 6.0
            p11 = m11 + h * m12 + q * h3 / 3.0
            p12 = m12 + q * h2 / 2.0
            p22 = p22 + q * h
            if fresh and robust:  # the robust start of the samples after the gap, gated like any sample
                rm = np.empty((1, 3, 3))  # (allocated here: restarts are rare, filter calls are not)
                rc = np.empty((1, 3, 3))
                segment_start(T, Z, OBS, RES, k, math.sqrt(rv), _START_VAR3, rm, rc)
                x0, x1, x2 = rm[0, 0, 0], rm[0, 0, 1], rm[0, 0, 2]
                y0, y1, y2 = rm[0, 1, 0], rm[0, 1, 1], rm[0, 1, 2]
                w0, w1, w2 = rm[0, 2, 0], rm[0, 2, 1], rm[0, 2, 2]
                p00, p01, p02 = rc[0, 0, 0], rc[0, 0, 1], rc[0, 0, 2]
                p11, p12, p22 = rc[0, 1, 1], rc[0, 1, 2], rc[0, 2, 2]
                rejections = 0
                snap_k = -1
                cand = -1
                check = False
                fresh = False
            elif fresh:  # from this sample alone: it is the prior, and is not applied again
                x0, x1, x2 = a_z, 0.0, 0.0
                y0, y1, y2 = b_z, 0.0, 0.0
                w0, w1, w2 = c_z, 0.0, 0.0
                p00, p01, p02 = r_init, 0.0, 0.0
                p11, p12, p22 = pv0, 0.0, pa0
                rejections = 0
                snap_k = -1
                cand = -1
                check = False
        else:
            fresh = fresh0
        if store:
            _store(sp, k, x0, x1, x2, y0, y1, y2, w0, w1, w2, p00, p01, p02, p11, p12, p22)
        obs = OBS[k]
        ea, eb, ec = a_z - x0, b_z - y0, c_z - w0
        yy = ea * ea + eb * eb + ec * ec
        S = p00 + rv
        d2 = yy / S
        forced_now = False
        if not gated:
            ok = obs
        else:
            inside = (d2 <= g) or (yy <= mo2)
            back, forced, snap_k, cand, seen, check = run_trial(
                obs, fresh, inside, rejections, max_rejections, snap_k, cand, seen, check
            )
            if back:
                k = snap_k
                x0, x1, x2, y0, y1, y2, w0, w1, w2 = s0, s1, s2, t0, t1, t2, u0, u1, u2
                p00, p01, p02, p11, p12, p22 = c00, c01, c02, c11, c12, c22
                loglik = snap_ll
                rejections = 0
                seen = 0
                replay = True
                continue
            ok = obs and (inside or fresh or forced)
            if obs and forced and not (inside or fresh):
                # a manoeuvre, not an outlier: the prior position variance is inflated to put the sample
                # on the gate, and decorrelated from the higher states (see kalman.kalman_filter)
                p00 = yy / g - rv
                p01 = p01 * 0.0
                p02 = p02 * 0.0
                S = p00 + rv
                d2 = yy / S
                forced_now = True
        if ok and not fresh:
            loglik = loglik + -0.5 * (d2 + 3.0 * math.log(S) + 3.0 * _LOG2PI)
        if ok:
            rejections = 0
            if cand < 0:  # (a trial keeps the run's start until the sample after it decides)
                snap_k = -1
        elif obs:
            rejections = rejections + 1
            if rejections == 1 and cand < 0:  # a run starts: its prior, which the rejection left as it was
                snap_k = k
                s0, s1, s2, t0, t1, t2, u0, u1, u2 = x0, x1, x2, y0, y1, y2, w0, w1, w2
                c00, c01, c02, c11, c12, c22 = p00, p01, p02, p11, p12, p22
                snap_ll = loglik
        replay = False
        if ok and not fresh:
            k0, k1, k2 = p00 / S, p01 / S, p02 / S
            x0, x1, x2 = x0 + k0 * ea, x1 + k1 * ea, x2 + k2 * ea
            y0, y1, y2 = y0 + k0 * eb, y1 + k1 * eb, y2 + k2 * eb
            w0, w1, w2 = w0 + k0 * ec, w1 + k1 * ec, w2 + k2 * ec
            # P - P H^T H P / S, its first row as P0j rv / S (_kalman_reference._update_cov)
            w = rv / S
            a01 = p01 * w
            a02 = p02 * w
            a12 = p12 - k2 * p01
            p00, p11, p22 = p00 * w, p11 - k1 * p01, p22 - k2 * p02
            p01, p02, p12 = a01, a02, a12
        if store:
            acc[k] = 2 if forced_now else (1 if ok else 0)
            _store(sf, k, x0, x1, x2, y0, y1, y2, w0, w1, w2, p00, p01, p02, p11, p12, p22)
        k += 1
    return loglik


@njit
def ca_filter(T, Z, OBS, RES, q, rv, g, gated, max_rejections, mo2, prior, has_init, m0, c0, store, sf, sp, acc, ll):
    """Filter B constant-acceleration tracks.

    ``T`` (B, N) sample times, ``Z`` (B, N, 3) measurements, ``OBS``/``RES`` (B, N) observed and restart
    flags, ``q``/``rv`` (B,) process densities and measurement variances, ``g`` the gate (used when
    ``gated``), ``mo2`` the squared never-rejected innovation length, ``prior`` = (pv0, pa0, robust): the
    velocity/acceleration prior variances at a (re)start from one sample, and 1.0 where a restart after a
    gap starts from the robust start of the samples after it (:func:`segment_start`), ``m0``/``c0``
    (B, 3, 3) a prior at the first sample when ``has_init``. Writes the log-likelihoods into ``ll`` (B,)
    and, when ``store``, the filtered and predicted rows into ``sf``/``sp`` (B, N, 18) and into ``acc``
    (B, N) int8: 0 rejected, 1 accepted, 2 accepted by force (see :func:`~.kalman.kalman_filter`).
    (The prior's entries travel as one tuple: numba 0.68's dispatcher keeps ~400 bytes per call of a
    function of exactly 20 arguments until the garbage collector runs; this one has 19.)
    """
    pv0, pa0, robust = prior
    for b in range(T.shape[0]):
        ll[b] = filter_track(
            T[b], Z[b], OBS[b], RES[b], q[b], rv[b], g, gated, max_rejections, mo2, pv0, pa0, robust > 0.0,
            has_init, m0[b], c0[b], store, sf[b], sp[b], acc[b],
        )  # fmt: skip


@njit
def _solve_spd3(P, Y, X):
    """X = P^-1 Y for a symmetric positive definite 3x3 P (Cholesky) and a 3x3 Y; False (X untouched)
    when P is not numerically positive definite (a pivot <= 0 or not finite)."""
    d0 = P[0, 0]
    if not d0 > 0.0:
        return False
    l00 = math.sqrt(d0)
    l10 = P[1, 0] / l00
    l20 = P[2, 0] / l00
    d1 = P[1, 1] - l10 * l10
    if not d1 > 0.0:
        return False
    l11 = math.sqrt(d1)
    l21 = (P[2, 1] - l20 * l10) / l11
    d2 = P[2, 2] - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False
    l22 = math.sqrt(d2)
    for j in range(3):
        u0 = Y[0, j] / l00
        u1 = (Y[1, j] - l10 * u0) / l11
        u2 = (Y[2, j] - l20 * u0 - l21 * u1) / l22
        v2 = u2 / l22
        v1 = (u1 - l21 * v2) / l11
        X[0, j] = (u0 - l10 * v1 - l20 * v2) / l00
        X[1, j] = v1
        X[2, j] = v2
    return True


@njit
def _solve3(P, Y, X):
    """X = P^-1 Y by Gaussian elimination with partial pivoting (any non-singular 3x3 P); False when P is
    singular to working precision."""
    A = np.empty((3, 6))
    for i in range(3):
        for j in range(3):
            A[i, j] = P[i, j]
            A[i, 3 + j] = Y[i, j]
    scale = max(abs(P[0, 0]), abs(P[1, 1]), abs(P[2, 2]))
    for c in range(3):
        piv = c
        for i in range(c + 1, 3):
            if abs(A[i, c]) > abs(A[piv, c]):
                piv = i
        if not abs(A[piv, c]) > 1e-15 * scale:
            return False
        if piv != c:
            for j in range(6):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
        for i in range(3):
            if i != c:
                f = A[i, c] / A[c, c]
                for j in range(c, 6):
                    A[i, j] -= f * A[c, j]
    for i in range(3):
        for j in range(3):
            X[i, j] = A[i, 3 + j] / A[i, i]
    return True


@njit
def ca_smooth(xf, Pf, xp, Pp, dt, reset, xs, Ps):
    """Rauch-Tung-Striebel smoothing of B filtered tracks (n = 3), written into ``xs`` (B, N, 3, 3) and
    ``Ps`` (B, N, 3, 3) (see :func:`smooth_track`)."""
    for b in range(dt.shape[0]):
        smooth_track(xf[b], Pf[b], xp[b], Pp[b], dt[b], reset[b], xs[b], Ps[b])


@njit
def smooth_track(xf, Pf, xp, Pp, dt, reset, xs, Ps):
    """Rauch-Tung-Striebel smoothing of one filtered track (n = 3): means (N, 3, 3), covariances (N, 3, 3),
    steps and restart flags (N,); writes ``xs`` and ``Ps``:

        C_k^T = (P-_{k+1})^-1 F_{k+1} P_k       (zero where the filter restarts at k + 1)
        xs_k = x_k + C_k (xs_{k+1} - x-_{k+1}),   Ps_k = P_k + C_k (Ps_{k+1} - P-_{k+1}) C_k^T
    """
    N = dt.shape[0]
    FP = np.empty((3, 3))
    Ct = np.empty((3, 3))
    D = np.empty((3, 3))
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            xs[N - 1, i, j] = xf[N - 1, i, j]
            Ps[N - 1, i, j] = Pf[N - 1, i, j]
    for k in range(N - 2, -1, -1):
        P = Pf[k]
        if reset[k + 1]:
            for i in range(3):
                for j in range(3):
                    xs[k, i, j] = xf[k, i, j]
                    Ps[k, i, j] = P[i, j]
            continue
        h = dt[k + 1]
        hh = 0.5 * h * h
        for j in range(3):  # F P, F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]
            FP[0, j] = P[0, j] + h * P[1, j] + hh * P[2, j]
            FP[1, j] = P[1, j] + h * P[2, j]
            FP[2, j] = P[2, j]
        if not (_solve_spd3(Pp[k + 1], FP, Ct) or _solve3(Pp[k + 1], FP, Ct)):
            for i in range(3):  # a singular prior: nothing to bridge with, as at a restart
                for j in range(3):
                    xs[k, i, j] = xf[k, i, j]
                    Ps[k, i, j] = P[i, j]
            continue
        for a in range(3):  # xs_k = x_k + (xs_{k+1} - x-_{k+1}) C_k^T, one row per axis
            for j in range(3):
                s = xf[k, a, j]
                for i in range(3):
                    s += (xs[k + 1, a, i] - xp[k + 1, a, i]) * Ct[i, j]
                xs[k, a, j] = s
        for i in range(3):  # D = Ps_{k+1} - P-_{k+1}; E = D C^T; Ps_k = P_k + C E
            for j in range(3):
                D[i, j] = Ps[k + 1, i, j] - Pp[k + 1, i, j]
        for i in range(3):
            for j in range(3):
                s = 0.0
                for m in range(3):
                    s += D[i, m] * Ct[m, j]
                E[i, j] = s
        for i in range(3):
            for j in range(i, 3):
                s = P[i, j]
                for m in range(3):
                    s += Ct[m, i] * E[m, j]
                Ps[k, i, j] = s
                Ps[k, j, i] = s
