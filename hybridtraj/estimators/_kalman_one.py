"""The forward filter of :mod:`~hybridtraj.estimators.kalman` for one constant-acceleration track, on
plain Python floats held in local variables.

This is the scalar path of :func:`~hybridtraj.estimators.kalman.kalman_filter` for ``n = 3`` written out
by hand: the same equations in the same order of operations (so the same numbers, bit for bit, as the
generic path on Python floats), without the lists of lists, the per-step list comprehensions and the
generic storage. A long track (one filter over 20,000 samples) and the streaming forecast (a bank of
five filters over 21 samples) are dominated by this loop, which is why it is worth the repetition; the
tests check it against the generic code.

The state per axis is (position, velocity, acceleration); the covariance, shared by the axes, is held by
its upper triangle ``p00 p01 p02 p11 p12 p22`` (the generic code builds it symmetric, so the lower
triangle is the same numbers).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validation import FloatArray

__all__ = ["filter_one_ca"]

_LOG2PI = math.log(2.0 * math.pi)


def filter_one_ca(
    dts: list[float],
    Z: list[list[float]],
    OBS: list[bool],
    RES: list[bool],
    q: float,
    rv: float,
    gate: float | None,
    max_rejections: int,
    mo2: float,
    prior: list[float],
    initial: tuple[FloatArray, FloatArray] | None,
    store: bool,
) -> tuple[list[Any], list[Any], list[bool], float]:
    """Run one track; returns the filtered and predicted states as flat tuples (one per sample, the layout
    of the generic path: 9 means then the 9 covariance entries row by row), the accepted flags and the
    log-likelihood. With ``store=False`` only the log-likelihood is computed (the lists are empty)."""
    N = len(dts)
    zx, zy, zz = Z
    g = math.inf if gate is None else float(gate)
    gated = gate is not None
    log = math.log
    r_init = max(rv, 1e-12)
    pv0, pa0 = prior[1], prior[2]
    zero = 0.0
    if initial is None:
        x0, x1, x2 = zx[0], zero, zero
        y0, y1, y2 = zy[0], zero, zero
        w0, w1, w2 = zz[0], zero, zero
        p00, p01, p02 = zero + r_init, zero + 0.0, zero + 0.0
        p11, p12, p22 = zero + pv0, zero + 0.0, zero + pa0
        fresh0 = RES[0]
    else:
        m0, c0 = initial
        (x0, x1, x2), (y0, y1, y2), (w0, w1, w2) = m0[0].tolist()
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = c0[0].tolist()
        fresh0 = False
    rejections = 0
    loglik = 0.0
    store_f: list[Any] = []
    store_p: list[Any] = []
    accepted: list[bool] = []
    for k in range(N):
        a_z, b_z, c_z = zx[k], zy[k], zz[k]
        if k > 0:
            fresh = RES[k]
            h = dts[k]
            # F(h) x per axis, then F P F^T + Q(h) (see kalman._predict_mean / _predict_cov)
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
            if fresh:
                x0, x1, x2 = a_z, zero, zero
                y0, y1, y2 = b_z, zero, zero
                w0, w1, w2 = c_z, zero, zero
                p00, p01, p02 = zero + r_init, zero + 0.0, zero + 0.0
                p11, p12, p22 = zero + pv0, zero + 0.0, zero + pa0
                rejections = 0
        else:
            fresh = fresh0
        if store:
            store_p.append((x0, x1, x2, y0, y1, y2, w0, w1, w2, p00, p01, p02, p01, p11, p12, p02, p12, p22))

        obs = OBS[k]
        ea, eb, ec = a_z - x0, b_z - y0, c_z - w0
        yy = ea * ea + eb * eb + ec * ec
        S = p00 + rv
        d2 = yy / S
        if not gated:
            ok = obs
        else:
            forced = rejections >= max_rejections
            inside = (d2 <= g) | (yy <= mo2)
            ok = obs & (inside | fresh | forced)
            if obs and forced and not (inside or fresh):
                # a manoeuvre, not an outlier: the prior position variance is inflated to put the sample
                # on the gate, and decorrelated from the higher states (see kalman.kalman_filter)
                f = d2 / g
                p00 = p00 * f
                p01 = p01 * 0.0
                p02 = p02 * 0.0
                S = p00 + rv
                d2 = yy / S
        if ok and not fresh:
            loglik = loglik + -0.5 * (d2 + 3.0 * log(S) + 3.0 * _LOG2PI)
        if ok:
            rejections = 0
            k0, k1, k2 = p00 / S, p01 / S, p02 / S
            x0, x1, x2 = x0 + k0 * ea, x1 + k1 * ea, x2 + k2 * ea
            y0, y1, y2 = y0 + k0 * eb, y1 + k1 * eb, y2 + k2 * eb
            w0, w1, w2 = w0 + k0 * ec, w1 + k1 * ec, w2 + k2 * ec
            # P - P H^T H P / S (kalman._update_cov)
            a01 = p01 - k1 * p00
            a02 = p02 - k2 * p00
            a12 = p12 - k2 * p01
            p00, p11, p22 = p00 - k0 * p00, p11 - k1 * p01, p22 - k2 * p02
            p01, p02, p12 = a01, a02, a12
        elif obs:
            rejections = rejections + 1
        if store:
            accepted.append(bool(ok))
            store_f.append((x0, x1, x2, y0, y1, y2, w0, w1, w2, p00, p01, p02, p01, p11, p12, p02, p12, p22))
    return store_f, store_p, accepted, loglik


def unpack_one(store: list[Any], N: int) -> tuple[FloatArray, FloatArray]:
    """Means (1, N, 3, 3) and covariances (1, N, 3, 3) from the flat per-sample tuples."""
    arr = np.array(store, dtype=np.float64).reshape(1, N, 18)
    return arr[..., :9].reshape(1, N, 3, 3), arr[..., 9:].reshape(1, N, 3, 3)
