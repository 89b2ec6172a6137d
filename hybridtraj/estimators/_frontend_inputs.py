"""The argument and setting checks of :class:`~hybridtraj.estimators.frontend.KalmanFrontEnd`, the snap of
requested times to the samples they coincide with, and the merge of requested times with the samples into
one filter pass."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from .._validation import (
    FloatArray,
    as_float_array,
    check_choice,
    check_histories,
    check_positive,
    check_shape,
    describe,
)
from ..exceptions import ValidationError

__all__ = [
    "COINCIDE",
    "CHI2_3DOF",
    "SETTINGS",
    "snap_to_samples",
    "merge_grid",
    "gate_key",
    "checked_histories",
    "check_setting",
]

#: Seconds within which a requested time is the sample's at or before it (:meth:`KalmanFrontEnd.smooth_at`,
#: and the fused kernel's merge, ``hybridtraj.learned.fused``): far below any sampling step, far above the
#: rounding of times relative to the last sample (~1e-16 s for times of seconds).
COINCIDE = 1e-9


def snap_to_samples(times: FloatArray, g: FloatArray) -> FloatArray:
    """``g`` (B, M), with each time within :data:`COINCIDE` of the last sample at or before ``g + COINCIDE``
    replaced by that sample's time (rows of ``times`` (B, N) strictly increasing)."""
    B, N = times.shape
    out = g.copy()
    step = max(1, 4_000_000 // max(1, g.shape[1] * N))  # rows per chunk: a bounded (rows, M, N) comparison
    for a in range(0, B, step):
        t, gg = times[a : a + step], g[a : a + step]
        near = np.clip(np.sum(t[:, None, :] <= (gg + COINCIDE)[..., None], axis=-1) - 1, 0, N - 1)
        t_near = np.take_along_axis(t, near, axis=1)
        out[a : a + step] = np.where(np.abs(t_near - gg) <= COINCIDE, t_near, gg)
    return out


CHI2_3DOF = {0.99: 11.345, 0.999: 16.266, 0.9999: 21.108, 0.99999: 25.902}


def gate_key(value: object) -> float | None:
    """``gate_probability`` as the key of :data:`CHI2_3DOF` it stands for (a float32 0.9999 is 0.9999)."""
    if value is None:
        return None
    if isinstance(value, (numbers.Real, np.floating)) and not isinstance(value, (bool, np.bool_)):
        for key in CHI2_3DOF:
            if abs(float(value) - key) <= 1e-6 * key:
                return key
    raise ValidationError(f"gate_probability must be None or one of {sorted(CHI2_3DOF)}; got {describe(value)}")


def checked_histories(
    times: Any, positions: Any, noise_std: Any = None, density: Any = None
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """The arguments of :meth:`KalmanFrontEnd.filter_last` and :meth:`~KalmanFrontEnd.smooth_at` as float
    arrays, or a ValidationError that names the argument: ``times`` (B, N) finite and strictly increasing
    along each row, ``positions`` (B, N, 3) finite, ``noise_std`` and ``density`` (B,) positive finite.
    Arrays already of those kinds pass a fast check (a few microseconds)."""
    fast = (
        isinstance(times, np.ndarray)
        and isinstance(positions, np.ndarray)
        and times.dtype == np.float64
        and positions.dtype == np.float64
        and times.ndim == 2
        and times.shape[1] >= 1
        and positions.shape == times.shape + (3,)
        and bool(np.isfinite(positions).all())
        and bool(np.isfinite(times).all())
        and bool((times[:, 1:] > times[:, :-1]).all())
    )
    if not fast:
        times, positions = check_histories(times, positions)
    B = times.shape[0]
    out: list[FloatArray | None] = []
    for name, v in (("noise_std", noise_std), ("density", density)):
        if v is None:
            out.append(None)
            continue
        a = as_float_array(name, v)
        check_shape(name, a, (B,), f"(one per history; B={B})")
        if not (np.isfinite(a).all() and (a > 0).all()):
            raise ValidationError(f"{name} must hold positive finite numbers; got {a}")
        out.append(a)
    return times, positions, out[0], out[1]


#: The settings of :class:`KalmanFrontEnd` checked whenever one is set (``gate_probability`` is checked where
#: it is used, :attr:`KalmanFrontEnd.gate`, as before).
SETTINGS = frozenset(
    ("model", "process_density", "responsiveness", "noise_std", "noise_floor", "min_outlier", "max_gap")
)


def check_setting(name: str, value: Any) -> Any:
    """``value`` for the :class:`KalmanFrontEnd` setting ``name`` (one of :data:`SETTINGS`), or a
    ValidationError / TypeError naming the setting."""
    if name == "model":
        check_choice("model", value, ("ca", "cv"))
    elif name == "process_density":
        if isinstance(value, str):
            check_choice("process_density", value, ("auto",))
        else:
            check_positive("process_density", value)
    elif name == "noise_std":
        if value is not None:
            check_positive("noise_std", value, allow_zero=True)
            if value != 0:
                check_variance_fits(name, value)
    elif name == "min_outlier":
        check_positive("min_outlier", value, allow_zero=True)
    elif name == "max_gap":
        check_positive("max_gap", value, allow_inf=True)  # inf: never restart
    else:  # responsiveness, noise_floor
        check_positive(name, value)
        if name == "noise_floor":
            check_variance_fits(name, value)
    return value


def check_variance_fits(name: str, std: Any) -> None:
    """A positive standard deviation whose square, the filter's measurement variance, is a positive finite
    float (1e-300 squares to 0, which the filter refuses as a variance and the fused pass ran with)."""
    var = float(std) * float(std)
    if not 0.0 < var < math.inf:
        raise ValidationError(
            f"{name} must be a standard deviation whose square, the measurement variance, a float holds "
            f"(about 1e-154 to 1e154 m); got {std!r}"
        )


def merge_grid(times: FloatArray, positions: FloatArray, g: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Samples ``times`` (B, N), ``positions`` (B, N, 3) and requested times ``g`` (B, M) merged into one
    sorted row per history, for a filter that updates at the samples and only predicts at the requests.

    Returns ``merged`` (B, N + M) times, ``z`` (B, N + M, 3) the positions (zero at requests) and
    ``observed`` (B, N + M), True at samples. The sort is stable, so a request equal to a sample time comes
    after it (a zero-length prediction-only step: the state after the update), and requests appear in their
    own order within each row (``g`` sorted), so ``xs[~observed].reshape(B, M, ...)`` reads them back.
    """
    B, N = times.shape
    all_t = np.concatenate([times, g], axis=1)
    order = np.argsort(all_t, axis=1, kind="stable")
    merged = np.take_along_axis(all_t, order, axis=1)
    z = np.zeros((B, all_t.shape[1], 3))
    z[:, :N] = positions
    return merged, np.take_along_axis(z, order[..., None], axis=1), order < N
