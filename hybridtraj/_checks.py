"""Compiled all-clear tests behind the validation of :class:`~hybridtraj.types.Forecast`.

:func:`forecast_ok` decides in one pass over the arrays whether a forecast passes every check that
:mod:`hybridtraj._validation` makes (finite values, strictly increasing times, covariances symmetric and
positive semi-definite by the same tolerances). It is conservative: True means that every check would
pass; False sends the caller to those checks, which find the first problem and say what it is. A forecast
is validated on every construction, and this keeps that cheap enough for a stream.
"""

from __future__ import annotations

import math

from ._jit import njit

__all__ = ["forecast_ok"]


@njit(error_model="numpy")
def forecast_ok(times, positions, velocities, cov, has_cov):  # noqa: ANN001, ANN201
    """``times`` (R, H), ``positions``/``velocities`` (R * H, 3), ``cov`` (R * H, 3, 3) when ``has_cov``."""
    R, H = times.shape
    if H < 1:
        return False
    for r in range(R):
        prev = -math.inf
        for k in range(H):
            v = times[r, k]
            if not math.isfinite(v) or (k > 0 and not v > prev):
                return False
            prev = v
    for i in range(positions.shape[0]):
        for a in range(3):
            if not (math.isfinite(positions[i, a]) and math.isfinite(velocities[i, a])):
                return False
    if not has_cov:
        return True
    for i in range(cov.shape[0]):
        C = cov[i]
        scale = 1.0  # each matrix's own size, as check_covariance
        for a in range(3):
            for b in range(3):
                c = C[a, b]
                if not math.isfinite(c):
                    return False
                scale = max(scale, abs(c))
        tol = 1e-6 * scale  # check_covariance: tol (1e-9) * scale * 1e3
        eps = 1e-8 * scale
        if abs(C[0, 1] - C[1, 0]) > tol or abs(C[0, 2] - C[2, 0]) > tol or abs(C[1, 2] - C[2, 1]) > tol:
            return False
        # Sylvester's criterion on C + eps I, as _validation._psd3
        a00, a11, a22 = C[0, 0] + eps, C[1, 1] + eps, C[2, 2] + eps
        a01, a02, a12 = C[0, 1], C[0, 2], C[1, 2]
        m01 = a00 * a11 - a01 * a01
        m02 = a00 * a22 - a02 * a02
        m12 = a11 * a22 - a12 * a12
        det = a00 * m12 - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
        if a00 < 0 or a11 < 0 or a22 < 0 or m01 < 0 or m02 < 0 or m12 < 0 or det < 0:
            return False
    return True
