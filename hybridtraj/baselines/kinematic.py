"""Constant-velocity and constant-acceleration forecasters behind the Kalman front end.

Both filter each history with :class:`~hybridtraj.estimators.KalmanFrontEnd` (a constant-acceleration
filter by default) and extrapolate the filtered state at the last sample:

    cv:  p(t + tau) = p + v tau
    ca:  p(t + tau) = p + v tau + a tau^2 / 2

The variance of a forecast point, per axis, is a weighted sum of four parts:

    w0 J P J^T            the filter's state covariance mapped through the extrapolation
    w1 q tau^5 / 20       the future jerk of the white-noise-jerk model (q: the density chosen for
                          that history, so an agile history gets a wide cone, a steady one a narrow one)
    w2 a^2 tau^4 / 4      cv only: the acceleration it ignores (per axis)
    w3 P_aa tau^4 / 4     cv only: the uncertainty of that acceleration

With all weights 1 this is the model's own figure. The default weights were fitted on the project's
simulated flights (Gaussian likelihood of the forecast errors, then one common factor so that the 95%
ellipsoid 1 s ahead holds 95% of simulated truths at 0.05 m noise); ``python -m hybridtraj.calibration``
refits and prints them. None of the recorded dev flights took part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray, check_choice
from ..estimators.frontend import KalmanFrontEnd
from ..exceptions import ValidationError
from ..types import Forecast

__all__ = ["KinematicForecaster", "VarianceParts", "DEFAULT_WEIGHTS"]

#: Weights (w0, w1, w2, w3) of the variance parts, fitted on simulated flights (see module docstring).
DEFAULT_WEIGHTS: dict[str, tuple[float, float, float, float]] = {
    "cv": (1.114, 0.225, 1.148, 0.115),
    "ca": (0.734, 0.112, 0.0, 0.0),
}


@dataclass(frozen=True)
class VarianceParts:
    """The unweighted parts of the per-axis forecast variance, each (B, H, 3)."""

    state: FloatArray
    jerk: FloatArray
    ignored_acceleration: FloatArray
    acceleration_uncertainty: FloatArray

    def combine(self, weights: tuple[float, float, float, float]) -> FloatArray:
        """sum_i w_i part_i, (B, H, 3)."""
        w0, w1, w2, w3 = weights
        return w0 * self.state + w1 * self.jerk + w2 * self.ignored_acceleration + w3 * self.acceleration_uncertainty


class KinematicForecaster:
    """Extrapolate the Kalman front end's last state at constant velocity or acceleration.

    Parameters
    ----------
    kind : {"cv", "ca"}
        Constant velocity or constant acceleration extrapolation.
    frontend : KalmanFrontEnd or None
        The filter; by default a constant-acceleration filter that estimates the noise itself.
    weights : tuple of 4 floats or None
        Weights of the variance parts (see the module docstring); None takes ``DEFAULT_WEIGHTS``.
    """

    min_samples = 5

    def __init__(
        self,
        kind: str = "cv",
        frontend: KalmanFrontEnd | None = None,
        weights: tuple[float, float, float, float] | None = None,
    ) -> None:
        self.kind = check_choice("kind", kind, ("cv", "ca"))
        if frontend is not None and not isinstance(frontend, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {type(frontend).__name__}")
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        w = DEFAULT_WEIGHTS[kind] if weights is None else tuple(float(x) for x in weights)
        if len(w) != 4 or not all(np.isfinite(x) and x >= 0 for x in w):
            raise ValidationError(f"weights must be four finite non-negative numbers; got {weights!r}")
        self.weights: tuple[float, float, float, float] = w  # type: ignore[assignment]
        self.name = kind

    def __repr__(self) -> str:
        return f"KinematicForecaster(kind={self.kind!r}, frontend={self.frontend!r}, weights={self.weights!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        pos, vel, parts = self.forecast_parts(times, positions, future_times)
        var = parts.combine(self.weights)
        cov = np.zeros(pos.shape + (3,))
        idx = np.arange(3)
        cov[..., idx, idx] = np.maximum(var, 1e-12)
        return Forecast(future_times, pos, vel, cov, self.name)

    def forecast_parts(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, VarianceParts]:
        """Positions (B, H, 3), velocities (B, H, 3) and the unweighted variance parts."""
        st = self.frontend.filter_last(times, positions)
        tau = future_times - st.time[:, None]  # (B, H)
        m, P = st.mean, st.cov  # (B, 3, n), (B, n, n)
        n = m.shape[-1]
        p, v = m[..., 0], m[..., 1]
        a = m[..., 2] if n == 3 else np.zeros_like(p)
        t1 = tau[..., None]  # (B, H, 1)
        use_a = self.kind == "ca" and n == 3
        # Jacobian of the extrapolation w.r.t. the per-axis state: (B, H, n)
        J = np.zeros(tau.shape + (n,))
        J[..., 0] = 1.0
        J[..., 1] = tau
        if use_a:
            J[..., 2] = 0.5 * tau**2
        pos = p[:, None] + v[:, None] * t1
        vel = np.broadcast_to(v[:, None], pos.shape).copy()
        if use_a:
            pos = pos + 0.5 * a[:, None] * t1**2
            vel = vel + a[:, None] * t1
        ones = np.ones(pos.shape)
        state = np.einsum("bhi,bij,bhj->bh", J, P, J)[..., None] * ones
        q = st.process_density[:, None]
        jerk = (q * tau**5 / 20.0 if n == 3 else q * tau**3 / 3.0)[..., None] * ones
        zero = np.zeros(pos.shape)
        if not use_a and n == 3:
            ignored = a[:, None] ** 2 * t1**4 / 4.0
            a_unc = (P[:, None, 2, 2] * tau**4 / 4.0)[..., None] * ones
        else:
            ignored, a_unc = zero, zero
        return pos, vel, VarianceParts(state, jerk, ignored, a_unc)
