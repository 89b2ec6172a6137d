"""Argument checks shared by every public entry point.

Each check raises :class:`~hybridtraj.exceptions.ValidationError` (a ``ValueError``) or ``TypeError``
with one message template: the argument's name, what was expected, what arrived, and a fix where one
is obvious.
"""

from __future__ import annotations

import datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import ValidationError

FloatArray = NDArray[np.float64]


def describe(value: Any) -> str:
    """A short description of ``value`` for error messages."""
    if value is None:
        return "None"
    if isinstance(value, np.ndarray):
        return f"array of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, (list, tuple)):
        return f"{type(value).__name__} of length {len(value)}"
    return f"{type(value).__name__} {value!r}"[:120]


def datetime_hint(value: Any) -> str:
    """What to add to a message about a value that is no number where it holds dates and times
    (``numpy.datetime64``, ``datetime.datetime``, a pandas ``Timestamp``, arrays of them): how to give seconds."""
    first = value
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "M":
            first = value.reshape(-1)[0] if value.size else np.datetime64("NaT")
        elif value.dtype == object and value.size:
            first = value.reshape(-1)[0]
    if isinstance(first, (np.datetime64, datetime.datetime, datetime.date)):
        return (
            " (a date and time: give seconds, e.g. (t - t0) / np.timedelta64(1, 's') for a datetime64, "
            "t.timestamp() for a datetime)"
        )
    return ""


def as_float_array(name: str, value: Any) -> FloatArray:
    """Convert ``value`` to a float64 array, refusing None, strings, objects and complex numbers."""
    if value is None:
        raise TypeError(f"{name} must be an array of real numbers; got None")
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be an array of real numbers; got {describe(value)}")
    if isinstance(value, np.ma.MaskedArray) and np.ma.getmaskarray(value).any():
        # np.asarray would keep the hidden values as if they were data
        n = int(np.ma.getmaskarray(value).sum())
        raise ValidationError(
            f"{name} must be an array of real numbers; got a masked array with {n} of {value.size} entries masked "
            "(fill or drop the missing values first)"
        )
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nested lists
        raise ValidationError(
            f"{name} must be a rectangular array of real numbers; got {describe(value)} ({exc})"
        ) from None
    if (
        arr.dtype == object
        and arr.size
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in arr.reshape(-1).tolist())
    ):  # Python integers past int64 (2**70), beside floats or not: numbers, for the range checks to judge
        try:
            return np.asarray(arr.astype(np.float64), dtype=np.float64)
        except OverflowError:
            raise ValidationError(
                f"{name} must hold real numbers a float can hold; got an integer past 1.8e308"
            ) from None
    if arr.dtype == object or arr.dtype.kind in "USVMmc":
        raise TypeError(f"{name} must hold real numbers; got {describe(arr)}{datetime_hint(arr)}")
    if arr.dtype.kind == "b":
        raise TypeError(f"{name} must hold real numbers, not booleans; got {describe(arr)}")
    return np.asarray(arr, dtype=np.float64)


#: What :func:`check_finite` tells a caller to do about a value that is not finite, by default (an input sample's).
SAMPLE_HINT = "drop or repair that sample"


def check_finite(name: str, arr: FloatArray, hint: str = SAMPLE_HINT) -> None:
    """Raise if ``arr`` holds NaN or infinity, naming the first bad index (and what to do: ``hint``)."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValidationError(f"{name} must be finite; got {arr[idx]} at index {idx} ({hint})")


#: The largest position coordinate (m) a forecast input may have. No Earth frame reaches past ~6.4e6 m (ECEF);
#: beyond 1e9 m a value is a receiver's "no fix" sentinel (FLT_MAX, 1e10, ...) or not in metres, and as the
#: reference point of a history (its last sample) it would cancel the others' digits (1e16 + 1 == 1e16).
MAX_POSITION = 1e9


def check_position_range(name: str, arr: FloatArray) -> None:
    """Raise if a coordinate of ``arr`` lies beyond :data:`MAX_POSITION` metres, naming the first such index."""
    big = np.abs(arr) > MAX_POSITION
    if big.any():
        idx = tuple(int(i) for i in np.argwhere(big)[0])
        raise ValidationError(
            f"{name} must lie within {MAX_POSITION:g} m of the origin in every coordinate (no Earth frame reaches "
            f"further); got {float(arr[idx])!r} m at index {idx} (a receiver's 'no fix' value, or not metres? drop or "
            "repair that sample)"
        )


def check_rng(rng: Any, name: str = "rng") -> np.random.Generator:
    """``rng`` itself, or TypeError unless it is a ``numpy.random.Generator`` (an int seed is not one)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"{name} must be a numpy.random.Generator (np.random.default_rng(seed)); got {describe(rng)}")
    return rng


