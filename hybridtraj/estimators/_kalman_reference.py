"""The generic forward filter: the reference the compiled kernels (:mod:`._ca_kernels`, :mod:`._cv_kernels`)
are tested against, and what :func:`~hybridtraj.estimators.kalman.kalman_filter` runs with ``compiled=False``.

The same code runs on NumPy arrays of shape (B,) (a batch of tracks: the only loop is over time) or on plain
Python floats (one track); the model and the equations are those of :mod:`hybridtraj.estimators.kalman`.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray
from .kalman import _LOG2PI, FilterResult, _run, restart_samples
from .motion import KinematicModel


class _Ops:
    """Element-wise primitives for arrays (batched) or Python scalars (one track)."""

    def __init__(self, batched: bool) -> None:
        if batched:
            self.where: Any = np.where
            self.log: Any = np.log
            self.NOT: Any = np.logical_not
        else:
            self.where = lambda c, a, b: a if c else b
            self.log = math.log
            self.NOT = operator.not_


def _fpow(h: Any, n: int) -> list[Any]:
    """h^d / d! for d = 0..n-1: the entries of F(h) = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]."""
    return [1.0, h] if n == 2 else [1.0, h, 0.5 * h * h]


def _predict_mean(x: list[Any], h: Any, n: int) -> list[Any]:
    """F(h) x for one axis."""
    if n == 2:
        return [x[0] + h * x[1], x[1]]
    return [x[0] + h * x[1] + 0.5 * h * h * x[2], x[1] + h * x[2], x[2]]


def _predict_cov(P: list[list[Any]], q: Any, h: Any, n: int) -> list[list[Any]]:
    """F P F^T + Q(h), written out; Q is the white-noise integral of :mod:`.motion`."""
    if n == 2:
        p00, p01, p11 = P[0][0], P[0][1], P[1][1]
        h2 = h * h
        a = p00 + 2.0 * h * p01 + h2 * p11 + q * h2 * h / 3.0
        b = p01 + h * p11 + q * h2 / 2.0
        c = p11 + q * h
        return [[a, b], [b, c]]
    p00, p01, p02 = P[0][0], P[0][1], P[0][2]
    p11, p12, p22 = P[1][1], P[1][2], P[2][2]
    b = 0.5 * h * h
    m00 = p00 + h * p01 + b * p02
    m01 = p01 + h * p11 + b * p12
    m02 = p02 + h * p12 + b * p22
    m11 = p11 + h * p12
    m12 = p12 + h * p22
    h2 = h * h
    h3 = h2 * h
    a00 = m00 + h * m01 + b * m02 + q * h3 * h2 / 20.0
    a01 = m01 + h * m02 + q * h2 * h2 / 8.0
    a02 = m02 + q * h3 / 6.0
    a11 = m11 + h * m12 + q * h3 / 3.0
    a12 = m12 + q * h2 / 2.0
    a22 = p22 + q * h
    return [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]


def _update_cov(P: list[list[Any]], S: Any, rv: Any, n: int) -> list[list[Any]]:
    """P - P H^T H P / S for H = e0 and S = P00 + rv, written out and symmetric by construction (for a
    scalar measurement with the optimal gain this equals the Joseph form (I - K H) P (I - K H)^T + K r K^T).
    The first row is computed as P0j rv / S, the same value without the cancellation of P0j - P0j P00 / S
    when the measurement is far more precise than the prior (the position variance stays within (0, rv])."""
    if n == 2:
        (p00, p01), (_, p11) = P
        w = rv / S
        c1 = p01 / S
        return [[p00 * w, p01 * w], [p01 * w, p11 - c1 * p01]]
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P
    w = rv / S
    c1, c2 = p01 / S, p02 / S
    a01 = p01 * w
    a02 = p02 * w
    a12 = p12 - c2 * p01
    return [[p00 * w, a01, a02], [a01, p11 - c1 * p01, a12], [a02, a12, p22 - c2 * p02]]


def _restart_priors(
    times: FloatArray, z: FloatArray, observed: NDArray[np.bool_], resets: NDArray[np.bool_], r: FloatArray, n: int
) -> tuple[FloatArray, FloatArray] | None:
    """The robust start (:func:`~hybridtraj.estimators.robust.robust_initial_state`) of every restart after
    a gap, (B, N, 3, n) and (B, N, n, n) (zero elsewhere), fitted to the samples that follow it; None when
    no track restarts after its first sample."""
    from .robust import START_SAMPLES, robust_initial_state

    rows, ks = np.nonzero(resets[:, 1:])
    if rows.size == 0:
        return None
    B, N = times.shape
    means = np.zeros((B, N, 3, n))
    covs = np.zeros((B, N, n, n))
    std = np.sqrt(np.broadcast_to(np.asarray(r, dtype=np.float64).reshape(-1), (B,)))
    for b, k in zip(rows.tolist(), (ks + 1).tolist(), strict=True):
        idx = restart_samples(times[b], observed[b], resets[b], k, START_SAMPLES)
        m0, c0 = robust_initial_state(
            np.ascontiguousarray(times[b, idx][None]), np.ascontiguousarray(z[b, idx][None]), std[b : b + 1], n,
            m=len(idx),
        )  # fmt: skip
        means[b, k], covs[b, k] = m0[0], c0[0]
    return means, covs


def run_reference(
    times: FloatArray,
    z: FloatArray,
    model: KinematicModel,
    r: FloatArray,
    observed: NDArray[np.bool_],
    resets: NDArray[np.bool_],
    dts: FloatArray,
    qv: FloatArray,
    q_scale: FloatArray | None,
    gate: float | None,
    max_rejections: int,
    max_gap: float,
    min_outlier: float,
    init_std: tuple[float, float],
    prior: list[float],
    initial: tuple[FloatArray, FloatArray] | None,
    store: bool,
    robust_restarts: bool,
) -> tuple[FilterResult | None, FloatArray]:
    """``kalman._run`` by the generic code (``compiled=False``): ``observed``, ``resets`` and the steps ``dts``
    as ``kalman._steps`` gives them, the densities ``qv`` (B,) and the prior variances ``prior`` as
    ``kalman._run`` derives them."""
    B, N = times.shape
    n = model.order
    batched = B > 1
    ops = _Ops(batched)
    where, NOT, log = ops.where, ops.NOT, ops.log
    g = math.inf if gate is None else float(gate)
    mo2 = float(min_outlier) ** 2
    restart = _restart_priors(times, z, observed, resets, r, n) if robust_restarts else None

    def col(a: np.ndarray) -> list[Any]:
        return list(a.T) if batched else a[0].tolist()

    H = col(dts)
    Z = [col(z[:, :, a]) for a in range(3)]
    OBS = col(observed)
    RES = col(resets)
    q: Any  # arrays (B,) when batched, floats for one track: the same code runs on both
    rv: Any
    zero: Any
    if batched:
        q, rv, zero = qv, np.asarray(r, dtype=np.float64), np.zeros(B)
        rejections: Any = np.zeros(B, dtype=np.int64)
        loglik: Any = np.zeros(B)
    else:
        q, rv, zero = float(qv[0]), float(np.asarray(r).reshape(-1)[0]), 0.0
        rejections, loglik = 0, 0.0
    rv = rv + 0.0 * zero
    r_init = np.maximum(rv, 1e-12) if batched else max(rv, 1e-12)

    def fresh_state(a_z: list[Any]) -> tuple[list[list[Any]], list[list[Any]]]:
        xs = [[a_z[a]] + [zero] * (n - 1) for a in range(3)]
        Pn = [[zero + (r_init if (i == j == 0) else (prior[i] if i == j else 0.0)) for j in range(n)] for i in range(n)]
        return xs, Pn

    # storage: arrays (N, 3n + n^2, B) written per step (batched), or flat tuples (one track)
    width = 3 * n + n * n
    store_f: Any = np.empty((N, width, B)) if batched and store else [None] * (N if store else 0)
    store_p: Any = np.empty((N, width, B)) if batched and store else [None] * (N if store else 0)
    acc_rows: list[Any] = [None] * N

    def flat(x: list[list[Any]], P: list[list[Any]]) -> tuple[Any, ...]:
        return (*x[0], *x[1], *x[2], *P[0], *P[1], *P[2]) if n == 3 else (*x[0], *x[1], *x[2], *P[0], *P[1])

    x, P = fresh_state([Z[a][0] for a in range(3)])
    if initial is not None:
        m0, c0 = initial
        if batched:
            x = [[m0[:, a, i].copy() for i in range(n)] for a in range(3)]
            P = [[c0[:, i, j].copy() for j in range(n)] for i in range(n)]
        else:
            x = m0[0].tolist()
            P = c0[0].tolist()
    RES0 = RES[0] if initial is None else (np.zeros(B, dtype=bool) if batched else False)
    # A run of rejections that ends outside the gate goes back to its first sample and tries its samples in
    # turn (see kalman_filter): one track does it in place, from a snapshot of the run's first prior and the
    # log-likelihood then (``snap``), the sample on trial (``cand``: its place in the run, -1: none), the
    # run's samples seen since going back and whether the next sample decides the trial (``check``); the
    # tracks of a batch that would, run again alone afterwards (a batch steps its tracks together; the
    # one-track code is the same arithmetic).
    rewound = np.zeros(B, dtype=bool)
    snap: tuple[int, list[list[Any]], list[list[Any]], Any] | None = None
    cand, seen, check = -1, 0, False
    replay = False
    k = 0
    while k < N:
        zk = [Z[0][k], Z[1][k], Z[2][k]]
        fresh: Any = RES[k] if k > 0 else RES0
        if replay:  # the prior of the run's first sample, restored: already predicted (and restarted)
            fresh = False
        elif k > 0:
            h = H[k]
            x = [_predict_mean(xa, h, n) for xa in x]
            P = _predict_cov(P, q, h, n)
            if fresh.any() if batched else fresh:
                if restart is None:  # from this sample alone (its update is then skipped: it is the prior)
                    x0, P0 = fresh_state(zk)
                elif batched:  # from the robust start of the samples that follow (gated like any sample)
                    x0 = [[restart[0][:, k, a, i] for i in range(n)] for a in range(3)]
                    P0 = [[restart[1][:, k, i, j] for j in range(n)] for i in range(n)]
                else:
                    x0, P0 = restart[0][0, k].tolist(), restart[1][0, k].tolist()
                x = [[where(fresh, x0[a][i], x[a][i]) for i in range(n)] for a in range(3)]
                P = [[where(fresh, P0[i][j], P[i][j]) for j in range(n)] for i in range(n)]
                rejections = where(fresh, 0, rejections)
                if not batched:
                    snap, cand, check = None, -1, False
                if restart is not None:
                    fresh = zero > 0.0 if batched else False
        if not store:
            pass
        elif batched:
            store_p[k] = flat(x, P)
        else:
            store_p[k] = flat(x, P)

        obs = OBS[k]
        forced_now: Any = zero > 0.0 if batched else False
        y = [zk[a] - x[a][0] for a in range(3)]
        yy = y[0] * y[0] + y[1] * y[1] + y[2] * y[2]
        S = P[0][0] + rv
        d2 = yy / S
        if gate is None:
            ok = obs
        else:
            small = yy <= mo2
            inside = (d2 <= g) | small
            trial_here = back = False
            if batched:
                pass
            elif obs and check and not fresh:
                # the sample after the one on trial: the trial holds if this one is inside the gate it gives
                check = False
                if inside:
                    cand, snap = -1, None
                else:  # the run's next sample on trial (the one that ended the run comes last)
                    cand, back = cand + 1, True
            elif obs and cand >= 0:
                trial_here = seen == cand
                seen += 1
            forced = (rejections >= max_rejections) | trial_here
            inflate = obs & forced & NOT(inside | fresh)
            if batched:
                if max_rejections > 0:
                    rewound |= inflate
            elif inflate and snap is not None and cand < 0:
                cand, back = 0, True  # a run ended outside the gate: back to its first sample, the first on trial
            if back and snap is not None:
                k, x, P, loglik = snap[0], [xa[:] for xa in snap[1]], [Pi[:] for Pi in snap[2]], snap[3]
                rejections, seen, replay = 0, 0, True
                continue
            ok = obs & (inside | fresh | forced)
            if trial_here:
                if cand < max_rejections:
                    check = True  # the next observed sample decides
                else:  # the sample that ended the run: forced, as no earlier one fitted the sample after it
                    cand, snap = -1, None
            if inflate.any() if batched else inflate:
                # The target has left the gate several times running: a manoeuvre, not an outlier.
                # Inflate the prior so that the sample sits on the gate boundary, and follow it.
                # The position alone becomes uncertain enough to put the sample on the gate, and its
                # correlation with the higher states is dropped: a persistent jump (a re-referenced
                # sensor, a vehicle that was not where it seemed) then moves the position estimate
                # without throwing the velocity and acceleration; a real manoeuvre reaches them
                # through the following samples, which are back inside the gate.
                keep = where(inflate, 0.0, 1.0)
                P = [
                    [
                        where(inflate, yy / g - rv, P[0][0])
                        if i == j == 0
                        else P[i][j] * (keep if (i == 0) != (j == 0) else 1.0)
                        for j in range(n)
                    ]
                    for i in range(n)
                ]
                S = P[0][0] + rv
                d2 = yy / S
                forced_now = inflate
        ll_term = -0.5 * (d2 + 3.0 * log(S) + 3.0 * _LOG2PI)
        loglik = loglik + where(ok & NOT(fresh), ll_term, 0.0)
        rejections = where(ok, 0, where(obs, rejections + 1, rejections))
        if batched:
            pass
        elif ok:
            if cand < 0:  # (a trial keeps the run's start until the sample after it decides)
                snap = None
        elif obs and rejections == 1 and cand < 0:  # a run starts: its prior, which the rejection left as it was
            snap = (k, [xa[:] for xa in x], [Pi[:] for Pi in P], loglik)
        replay = False

        K = [P[i][0] / S for i in range(n)]
        xn = [[x[a][i] + K[i] * y[a] for i in range(n)] for a in range(3)]
        Pn = _update_cov(P, S, rv, n)
        upd = ok & NOT(fresh)  # a fresh start from this sample is already its posterior
        if batched and not upd.all():
            x = [[where(upd, xn[a][i], x[a][i]) for i in range(n)] for a in range(3)]
            P = [[where(upd, Pn[i][j], P[i][j]) for j in range(n)] for i in range(n)]
        elif batched:
            x, P = xn, Pn
        elif upd:
            x, P = xn, Pn
        if store:
            acc_rows[k] = where(forced_now, 2, where(ok, 1, 0))
            store_f[k] = flat(x, P)
        k += 1

    def unpack(store: Any) -> tuple[FloatArray, FloatArray]:
        arr = np.moveaxis(store, -1, 0) if batched else np.asarray(store, dtype=np.float64)[None]
        return arr[..., : 3 * n].reshape(B, N, 3, n), arr[..., 3 * n :].reshape(B, N, n, n)

    ll = np.asarray(loglik, dtype=np.float64).reshape(B)
    if store:
        xf, Pf = unpack(store_f)
        xp, Pp = unpack(store_p)
        codes = np.asarray(acc_rows, dtype=np.int8)
        codes = codes.T if batched else codes[None]
    r_b = np.broadcast_to(np.asarray(r, dtype=np.float64).reshape(-1), (B,))
    for b in np.flatnonzero(rewound).tolist():  # these tracks again, one at a time
        q_b = None if q_scale is None else np.broadcast_to(np.asarray(q_scale, dtype=np.float64), (B,))[b : b + 1]
        init_b = None if initial is None else (initial[0][b : b + 1], initial[1][b : b + 1])
        one, ll_b = _run(
            times[b : b + 1], z[b : b + 1], model, r_b[b : b + 1], observed[b : b + 1], q_b, gate, max_rejections,
            max_gap, min_outlier, init_std, init_b, store, False, robust_restarts,
        )  # fmt: skip
        ll[b] = ll_b[0]
        if one is not None:
            xf[b], Pf[b], xp[b], Pp[b] = one.x_filt[0], one.P_filt[0], one.x_pred[0], one.P_pred[0]
            codes[b] = np.where(one.forced[0], 2, np.where(one.accepted[0], 1, 0))  # type: ignore[index]
    if not store:
        return None, ll
    return FilterResult(xf, Pf, xp, Pp, dts, codes > 0, resets, ll, codes == 2), ll
