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

__all__ = ["BlendedForecaster", "MirrorAveragedForecaster"]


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


#: The reflections :class:`MirrorAveragedForecaster` knows: the axes whose sign each one flips.
MIRRORS = {"y": (1.0, -1.0, 1.0), "z": (1.0, 1.0, -1.0), "yz": (1.0, -1.0, -1.0)}


class MirrorAveragedForecaster:
    """A forecaster averaged over reflections of its input: the mean of its forecast of the histories and
    of its forecasts of the mirrored histories, each mirrored back.

    Flight has no handedness: a turn to the left mirrored in a vertical plane is a turn to the right, so a
    forecaster of free flight should commute with that reflection. A trained network does only
    approximately; averaging over the reflection makes it exact and, like an ensemble of two, averages
    away part of its error (the networks' errors on a history and on its mirror image are not the same).
    A linear forecaster (cv, ca, polynomial fits) already commutes with reflections: the average changes
    nothing there but the cost.

    Parameters
    ----------
    forecaster : Forecaster
        The forecaster to average; it runs once per history and once more per mirror.
    mirrors : sequence of str
        Reflections of the input, from :data:`MIRRORS`: "y" (a vertical plane: every vertical plane gives
        the same forecast for a forecaster that is invariant to yaw, as the heading-frame network is), "z"
        (the horizontal plane: not a symmetry of flight under gravity, offered for measurement) and "yz"
        (both).
    name : str
        Method name in tables.

    The covariance is that of the equal-weight mixture of the forecasts (each mirrored back):
    ``mean(C_i) + mean((p_i - p)(p_i - p)^T)``, or None when the forecaster gives none.
    """

    def __init__(self, forecaster: Forecaster, mirrors: tuple[str, ...] = ("y",), name: str = "mirrored") -> None:
        if not isinstance(forecaster, Forecaster):
            raise TypeError(f"forecaster must follow the Forecaster protocol; got {type(forecaster).__name__}")
        mirrors = tuple(mirrors)
        bad = [m for m in mirrors if m not in MIRRORS]
        if not mirrors or bad or len(set(mirrors)) != len(mirrors):
            raise ValidationError(
                f"mirrors must be distinct names from {sorted(MIRRORS)}, at least one; got {mirrors!r}"
            )
        self.forecaster = forecaster
        self.mirrors = mirrors
        self.name = name
        self._signs = [np.asarray(MIRRORS[m]) for m in mirrors]

    @property
    def min_samples(self) -> int:
        """The forecaster's minimum history length."""
        return int(self.forecaster.min_samples)

    def __repr__(self) -> str:
        return f"MirrorAveragedForecaster({self.forecaster!r}, mirrors={self.mirrors!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        p = np.asarray(positions, dtype=np.float64)
        first = self.forecaster.predict(times, p, future_times)
        pos, vel, cov = [first.positions], [first.velocities], [first.position_cov]
        for s in self._signs:
            f = self.forecaster.predict(times, p * s, future_times)
            pos.append(f.positions * s)
            vel.append(f.velocities * s)
            cov.append(None if f.position_cov is None else f.position_cov * (s[:, None] * s[None, :]))
        mean = np.mean(pos, axis=0)
        out_cov = None
        if all(c is not None for c in cov):
            spread = np.mean([(q - mean)[..., :, None] * (q - mean)[..., None, :] for q in pos], axis=0)
            out_cov = np.mean(cov, axis=0) + spread
        return Forecast(first.times, mean, np.mean(vel, axis=0), out_cov, self.name)
