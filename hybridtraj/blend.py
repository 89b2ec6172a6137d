"""Blending two forecasters by their own uncertainty: a learned model that is unsure leans on physics.

At every forecast point the two forecasts (p1, C1) and (p2, C2) are mixed with the inverse-variance
weight of the first,

    w = tr C2 / (tr C1 + tr C2),      p = w p1 + (1 - w) p2,

and the covariance is that of the two-component Gaussian mixture with weights (w, 1 - w),

    C = w C1 + (1 - w) C2 + w (1 - w) (p1 - p2)(p1 - p2)^T,

which is honest about the disagreement: when the two forecasts part, the ellipsoid covers both.
"""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np

from ._validation import FloatArray
from .estimators.sharing import shared_passes
from .exceptions import ValidationError
from .forecaster import Forecaster
from .types import Forecast

__all__ = ["BlendedForecaster"]


class BlendedForecaster:
    """Uncertainty-weighted blend of a ``primary`` and a ``fallback`` forecaster (see module docstring).

    Parameters
    ----------
    primary, fallback : Forecaster
        Both must return a position covariance.
    name : str
        Method name in tables.
    shared_frontend : bool
        Run both forecasts inside one :func:`~hybridtraj.estimators.sharing.shared_passes` block, so that
        a front end both forecasters use filters each history once (the same forecasts, to rounding).
    """

    def __init__(
        self, primary: Forecaster, fallback: Forecaster, name: str = "blend", shared_frontend: bool = True
    ) -> None:
        for arg, f in (("primary", primary), ("fallback", fallback)):
            if not isinstance(f, Forecaster):
                raise TypeError(f"{arg} must follow the Forecaster protocol; got {type(f).__name__}")
        self.primary = primary
        self.fallback = fallback
        self.name = name
        self.shared_frontend = bool(shared_frontend)

    @property
    def min_samples(self) -> int:
        """The larger of the two forecasters' minimum history lengths."""
        return max(int(self.primary.min_samples), int(self.fallback.min_samples))

    def __repr__(self) -> str:
        return f"BlendedForecaster(primary={self.primary!r}, fallback={self.fallback!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        with shared_passes() if self.shared_frontend else nullcontext():
            a = self.primary.predict(times, positions, future_times)
            b = self.fallback.predict(times, positions, future_times)
        if a.position_cov is None or b.position_cov is None:
            raise ValidationError("both forecasters of a blend must return a position covariance")
        ta = np.trace(a.position_cov, axis1=-2, axis2=-1)
        tb = np.trace(b.position_cov, axis1=-2, axis2=-1)
        w = (tb / np.maximum(ta + tb, 1e-300))[..., None]
        pos = w * a.positions + (1 - w) * b.positions
        vel = w * a.velocities + (1 - w) * b.velocities
        d = a.positions - b.positions
        w2 = w[..., None]
        cov = w2 * a.position_cov + (1 - w2) * b.position_cov + w2 * (1 - w2) * d[..., :, None] * d[..., None, :]
        return Forecast(future_times, pos, vel, cov, self.name)