def check_name(name: Any, what: str = "name") -> str:
    """A forecaster's ``name`` (every forecast's ``method``): a non-empty string (TypeError for another type)."""
    if not isinstance(name, str):
        raise TypeError(f"{what} must be a non-empty string; got {describe(name)}")
    if not name:
        raise ValidationError(f"{what} must be a non-empty string; got ''")
    return name


def check_histories(times: Any, positions: Any) -> tuple[FloatArray, FloatArray]:
    """B histories as float arrays: ``times`` (B, N) finite and strictly increasing along each row,
    ``positions`` (B, N, 3) finite, or the error that names what does not fit."""
    times = as_float_array("times", times)
    positions = as_float_array("positions", positions)
    check_shape("times", times, (None, None))
    check_times("times", times)
    check_shape("positions", positions, (times.shape[0], times.shape[1], 3), "to match times", axes="BN")
    check_finite("positions", positions)
    return times, positions


def check_times(name: str, times: FloatArray, min_len: int = 1, forecast: bool = False) -> None:
    """Check a time axis along the last dimension: finite, strictly increasing, long enough (``forecast``:
    the times asked for, not sample times, as the messages then say)."""
    check_finite(name, times, "forecast times must be finite" if forecast else "drop or repair that sample")
    if times.shape[-1] < min_len:
        what = "forecast time" if forecast else "sample"
        raise ValidationError(
            f"{name} must hold at least {min_len} {what}{'s' if min_len != 1 else ''}; got {times.shape[-1]}"
        )
    if times.shape[-1] > 1:
        d = np.diff(times, axis=-1)
        if (d <= 0).any():
            idx = tuple(int(i) for i in np.argwhere(d <= 0)[0])
            k = idx[-1]
            kind = "repeated" if d[idx] == 0 else "decreasing"
            where = f"{k + 1}" if len(idx) == 1 else f"{(*idx[:-1], k + 1)}"  # (row, sample) in a batch
            raise ValidationError(
                f"{name} must be strictly increasing; got {kind} times at index {where} "
                f"({times[idx[:-1] + (k,)]} then {times[idx[:-1] + (k + 1,)]}); "
                + ("sort them" if forecast else "sort the samples and drop duplicates")
            )


