"""The simulator's loop compiled: :func:`~hybridtraj.physics.simulator.fly` for each flight in turn.

The same equations as the NumPy functions the loop is written from (:func:`~hybridtraj.physics.dynamics.rk4_step`,
:func:`~hybridtraj.physics.dynamics.state_derivative`, :func:`~hybridtraj.physics.control.control_inputs` and
what they call), evaluated on one flight's scalars: the NumPy loop spends nearly all its time in the overhead
of small arrays (a 60 s flight at 100 Hz took about 3 s however few flights flew, 16 s for the demo's five),
which this loop does not have. ``fly(..., engine="numpy")`` runs the NumPy loop, the reference the tests hold
this one to (they agree to rounding: products and sums in another order).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from .control import MAX_CORRECTION, MIN_COLLECTIVE  # (compiled in as constants; an edit starts a fresh cache)
from .params import G


@njit
def _rotation(x, R):
    """R (3, 3) of the unit quaternion x[6:10] (w, x, y, z), as dynamics.rotation."""
    w, a, b, c = x[6], x[7], x[8], x[9]
    R[0, 0] = 1 - 2 * (b * b + c * c)
    R[0, 1] = 2 * (a * b - w * c)
    R[0, 2] = 2 * (a * c + w * b)
    R[1, 0] = 2 * (a * b + w * c)
    R[1, 1] = 1 - 2 * (a * a + c * c)
    R[1, 2] = 2 * (b * c - w * a)
    R[2, 0] = 2 * (a * c - w * b)
    R[2, 1] = 2 * (b * c + w * a)
    R[2, 2] = 1 - 2 * (a * a + b * b)


@njit
def _drag(R, v0, v1, v2, dxy, dz, out):
    """R diag(dxy, dxy, dz) R^T v into out (3,), as dynamics.drag_acceleration."""
    b0 = (R[0, 0] * v0 + R[1, 0] * v1 + R[2, 0] * v2) * dxy
    b1 = (R[0, 1] * v0 + R[1, 1] * v1 + R[2, 1] * v2) * dxy
    b2 = (R[0, 2] * v0 + R[1, 2] * v1 + R[2, 2] * v2) * dz
    for i in range(3):
        out[i] = R[i, 0] * b0 + R[i, 1] * b1 + R[i, 2] * b2


@njit
def _derivative(x, u, dxy, dz, tau, R, d, out):
    """x' (13,) into out, as dynamics.state_derivative (R (3, 3) and d (3,) scratch)."""
    _rotation(x, R)
    _drag(R, x[3], x[4], x[5], dxy, dz, d)
    for i in range(3):
        out[i] = x[3 + i]
        out[3 + i] = R[i, 2] * u[0] - d[i]
    out[5] -= G
    w, a, b, c = x[6], x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]
    out[6] = 0.5 * (w * 0.0 - a * p - b * q - c * r)
    out[7] = 0.5 * (w * p + a * 0.0 + b * r - c * q)
    out[8] = 0.5 * (w * q - a * r + b * 0.0 + c * p)
    out[9] = 0.5 * (w * r + a * q - b * p + c * 0.0)
    for i in range(3):
        out[10 + i] = (u[1 + i] - x[10 + i]) / tau


@njit
def _rk4(x, u, h, dxy, dz, tau, k1, k2, k3, k4, y, R, d):
    """One RK4 step of x (13,) in place, the quaternion renormalised, as dynamics.rk4_step."""
    _derivative(x, u, dxy, dz, tau, R, d, k1)
    for i in range(13):
        y[i] = x[i] + 0.5 * h * k1[i]
    _derivative(y, u, dxy, dz, tau, R, d, k2)
    for i in range(13):
        y[i] = x[i] + 0.5 * h * k2[i]
    _derivative(y, u, dxy, dz, tau, R, d, k3)
    for i in range(13):
        y[i] = x[i] + h * k3[i]
    _derivative(y, u, dxy, dz, tau, R, d, k4)
    for i in range(13):
        x[i] = x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] = x[i] / n


