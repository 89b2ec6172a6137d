"""Least-squares polynomial extrapolation over the recent window.

Each axis of each history is fitted with a polynomial of degree ``d`` in tau = (t - t_last) / T
(T = the window's span, for conditioning), by ordinary least squares; the forecast evaluates it at the
future times. The fit is made relative to each history's last position (so a forecast does not depend on
the origin of position) and solved by QR, without forming X^T X (whose condition number is that of X
squared): it is the least-squares fit ``numpy.linalg.lstsq`` gives. The covariance comes from the fit:
with residual variance s^2 pooled over the axes (n - d - 1 degrees of freedom per axis, n the samples
fitted) or the known noise variance when given, the coefficients have covariance s^2 (X^T X)^-1 and a
forecast point phi(tau)^T s^2 (X^T X)^-1 phi(tau) per axis. That is the uncertainty of the fit only: it says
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
from typing import Any

import numpy as np

from .._validation import FloatArray, check_future_times, check_histories, check_int, check_positive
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
        # each assignment is checked (__setattr__), here and after construction
        self.degree = degree
        self.noise_std = noise_std
        self.max_gap = max_gap
        self.name = "poly"

    def __setattr__(self, name: str, value: Any) -> None:
        # a setting changed after construction (``forecaster.degree = 3``) is checked as the constructor checks it
        if name == "degree":
            value = check_int("degree", value, 1)
        elif name == "noise_std":
            value = None if value is None else check_positive("noise_std", value, allow_zero=True)
        elif name == "max_gap":
            value = check_positive("max_gap", value, allow_inf=True)
        object.__setattr__(self, name, value)

    @property
    def min_samples(self) -> int:
        """``degree + 2``: the fit's parameters and one degree of freedom for the residual variance."""
        return self.degree + 2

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
        times, positions = check_histories(times, positions)
        future_times = check_future_times(times[:, -1], future_times)
        B, N = times.shape
        H = future_times.shape[1]
        d = self.degree
        t_last = times[:, -1:]
        # the samples after the last gap longer than max_gap (all of them when there is none)
        start = last_restart(times, self.max_gap)  # (B,)
        n_fit = N - start
        fresh = n_fit < self.min_samples  # too few samples since a gap: restart from the last one
        powers = np.arange(d + 1)
        pos = np.zeros((B, H, 3))
        vel = np.zeros((B, H, 3))
        var = np.zeros((B, H))
        fit = np.flatnonzero(~fresh)
        if fit.size:
            t, f_t = times[fit], future_times[fit]
            p = positions[fit] - positions[fit, -1:]  # relative to the last sample: no origin of position
            w = (np.arange(N) >= start[fit, None]).astype(np.float64)  # (b, N): 1 for the samples fitted
            t_first = np.take_along_axis(t, start[fit, None], axis=1)
            span = t[:, -1:] - t_first  # > 0: at least degree + 2 increasing samples
            u = (t - t[:, -1:]) / span  # (b, N) in [-1, 0] for the samples fitted
            X = u[..., None] ** powers  # (b, N, d+1)
            Xw = X * w[..., None]
            # least squares by QR: Xw = Q R with R (d+1, d+1) invertible (n_fit >= d + 2 distinct times)
            Q, R = np.linalg.qr(Xw)
            coef = np.linalg.solve(R, np.swapaxes(Q, 1, 2) @ (p * w[..., None]))  # (b, d+1, 3)
            resid = (p - X @ coef) * w[..., None]
            dof = n_fit[fit] - d - 1
            if self.noise_std is None:
                s2 = np.sum(resid**2, axis=(1, 2)) / (3 * dof)
            else:
                s2 = np.full(fit.size, max(self.noise_std, 1e-6) ** 2)
            uf = (f_t - t[:, -1:]) / span  # (b, H)
            Phi = uf[..., None] ** powers  # (b, H, d+1)
            dPhi = np.where(powers > 0, powers * uf[..., None] ** np.maximum(powers - 1, 0), 0.0) / span[..., None]
            pos[fit] = Phi @ coef + positions[fit, -1:]
            vel[fit] = dPhi @ coef
            # phi^T (X^T X)^-1 phi = |phi^T R^-1|^2
            a = Phi @ np.linalg.inv(R)
            var[fit] = np.sum(a * a, axis=-1) * s2[:, None]  # (b, H)
        # a floor, as the kinematic forecasters': an exact polynomial (a parked vehicle, noise-free) leaves no
        # residual, and a zero covariance has no ellipsoid
        cov = np.maximum(var, 1e-12)[..., None, None] * np.eye(3)
        if fresh.any():
            ahead = future_times[fresh] - t_last[fresh]  # (b, H)
            noise2 = 0.0 if self.noise_std is None else self.noise_std**2
            pos[fresh] = positions[fresh, -1][:, None, :]
            vel[fresh] = 0.0
            cov[fresh] = (noise2 + (DEFAULT_INIT_STD[0] * ahead) ** 2)[..., None, None] * np.eye(3)
        return Forecast(future_times, pos, vel, cov, self.name)
