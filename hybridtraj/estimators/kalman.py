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

Because ``n <= 3`` and ``H`` picks one state, every matrix product is written out entry by entry. The same
code then runs on NumPy arrays of shape (B,) (a batch of tracks: the only loop is over time) or on plain
Python floats (one long track, where NumPy's per-call overhead would dominate): the arithmetic and the order
of operations are identical, so both give the same numbers (but for the log-likelihood, where NumPy's ``log``
on an array may differ from ``math.log`` by a unit in the last place). Both models run compiled kernels
(:mod:`._ca_kernels`, :mod:`._cv_kernels`) with the same arithmetic again; the generic code
(:mod:`._kalman_reference`, ``compiled=False``) is their reference. (In it, a track of a batch whose run of
rejections ends outside the gate is filtered again alone, on Python floats, as going back over the run cannot
be done in step with the others.)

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
    compiled kernel of their order unless ``compiled`` is False (the generic code of
    :mod:`._kalman_reference`, on arrays for a batch and on Python floats for one track, is the reference
    the kernels are tested against)."""
    # float64 throughout: the compiled kernels step by differences of float64 times, and the steps stored in
    # the result (which the smoother reads) must be those, not differences taken in a narrower input dtype
    times = np.asarray(times, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    B = times.shape[0]
    n = model.order
    dts, observed, resets = _steps(times, observed, max_gap)
    # one density per track: a single q_scale (as _check_args allows, like r) is broadcast, as the compiled
    # kernels read q[b] for every track without bounds checks
    qv = model.q * (
        np.ones(B) if q_scale is None else np.broadcast_to(np.asarray(q_scale, dtype=np.float64).reshape(-1), (B,))
    )
    mo2 = float(min_outlier) ** 2
    prior = [0.0] + [s * s for s in init_std[: n - 1]]
    if compiled:  # the compiled kernels, written out entry by entry for each order
        return _run_compiled(
            n, times, z, dts, observed, resets, qv, r, gate, max_rejections, mo2, prior, initial, store,
            robust_restarts,
        )  # fmt: skip
    from ._kalman_reference import run_reference  # (it imports this module: imported when first needed)

    return run_reference(
        times, z, model, r, observed, resets, dts, qv, q_scale, gate, max_rejections, max_gap, min_outlier, init_std,
        prior, initial, store, robust_restarts,
    )  # fmt: skip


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