@njit
def _control(x, pr, vr, ar, kp, kv, katt, kyaw, dxy, dz, cmax, tilt, max_rate, R, d, u):
    """Inputs u (4,) tracking the reference (3,) each, yaw held at 0: control.control_inputs,
    saturate_thrust and thrust_inputs for one vehicle."""
    c0 = kp * (pr[0] - x[0])
    c1 = kp * (pr[1] - x[1])
    c2 = kp * (pr[2] - x[2])
    n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    gain = min(1.0, MAX_CORRECTION / max(n, 1e-12))
    _rotation(x, R)
    _drag(R, x[3], x[4], x[5], dxy, dz, d)
    f0 = ar[0] + kv * (vr[0] + c0 * gain - x[3]) + 0.0 + d[0]
    f1 = ar[1] + kv * (vr[1] + c1 * gain - x[4]) + 0.0 + d[1]
    f2 = ar[2] + kv * (vr[2] + c2 * gain - x[5]) + G + d[2]
    # saturation: altitude first, then the tilt and the collective
    fz = min(max(f2, MIN_COLLECTIVE), cmax)
    hn = math.sqrt(f0 * f0 + f1 * f1)
    hmax = min(fz * math.tan(tilt), math.sqrt(max(cmax * cmax - fz * fz, 0.0)))
    scale = hmax / max(hn, 1e-12) if hn > hmax else 1.0
    f0 = f0 * scale
    f1 = f1 * scale
    f2 = fz
    # the collective along the body z axis, the reduced-attitude rates towards the thrust direction
    bz0, bz1, bz2 = R[0, 2], R[1, 2], R[2, 2]
    fn = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    d0, d1, d2 = f0 / fn, f1 / fn, f2 / fn
    u[0] = min(max(f0 * bz0 + f1 * bz1 + f2 * bz2, MIN_COLLECTIVE), cmax)
    a0 = bz1 * d2 - bz2 * d1
    a1 = bz2 * d0 - bz0 * d2
    a2 = bz0 * d1 - bz1 * d0
    s = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    angle = math.atan2(s, bz0 * d0 + bz1 * d1 + bz2 * d2)
    if s > 1e-12:
        a0, a1, a2 = a0 / s, a1 / s, a2 / s
    else:
        a0, a1, a2 = 0.0, 0.0, 0.0
    k = katt * angle
    w, qa, qb, qc = x[6], x[7], x[8], x[9]
    yaw = math.atan2(2 * (w * qc + qa * qb), 1 - 2 * (qb * qb + qc * qc))
    err = math.atan2(math.sin(-yaw), math.cos(-yaw))  # the angle of exp(1j * (0 - yaw)), in (-pi, pi]
    for i in range(3):
        rate = (R[0, i] * a0 + R[1, i] * a1 + R[2, i] * a2) * k
        if i == 2:
            rate += kyaw * err
        u[1 + i] = min(max(rate, -max_rate), max_rate)


@njit
def fly_rows(lo, hi, rp, rv, ra, x0, n, h, prm, gains, P, V, A, Q, W, U):
    """Fly flights lo..hi-1 of the references rp, rv, ra (F, S, 3) from states x0 (F, 13) with n control and
    RK4 steps of h per sample step, writing the states at the samples into P, V, A (F, S, 3), Q (F, S, 4),
    W (F, S, 3) and the inputs into U (F, S, 4). ``prm`` (F, 6): drag_xy, drag_z, rate_time_constant,
    max_collective, max_tilt, max_rate; ``gains`` (F, 4): position, velocity, attitude, yaw."""
    S = rp.shape[1]
    x = np.empty(13)
    u = np.empty(4)
    xd = np.empty(13)
    k1 = np.empty(13)
    k2 = np.empty(13)
    k3 = np.empty(13)
    k4 = np.empty(13)
    y = np.empty(13)
    R = np.empty((3, 3))
    d = np.empty(3)
    r = np.empty((3, 3))
    for fl in range(lo, hi):
        dxy, dz, tau, cmax, tilt, max_rate = prm[fl, 0], prm[fl, 1], prm[fl, 2], prm[fl, 3], prm[fl, 4], prm[fl, 5]
        kp, kv, katt, kyaw = gains[fl, 0], gains[fl, 1], gains[fl, 2], gains[fl, 3]
        for i in range(13):
            x[i] = x0[fl, i]
        for k in range(S):
            _control(x, rp[fl, k], rv[fl, k], ra[fl, k], kp, kv, katt, kyaw, dxy, dz, cmax, tilt, max_rate, R, d, u)
            _derivative(x, u, dxy, dz, tau, R, d, xd)
            for i in range(3):
                P[fl, k, i] = x[i]
                V[fl, k, i] = x[3 + i]
                A[fl, k, i] = xd[3 + i]
                W[fl, k, i] = x[10 + i]
            for i in range(4):
                Q[fl, k, i] = x[6 + i]
                U[fl, k, i] = u[i]
            if k + 1 < S:
                for j in range(n):
                    if j > 0:  # the reference between samples, linearly interpolated
                        f = j / n
                        for i in range(3):
                            r[0, i] = (1 - f) * rp[fl, k, i] + f * rp[fl, k + 1, i]
                            r[1, i] = (1 - f) * rv[fl, k, i] + f * rv[fl, k + 1, i]
                            r[2, i] = (1 - f) * ra[fl, k, i] + f * ra[fl, k + 1, i]
                        _control(x, r[0], r[1], r[2], kp, kv, katt, kyaw, dxy, dz, cmax, tilt, max_rate, R, d, u)
                    _rk4(x, u, h, dxy, dz, tau, k1, k2, k3, k4, y, R, d)
