"""Measurement-noise estimation from the positions themselves.

Each interior sample k is compared with the cubic through its four neighbours (k-2, k-1, k+1, k+2),
evaluated at its own time with Lagrange weights computed from the actual timestamps (irregular timing
is fine). For a trajectory that is locally smooth (a cubic over +-2 samples) the residual is pure noise:

    e_k = z_k - sum_j w_j z_j,     Var(e_k) = sigma^2 (1 + sum_j w_j^2)

so |e_k|^2 / (1 + sum w^2) is sigma^2 times a chi-square with three degrees of freedom (isotropic
noise, the 3-D residual: the estimate does not depend on the orientation of the frame). A median
replaces the mean (median of chi-square(3) = 2.36597), which makes the estimate robust to outliers and
to the occasional residual carried by a sharp manoeuvre.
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


def _neighbour_weights(times: FloatArray) -> FloatArray:
    """Lagrange weights (B, N-4, 4) predicting each interior sample from its four neighbours."""
    t = times
    tk = t[:, 2:-2]
    nb = np.stack([t[:, :-4], t[:, 1:-3], t[:, 3:-1], t[:, 4:]], axis=-1)  # (B, M, 4)
    w = np.ones(nb.shape)
    for j in range(4):
        for m in range(4):
            if m != j:
                w[..., j] *= (tk - nb[..., m]) / (nb[..., j] - nb[..., m])
    return w


def estimate_noise_std(
    times: FloatArray, positions: FloatArray, floor: float = 1e-3, *, compiled: bool = True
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
        finite, ``floor`` not non-negative finite numbers (one, or one per history), or N < 5.
    """
    times, positions = check_histories(times, positions)
    if np.ndim(floor) == 0:
        floor = check_positive("floor", floor, allow_zero=True)
    else:  # one floor per history (the NumPy reference takes it)
        each = as_float_array("floor", floor)
        check_shape("floor", each, (times.shape[0],), "(one per history), or a number", axes="B")
        check_finite("floor", each)
        if np.any(each < 0):
            raise ValidationError(f"floor must be non-negative; got {float(each[each < 0][0])!r}")
        floor = each  # type: ignore[assignment]
    return noise_std_checked(times, positions, floor, compiled=compiled)


def noise_std_checked(times: FloatArray, positions: FloatArray, floor: float, *, compiled: bool = True) -> FloatArray:
    """:func:`estimate_noise_std` on arguments its caller has checked (the front end's hot path)."""
    if times.shape[1] < MIN_SAMPLES_FOR_NOISE:
        raise ValueError(
            f"estimating the noise needs at least {MIN_SAMPLES_FOR_NOISE} samples per track; got {times.shape[1]} "
            "(pass the measurement noise explicitly instead)"
        )
    if compiled and _compilable(times, positions, floor):
        out = np.empty(times.shape[0])
        # inputs as _jit.kernel_array hands them over: one compilation of the kernel
        noise_level(kernel_array(times), kernel_array(positions), float(floor), _MEDIAN_CHI2_3, out)
        return out
    return _estimate_noise_std_numpy(times, positions, floor)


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


def _estimate_noise_std_numpy(times: FloatArray, positions: FloatArray, floor: float = 1e-3) -> FloatArray:
    """The NumPy reference of :func:`estimate_noise_std` (N >= 5 checked by the caller)."""
    w = _neighbour_weights(times)  # (B, M, 4)
    z = positions
    nb = np.stack([z[:, :-4], z[:, 1:-3], z[:, 3:-1], z[:, 4:]], axis=-2)  # (B, M, 4, 3)
    e = z[:, 2:-2] - np.einsum("bmj,bmja->bma", w, nb)  # (B, M, 3)
    gain = 1.0 + np.sum(w * w, axis=-1)  # (B, M)
    s2 = np.sum(e * e, axis=-1) / gain  # (B, M)
    var = np.median(s2, axis=1) / _MEDIAN_CHI2_3
    return np.maximum(np.sqrt(var), floor)
