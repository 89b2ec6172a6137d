"""Batched linear Kalman filter for position-only measurements (the smoother is in :mod:`.smoother`).

Model: each of x, y, z is an integrator chain of ``n`` states (see :mod:`~hybridtraj.estimators.motion`)
observed through ``H = [1, 0, ..., 0]``, with the same measurement variance ``r`` on the three axes
(isotropic noise). The axes are then independent and share one covariance matrix, which is computed
once per track. The equations are the textbook ones; filterpy's ``predict``/``update``/``rts_smoother``
compute the same thing one track at a time and the tests check that the two agree:

    predict:  x- = F x,             P- = F P F^T + Q
    update:   y = z - H x-,         S = H P- H^T + r,      K = P- H^T / S
              x = x- + K y,         P = P- - K S K^T   (= the Joseph form for this optimal gain)
    smooth:   C_k = P_k F_{k+1}^T (P-_{k+1})^-1
              xs_k = x_k + C_k (xs_{k+1} - x-_{k+1}),  Ps_k = P_k + C_k (Ps_{k+1} - P-_{k+1}) C_k^T

Because ``n <= 3`` and ``H`` picks one state, every matrix product is written out entry by entry. The
same code then runs on NumPy arrays of shape (B,) (a batch of tracks: the only loop is over time) or on
plain Python floats (one long track, where NumPy's per-call overhead would dominate): the arithmetic
and the order of operations are identical, so both give the same numbers (but for the log-likelihood,
where NumPy's ``log`` on an array may differ from ``math.log`` by a unit in the last place). Both models
run compiled kernels
(:mod:`._ca_kernels`, :mod:`._cv_kernels`) with the same arithmetic again; this generic code is their
reference. (In it, a track of a batch whose run of rejections ends outside the gate is filtered again
alone, on Python floats, as going back over the run cannot be done in step with the others.)

Robustness: an update whose innovation fails a chi-square test on the 3-D innovation
(``d^2 = |y|^2 / S > gate``) and is longer than ``min_outlier`` metres is skipped, so an outlier is
rejected rather than followed; when the sample after ``max_rejections`` rejections in a row is outside the
gate too, the filter concludes that the target really moved. It goes back over the run and accepts by force
the first of its samples that the sample after it agrees with (falls inside the gate of the state it
gives), or the sample that ended the run if none does: its prior position variance is inflated to put it
on the gate (and decorrelated from the higher states), so a jump moves the position without throwing the
velocity estimate, and the samples after it are filtered again, so that a jump loses none of its samples
and an outlier just before it is not taken for it. The smoother does not bridge that step. A
step longer than ``max_gap`` seconds re-initialises the filter, from that sample or (``robust_restarts``)
from the robust start of the samples after the gap; the smoother does not bridge it either.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel_array
from .._validation import FloatArray, check_int, check_positive, describe
from ..exceptions import ValidationError
from ._ca_kernels import ca_filter
from ._cv_kernels import cv_filter
from .motion import KinematicModel

__all__ = ["FilterResult", "kalman_filter", "kalman_loglik", "DEFAULT_GATE"]

#: chi-square(3 dof) quantile 0.9999: a genuine sample is rejected once in 10,000.
DEFAULT_GATE = 21.108
#: Consecutive rejections after which the filter goes back to the first and accepts it with an inflated prior.
DEFAULT_MAX_REJECTIONS = 3
#: Prior standard deviations of velocity (m/s) and acceleration (m/s^2) at a (re)start.
DEFAULT_INIT_STD = (15.0, 15.0)
_LOG2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class FilterResult:
    """Everything the smoother needs, for B tracks of N samples, 3 axes and n states per axis.

    Attributes
    ----------
    x_filt, P_filt : (B, N, 3, n), (B, N, n, n)
        Filtered means (per axis) and covariance (shared by the axes) after the update at each sample.
    x_pred, P_pred : (B, N, 3, n), (B, N, n, n)
        Predicted means and covariance at each sample before its update (at a reset: the fresh prior).
    dt : (B, N)
        Step into each sample (0 at the first).
    accepted : (B, N) bool
        Whether the sample's measurement was used.
    reset : (B, N) bool
        Whether the filter (re)started at that sample (always true at k = 0).
    loglik : (B,)
        Gaussian log-likelihood of the accepted innovations after each (re)start.
    forced : (B, N) bool
        Whether the sample was accepted by force, with its prior inflated onto the gate (a jump or a
        manoeuvre the model did not expect): of a run of ``max_rejections`` rejected samples whose next
        sample is outside the gate too, the first that the sample after it agrees with, or that next sample
        (the samples after it are then filtered again). The smoother does not
        bridge such a step, as it does not bridge a restart: the inflated prior is no process noise the
        backward pass could explain the jump with, and bridging it would smear the jump over the
        samples accepted before it.
    """

    x_filt: FloatArray
    P_filt: FloatArray
    x_pred: FloatArray
    P_pred: FloatArray
    dt: FloatArray
    accepted: NDArray[np.bool_]
    reset: NDArray[np.bool_]
    loglik: FloatArray
    forced: NDArray[np.bool_] | None = None

    @property
    def breaks(self) -> NDArray[np.bool_]:
        """Where the smoother starts over: the restarts and the forced acceptances (B, N)."""
        return self.reset if self.forced is None else self.reset | self.forced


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


def kalman_filter(
    times: FloatArray,
    z: FloatArray,
    model: KinematicModel,
    r: FloatArray,
    *,
    observed: NDArray[np.bool_] | None = None,
    q_scale: FloatArray | None = None,
    gate: float | None = DEFAULT_GATE,
    max_rejections: int = DEFAULT_MAX_REJECTIONS,
    max_gap: float = math.inf,
    min_outlier: float = 0.0,
    init_std: tuple[float, float] = DEFAULT_INIT_STD,
    initial: tuple[FloatArray, FloatArray] | None = None,
    robust_restarts: bool = False,
) -> FilterResult:
    """Run the forward filter over B tracks at once.

    Parameters
    ----------
    times : (B, N)
        Non-decreasing sample times of each track (s); validated by the caller.
    z : (B, N, 3)
        Position measurements (m), finite where observed (not checked: the caller's, as for ``times``).
        Entries where ``observed`` is False are ignored.
    model : KinematicModel
        Motion model: its order and process density give F(dt), Q(dt).
    r : (B,)
        Measurement variance per track, the same on each axis (m^2); one number is every track's.
    observed : (B, N) bool, optional
        False marks a time without a measurement (a prediction-only step, used to evaluate the state on
        a requested grid). The first sample of each track must be observed.
    q_scale : (B,), optional
        Per-track multiplier of the process density (a bank of filters runs as one batch); one number is
        every track's.
    gate : float or None
        Chi-square threshold on the 3-D innovation; None disables gating.
    max_rejections : int
        Consecutive rejections after which, when the next sample is outside the gate too, the filter goes
        back over them and accepts with an inflated prior the first that the sample after it agrees with
        (or that next sample), then filters the rest again (0: a sample outside the gate is accepted so at
        once, and no sample is ever rejected).
    max_gap : float
        A step longer than this (s) re-initialises the filter.
    min_outlier : float
        An innovation shorter than this (m) is never rejected, whatever the gate says: quantised or
        slightly mis-modelled data must not be mistaken for outliers when the noise is tiny.
    init_std : (float, float)
        Prior standard deviations of velocity (m/s) and acceleration (m/s^2) at (re)initialisation.
    initial : (mean (B, 3, n), cov (B, n, n)), optional
        A prior at the first sample time instead of the diffuse one centred on the first measurement
        (a symmetric covariance: the compiled kernels read its upper triangle); the first sample is then
        gated against it like any other (see
        :func:`~hybridtraj.estimators.robust.robust_initial_state`).
    robust_restarts : bool
        Whether a restart after a gap starts from the robust start of the samples that follow it (up to
        five, before the next gap), gating its first sample like any other, rather than from that sample
        alone: one outlier just after a gap is then rejected instead of becoming the state. A restart
        from one sample takes it as the position (variance r) without counting it twice.
    """
    _check_args(times, z, model, r, observed, q_scale, gate, max_rejections, max_gap, min_outlier, init_std, initial)
    res, _ = _run(
        times, z, model, r, observed, q_scale, gate, max_rejections, max_gap, min_outlier, init_std, initial, True,
        robust_restarts=robust_restarts,
    )  # fmt: skip
    return cast(FilterResult, res)  # store=True: always a result


def kalman_loglik(
    times: FloatArray,
    z: FloatArray,
    model: KinematicModel,
    r: FloatArray,
    *,
    q_scale: FloatArray | None = None,
    gate: float | None = DEFAULT_GATE,
    max_rejections: int = DEFAULT_MAX_REJECTIONS,
    max_gap: float = math.inf,
    min_outlier: float = 0.0,
    init_std: tuple[float, float] = DEFAULT_INIT_STD,
    initial: tuple[FloatArray, FloatArray] | None = None,
    robust_restarts: bool = False,
) -> FloatArray:
    """The log-likelihoods (B,) that :func:`kalman_filter` would report, without keeping the states.

    The arguments are those of :func:`kalman_filter` (every sample observed). A bank of filters that is
    only asked which process density explains the data best needs nothing else.
    """
    _check_args(times, z, model, r, None, q_scale, gate, max_rejections, max_gap, min_outlier, init_std, initial)
    _, ll = _run(
        times, z, model, r, None, q_scale, gate, max_rejections, max_gap, min_outlier, init_std, initial, False,
        robust_restarts=robust_restarts,
    )  # fmt: skip
    return ll


def _check_args(
    times: Any,
    z: Any,
    model: Any,
    r: Any,
    observed: Any,
    q_scale: Any,
    gate: Any,
    max_rejections: Any,
    max_gap: Any,
    min_outlier: Any,
    init_std: Any,
    initial: Any,
) -> None:
    """Raise ValidationError (or TypeError) naming the argument unless the arguments of :func:`kalman_filter`
    have the kinds and shapes it documents. Only O(B) work: the content of ``times`` (non-decreasing) and
    ``z`` (finite where observed) is the caller's to check, as documented. (The compiled kernels read the
    arrays without bounds checks: a ``z`` shorter than ``times`` would be read past its end.)"""
    if not isinstance(model, KinematicModel):
        raise TypeError(f"model must be a KinematicModel; got {describe(model)}")
    if not (isinstance(times, np.ndarray) and times.ndim == 2 and times.shape[1] >= 1):
        raise ValidationError(f"times must be an array of shape (B, N) with N >= 1; got {describe(times)}")
    B, N = times.shape
    if times.dtype.kind not in "fiu":
        raise TypeError(f"times must hold real numbers; got {describe(times)}")
    if not (isinstance(z, np.ndarray) and z.shape == (B, N, 3) and z.dtype.kind in "fiu"):
        raise ValidationError(
            f"z must be an array of real numbers of shape ({B}, {N}, 3) to match times; got {describe(z)}"
        )
    _check_r(r, times)
    if observed is not None:
        if not (isinstance(observed, np.ndarray) and observed.dtype == np.bool_ and observed.shape == (B, N)):
            raise ValidationError(
                f"observed must be a boolean array of shape ({B}, {N}) to match times; got {describe(observed)}"
            )
        if not observed[:, 0].all():
            b = int(np.argmin(observed[:, 0]))
            raise ValidationError(f"observed must be True at the first sample of each track; got False in track {b}")
    if q_scale is not None:
        qs = np.asarray(q_scale)
        if qs.dtype.kind not in "fiu" or qs.size not in (1, B) or qs.ndim > 1:
            raise ValidationError(f"q_scale must hold one positive finite number per track (B={B}); got {describe(qs)}")
        qs = qs.astype(np.float64)
        if not (np.isfinite(qs).all() and (qs > 0).all()):
            raise ValidationError(f"q_scale must hold positive finite numbers; got {qs!r}")
    if gate is not None:
        check_positive("gate", gate, allow_inf=True)
    check_int("max_rejections", max_rejections, 0)
    check_positive("max_gap", max_gap, allow_zero=True, allow_inf=True)
    check_positive("min_outlier", min_outlier, allow_zero=True)
    if not (isinstance(init_std, (tuple, list)) and len(init_std) == 2):
        raise ValidationError(f"init_std must be a pair (velocity std, acceleration std); got {describe(init_std)}")
    for name, v in zip(("init_std[0]", "init_std[1]"), init_std, strict=True):
        check_positive(name, v)
    if initial is not None:
        n = model.order
        if not (isinstance(initial, (tuple, list)) and len(initial) == 2):
            raise ValidationError(f"initial must be a pair (mean, cov); got {describe(initial)}")
        for name, a, shape in (("initial mean", initial[0], (B, 3, n)), ("initial cov", initial[1], (B, n, n))):
            if not (isinstance(a, np.ndarray) and a.shape == shape and a.dtype.kind in "fiu"):
                raise ValidationError(f"{name} must be an array of real numbers of shape {shape}; got {describe(a)}")
            if not np.isfinite(a).all():
                raise ValidationError(f"{name} must be finite; got a value that is not")


def _check_r(r: Any, times: Any) -> None:
    """Raise ValidationError unless the measurement variances are positive finite numbers, one per track."""
    rv = np.asarray(r, dtype=np.float64).reshape(-1)
    B = np.shape(times)[0] if np.ndim(times) == 2 else None
    if rv.size not in (1, B) or not (np.isfinite(rv).all() and (rv > 0).all()):
        raise ValidationError(
            f"r must hold one positive finite measurement variance (m^2) per track (B={B}); got {np.asarray(r)!r}"
        )


def _steps(
    times: FloatArray, observed: NDArray[np.bool_] | None, max_gap: float
) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
    """The step into each sample (B, N), the observed flags and where the filter (re)starts."""
    B, N = times.shape
    dts = np.zeros((B, N))
    dts[:, 1:] = np.diff(times, axis=1)
    if observed is None:
        observed = np.ones((B, N), dtype=bool)
    resets = np.zeros((B, N), dtype=bool)
    # a restart happens at an observed sample that comes more than max_gap after the previous observed
    # one (prediction-only grid points inside a gap neither restart the filter nor hide the gap)
    prev_obs = np.maximum.accumulate(np.where(observed, times, -np.inf), axis=1)
    resets[:, 0] = True
    resets[:, 1:] = observed[:, 1:] & (times[:, 1:] - prev_obs[:, :-1] > max_gap)
    return dts, observed, resets


def last_restart(times: FloatArray, max_gap: float) -> NDArray[np.intp]:
    """Per history (B, N) of samples, the index of the filter's last (re)start: 0, or the first sample after
    the last step longer than ``max_gap`` (every sample observed)."""
    B, N = times.shape
    gaps = np.diff(times, axis=1) > max_gap  # (B, N - 1): the step into sample k + 1
    return np.where(gaps.any(axis=1), N - 1 - np.argmax(gaps[:, ::-1], axis=1), 0)


def restart_samples(times_row: Any, observed_row: Any, resets_row: Any, k: int, m: int) -> list[int]:
    """The samples a restart at ``k`` fits its robust start to: the first ``m`` observed samples from ``k``
    on, before the next restart (the compiled kernel, :func:`~._ca_kernels.segment_start`, picks the same)."""
    idx: list[int] = []
    for j in range(k, len(times_row)):
        if j > k and resets_row[j]:
            break
        if observed_row[j]:
            idx.append(j)
            if len(idx) == m:
                break
    return idx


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


def _run(
    times: FloatArray,
    z: FloatArray,
    model: KinematicModel,
    r: FloatArray,
    observed: NDArray[np.bool_] | None,
    q_scale: FloatArray | None,
    gate: float | None,
    max_rejections: int,
    max_gap: float,
    min_outlier: float,
    init_std: tuple[float, float],
    initial: tuple[FloatArray, FloatArray] | None,
    store: bool,
    compiled: bool = True,
    robust_restarts: bool = False,
) -> tuple[FilterResult | None, FloatArray]:
    """The forward filter behind :func:`kalman_filter` and :func:`kalman_loglik`: returns the result, or
    with ``store=False`` only the log-likelihoods (B,) (nothing per sample is kept). Tracks run the
    compiled kernel of their order unless ``compiled`` is False (the generic code below, on arrays for a
    batch and on Python floats for one track, is the reference the kernels are tested against)."""
    # float64 throughout: the compiled kernels step by differences of float64 times, and the steps stored in
    # the result (which the smoother reads) must be those, not differences taken in a narrower input dtype
    times = np.asarray(times, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    B, N = times.shape
    n = model.order
    batched = B > 1
    ops = _Ops(batched)
    where, NOT, log = ops.where, ops.NOT, ops.log
    dts, observed, resets = _steps(times, observed, max_gap)
    # one density per track: a single q_scale (as _check_args allows, like r) is broadcast, as the compiled
    # kernels read q[b] for every track without bounds checks
    qv = model.q * (
        np.ones(B) if q_scale is None else np.broadcast_to(np.asarray(q_scale, dtype=np.float64).reshape(-1), (B,))
    )
    g = math.inf if gate is None else float(gate)
    mo2 = float(min_outlier) ** 2
    prior = [0.0] + [s * s for s in init_std[: n - 1]]
    if compiled:  # the compiled kernels, written out entry by entry for each order
        return _run_compiled(
            n, times, z, dts, observed, resets, qv, r, gate, max_rejections, mo2, prior, initial, store,
            robust_restarts,
        )  # fmt: skip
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
            max_gap, min_outlier, init_std, init_b, store, compiled, robust_restarts,
        )  # fmt: skip
        ll[b] = ll_b[0]
        if one is not None:
            xf[b], Pf[b], xp[b], Pp[b] = one.x_filt[0], one.P_filt[0], one.x_pred[0], one.P_pred[0]
            codes[b] = np.where(one.forced[0], 2, np.where(one.accepted[0], 1, 0))  # type: ignore[index]
    if not store:
        return None, ll
    return FilterResult(xf, Pf, xp, Pp, dts, codes > 0, resets, ll, codes == 2), ll


def _run_compiled(
    n: int,
    times: FloatArray,
    z: FloatArray,
    dts: FloatArray,
    observed: NDArray[np.bool_],
    resets: NDArray[np.bool_],
    qv: FloatArray,
    r: FloatArray,
    gate: float | None,
    max_rejections: int,
    mo2: float,
    prior: list[float],
    initial: tuple[FloatArray, FloatArray] | None,
    store: bool,
    robust_restarts: bool,
) -> tuple[FilterResult | None, FloatArray]:
    """:func:`_run` by the compiled kernel of order ``n``: constant acceleration
    (:func:`~hybridtraj.estimators._ca_kernels.ca_filter`) or constant velocity
    (:func:`~hybridtraj.estimators._cv_kernels.cv_filter`)."""
    B, N = times.shape
    if initial is None:
        m0, c0 = np.zeros((B, 3, n)), np.zeros((B, n, n))
    else:
        m0, c0 = initial[0], initial[1]
    width = N if store else 0
    row = 3 * n + n * n
    sf = np.empty((B, width, row))
    sp = np.empty((B, width, row))
    acc = np.zeros((B, width), dtype=np.int8)
    ll = np.empty(B)
    rv = np.broadcast_to(np.asarray(r, dtype=np.float64).reshape(-1), (B,)) + 0.0
    robust = 1.0 if robust_restarts else 0.0
    kernel, prior_args = (
        (ca_filter, (float(prior[1]), float(prior[2]), robust)) if n == 3 else (cv_filter, (float(prior[1]), robust))
    )
    f64, ka = np.float64, kernel_array  # inputs as kernel_array hands them over: one compilation per kernel
    kernel(
        ka(times, f64), ka(z, f64), ka(observed, np.bool_), ka(resets, np.bool_), ka(qv, f64), ka(rv),
        math.inf if gate is None else float(gate), gate is not None, int(max_rejections), float(mo2),
        prior_args, initial is not None, ka(m0, f64), ka(c0, f64), store, sf, sp, acc, ll,
    )  # fmt: skip
    if not store:
        return None, ll
    xf, Pf = sf[..., : 3 * n].reshape(B, N, 3, n), sf[..., 3 * n :].reshape(B, N, n, n)
    xp, Pp = sp[..., : 3 * n].reshape(B, N, 3, n), sp[..., 3 * n :].reshape(B, N, n, n)
    return FilterResult(xf, Pf, xp, Pp, dts, acc > 0, resets, ll, acc == 2), ll
