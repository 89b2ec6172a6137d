"""Least-squares polynomial extrapolation over the recent window.

Each axis of each history is fitted with a polynomial of degree ``d`` in tau = (t - t_last) / T
(T = the window's span, for conditioning), by ordinary least squares; the forecast evaluates it at the
future times. The covariance comes from the fit: with residual variance s^2 pooled over the axes
(or the known noise variance when given), the coefficients have covariance s^2 (X^T X)^-1 and a forecast
point phi(tau)^T s^2 (X^T X)^-1 phi(tau) per axis. That is the uncertainty of the fit only: it says
nothing of manoeuvres to come, so it is narrow a second ahead (the comparison tables show it).

A step between samples longer than ``max_gap`` starts the fit over, as it restarts the Kalman front
end: only the samples after the last such gap are fitted. When fewer than ``degree + 2`` are left, the
forecast restarts as the front end does, at the last sample with no velocity known: its position is
held, with a variance of the noise told (``noise_std``; none where it is not told, as there is no fit to
estimate it from) plus (15 m/s x the time ahead)^2 per axis (the filter's prior on the velocity,
:data:`~hybridtraj.estimators.kalman.DEFAULT_INIT_STD`).
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import FloatArray, check_int, check_positive
from ..estimators.kalman import DEFAULT_INIT_STD, last_restart
from ..types import Forecast

__all__ = ["PolynomialForecaster"]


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
    """

    def __init__(self, degree: int = 2, noise_std: float | None = None, max_gap: float = math.inf) -> None:
        self.degree = check_int("degree", degree, 1)
        self.noise_std = None if noise_std is None else check_positive("noise_std", noise_std, allow_zero=True)
        self.max_gap = check_positive("max_gap", max_gap, allow_inf=True)
        self.name = "poly"
        self.min_samples = self.degree + 2

    def __repr__(self) -> str:
        gap = "" if self.max_gap == math.inf else f", max_gap={self.max_gap!r}"
        return f"PolynomialForecaster(degree={self.degree!r}, noise_std={self.noise_std!r}{gap})"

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
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), an isotropic ``position_cov``
            (B, H, 3, 3) from the fit (see the module docstring).
        """
        B, N = times.shape
        d = self.degree
        t_last = times[:, -1:]
        # the samples after the last gap longer than max_gap (all of them when there is none)
        start = last_restart(times, self.max_gap)  # (B,)
        w = (np.arange(N) >= start[:, None]).astype(np.float64)  # (B, N): 1 for the samples fitted
        n_fit = N - start
        t_first = np.take_along_axis(times, start[:, None], axis=1)
        span = np.maximum(times[:, -1:] - t_first, 1e-9)
        u = (times - t_last) / span  # (B, N) in [-1, 0] for the samples fitted
        powers = np.arange(d + 1)
        X = u[..., None] ** powers  # (B, N, d+1)
        Xw = X * w[..., None]
        XtX = np.swapaxes(Xw, 1, 2) @ X
        # Tikhonov-free solve; tiny ridge only guards exactly singular designs
        XtX = XtX + 1e-12 * np.eye(d + 1)
        coef = np.linalg.solve(XtX, np.swapaxes(Xw, 1, 2) @ positions)  # (B, d+1, 3)
        resid = (positions - X @ coef) * w[..., None]
        dof = np.maximum(n_fit - d - 1, 1)
        if self.noise_std is None:
            s2 = np.sum(resid**2, axis=(1, 2)) / (3 * dof)
        else:
            s2 = np.full(B, max(self.noise_std, 1e-6) ** 2)
        uf = (future_times - t_last) / span  # (B, H)
        Phi = uf[..., None] ** powers  # (B, H, d+1)
        dPhi = np.where(powers > 0, powers * uf[..., None] ** np.maximum(powers - 1, 0), 0.0) / span[..., None]
        pos = Phi @ coef
        vel = dPhi @ coef
        inv = np.linalg.inv(XtX)
        var = np.einsum("bhi,bij,bhj->bh", Phi, inv, Phi) * s2[:, None]  # (B, H)
        # a floor, as the kinematic forecasters': an exact polynomial (a parked vehicle, noise-free) leaves no
        # residual, and a zero covariance has no ellipsoid
        cov = np.maximum(var, 1e-12)[..., None, None] * np.eye(3)
        fresh = n_fit < self.min_samples  # too few samples since a gap: restart from the last one
        if fresh.any():
            ahead = future_times[fresh] - t_last[fresh]  # (b, H)
            noise2 = 0.0 if self.noise_std is None else self.noise_std**2
            pos[fresh] = positions[fresh, -1][:, None, :]
            vel[fresh] = 0.0
            cov[fresh] = (noise2 + (DEFAULT_INIT_STD[0] * ahead) ** 2)[..., None, None] * np.eye(3)
        return Forecast(future_times, pos, vel, cov, self.name)
