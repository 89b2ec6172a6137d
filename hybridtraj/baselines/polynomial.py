"""Least-squares polynomial extrapolation over the recent window.

Each axis of each history is fitted with a polynomial of degree ``d`` in tau = (t - t_last) / T
(T = the window's span, for conditioning), by ordinary least squares; the forecast evaluates it at the
future times. The covariance comes from the fit: with residual variance s^2 pooled over the axes
(or the known noise variance when given), the coefficients have covariance s^2 (X^T X)^-1 and a forecast
point phi(tau)^T s^2 (X^T X)^-1 phi(tau) per axis. That is the uncertainty of the fit only: it says
nothing of manoeuvres to come, so it is narrow a second ahead (the comparison tables show it).
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray, check_int, check_positive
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
    """

    def __init__(self, degree: int = 2, noise_std: float | None = None) -> None:
        self.degree = check_int("degree", degree, 1)
        self.noise_std = None if noise_std is None else check_positive("noise_std", noise_std, allow_zero=True)
        self.name = "poly"
        self.min_samples = self.degree + 2

    def __repr__(self) -> str:
        return f"PolynomialForecaster(degree={self.degree!r}, noise_std={self.noise_std!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        B, N = times.shape
        d = self.degree
        t_last = times[:, -1:]
        span = np.maximum(times[:, -1:] - times[:, :1], 1e-9)
        u = (times - t_last) / span  # (B, N) in [-1, 0]
        powers = np.arange(d + 1)
        X = u[..., None] ** powers  # (B, N, d+1)
        XtX = np.swapaxes(X, 1, 2) @ X
        # Tikhonov-free solve; tiny ridge only guards exactly singular designs
        XtX = XtX + 1e-12 * np.eye(d + 1)
        coef = np.linalg.solve(XtX, np.swapaxes(X, 1, 2) @ positions)  # (B, d+1, 3)
        resid = positions - X @ coef
        dof = max(N - d - 1, 1)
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
        cov = var[..., None, None] * np.eye(3)
        return Forecast(future_times, pos, vel, cov, self.name)
