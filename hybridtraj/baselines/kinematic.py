"""Constant-velocity and constant-acceleration forecasters behind the Kalman front end.

Both filter each history with :class:`~hybridtraj.estimators.KalmanFrontEnd` (a constant-acceleration
filter by default) and extrapolate the filtered state at the last sample:

    cv:  p(t + tau) = p + v tau
    ca:  p(t + tau) = p + v tau + a tau^2 / 2

The covariance of a forecast point is the filter's state covariance mapped through the extrapolation,
J P J^T, plus what the extrapolation does not know: the future jerk of the white-noise-jerk model,
Q(tau)[0, 0] = q tau^5 / 20, and for cv the acceleration it ignores, (a^2 + P_aa) tau^4 / 4, all per
axis. The process density ``q`` is the one the front end chose for that history (by maximum
likelihood with the default "auto"), so an agile history gets a wide cone and a steady one a narrow one.
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray, check_choice
from ..estimators.frontend import KalmanFrontEnd
from ..types import Forecast

__all__ = ["KinematicForecaster"]


class KinematicForecaster:
    """Extrapolate the Kalman front end's last state at constant velocity or acceleration.

    Parameters
    ----------
    kind : {"cv", "ca"}
        Constant velocity or constant acceleration extrapolation.
    frontend : KalmanFrontEnd or None
        The filter; by default a constant-acceleration filter that estimates the noise itself.
    uncertainty_scale : float
        Multiplies the forecast covariance's model-error part (the future-jerk and, for cv, the
        ignored-acceleration terms). 1 is the model's own figure.
    """

    min_samples = 5

    def __init__(self, kind: str = "cv", frontend: KalmanFrontEnd | None = None, uncertainty_scale: float = 1.0) -> None:
        self.kind = check_choice("kind", kind, ("cv", "ca"))
        if frontend is not None and not isinstance(frontend, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {type(frontend).__name__}")
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        self.uncertainty_scale = float(uncertainty_scale)
        self.name = kind

    def __repr__(self) -> str:
        return f"KinematicForecaster(kind={self.kind!r}, frontend={self.frontend!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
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
        var = np.einsum("bhi,bij,bhj->bh", J, P, J)[..., None]  # (B, H, 1): the same on each axis
        q = st.process_density[:, None]
        # the future driving noise of the filter's own model, Q(tau)[0, 0]
        model = q * tau**5 / 20.0 if n == 3 else q * tau**3 / 3.0
        extra = model[..., None]
        if not use_a and n == 3:
            extra = extra + (a[:, None] ** 2 + P[:, None, None, 2, 2]) * (t1**4) / 4.0
        var = var + self.uncertainty_scale * extra
        cov = np.zeros(pos.shape + (3,))
        idx = np.arange(3)
        cov[..., idx, idx] = var
        return Forecast(future_times, pos, vel, cov, self.name)
