"""Kinematic motion models for the Kalman front end.

Each axis is an independent chain of integrators driven by continuous white noise on its highest
derivative (Singer / Bar-Shalom "white-noise jerk" for constant acceleration, "white-noise
acceleration" for constant velocity). A model gives the exact discretisation ``F(dt)`` and ``Q(dt)``
for any step, so irregular timestamps need no resampling:

    x(t + dt) = F(dt) x(t) + w,    w ~ N(0, Q(dt)),
    F_ij = dt^(j-i) / (j-i)!                                   (j >= i)
    Q_ij = q dt^(2n-1-i-j) / ((2n-1-i-j) (n-1-i)! (n-1-j)!)    (Van Loan's integral, closed form)

with n the number of states per axis and ``q`` the power spectral density of the driving noise
(m^2/s^3 for white acceleration, m^2/s^5 for white jerk). ``F`` and ``Q`` accept a scalar or an
array of steps and broadcast over it.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from .._validation import FloatArray, as_float_array, check_finite, check_positive

__all__ = ["KinematicModel", "ConstantVelocity", "ConstantAcceleration", "transition_matrix", "process_noise"]


def transition_matrix(dt: FloatArray | float, order: int) -> FloatArray:
    """State transition F(dt) of an ``order``-state integrator chain, shape (*dt.shape, order, order).

    Parameters
    ----------
    dt : float or ndarray
        Step(s) (s), any shape; not checked (a negative step propagates backwards exactly).
    order : int
        States per axis: 2 (position, velocity) or 3 (position, velocity, acceleration).
    """
    dt = np.asarray(dt, dtype=np.float64)
    F = np.zeros(dt.shape + (order, order))
    for i in range(order):
        for j in range(i, order):
            F[..., i, j] = dt ** (j - i) / factorial(j - i)
    return F


def process_noise(dt: FloatArray | float, order: int, q: float) -> FloatArray:
    """Discrete process noise Q(dt) for continuous white noise of density ``q`` on the highest derivative.

    Parameters
    ----------
    dt : float or ndarray
        Step(s) (s), any shape; not checked.
    order : int
        States per axis: 2 (position, velocity) or 3 (position, velocity, acceleration).
    q : float
        Power spectral density of the driving noise (m^2/s^3 for order 2, m^2/s^5 for order 3).

    Returns
    -------
    ndarray
        Shape (*dt.shape, order, order).
    """
    dt = np.asarray(dt, dtype=np.float64)
    Q = np.empty(dt.shape + (order, order))
    n = order
    for i in range(n):
        for j in range(n):
            p = 2 * n - 1 - i - j
            Q[..., i, j] = q * dt**p / (p * factorial(n - 1 - i) * factorial(n - 1 - j))
    return Q


@dataclass(frozen=True)
class KinematicModel:
    """An integrator chain per axis with white noise of density ``q`` on its highest derivative.

    Parameters
    ----------
    order : int
        States per axis: 2 (position, velocity) or 3 (position, velocity, acceleration).
    q : float
        Power spectral density of the driving noise (m^2/s^3 for order 2, m^2/s^5 for order 3).
    """

    order: int
    q: float

    def __post_init__(self) -> None:
        if isinstance(self.order, bool) or not isinstance(self.order, (int, np.integer)) or self.order not in (2, 3):
            raise ValueError(f"order must be 2 (constant velocity) or 3 (constant acceleration); got {self.order!r}")
        object.__setattr__(self, "q", check_positive("q", self.q))

    def F(self, dt: FloatArray | float) -> FloatArray:
        """Transition matrix for step(s) ``dt`` (s), shape (*dt.shape, order, order).

        Parameters
        ----------
        dt : float or array_like
            Finite, non-negative step(s) (s), any shape.
        """
        return transition_matrix(self._dt(dt), self.order)

    def Q(self, dt: FloatArray | float) -> FloatArray:
        """Process-noise covariance for step(s) ``dt`` (s), shape (*dt.shape, order, order).

        Parameters
        ----------
        dt : float or array_like
            Finite, non-negative step(s) (s), any shape.
        """
        return process_noise(self._dt(dt), self.order, self.q)

    @staticmethod
    def _dt(dt: FloatArray | float) -> FloatArray:
        arr = as_float_array("dt", dt)
        check_finite("dt", arr)
        if (arr < 0).any():
            raise ValueError(f"dt must be non-negative (seconds); got minimum {arr.min()}")
        return arr


def ConstantVelocity(q: float) -> KinematicModel:
    """Constant velocity (white-noise acceleration of density ``q``, m^2/s^3).

    Parameters
    ----------
    q : float
        Positive power spectral density of the white-noise acceleration (m^2/s^3).

    Returns
    -------
    KinematicModel
        ``KinematicModel(order=2, q=q)``.
    """
    return KinematicModel(order=2, q=q)


def ConstantAcceleration(q: float) -> KinematicModel:
    """Constant acceleration (white-noise jerk of density ``q``, m^2/s^5).

    Parameters
    ----------
    q : float
        Positive power spectral density of the white-noise jerk (m^2/s^5).

    Returns
    -------
    KinematicModel
        ``KinematicModel(order=3, q=q)``.
    """
    return KinematicModel(order=3, q=q)
