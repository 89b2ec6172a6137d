"""Measurement-noise estimation from the positions themselves.

Each interior sample k is compared with the cubic through its four neighbours (k-2, k-1, k+1, k+2),
evaluated at its own time with Lagrange weights computed from the actual timestamps (irregular timing
is fine). For a trajectory that is locally smooth (a cubic over +-2 samples) the residual is pure noise:

    e_k = z_k - sum_j w_j z_j,     Var(e_k) = sigma^2 (1 + sum_j w_j^2)

so |e_k|^2 / (1 + sum w^2) is sigma^2 times a chi-square with three degrees of freedom (isotropic
noise, the 3-D residual: the estimate does not depend on the orientation of the frame). A median
replaces the mean (median of chi-square(3) = 2.36597), which makes the estimate robust to outliers and
to the occasional residual carried by a sharp manoeuvre.

But one wild sample spoils five residuals (its own and, as a neighbour, its four neighbours'), most of
a history shorter than 15 samples, and the median with them: the noise level then becomes the outlier's
size, the gate lets it through, and the first forecasts of a stream follow it. With a ``gate`` (the front
end's), the estimate therefore also tries leaving one sample out: of the candidates (the sample of the
largest residual, which an interior outlier is, and the first two and the last two, whose outliers spoil
only neighbours' residuals), the one whose leaving out gives the smallest median. That sample is left out
only if

- it spoiled the median: leaving it out divides the estimated variance by at least
  :data:`LEAVE_OUT_RATIO` (9: the level falls to a third or less), and
- it is an outlier by the gate's own test against the rest: its squared distance from the cubic through
  its four nearest other samples exceeds ``gate`` times the remaining samples' noise variance (no lower
  than the floor's) times the cubic's gain, and ``min_outlier`` squared (the front end never rejects a
  shorter innovation).

A sharp manoeuvre, a stamp error at speed or an ordinary large residual moves the median little and stays
in: no figure of the recorded dev flights without outliers changes (at 0, 0.05 and 0.2 m of noise, ``ca``'s
front end with ``min_outlier=0`` included; a ratio of 4 moved ``ca``'s noise-free mean by 0.1%). In a
6-sample history the estimate without the sample rests on one residual, and the median must fall to a
hundredth (:data:`LEAVE_OUT_RATIO_SIX`): with a ninth, chance alone would leave a sample out of one clean
6-sample history in ten (``min_outlier=0``; one in seventy with 1 m), with a hundredth one in five hundred
(one in two thousand), and a 100 m sample is still left out of 99.9% of them.

Two wild samples spoil up to ten residuals, and leaving one out leaves the other's five, which carry the
median of the N-5 residuals left below 16 samples (:data:`PAIR_MAX_SAMPLES`). In histories of 8 to 15 samples
the estimate then also tries every pair: of the pairs both of whose samples are outliers by the same test
against the rest (each against the cubic through its four nearest samples but the other), and whose leaving
out divides the estimated variance (after the single sample's step) by at least :data:`LEAVE_PAIR_RATIO` (50),
the one that gives the smallest median. The ratio is higher than one sample's because the smallest of up to
105 medians is smaller by chance: on 8,000 seeded smooth histories of 8-15 samples with 1 mm to 0.3 m of noise
a ratio of 9 left a pair out of 5-6% of the clean 8- and 9-sample histories (``min_outlier=0``; under 0.1%
with 1 m), 25 of 0.4-0.5%, 50 of 0.05-0.06% (none with 1 m); with two 5 m outliers in them, the estimate stays
within twice the clean one in 84-88% (42-66% before; a script, 2026-12-25). Not in 7 samples (one residual
remains; a ratio of 100 left a pair out of 0.9% of clean ones), where two wild samples still spoil the
estimate, nor from 16 samples on, where leaving one out restores the median. The search costs up to 105
medians: 5-30 us per history of 8-15 samples.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel_array
from .._validation import FloatArray, as_float_array, check_finite, check_histories, check_positive, check_shape
from ..exceptions import ValidationError
from ._start_kernels import noise_level

__all__ = ["estimate_noise_std", "MIN_SAMPLES_FOR_NOISE"]

_MEDIAN_CHI2_3 = 2.365973884375338
#: Fewest samples from which a noise level can be estimated (one interior residual).
MIN_SAMPLES_FOR_NOISE = 5
#: Leaving a sample out must divide the noise variance by at least this (the level to a third), or it stays in.
LEAVE_OUT_RATIO = 9.0
#: The same for a 6-sample history, where one residual remains without the sample.
LEAVE_OUT_RATIO_SIX = 100.0
#: Leaving a pair of samples out must divide the noise variance by at least this (the level to a seventh).
LEAVE_PAIR_RATIO = 50.0
#: Histories of this many samples or more may have a pair of wild samples left out...
PAIR_MIN_SAMPLES = 8
#: ... and of this many at most (from 16 samples on, leaving one of two wild samples out restores the median).
PAIR_MAX_SAMPLES = 15


def _neighbour_weights(times: FloatArray) -> FloatArray:
    """Lagrange weights (B, N-4, 4) predicting each interior sample from its four neighbours."""
    t = times
    tk = t[:, 2:-2]
    nb = np.stack([t[:, :-4], t[:, 1:-3], t[:, 3:-1], t[:, 4:]], axis=-1)  # (B, M, 4)
    return _lagrange(tk, nb)


def _lagrange(tk: FloatArray, nb: FloatArray) -> FloatArray:
    """Lagrange weights (..., 4) of the cubic through the times ``nb`` (..., 4), evaluated at ``tk`` (...)."""
    w = np.ones(nb.shape)
    for j in range(4):
        for m in range(4):
            if m != j:
                w[..., j] *= (tk - nb[..., m]) / (nb[..., j] - nb[..., m])
    return w


def estimate_noise_std(
    times: FloatArray,
    positions: FloatArray,
    floor: float = 1e-3,
    *,
    gate: float | None = None,
    min_outlier: float = 1.0,
    compiled: bool = True,
) -> FloatArray:
    """Robust estimate of the isotropic position-noise standard deviation of each track.

    Parameters
    ----------
    times : (B, N)
        Strictly increasing times (s), N >= 5.
    positions : (B, N, 3)
        Measured positions (m).
    floor : float or (B,) array
        Lower bound of the estimate (m), for all histories or one each: no sensor is perfect, and a zero
        variance would make the filter trust every sample exactly.
    gate : float or None
        A chi-square threshold (3 degrees of freedom; the front end passes its innovation gate's): where
        given, one wild sample is left out of histories of at least 6 samples, and a pair of 8 to 15 (see the
        module's notes).
        None: the plain median of every residual.
    min_outlier : float
        With ``gate``: a sample closer than this (m) to the cubic through its neighbours is never left out,
        as the front end never rejects a shorter innovation.
    compiled : bool
        Float64 ``times`` and ``positions`` with a scalar ``floor`` go through the compiled kernel
        (:func:`~hybridtraj.estimators._start_kernels.noise_level`) unless this is False; anything else
        (and ``compiled=False``) through the NumPy reference, which gives the same numbers.

    Returns
    -------
    (B,) standard deviations in metres.

    Raises
    ------
    ValidationError
        ``times`` is not (B, N) finite and strictly increasing along each row, ``positions`` not (B, N, 3)
        finite, ``floor`` not non-negative finite numbers (one, or one per history), ``gate`` not a positive
        finite number or None, ``min_outlier`` not a non-negative finite number, or N < 5.
    """
    times, positions = check_histories(times, positions)
    if gate is not None:
        gate = check_positive("gate", gate)
    min_outlier = check_positive("min_outlier", min_outlier, allow_zero=True)
    if np.ndim(floor) == 0:
        floor = check_positive("floor", floor, allow_zero=True)
    else:  # one floor per history (the NumPy reference takes it)
        each = as_float_array("floor", floor)
        check_shape("floor", each, (times.shape[0],), "(one per history), or a number", axes="B")
        check_finite("floor", each)
        if np.any(each < 0):
            raise ValidationError(f"floor must be non-negative; got {float(each[each < 0][0])!r}")
        floor = each  # type: ignore[assignment]
    return noise_std_checked(times, positions, floor, gate=gate, min_outlier=min_outlier, compiled=compiled)


def noise_std_checked(
    times: FloatArray,
    positions: FloatArray,
    floor: float,
    *,
    gate: float | None = None,
    min_outlier: float = 1.0,
    compiled: bool = True,
) -> FloatArray:
    """:func:`estimate_noise_std` on arguments its caller has checked (the front end's hot path)."""
    if times.shape[1] < MIN_SAMPLES_FOR_NOISE:
        raise ValueError(
            f"estimating the noise needs at least {MIN_SAMPLES_FOR_NOISE} samples per track; got {times.shape[1]} "
            "(pass the measurement noise explicitly instead)"
        )
    if compiled and _compilable(times, positions, floor):
        out = np.empty(times.shape[0])
        # inputs as _jit.kernel_array hands them over: one compilation of the kernel
        g = -1.0 if gate is None else float(gate)
        mo2 = float(min_outlier) ** 2
        noise_level(
            kernel_array(times),
            kernel_array(positions),
            float(floor),
            _MEDIAN_CHI2_3,
            g,
            mo2,
            LEAVE_OUT_RATIO,
            LEAVE_OUT_RATIO_SIX,
            LEAVE_PAIR_RATIO,
            PAIR_MIN_SAMPLES,
            PAIR_MAX_SAMPLES,
            out,
        )
        return out
    return _estimate_noise_std_numpy(times, positions, floor, gate, min_outlier)


def _compilable(times: FloatArray, positions: FloatArray, floor: float) -> bool:
    """Whether the arguments are of the kinds the kernel takes (the reference handles, or rejects, the rest)."""
    return (
        isinstance(times, np.ndarray)
        and times.dtype == np.float64
        and times.ndim == 2
        and isinstance(positions, np.ndarray)
        and positions.dtype == np.float64
        and positions.shape == (*times.shape, 3)
        and isinstance(floor, (int, float, np.integer, np.floating))
    )


def _residuals(times: FloatArray, positions: FloatArray) -> FloatArray:
    """Squared residuals over their gains (B, N-4) of each interior sample against its four neighbours' cubic."""
    w = _neighbour_weights(times)  # (B, M, 4)
    z = positions
    nb = np.stack([z[:, :-4], z[:, 1:-3], z[:, 3:-1], z[:, 4:]], axis=-2)  # (B, M, 4, 3)
    e = z[:, 2:-2] - np.einsum("bmj,bmja->bma", w, nb)  # (B, M, 3)
    gain = 1.0 + np.sum(w * w, axis=-1)  # (B, M)
    return np.sum(e * e, axis=-1) / gain  # (B, M)


def _without(x: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Each history of ``x`` (B, N, ...) without its sample ``j[b]``, (B, N-1, ...)."""
    N = x.shape[1]
    idx = np.arange(N - 1)[None, :] + (np.arange(N - 1)[None, :] >= j[:, None])
    return np.take_along_axis(x, idx.reshape(idx.shape + (1,) * (x.ndim - 2)), axis=1)


def _outlier_residual(times: FloatArray, positions: FloatArray, j: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Squared distance (B,) of each history's sample ``j`` from the cubic through its four nearest others
    (the two before and after it, or the first or last four) and that cubic's gain 1 + sum w^2 (B,)."""
    B, N = times.shape
    lo = np.clip(j - 2, 0, N - 5)
    five = lo[:, None] + np.arange(5)[None, :]
    idx = five[five != j[:, None]].reshape(B, 4)
    nb = np.take_along_axis(times, idx, axis=1)
    w = _lagrange(np.take_along_axis(times, j[:, None], axis=1)[:, 0], nb)
    pred = np.einsum("bj,bja->ba", w, np.take_along_axis(positions, idx[..., None], axis=1))
    e = np.take_along_axis(positions, j[:, None, None], axis=1)[:, 0] - pred
    return np.sum(e * e, axis=-1), 1.0 + np.sum(w * w, axis=-1)


def _estimate_noise_std_numpy(
    times: FloatArray,
    positions: FloatArray,
    floor: float | FloatArray = 1e-3,
    gate: float | None = None,
    min_outlier: float = 1.0,
) -> FloatArray:
    """The NumPy reference of :func:`estimate_noise_std` (N >= 5 checked by the caller)."""
    s2 = _residuals(times, positions)
    med = np.median(s2, axis=1)
    B, N = times.shape
    floor2 = np.asarray(floor, dtype=np.float64) ** 2
    if gate is not None and N >= 6:
        top = np.argmax(s2, axis=1) + 2
        cands = np.stack([top, np.zeros(B, int), np.ones(B, int), np.full(B, N - 2), np.full(B, N - 1)], axis=1)
        meds = np.stack(
            [np.median(_residuals(_without(times, c), _without(positions, c)), axis=1) for c in cands.T], axis=1
        )
        pick = np.argmin(np.where(np.isnan(meds), np.inf, meds), axis=1)
        best = np.take_along_axis(meds, pick[:, None], axis=1)[:, 0]
        drop = np.take_along_axis(cands, pick[:, None], axis=1)[:, 0]
        e2, gain = _outlier_residual(times, positions, drop)
        with np.errstate(invalid="ignore"):
            level = np.maximum(best / _MEDIAN_CHI2_3, floor2)
            leave = (
                (e2 > gate * level * gain)
                & (e2 > min_outlier * min_outlier)
                & ~np.isnan(med)
                & (med > (LEAVE_OUT_RATIO_SIX if N == 6 else LEAVE_OUT_RATIO) * best)
            )
        med = np.where(leave, best, med)
    if gate is not None and PAIR_MIN_SAMPLES <= N <= PAIR_MAX_SAMPLES:
        med = _leave_pair_out(times, positions, med, floor2, gate, min_outlier)
    var = med / _MEDIAN_CHI2_3
    return np.maximum(np.sqrt(var), floor)


def _pairs(N: int) -> np.ndarray:
    """Every pair (P, 2) of N samples, i < j, in lexicographic order."""
    i, j = np.triu_indices(N, k=1)
    return np.stack([i, j], axis=1)


def _leave_pair_out(
    times: FloatArray, positions: FloatArray, med: FloatArray, floor2: FloatArray, gate: float, min_outlier: float
) -> FloatArray:
    """``med`` (B,), or the smallest median without a pair of samples both of which are outliers against the
    rest and whose leaving out divides the median by the ratio (the module's notes)."""
    B, N = times.shape
    out = med.copy()
    for i, j in _pairs(N):
        keep = np.setdiff1d(np.arange(N), [i, j])
        m = np.median(_residuals(times[:, keep], positions[:, keep]), axis=1)
        with np.errstate(invalid="ignore"):
            level = np.maximum(m / _MEDIAN_CHI2_3, floor2)
            ok = ~np.isnan(med) & (med > LEAVE_PAIR_RATIO * m) & (m < out)
        for one, other in ((i, j), (j, i)):
            # each of the pair against the cubic through its four nearest samples but the other
            sel = np.full(B, other)
            e2, gain = _outlier_residual(
                _without(times, sel), _without(positions, sel), np.full(B, one - (one > other))
            )
            with np.errstate(invalid="ignore"):
                ok &= (e2 > gate * level * gain) & (e2 > min_outlier * min_outlier)
        out = np.where(ok, m, out)
    return out
