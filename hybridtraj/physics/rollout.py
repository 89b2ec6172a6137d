"""Roll a fitted quadrotor forward under a decaying manoeuvre: the forecast's mean and its samples.

What the unknown pilot or autopilot will command is modelled as the same Ornstein-Uhlenbeck manoeuvre
the moving-horizon fit assumed: the commanded acceleration relaxes from the one estimated now,
``a_sp(tau) = exp(-tau / T) a_now`` (the process's mean; its noise enters the covariance in closed
form), on top of steady flight (gravity and drag compensated). The vehicle then flies it with its own
physics: the thrust vector is saturated by the tilt and collective limits, the attitude follows through
the attitude loop and the lagged rate loop, drag acts on the velocity. All in NumPy, vectorised over
every history and sample.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import FloatArray, check_positive
from ..exceptions import ValidationError
from .control import ControllerGains, design_gains, saturate_thrust, thrust_inputs
from .dynamics import drag_acceleration, rk4_step, rotation
from .params import G, QuadrotorParams

__all__ = ["attitude_for", "rollout", "manoeuvre_variance"]


def attitude_for(f: FloatArray) -> FloatArray:
    """Quaternions (F, 4), yaw zero, whose body z axis points along thrust vectors f (F, 3)."""
    bz = f / np.linalg.norm(f, axis=1, keepdims=True)
    axis = np.column_stack([-bz[:, 1], bz[:, 0], np.zeros(len(bz))])  # e_z x b_z
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, bz[:, 2])
    axis = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    return np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])


def rollout(
    position: FloatArray,
    velocity: FloatArray,
    acceleration: FloatArray,
    params: QuadrotorParams,
    *,
    duration: float,
    dt: float,
    manoeuvre_time: float,
    gains: ControllerGains | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fly F vehicles from (p, v, a) (F, 3) each for ``duration`` seconds in steps of ``dt``.

    The initial attitude and collective are those that give acceleration ``a`` at velocity ``v`` (within
    the limits); the commanded acceleration relaxes as exp(-tau / manoeuvre_time), the mean of the
    manoeuvre process (its noise is accounted for in closed form, :func:`manoeuvre_variance`). Returns
    times (K,) from 0, positions and velocities (F, K, 3).
    """
    position, velocity, acceleration = (np.asarray(a, dtype=float) for a in (position, velocity, acceleration))
    if (
        position.ndim != 2
        or position.shape[1] != 3
        or velocity.shape != position.shape
        or acceleration.shape != (position.shape)
    ):
        raise ValidationError(
            "position, velocity and acceleration must each have shape (F, 3); got "
            f"{position.shape}, {velocity.shape} and {acceleration.shape}"
        )
    duration = check_positive("duration", duration, allow_zero=True)
    dt = check_positive("dt", dt)
    manoeuvre_time = check_positive("manoeuvre_time", manoeuvre_time)
    F = position.shape[0]
    prm = params.broadcast(F)
    if gains is None:  # each vehicle's own (the attitude gain follows its rate loop)
        gains = design_gains(prm)
    # RK4 on the rate loop (pole -1/tau) and the attitude loop is stable while a step is within about 2.5
    # time constants: a vehicle with a faster rate loop than the step allows is flown in substeps
    tau = float(np.min(np.asarray(prm.rate_time_constant, dtype=float)))
    n_sub = max(1, int(np.ceil(dt / (2.0 * tau) - 1e-9)))
    K = int(np.ceil(duration / dt - 1e-9)) + 1
    drag = np.asarray(prm.drag_xy, dtype=float)[:, None]
    ez = np.array([0.0, 0.0, G])
    x = np.zeros((F, 13))
    x[:, 0:3], x[:, 3:6] = position, velocity
    x[:, 6:10] = attitude_for(saturate_thrust(acceleration + ez + drag * velocity, prm))
    for _ in range(2):  # the body-frame drag depends on the attitude: a short fixed-point iteration
        drag_b = drag_acceleration(rotation(x[:, 6:10]), velocity, prm)
        x[:, 6:10] = attitude_for(saturate_thrust(acceleration + ez + drag_b, prm))
    phi = float(np.exp(-dt / manoeuvre_time))
    h, phi_h = dt / n_sub, float(np.exp(-dt / n_sub / manoeuvre_time))
    a_sp = np.asarray(acceleration, dtype=float).copy()
    P = np.empty((F, K, 3))
    V = np.empty((F, K, 3))
    P[:, 0], V[:, 0] = position, velocity
    for k in range(1, K):
        a_sub = a_sp
        for _ in range(n_sub):  # one step of dt, unless the rate loop asks for substeps
            f = saturate_thrust(a_sub + ez + drag_acceleration(rotation(x[:, 6:10]), x[:, 3:6], prm), prm)
            u = thrust_inputs(x[:, 6:10], f, gains, prm, yaw_ref=None)
            x = rk4_step(x, u, h, prm)
            a_sub = phi_h * a_sub
        P[:, k], V[:, k] = x[:, 0:3], x[:, 3:6]
        a_sp = phi * a_sp
    return dt * np.arange(K, dtype=float), P, V


def manoeuvre_variance(tau: FloatArray, std: float, time_constant: float) -> FloatArray:
    """Variance (per axis, m^2) of the position after ``tau`` seconds due to the manoeuvre process alone:
    an Ornstein-Uhlenbeck acceleration of standard deviation ``std`` and time constant T, integrated
    twice from a known state (Singer's model, 1970; alpha = 1 / T, q = 2 alpha std^2):

        q / (2 alpha^5) [1 - e^(-2 alpha tau) + 2 alpha tau + 2 alpha^3 tau^3 / 3 - 2 alpha^2 tau^2
                         - 4 alpha tau e^(-alpha tau)]

    The bracket's terms cancel to (alpha tau)^5 / 10 for small alpha tau, so below alpha tau = 0.1 its
    Taylor series (terms 5 to 16) stands in: the closed form loses digits as (alpha tau)^5 shrinks, all of
    them below alpha tau ~ 1e-3, where it went negative (a time constant of 3000 s gave -1e-3 m^2 a second
    ahead).
    """
    al = 1.0 / check_positive("time_constant", time_constant)
    std = check_positive("std", std, allow_zero=True)
    tau = np.asarray(tau, dtype=float)
    ok = np.isfinite(tau) & (tau >= 0)  # before 0 the formula would give a negative variance
    if not np.all(ok):
        bad = tau[~ok].ravel()[0]
        raise ValidationError(f"tau must hold non-negative, finite times ahead (s); got {bad:g}")
    q = 2 * al * std**2
    x = al * tau
    closed = 1 - np.exp(-2 * x) + 2 * x + 2 * x**3 / 3 - 2 * x**2 - 4 * x * np.exp(-x)
    series = x**5 * np.polyval(_SERIES[::-1], np.minimum(x, _SERIES_BELOW))
    return q / (2 * al**5) * np.where(x < _SERIES_BELOW, series, closed)


#: Below this alpha tau, manoeuvre_variance's bracket is summed as its Taylor series (the next term, 17, is
#: below 1e-16 of the sum there, where the closed form has lost about 1e-10 to cancellation).
_SERIES_BELOW = 0.1
#: Its coefficients of x^5 ... x^16: (-1)^(n+1) (2^n / n! - 4 / (n - 1)!) for x^n.
_SERIES = np.array([(-1) ** (n + 1) * (2.0**n / math.factorial(n) - 4.0 / math.factorial(n - 1)) for n in range(5, 17)])
