"""The coordinated turn: the velocity turned at a constant rate about a fixed axis, its speed held.

The textbook turn model of target tracking (constant speed and turn rate, CT), in three dimensions. From
the front end's filtered velocity v and acceleration a at the last sample, the turn rate is the part of a
normal to v divided by the speed,

    omega = v x a / |v|^2,

so a level circle of speed s and radius r gives |omega| = s / r, the circle itself. The velocity then
turns about omega (Rodrigues' rotation) and the position follows in closed form:

    v(tau) = v_par + v_perp cos(w tau) + k x v_perp sin(w tau)
    p(tau) = p + v_par tau + v_perp sin(w tau) / w + k x v_perp (1 - cos(w tau)) / w

(w = |omega|, k = omega / w, v_par and v_perp the parts of v along and across k; v_par is 0 here, as omega
is normal to v). The acceleration along v is not extrapolated: braking and speeding up belong to the
covariance, as the constant-acceleration extrapolation of noisy accelerations does more harm than good
(``ca`` on the recorded flights). Two guards keep noise from reading as a turn: below ``min_speed`` the rate
is 0 (at a hover the direction of v is noise), and its size is capped at ``max_turn_rate``.
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray

__all__ = ["MAX_TURN_RATE", "MIN_TURN_SPEED", "turn_extrapolate", "turn_rate"]

#: The cap on the turn rate's size (rad/s), chosen on simulated flights of the training mix with tight turns
#: (100 flights, seed 4242; none of the recorded ones): 2 rad/s gave the lowest mean error at 0.05 and 0.2 m
#: of noise among 1, 2, 3, 4 rad/s and no cap, and tied 3 rad/s noise-free. A 3 g circle of 5 m turns at 2.4
#: rad/s; at that rate a second of forecast turns the velocity by 115 degrees.
MAX_TURN_RATE = 2.0

#: Below this speed (m/s) the turn rate is 0: the direction of a hovering vehicle's velocity is noise.
MIN_TURN_SPEED = 0.5


def turn_rate(v: FloatArray, a: FloatArray, max_rate: float = MAX_TURN_RATE, min_speed: float = MIN_TURN_SPEED):
    """The turn rate vector omega = v x a / |v|^2 (rad/s) of velocities ``v`` and accelerations ``a``
    (..., 3), 0 below ``min_speed``, its size capped at ``max_rate``."""
    vv = np.sum(v * v, axis=-1, keepdims=True)
    fast = vv > min_speed**2
    w = np.where(fast, np.cross(v, a) / np.where(fast, vv, 1.0), 0.0)
    size = np.linalg.norm(w, axis=-1, keepdims=True)
    return w * np.minimum(1.0, max_rate / np.maximum(size, 1e-300))


def turn_extrapolate(v: FloatArray, omega: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Displacements and velocities (B, H, 3) after ``tau`` (B, H) seconds of velocities ``v`` (B, 3)
    turning at ``omega`` (B, 3) rad/s, in closed form (a straight line where omega is 0)."""
    w = np.linalg.norm(omega, axis=-1)[:, None]  # (B, 1)
    turning = w > 1e-12
    k = np.where(turning, omega / np.where(turning, w, 1.0), 0.0)  # unit axis, (B, 3)
    v_par = k * np.sum(k * v, axis=-1, keepdims=True)
    v_perp = v - v_par
    k_x_v = np.cross(k, v_perp)
    th = w * tau  # (B, H)
    w_safe = np.where(turning, w, 1.0)
    # sin(th)/w and (1 - cos(th))/w, by their series where th is tiny (and exactly tau, 0 where w is 0)
    small = th < 1e-4
    s = np.where(small, tau * (1.0 - th**2 / 6.0), np.sin(th) / w_safe)
    c = np.where(small, tau * th / 2.0, (1.0 - np.cos(th)) / w_safe)
    disp = v_par[:, None] * tau[..., None] + v_perp[:, None] * s[..., None] + k_x_v[:, None] * c[..., None]
    vel = v_par[:, None] + v_perp[:, None] * np.cos(th)[..., None] + k_x_v[:, None] * np.sin(th)[..., None]
    return disp, vel
