"""The ``quadrotor`` forecaster: fit the model to the recent history, then fly it forward.

For each history: the front end estimates the noise level (and gives a starting point); the
moving-horizon estimator (:mod:`hybridtraj.physics.mhe`) fits the quadrotor's state and inputs to the
last ``window`` seconds under the vehicle's limits; the rollout (:mod:`hybridtraj.physics.rollout`)
flies the fitted vehicle over the horizon under a relaxing manoeuvre. The covariance of every forecast
point has two parts: the fit's Gauss-Newton posterior of the current position, velocity and
acceleration carried through the physical rollout by 18 sigma points (plus and minus along each
eigenvector: deterministic, and it turns with the data), and the future manoeuvre's own spread in closed
form (Singer's model); their sum times ``covariance_scale`` (fitted on simulated flights).

In streaming use (one history at a time, each a little later than the last) the fit is warm-started
from the previous solution, shifted by the elapsed intervals.
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray, check_positive
from ..estimators.frontend import KalmanFrontEnd
from ..exceptions import ValidationError
from ..types import Forecast
from .mhe import MheSolution, MovingHorizonEstimator, bin_measurements
from .params import QuadrotorParams
from .rollout import manoeuvre_variance, rollout

__all__ = ["QuadrotorForecaster", "DEFAULT_MANOEUVRE"]

#: (standard deviation m/s^2, time constant s) of the manoeuvre process, fitted on simulated quadrotor
#: flights (``python -m hybridtraj.physics.tune``).
DEFAULT_MANOEUVRE = (2.0, 0.5)
#: Factor on the sampled covariance, fitted on simulated quadrotor flights (95% coverage at 0.05 m).
DEFAULT_COVARIANCE_SCALE = 1.0
#: Position mismatch (m) between the nominal model and a real vehicle, added to the noise in the fit.
MODEL_MISMATCH = 0.02
#: Samples farther than this many (noise + mismatch) deviations from the smoothed track are outliers.
OUTLIER_GATE = 6.0
#: The nominal vehicle of the forecaster: the tracked drone is unknown, so its limits are generous
#: (a racer's tilt and rates), its drag and rate loop those of a typical multirotor.
NOMINAL = QuadrotorParams(thrust_to_weight=4.0, max_tilt=float(np.deg2rad(70.0)), max_rate=15.0)


class QuadrotorForecaster:
    """Moving-horizon fit of a quadrotor, then a physical rollout (see module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        The nominal vehicle (its drag and limits); the tracked drone's own are unknown.
    window : float
        Seconds of history fitted.
    intervals : int
        Input intervals over the window.
    manoeuvre_std, manoeuvre_time : float
        The manoeuvre process (m/s^2, s); None takes :data:`DEFAULT_MANOEUVRE`.
    dt : float
        Step of the rollout (s).
    covariance_scale : float
        Factor on the sampled covariance.
    frontend : KalmanFrontEnd, optional
        Estimates the noise level and the starting point of each fit.
    """

    name = "quadrotor"
    min_samples = 5

    def __init__(
        self,
        params: QuadrotorParams = NOMINAL,
        *,
        window: float = 1.0,
        intervals: int = 10,
        manoeuvre_std: float | None = None,
        manoeuvre_time: float | None = None,
        dt: float = 0.05,
        covariance_scale: float = DEFAULT_COVARIANCE_SCALE,
        frontend: KalmanFrontEnd | None = None,
    ) -> None:
        self.params = params
        self.manoeuvre_std = check_positive("manoeuvre_std", DEFAULT_MANOEUVRE[0] if manoeuvre_std is None else manoeuvre_std)
        self.manoeuvre_time = check_positive(
            "manoeuvre_time", DEFAULT_MANOEUVRE[1] if manoeuvre_time is None else manoeuvre_time
        )
        self.mhe = MovingHorizonEstimator(
            params,
            window=window,
            intervals=intervals,
            manoeuvre_std=self.manoeuvre_std,
            manoeuvre_time=self.manoeuvre_time,
        )
        self.dt = check_positive("dt", dt)
        self.covariance_scale = check_positive("covariance_scale", covariance_scale)
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        self._last: tuple[float, FloatArray, MheSolution] | None = None  # (t_end, last position, solution)

    def __repr__(self) -> str:
        return (
            f"QuadrotorForecaster(window={self.mhe.window:g}, intervals={self.mhe.intervals}, "
            f"manoeuvre_std={self.manoeuvre_std:g}, manoeuvre_time={self.manoeuvre_time:g})"
        )

    def reset(self) -> None:
        """Forget the warm start."""
        self._last = None

    def fit(self, times: FloatArray, positions: FloatArray) -> tuple[FloatArray, FloatArray, list[MheSolution]]:
        """Fit every history: the last knot's (p, v, a) relative to the last sample (B, 3, 3) (rows p,
        v, a), their Gauss-Newton covariances (B, 9, 9), and the solutions."""
        B = times.shape[0]
        sigma = self.frontend.noise_variance(times, positions)
        h = self.mhe.window / self.mhe.intervals
        knots = times[:, -1:] - self.mhe.window + h * np.arange(self.mhe.intervals + 1)
        sm, _ = self.frontend.smooth_at(times, positions, np.maximum(knots, times[:, :1]), noise_std=sigma)
        # the model cannot follow a real drone to the millimetre: its mismatch adds to the noise
        sigma_fit = np.sqrt(sigma**2 + MODEL_MISMATCH**2)
        out = np.empty((B, 3, 3))
        covs = np.empty((B, 9, 9))
        sols = []
        for b in range(B):
            t, p_last = times[b], positions[b, -1]
            rel = positions[b] - p_last
            m = sm[b]  # (M + 1, 3, n)
            # outliers: samples far from the smoothed track (nearest knot, first order) are left out
            k = np.clip(np.rint((t - knots[b, 0]) / h).astype(int), 0, self.mhe.intervals)
            pred = m[k, :, 0] + m[k, :, 1] * (t - knots[b, k])[:, None]
            keep = np.linalg.norm(positions[b] - pred, axis=1) <= OUTLIER_GATE * sigma_fit[b]
            keep[-1] = True  # the frame's origin; a wild last sample is gated by the front end's state
            y, d, w = bin_measurements(t[keep], rel[keep], float(t[-1]), self.mhe.window, self.mhe.intervals)
            acc = m[..., 2] if m.shape[-1] == 3 else np.zeros(m.shape[:2])
            z0 = self.mhe.initial_guess(m[..., 1], acc, m[..., 0] - p_last)
            if B == 1 and self._last is not None:
                t_prev, p_prev, sol_prev = self._last
                steps = int(round((t[-1] - t_prev) / h))
                if 0 <= steps < self.mhe.intervals and abs(t[-1] - t_prev - steps * h) < 0.25 * h:
                    z0 = self.mhe.shift(sol_prev, steps)
                    z0[0:3] += p_prev - p_last  # into the new frame (relative to the new last sample)
            sol, cov = self.mhe.fit(y, d, w, float(sigma_fit[b]), z0)
            sols.append(sol)
            out[b, 0], out[b, 1], out[b, 2] = sol.states[-1, 0:3], sol.states[-1, 3:6], sol.accelerations[-1]
            covs[b] = cov
            if B == 1:
                self._last = (float(t[-1]), p_last.copy(), sol)
        return out, covs, sols

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        B = times.shape[0]
        if times.shape[1] < self.min_samples:
            raise ValidationError(f"times must hold at least {self.min_samples} samples per history; got {times.shape[1]}")
        state, covs, _ = self.fit(times, positions)
        tau = future_times - times[:, -1:]
        # sigma points of the fitted (p, v, a): the centre and +-sqrt(9 lambda_i) along each eigenvector
        lam, vec = np.linalg.eigh(covs)
        spread = vec * np.sqrt(9 * np.maximum(lam, 0.0))[:, None, :]  # (B, 9, 9), columns are the offsets
        offsets = np.concatenate([np.zeros((B, 1, 9)), spread.transpose(0, 2, 1), -spread.transpose(0, 2, 1)], axis=1)
        S = offsets.shape[1]
        draws = (state.reshape(B, 1, 9) + offsets).reshape(B * S, 3, 3)
        T, P, V = rollout(
            draws[:, 0],
            draws[:, 1],
            draws[:, 2],
            self.params,
            duration=float(tau.max()),
            dt=self.dt,
            manoeuvre_time=self.manoeuvre_time,
        )
        P = P.reshape(B, S, -1, 3)
        V = V.reshape(B, S, -1, 3)
        # interpolate every path at the requested times
        k = np.clip(tau / self.dt, 0, len(T) - 1)
        k0 = np.minimum(np.floor(k).astype(int), max(len(T) - 2, 0))
        k1 = np.minimum(k0 + 1, len(T) - 1)
        w = (k - k0)[:, None, :, None]
        bi = np.arange(B)[:, None, None]
        si = np.arange(S)[None, :, None]

        def at(X: FloatArray) -> FloatArray:  # (B, S, K, 3) -> (B, S, H, 3)
            return (1 - w) * X[bi, si, k0[:, None]] + w * X[bi, si, k1[:, None]]

        Ph, Vh = at(P), at(V)
        nominal = Ph[:, 0]
        dev = Ph[:, 1:] - nominal[:, None]
        cov = np.einsum("bshi,bshj->bhij", dev, dev) / (S - 1)
        cov = cov + manoeuvre_variance(tau, self.manoeuvre_std, self.manoeuvre_time)[..., None, None] * np.eye(3)
        cov = self.covariance_scale * 0.5 * (cov + np.swapaxes(cov, -1, -2)) + 1e-9 * np.eye(3)
        pos = nominal + positions[:, -1][:, None]
        return Forecast(future_times, pos, Vh[:, 0], cov, self.name)