def check_shape(name: str, arr: FloatArray, shape: tuple[int | None, ...], context: str = "", axes: str = "") -> None:
    """Check ``arr.shape`` against ``shape`` where None matches any length.

    ``axes`` names the free axes in the message, one letter each (default: N, or B, N for two).
    """
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape, strict=False))
    if not ok:
        free = sum(s is None for s in shape)
        letters = axes or ("BN" if free == 2 else "N" * free)
        it = iter(letters)
        want = (
            "(" + ", ".join(next(it, "N") if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        )
        extra = f" {context}" if context else ""
        raise ValidationError(f"{name} must have shape {want}{extra}; got {arr.shape}")


def check_covariance(name: str, cov: FloatArray, tol: float = 1e-9, hint: str = SAMPLE_HINT) -> None:
    """Check a stack of covariance matrices (..., n, n): finite (``hint``: what to do, for the message, as
    :func:`check_finite`'s), symmetric, positive semi-definite."""
    check_finite(name, cov, hint)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise ValidationError(f"{name} must be a stack of square matrices (..., n, n); got shape {cov.shape}")
    if not cov.size:
        return
    # tolerances relative to each matrix's own size, so that a large matrix of the stack (a forecast far
    # ahead) does not relax the test of the small ones
    scale = np.maximum(1.0, np.max(np.abs(cov), axis=(-1, -2)))[..., None, None]
    asym = np.abs(cov - np.swapaxes(cov, -1, -2))
    if (asym > tol * scale * 1e3).any():
        raise ValidationError(f"{name} must be symmetric; got an asymmetry of {asym.max():.3g}")
    eps = 1e-8 * scale
    if not (cov.shape[-1] == 3 and _psd3(cov, eps)) and not _chol_psd(cov, eps):
        eig = np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
        low = eig < -eps[..., 0]
        if low.any():
            raise ValidationError(f"{name} must be positive semi-definite; got an eigenvalue of {eig[low].min():.3g}")


def _chol_psd(cov: FloatArray, eps: Any) -> bool:
    """True when every matrix of the stack plus 2 eps I has a Cholesky factor (so all its eigenvalues are
    above -2 eps): one batched factorisation, several times cheaper than the eigenvalues. A False sends
    the caller to the exact eigenvalue test (which decides, with the message)."""
    n = cov.shape[-1]
    try:
        np.linalg.cholesky(0.5 * (cov + np.swapaxes(cov, -1, -2)) + 2 * eps * np.eye(n))
    except np.linalg.LinAlgError:
        return False
    return True


def _psd3(cov: FloatArray, eps: Any) -> bool:
    """True when every 3x3 matrix of the stack has all eigenvalues >= -eps: the principal minors of
    C + eps I are non-negative (Sylvester's criterion for semi-definiteness), in closed form. A False
    sends the caller to the exact (slower) eigenvalue test."""
    a = cov + eps * np.eye(3)
    a00, a11, a22 = a[..., 0, 0], a[..., 1, 1], a[..., 2, 2]
    a01, a02, a12 = a[..., 0, 1], a[..., 0, 2], a[..., 1, 2]
    m01 = a00 * a11 - a01 * a01
    m02 = a00 * a22 - a02 * a02
    m12 = a11 * a22 - a12 * a12
    det = a00 * m12 - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    return bool(
        (a00 >= 0).all()
        and (a11 >= 0).all()
        and (a22 >= 0).all()
        and (m01 >= 0).all()
        and (m02 >= 0).all()
        and (m12 >= 0).all()
        and (det >= 0).all()
    )


def check_positive(name: str, value: Any, allow_zero: bool = False, allow_inf: bool = False) -> float:
    """A real scalar parameter that must be positive (or non-negative), finite unless ``allow_inf``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number; got {describe(value)}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond float's range
        raise ValidationError(
            f"{name} must be a finite number; got an integer of {len(str(abs(value)))} digits"
        ) from None
    if not (np.isfinite(v) or (allow_inf and v == np.inf)) or v < 0 or (v == 0 and not allow_zero):
        want = "a non-negative" if allow_zero else "a positive"
        raise ValidationError(f"{name} must be {want} {'number' if allow_inf else 'finite number'}; got {value!r}")
    return v


def check_share(name: str, value: Any, *, include_one: bool = False, word: str = "a share") -> float:
    """A fraction in [0, 1), or [0, 1] with ``include_one`` (``word`` names it in the message)."""
    v = check_positive(name, value, allow_zero=True)
    if v > 1.0 or (v == 1.0 and not include_one):
        raise ValidationError(f"{name} must be {word} in [0, 1{']' if include_one else ')'}; got {value!r}")
    return v


def check_int(name: str, value: Any, minimum: int) -> int:
    """An integer parameter with a lower bound."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer; got {describe(value)}")
    if value < minimum:
        raise ValidationError(f"{name} must be an integer >= {minimum}; got {value}")
    return int(value)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """A string parameter from a fixed set."""
    if not isinstance(value, str) or value not in choices:
        raise ValidationError(f"{name} must be one of {', '.join(repr(c) for c in choices)}; got {describe(value)}")
    return value


def check_future_times(t_last: FloatArray, future_times: Any) -> FloatArray:
    """``future_times`` as a float array (B, H), finite, strictly increasing along each row and after each
    history's last sample time ``t_last`` (B,), or the error that names what does not fit."""
    B = t_last.shape[0]
    f = as_float_array("future_times", future_times)
    check_shape("future_times", f, (B, None), f"(a row of forecast times per history; B={B})", "H")
    check_times("future_times", f, forecast=True)
    early = np.flatnonzero(~(f[:, 0] > t_last))
    if early.size:
        b = int(early[0])
        raise ValidationError(
            f"future_times must lie after each history's last sample time; got {float(f[b, 0])!r} s for history "
            f"{b}, whose last sample is at {float(t_last[b])!r} s"
        )
    return f
