"""Forecast error metrics: pure functions on arrays, in metres (never normalised).

Conventions: ``pred`` and ``truth`` have shape (..., H, 3) (H forecast steps, x/y/z last); the error
at step k is the 3-D Euclidean distance e_k = ||pred_k - truth_k||. Per-window figures reduce over H
and return shape (...); the caller averages over windows.
"""

from __future__ import annotations

import numpy as np

from ._validation import FloatArray, as_float_array, check_covariance, check_finite, check_positive
from .exceptions import ValidationError
from .types import Forecast

__all__ = [
    "step_errors",
    "rmse",
    "ade",
    "fde",
    "rmse_by_step",
    "mae",
    "r2",
    "nees",
    "coverage",
    "CHI2_3DOF_95",
]

#: chi-square quantile, 3 degrees of freedom, probability 0.95.
CHI2_3DOF_95 = 7.814727903251178

#: Magnitudes beyond these are divided by a power of two (exactly) before they are squared or summed, so that
#: an error of 1e160 m or 1e-170 m neither overflows to inf nor underflows to 0; between them nothing is
#: rescaled and every figure is, bit for bit, the plain formula's.
_BIG = 2.0**500
_SMALL = 2.0**-500


def _scale(x: FloatArray, axis: int | tuple[int, ...]) -> FloatArray | None:
    """A power of two near the largest ``|x|`` of each slice along ``axis`` (kept, as size 1), where that lies
    outside [_SMALL, _BIG], and 1 elsewhere; None where no slice needs one. ``x`` finite, not empty."""
    m = np.max(np.abs(x), axis=axis, keepdims=True)
    odd = (m > _BIG) | ((m < _SMALL) & (m > 0))
    if not odd.any():
        return None
    s = np.ones_like(m)
    s[odd] = np.ldexp(1.0, np.frexp(m[odd])[1] - 1)  # |x| / s <= 2; 2**1023 at most, a float
    return s


def _rms(e: FloatArray, axis: int) -> FloatArray:
    """sqrt(mean of e^2) along ``axis`` (non-empty), rescaled where e^2 would overflow or underflow."""
    s = _scale(e, axis)
    if s is None:
        return np.sqrt(np.mean(e * e, axis=axis))
    u = e / s
    return np.sqrt(np.mean(u * u, axis=axis)) * np.squeeze(s, axis=axis)


def _mean(x: FloatArray, axis: int | tuple[int, ...]) -> FloatArray:
    """The mean along ``axis`` (non-empty), rescaled where the sum would overflow."""
    s = _scale(x, axis)
    if s is None:
        return np.mean(x, axis=axis)
    return np.mean(x / s, axis=axis) * np.squeeze(s, axis=axis)


def _pair(pred: object, truth: object) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``pred`` and ``truth`` checked, and their difference ``pred - truth`` (finite: checked too)."""
    for name, value in (("pred", pred), ("truth", truth)):
        if isinstance(value, Forecast):  # (NumPy would take it apart as a sequence, into a muddled message)
            raise TypeError(
                f"{name} must be an array of positions (..., H, 3); got a Forecast: pass forecast.positions (and "
                "forecast.position_cov as cov)"
            )
    p = as_float_array("pred", pred)
    t = as_float_array("truth", truth)
    if p.shape != t.shape:
        raise ValidationError(f"pred and truth must have the same shape; got {p.shape} and {t.shape}")
    if p.ndim < 2 or p.shape[-1] != 3:
        raise ValidationError(f"pred must have shape (..., H, 3); got {p.shape}")
    if p.shape[-2] == 0:
        raise ValidationError(f"pred must hold at least one forecast step (H >= 1); got shape {p.shape}")
    check_finite("pred", p)
    check_finite("truth", t)
    with np.errstate(over="ignore"):
        d = p - t
    if not np.isfinite(d).all():  # 1e308 - (-1e308): inf, and every figure after it inf or NaN
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(d))[0])
        raise ValidationError(
            f"pred and truth must differ by less than a float holds (1.8e308 m); got {p[idx]!r} and {t[idx]!r} at "
            f"index {idx} (not metres?)"
        )
    return p, t, d


def _errors(d: FloatArray) -> FloatArray:
    """||d|| over the last axis of the difference ``d`` from :func:`_pair`, rescaled where the squares would
    overflow or underflow (an error of 1e200 m was inf, one of 1e-200 m was 0)."""
    s = _scale(d, -1)
    if s is None:
        e = np.linalg.norm(d, axis=-1)
    else:
        with np.errstate(over="ignore"):  # past 1.8e308: refused below
            e = np.linalg.norm(d / s, axis=-1) * s[..., 0]
    if not np.isfinite(e).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(e))[0])
        raise ValidationError(
            f"pred must lie within 1.8e308 m of truth (a float); got an error past that at index {idx} (not metres?)"
        )
    return e


def step_errors(pred: object, truth: object) -> FloatArray:
    """3-D Euclidean error at every step, shape (..., H), metres.

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    return _errors(_pair(pred, truth)[2])


