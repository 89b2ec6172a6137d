"""Compiled kernel of the constant-velocity filter (:mod:`hybridtraj._jit`).

:func:`cv_filter` is the forward filter of :func:`~hybridtraj.estimators.kalman.kalman_filter` for ``n = 2``
written out entry by entry, as :func:`~hybridtraj.estimators._ca_kernels.ca_filter` is for ``n = 3``: the
same equations in the same order of operations as the generic path, so the same numbers bit for bit (the
tests check it), with the same treatment of rejections, runs that end outside the gate, restarts and
robust restarts. The state per axis is (position, velocity); the covariance, shared by the axes, is held by
``p00 p01 p11``. Stored rows have the layout of the generic path: the 6 means (axis by axis), then the 4
covariance entries row by row.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ._ca_kernels import _START_VAR2, run_trial, segment_start

__all__ = ["cv_filter", "filter_track_cv"]

_LOG2PI = math.log(2.0 * math.pi)


@njit
def _store2(out, k, x0, x1, y0, y1, w0, w1, p00, p01, p11):
    out[k, 0], out[k, 1] = x0, x1
    out[k, 2], out[k, 3] = y0, y1
    out[k, 4], out[k, 5] = w0, w1
    out[k, 6], out[k, 7] = p00, p01
    out[k, 8], out[k, 9] = p01, p11


@njit
def filter_track_cv(
    T, Z, OBS, RES, q, rv, g, gated, max_rejections, mo2, pv0, robust, has_init, m0, c0, store, sf, sp, acc
):
    """One constant-velocity track (see :func:`cv_filter`); returns its log-likelihood. The logic is that of
    :func:`~hybridtraj.estimators._ca_kernels.filter_track`, line for line, on two states per axis."""
    N = T.shape[0]
    r_init = max(rv, 1e-12)
    if not has_init:
        x0, x1 = Z[0, 0], 0.0
        y0, y1 = Z[0, 1], 0.0
        w0, w1 = Z[0, 2], 0.0
        p00, p01, p11 = r_init, 0.0, pv0
        fresh0 = RES[0]
    else:
        x0, x1 = m0[0, 0], m0[0, 1]
        y0, y1 = m0[1, 0], m0[1, 1]
        w0, w1 = m0[2, 0], m0[2, 1]
        p00, p01, p11 = c0[0, 0], c0[0, 1], c0[1, 1]
        fresh0 = False
    rejections = 0
    loglik = 0.0
    snap_k = -1  # the run's first sample, its prior and the log-likelihood then (see filter_track)
    s0 = s1 = t0 = t1 = u0 = u1 = 0.0
    c00 = c01 = c11 = 0.0
    snap_ll = 0.0
    cand = -1
    seen = 0
    check = False
    replay = False
    k = 0
    while k < N:
        a_z, b_z, c_z = Z[k, 0], Z[k, 1], Z[k, 2]
        if replay:
            fresh = False
        elif k > 0:
            fresh = RES[k]
            h = T[k] - T[k - 1]
            # F(h) x per axis, then F P F^T + Q(h) (see _kalman_reference._predict_mean / _predict_cov)
            x0 = x0 + h * x1
            y0 = y0 + h * y1
            w0 = w0 + h * w1
            h2 = h * h
            a = p00 + 2.0 * h * p01 + h2 * p11 + q * h2 * h / 3.0
            b = p01 + h * p11 + q * h2 / 2.0
            c = p11 + q * h
            p00, p01, p11 = a, b, c
            if fresh and robust:  # the robust start of the samples after the gap, gated like any sample
                rm = np.empty((1, 3, 2))
                rc = np.empty((1, 2, 2))
                segment_start(T, Z, OBS, RES, k, math.sqrt(rv), _START_VAR2, rm, rc)
                x0, x1 = rm[0, 0, 0], rm[0, 0, 1]
                y0, y1 = rm[0, 1, 0], rm[0, 1, 1]
                w0, w1 = rm[0, 2, 0], rm[0, 2, 1]
                p00, p01, p11 = rc[0, 0, 0], rc[0, 0, 1], rc[0, 1, 1]
                rejections = 0
                snap_k = -1
                cand = -1
                check = False
                fresh = False
            elif fresh:  # from this sample alone: it is the prior, and is not applied again
                x0, x1 = a_z, 0.0
                y0, y1 = b_z, 0.0
                w0, w1 = c_z, 0.0
                p00, p01, p11 = r_init, 0.0, pv0
                rejections = 0
                snap_k = -1
                cand = -1
                check = False
        else:
            fresh = fresh0
        if store:
            _store2(sp, k, x0, x1, y0, y1, w0, w1, p00, p01, p11)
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
                x0, x1, y0, y1, w0, w1 = s0, s1, t0, t1, u0, u1
                p00, p01, p11 = c00, c01, c11
                loglik = snap_ll
                rejections = 0
                seen = 0
                replay = True
                continue
            ok = obs and (inside or fresh or forced)
            if obs and forced and not (inside or fresh):
                # the prior position variance inflated to put the sample on the gate, decorrelated from the
                # velocity (see kalman.kalman_filter)
                p00 = yy / g - rv
                p01 = p01 * 0.0
                S = p00 + rv
                d2 = yy / S
                forced_now = True
        if ok and not fresh:
            loglik = loglik + -0.5 * (d2 + 3.0 * math.log(S) + 3.0 * _LOG2PI)
        if ok:
            rejections = 0
            if cand < 0:
                snap_k = -1
        elif obs:
            rejections = rejections + 1
            if rejections == 1 and cand < 0:
                snap_k = k
                s0, s1, t0, t1, u0, u1 = x0, x1, y0, y1, w0, w1
                c00, c01, c11 = p00, p01, p11
                snap_ll = loglik
        replay = False
        if ok and not fresh:
            k0, k1 = p00 / S, p01 / S
            x0, x1 = x0 + k0 * ea, x1 + k1 * ea
            y0, y1 = y0 + k0 * eb, y1 + k1 * eb
            w0, w1 = w0 + k0 * ec, w1 + k1 * ec
            # P - P H^T H P / S, its first row as P0j rv / S (_kalman_reference._update_cov)
            w = rv / S
            p00, p01, p11 = p00 * w, p01 * w, p11 - k1 * p01
        if store:
            acc[k] = 2 if forced_now else (1 if ok else 0)
            _store2(sf, k, x0, x1, y0, y1, w0, w1, p00, p01, p11)
        k += 1
    return loglik


@njit
def cv_filter(T, Z, OBS, RES, q, rv, g, gated, max_rejections, mo2, prior, has_init, m0, c0, store, sf, sp, acc, ll):
    """Filter B constant-velocity tracks: the arguments of :func:`~hybridtraj.estimators._ca_kernels.ca_filter`,
    with ``m0``/``c0`` (B, 3, 2) and (B, 2, 2), ``prior`` = (pv0, robust) and rows ``sf``/``sp`` (B, N, 10)."""
    pv0, robust = prior
    for b in range(T.shape[0]):
        ll[b] = filter_track_cv(
            T[b], Z[b], OBS[b], RES[b], q[b], rv[b], g, gated, max_rejections, mo2, pv0, robust > 0.0, has_init,
            m0[b], c0[b], store, sf[b], sp[b], acc[b],
        )  # fmt: skip
