"""Quadrotor rigid-body dynamics in NumPy, vectorised over a batch of vehicles.

State ``x`` (..., 13): position p (m), velocity v (m/s), attitude quaternion q = (w, x, y, z) rotating
body to world (z up), body rates w (rad/s). Input ``u`` (..., 4): mass-normalised collective thrust c
(m/s^2) and the commanded body rates w_cmd (rad/s), which the rate loop follows with a first-order lag:

    p' = v
    v' = c R(q) e_z - g e_z - R diag(d_xy, d_xy, d_z) R^T v
    q' = q (x) (0, w) / 2
    w' = (w_cmd - w) / tau

These functions are the simulator's and the rollout's; :mod:`hybridtraj.physics.model` builds the same
equations in CasADi (the tests check that both agree).
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from .params import G, QuadrotorParams

__all__ = [
    "rotation",
    "quat_multiply",
    "drag_acceleration",
    "state_derivative",
    "rk4_step",
    "hover_state",
    "tilt_of",
    "yaw_of",
]


def rotation(q: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z) order."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def quat_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a (x) b of quaternions (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _param(prm: QuadrotorParams, name: str) -> FloatArray:
    return np.asarray(getattr(prm, name), dtype=float)[..., None]


def drag_acceleration(R: FloatArray, v: FloatArray, prm: QuadrotorParams) -> FloatArray:
    """Rotor drag R diag(d_xy, d_xy, d_z) R^T v (..., 3) of velocities v (..., 3) at attitudes R (..., 3, 3)."""
    vb = np.einsum("...ji,...j->...i", R, v)  # velocity in the body frame
    d = np.concatenate(
        [np.broadcast_to(_param(prm, "drag_xy"), vb.shape[:-1] + (1,))] * 2
        + [np.broadcast_to(_param(prm, "drag_z"), vb.shape[:-1] + (1,))],
        axis=-1,
    )
    return np.einsum("...ij,...j->...i", R, d * vb)


def state_derivative(x: FloatArray, u: FloatArray, prm: QuadrotorParams) -> FloatArray:
    """x' for states (F, 13) or (13,) and inputs of matching shape (see module docstring)."""
    v, q, w = x[..., 3:6], x[..., 6:10], x[..., 10:13]
    R = rotation(q)
    acc = R[..., :, 2] * u[..., :1] - drag_acceleration(R, v, prm)
    acc[..., 2] -= G
    qdot = 0.5 * quat_multiply(q, np.concatenate([np.zeros(w.shape[:-1] + (1,)), w], axis=-1))
    wdot = (u[..., 1:4] - w) / _param(prm, "rate_time_constant")
    return np.concatenate([v, acc, qdot, wdot], axis=-1)


def rk4_step(x: FloatArray, u: FloatArray, dt: float, prm: QuadrotorParams) -> FloatArray:
    """One classical Runge-Kutta step of length ``dt`` with the input held; the quaternion is renormalised."""
    k1 = state_derivative(x, u, prm)
    k2 = state_derivative(x + 0.5 * dt * k1, u, prm)
    k3 = state_derivative(x + 0.5 * dt * k2, u, prm)
    k4 = state_derivative(x + dt * k3, u, prm)
    out = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[..., 6:10] /= np.linalg.norm(out[..., 6:10], axis=-1, keepdims=True)
    return out


def hover_state(position: FloatArray, velocity: FloatArray | None = None) -> FloatArray:
    """States (..., 13) level, at rest in attitude and rates, at ``position`` (..., 3)."""
    p = np.asarray(position, dtype=float)
    x = np.zeros(p.shape[:-1] + (13,))
    x[..., 0:3] = p
    if velocity is not None:
        x[..., 3:6] = velocity
    x[..., 6] = 1.0
    return x


def tilt_of(q: FloatArray) -> FloatArray:
    """Angle between the body z axis and the vertical (rad), (...)."""
    bz = 1 - 2 * (q[..., 1] ** 2 + q[..., 2] ** 2)
    return np.arccos(np.clip(bz, -1.0, 1.0))


def yaw_of(q: FloatArray) -> FloatArray:
    """Heading of the body x axis (rad), (...)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