def rmse(pred: object, truth: object) -> FloatArray:
    """Per-window RMSE of the 3-D error, sqrt(mean_k e_k^2), shape (...).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    return _rms(step_errors(pred, truth), -1)


def ade(pred: object, truth: object) -> FloatArray:
    """Average displacement error, mean_k e_k, shape (...).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    return _mean(step_errors(pred, truth), -1)


def fde(pred: object, truth: object) -> FloatArray:
    """Final displacement error, e_H, shape (...).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    return step_errors(pred, truth)[..., -1]


def rmse_by_step(pred: object, truth: object) -> FloatArray:
    """RMSE over windows at each horizon step, sqrt(mean_windows e_k^2), shape (H,).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    e = step_errors(pred, truth)
    if e.size == 0:
        raise ValidationError(f"pred must hold at least one window; got shape {e.shape + (3,)}")
    return _rms(e.reshape(-1, e.shape[-1]), 0)


def mae(pred: object, truth: object) -> FloatArray:
    """Per-window mean absolute coordinate error, mean over steps and axes, shape (...).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    return _mean(np.abs(_pair(pred, truth)[2]), (-2, -1))


def r2(pred: object, truth: object) -> float:
    """Coefficient of determination over all windows, steps and axes (1 is perfect).

    NaN when every true position is the same (the truth does not vary).

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    """
    p, t, _ = _pair(pred, truth)
    if p.size == 0:  # the mean of no truth: NaN, with NumPy's warnings
        raise ValidationError(f"pred must hold at least one window; got shape {p.shape}")
    s = _scale(np.concatenate([p.ravel(), t.ravel()]), 0)  # one power of two for both: the ratio is the same
    if s is not None:
        p, t = p / s[0], t / s[0]
    ss_res = float(np.sum((p - t) ** 2))
    ss_tot = float(np.sum((t - t.reshape(-1, 3).mean(axis=0)) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")


def nees(pred: object, truth: object, cov: object) -> FloatArray:
    """Normalised estimation error squared e^T C^-1 e per point, shape (..., H).

    Its mean is 3 for a consistent 3-D estimator.

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    cov : array_like (..., H, 3, 3)
        Position covariance of each forecast point (m^2), symmetric positive definite.
    """
    p, _, e = _pair(pred, truth)
    c = as_float_array("cov", cov)
    if c.shape != p.shape + (3,):
        raise ValidationError(f"cov must have shape {p.shape + (3,)} to match pred; got {c.shape}")
    # finite, symmetric, positive semi-definite: a -C would count every miss inside
    check_covariance("cov", c, hint="a forecast's covariance must be finite")
    try:
        sol = np.linalg.solve(c, e[..., None])[..., 0]
    except np.linalg.LinAlgError:
        at = np.argwhere(np.linalg.det(c) == 0)  # the factorisation's exact zero pivot, which solve refused
        where = f" at index {tuple(int(i) for i in at[0])}" if len(at) else ""
        raise ValidationError(f"cov must be positive definite (invertible); got a singular matrix{where}") from None
    with np.errstate(over="ignore"):  # past 1.8e308 (an error of 1e200 m, C = I) is inf, correctly: outside
        out = np.sum(e * sol, axis=-1)
    if np.isnan(out).any():  # inf * 0 or inf - inf, from a solution past 1.8e308
        idx = tuple(int(i) for i in np.argwhere(np.isnan(out))[0])
        raise ValidationError(
            f"cov must be large enough for the error at index {idx}: C^-1 e overflows a float there (got an error "
            f"of {float(np.linalg.norm(e[idx])):.3g} m; not metres?)"
        )
    # e^T C^-1 e < 0 only where C has a non-positive eigenvalue (within check_covariance's rounding tolerance)
    # along e: not positive definite, and such a point would count inside every ellipsoid (coverage)
    neg = out < 0
    if neg.any():
        idx = tuple(int(i) for i in np.argwhere(neg)[0])
        raise ValidationError(
            f"cov must be positive definite; got a matrix at index {idx} with a non-positive variance along the "
            f"error there (e^T C^-1 e = {out[idx]:.3g}; is a variance zero up to rounding?)"
        )
    return out


def coverage(pred: object, truth: object, cov: object, threshold: float = CHI2_3DOF_95) -> float:
    """Share of points whose truth lies inside the ellipsoid e^T C^-1 e <= ``threshold``.

    With the default threshold the ellipsoid is the 95% one of a 3-D Gaussian. Pass one horizon step
    (..., 1, 3) to get the coverage at that step.

    Parameters
    ----------
    pred : array_like (..., H, 3)
        Forecast positions (m), finite.
    truth : array_like (..., H, 3)
        True positions (m), finite, of the shape of ``pred``.
    cov : array_like (..., H, 3, 3)
        Position covariance of each forecast point (m^2), symmetric positive definite.
    threshold : float
        Bound on the squared Mahalanobis distance, positive; the default is the chi-square(3) 0.95 quantile.
    """
    threshold = check_positive("threshold", threshold)
    d2 = nees(pred, truth, cov)
    if d2.size == 0:
        raise ValidationError(f"pred must hold at least one point; got shape {d2.shape + (3,)}")
    return float(np.mean(d2 <= threshold))
