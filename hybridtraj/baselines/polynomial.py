"""Least-squares polynomial extrapolation over the recent window, with a calibrated covariance.

Each axis of each history is fitted with a polynomial of degree ``d`` in u = (t - t_last) / T
(T = the window's span, for conditioning), by ordinary least squares; the forecast evaluates it at the
future times. The fit is made relative to each history's last position (so a forecast does not depend on
the origin of position) and solved by QR, without forming X^T X (whose condition number is that of X
squared): it is the least-squares fit ``numpy.linalg.lstsq`` gives.

The covariance of a forecast point tau ahead is a weighted sum of four parts, as the kinematic forecasters'
(:class:`~hybridtraj.baselines.kinematic.VarianceParts`, whose field names are theirs):

    w0 s^2 phi^T (X^T X)^-1 phi I    ``state``: the fit's own variance, s^2 the residual variance pooled over
                                     the axes (n - d - 1 degrees of freedom per axis) or the noise told
    w1 tau^(2d+1) / (d!^2 (2d+1)) I  ``jerk``: manoeuvres to come, white noise of unit density on the
                                     (d+1)-th derivative (for d = 2 the white-noise jerk's tau^5 / 20)
    w2 u u^T                         ``u``: what the fit of the next degree adds to the forecast (the term this
                                     one ignores, along its direction)
    w3 c^2 tau^2 I                   ``acceleration_uncertainty``: the backcast, how fast a fit of this history
                                     loses it: the same fit on the first two thirds of the span, extrapolated
                                     over the last third, gives c^2, its squared error there beyond what the
                                     noise explains, per unit of squared lead (pooled over the axes)

The fit's own variance alone (weights :data:`FIT_ONLY`) is exact when the motion is a polynomial of the
degree, and says nothing of anything else: on the recorded dev flights its 95% ellipsoid held the truth 1 s
ahead in 5% / 12% / 40% of windows at 0 / 0.05 / 0.2 m of noise. The default weights
(:data:`DEFAULT_WEIGHTS`, degrees 1-4; other degrees get the fit's own variance alone) were fitted as the
kinematic ones are (:func:`hybridtraj.calibration.fit_weights`: Gaussian likelihood of the forecast errors
over all steps at 0 / 0.05 / 0.1 / 0.2 m, then one common factor for 95% at 1 s at 0.05 m), on
:func:`hybridtraj.calibration.calibration_flights` (60 simulated flights of the shipped learned model's
training mix with its truth jitter; ``python -m hybridtraj.calibration`` refits and prints them). None of the
recorded dev flights took part. On them, 1 s ahead at 0 / 0.05 / 0.2 m, degree 2 holds the truth in 95.0 /
95.1 / 96.5% of windows (95.0-100% over the ten steps; wide in the first ones), degree 1 in 95.6 / 95.9 / 97.1%,
degree 3 in 89.9 / 90.3 / 96.6%, degree 4 in 65.5 / 89.1 / 99.7% (its extrapolation outruns its parts).

A step between samples longer than ``max_gap`` starts the fit over, as it restarts the Kalman front
end: only the samples after the last such gap are fitted. When fewer than ``degree + 2`` are left, the
forecast restarts as the front end does, at the last sample with no velocity known: its position is
held, with a variance of the noise told (``noise_std``; none where it is not told, as there is no fit to
estimate it from) plus (15 m/s x the time ahead)^2 per axis (the filter's prior on the velocity,
:data:`~hybridtraj.estimators.kalman.DEFAULT_INIT_STD`), not weighted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validation import FloatArray, check_future_times, check_histories, check_int, check_positive
from ..estimators.kalman import DEFAULT_INIT_STD, last_restart
from ..types import Forecast
from .kinematic import VarianceParts, _weights

__all__ = ["PolynomialForecaster", "DEFAULT_WEIGHTS", "FIT_ONLY"]

#: Weights (w0, w1, w2, w3) of the variance parts per degree, fitted on simulated flights (module docstring).
DEFAULT_WEIGHTS: dict[int, tuple[float, float, float, float]] = {
    1: (16.98, 0.0835, 1.587, 1.021),
    2: (10.94, 5.079, 1.476, 2.424),
    3: (4.317, 569.4, 0.5566, 0.9401),
    4: (4.118, 28.24, 0.2022, 0.3243),
}

#: The weights of the fit's own covariance alone (the covariance of degrees without fitted weights).
FIT_ONLY = (1.0, 0.0, 0.0, 0.0)


class PolynomialForecaster:
    """Polynomial least-squares fit of the history, extrapolated.

    Parameters
    ----------
    degree : int
        Polynomial degree (1: line, 2: parabola, ...).
    noise_std : float or None
        Known measurement noise (m); None uses the fit's residuals.
    max_gap : float
        A step between samples longer than this (s) starts the fit over (default: never).
    weights : tuple of 4 floats or None
        Weights of the variance parts (see the module docstring); None takes ``DEFAULT_WEIGHTS[degree]``
        (:data:`FIT_ONLY`, the fit's own variance, for a degree without fitted weights); ``FIT_ONLY`` gives
        the fit's own covariance at any degree.
    """

    def __init__(
        self,
        degree: int = 2,
        noise_std: float | None = None,
        max_gap: float = math.inf,
        weights: tuple[float, float, float, float] | None = None,
    ) -> None:
        # each assignment is checked (__setattr__), here and after construction
        self.degree = degree
        self.noise_std = noise_std
        self.max_gap = max_gap
        self.weights = weights
        self.name = "poly"

    def __setattr__(self, name: str, value: Any) -> None:
        # a setting changed after construction (``forecaster.degree = 3``) is checked as the constructor checks it
        if name == "degree":
            value = check_int("degree", value, 1)
        elif name == "noise_std":
            value = None if value is None else check_positive("noise_std", value, allow_zero=True)
        elif name == "max_gap":
            value = check_positive("max_gap", value, allow_inf=True)
        elif name == "weights":
            value = None if value is None else _weights(value)
        object.__setattr__(self, name, value)

    @property
    def min_samples(self) -> int:
        """``degree + 2``: the fit's parameters and one degree of freedom for the residual variance."""
        return self.degree + 2

    def __repr__(self) -> str:
        gap = "" if self.max_gap == math.inf else f", max_gap={self.max_gap!r}"
        weights = "" if self.weights is None else f", weights={self.weights!r}"
        return f"PolynomialForecaster(degree={self.degree!r}, noise_std={self.noise_std!r}{gap}{weights})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`).

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples`
            (``degree + 2``).
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), strictly increasing along each row, after the row's last sample time.

        Returns
        -------
        Forecast
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), ``position_cov`` (B, H, 3, 3) from
            the variance parts weighted by ``weights`` (see the module docstring).
        """
        times, positions = check_histories(times, positions)
        future_times = check_future_times(times[:, -1], future_times)
        pos, vel, parts, fresh = self._parts(times, positions, future_times)
        cov = parts.combine(self._active_weights())
        # a restarted history's prior is the front end's, not a fitted part: it is not weighted
        cov[fresh] = np.maximum(parts.state[fresh], 1e-12)[..., None, None] * np.eye(3)
        return Forecast(future_times, pos, vel, cov, self.name)

    def forecast_parts(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, VarianceParts]:
        """Positions (B, H, 3), velocities (B, H, 3) and the unweighted variance parts (see the module
        docstring).

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples`.
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), after each row's last sample time.

        Returns
        -------
        positions : (B, H, 3) ndarray
            Extrapolated positions (m).
        velocities : (B, H, 3) ndarray
            Extrapolated velocities (m/s).
        parts : VarianceParts
            ``state``, the fit's own variance; ``jerk``, the unit-density term of manoeuvres to come; ``u``, what
            the next degree's fit adds (m); ``acceleration_uncertainty``, the backcast's part (m^2 each, but
            ``jerk`` in s^(2d+1): its weight is a density, m^2 / s^(2d+1)). A history restarted after a gap
            (fewer than ``degree + 2`` samples fitted) holds its prior in ``state`` and nothing in the other
            parts; :meth:`predict` does not weight it.
        """
        times, positions = check_histories(times, positions)
        future_times = check_future_times(times[:, -1], future_times)
        pos, vel, parts, _ = self._parts(times, positions, future_times)
        return pos, vel, parts

    def _active_weights(self) -> tuple[float, float, float, float]:
        if self.weights is not None:
            return self.weights
        return DEFAULT_WEIGHTS.get(self.degree, FIT_ONLY)

    def _parts(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, VarianceParts, np.ndarray]:
        """Positions, velocities, the unweighted parts and which histories restarted (fewer than
        ``degree + 2`` samples since the last gap), for checked inputs."""
        B, N = times.shape
        H = future_times.shape[1]
        d = self.degree
        t_last = times[:, -1:]
        # the samples after the last gap longer than max_gap (all of them when there is none)
        start = last_restart(times, self.max_gap)  # (B,)
        n_fit = N - start
        fresh = n_fit < self.min_samples  # too few samples since a gap: restart from the last one
        pos = np.zeros((B, H, 3))
        vel = np.zeros((B, H, 3))
        state = np.zeros((B, H))
        nxt = np.zeros((B, H, 3))
        back = np.zeros((B, H))
        ahead = future_times - t_last  # (B, H), s
        fit = np.flatnonzero(~fresh)
        if fit.size:
            t, f_t = times[fit], future_times[fit]
            p = positions[fit] - positions[fit, -1:]  # relative to the last sample: no origin of position
            w = (np.arange(N) >= start[fit, None]).astype(np.float64)  # (b, N): 1 for the samples fitted
            t_first = np.take_along_axis(t, start[fit, None], axis=1)
            span = t[:, -1:] - t_first  # > 0: at least degree + 2 increasing samples
            u = (t - t[:, -1:]) / span  # (b, N) in [-1, 0] for the samples fitted
            uf = (f_t - t[:, -1:]) / span  # (b, H)
            V, Vf = _vander(u, d + 2), _vander(uf, d + 2)  # the degree's columns and the next one's
            X, Phi = V[..., : d + 1], Vf[..., : d + 1]  # (b, N, d+1), (b, H, d+1)
            coef, R = _lstsq(X, w, p)
            resid = (p - X @ coef) * w[..., None]
            dof = n_fit[fit] - d - 1
            if self.noise_std is None:
                s2 = np.sum(resid**2, axis=(1, 2)) / (3 * dof)
            else:
                s2 = np.full(fit.size, max(self.noise_std, 1e-6) ** 2)
            dPhi = np.concatenate([np.zeros(uf.shape + (1,)), Vf[..., :d] * np.arange(1, d + 1)], axis=-1)
            pos[fit] = Phi @ coef + positions[fit, -1:]
            vel[fit] = dPhi / span[..., None] @ coef
            a = Phi @ np.linalg.inv(R)  # phi^T (X^T X)^-1 phi = |phi^T R^-1|^2
            state[fit] = np.sum(a * a, axis=-1) * s2[:, None]
            # the next degree's fit (d + 2 parameters: exact through d + 2 samples at the least)
            coef1, _ = _lstsq(V, w, p)
            nxt[fit] = Vf @ coef1 - Phi @ coef
            back[fit] = self._backcast(t, X, u, w, p, s2)[:, None] * ahead[fit] ** 2
        jerk = ahead ** (2 * d + 1) / (math.factorial(d) ** 2 * (2 * d + 1))
        if fresh.any():
            noise2 = 0.0 if self.noise_std is None else self.noise_std**2
            pos[fresh] = positions[fresh, -1][:, None, :]
            vel[fresh] = 0.0
            state[fresh] = noise2 + (DEFAULT_INIT_STD[0] * ahead[fresh]) ** 2
            jerk[fresh] = 0.0
        return pos, vel, VarianceParts(state, jerk, nxt, back), fresh

    def _backcast(
        self, t: FloatArray, X: FloatArray, u: FloatArray, w: FloatArray, p: FloatArray, s2: FloatArray
    ) -> FloatArray:
        """c^2 (m^2 / s^2) per history, for the part c^2 tau^2: the same fit on the first two thirds of the span,
        extrapolated over the last third, and its squared errors there beyond what the noise explains (s2 times
        1 + the extrapolation's own variance factor, s2 that fit's residual variance or the noise told), per unit
        of the squared lead past the last sample it fitted. Zero where the first two thirds hold fewer than
        ``degree + 2`` samples."""
        d = self.degree
        wb = w * (u <= -1.0 / 3.0)
        ok = wb.sum(axis=1) >= d + 2
        wb = np.where(ok[:, None], wb, w)  # too few: any design that solves (its part is zero)
        coef, R = _lstsq(X, wb, p)
        held = w - wb  # (b, N): 1 for the last third
        r2 = np.sum((p - X @ coef) ** 2, axis=-1)  # (b, N)
        err2 = r2 * held
        if self.noise_std is None:
            s2b = np.sum(r2 * wb, axis=1) / (3 * np.maximum(wb.sum(axis=1) - d - 1, 1))
        else:
            s2b = s2
        a = X @ np.linalg.inv(R)  # the backcast's variance at each sample is s2 |a|^2
        explained = 3 * s2b * np.sum(held * (1.0 + np.sum(a * a, axis=-1)), axis=1)
        t_cut = np.max(np.where(wb > 0, t, -np.inf), axis=1, keepdims=True)
        den = np.sum((np.maximum(t - t_cut, 0.0) * held) ** 2, axis=1)
        excess = np.maximum(np.sum(err2, axis=1) - explained, 0.0)
        return np.where(ok & (den > 0), excess / (3 * np.where(den > 0, den, 1.0)), 0.0)


def _vander(u: FloatArray, k: int) -> FloatArray:
    """The powers u^0 .. u^(k-1) along a new last axis (products, not ``**``: a fifth of the time)."""
    V = np.empty(u.shape + (k,))
    V[..., 0] = 1.0
    for j in range(1, k):
        V[..., j] = V[..., j - 1] * u
    return V


def _lstsq(X: FloatArray, w: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The least-squares fit of the design X (b, N, k) through the samples of weight 1 in w (b, N), by QR of the
    weighted design (R invertible: at least k distinct samples fitted): its coefficients (b, k, 3) and R (b, k, k),
    whose inverse's rows give phi^T (X^T X)^-1 phi = |phi^T R^-1|^2."""
    Q, R = np.linalg.qr(X * w[..., None])
    return np.linalg.solve(R, np.swapaxes(Q, 1, 2) @ (p * w[..., None])), R
