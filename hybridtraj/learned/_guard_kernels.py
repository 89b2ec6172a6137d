"""The compiled training-envelope guard of :class:`~hybridtraj.learned.fused.FusedForecaster`: the coordinated
turn from the filtered last state, and the widening of the forecast's covariance to cover it where the
history's sustained acceleration passes the envelope (:class:`~hybridtraj.guard.EnvelopeGuard`, which
documents the rule; :class:`~hybridtraj.baselines.KinematicForecaster` ``"ct"`` and
:mod:`hybridtraj.baselines.turn` for the turn). Nothing here checks its arguments (see
:mod:`hybridtraj.learned._fused_kernels`)."""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..baselines.turn import MAX_TURN_RATE, MIN_TURN_SPEED

_MAX_RATE = float(MAX_TURN_RATE)
_MIN_SPEED2 = float(MIN_TURN_SPEED) ** 2


@njit(error_model="numpy")
def _sustained(mean, first, i):
    """The smallest size, over the grid points from ``first`` on, of state ``i`` (1: velocity, 2: acceleration)
    of a history's grid states mean (G, 3, 3): its sustained speed or acceleration
    (:func:`hybridtraj.guard.sustained_speed`, :func:`hybridtraj.guard.sustained_acceleration`)."""
    s = math.inf
    for k in range(first, mean.shape[0]):
        s = min(s, math.sqrt(mean[k, 0, i] ** 2 + mean[k, 1, i] ** 2 + mean[k, 2, i] ** 2))
    return s


@njit(error_model="numpy")
def _ramp(s, low, high):
    """The turn's weight for a sustained value ``s`` (:func:`hybridtraj.guard.guard_weight`)."""
    return min(max((s - low) / (high - low), 0.0), 1.0)


@njit(error_model="numpy")
def _guard(s_acc, s_speed, ml, Pl, q, taus, p_off, w_ct, env, pos, vel, cov):
    """Lean the forecast pos, vel (H, 3), cov (H, 3, 3) on the coordinated turn, in place, where the sustained
    acceleration ``s_acc`` or speed ``s_speed`` passes its envelope, env = (acceleration low, high, speed low,
    high) (:class:`hybridtraj.guard.EnvelopeGuard`): the turn's share of the covariance is the larger of the two
    weights, its share of the mean the speed's. The turn runs from the filtered last state, means ml (3, 3)
    (per axis: position, velocity, acceleration, in the frame offset by p_off) and covariance Pl (3, 3) of one
    axis, process density q, at the times taus (H,) after it, with the variance weights w_ct (4)."""
    gm = _ramp(s_speed, env[2], env[3])
    g = max(_ramp(s_acc, env[0], env[1]), gm)
    if not g > 0.0:
        return
    mix = (1.0 - g) * gm**2 + g * (1.0 - gm) ** 2  # guard.mix_coefficient
    v = np.empty(3)
    acc = np.empty(3)
    for a in range(3):
        v[a] = ml[a, 1]
        acc[a] = ml[a, 2]
    # the turn rate omega = v x a / |v|^2, none below the turn speed, its size capped (turn.turn_rate)
    om = np.zeros(3)
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if vv > _MIN_SPEED2:
        om[0] = (v[1] * acc[2] - v[2] * acc[1]) / vv
        om[1] = (v[2] * acc[0] - v[0] * acc[2]) / vv
        om[2] = (v[0] * acc[1] - v[1] * acc[0]) / vv
    size = math.sqrt(om[0] ** 2 + om[1] ** 2 + om[2] ** 2)
    cap = min(1.0, _MAX_RATE / max(size, 1e-300))
    for a in range(3):
        om[a] = om[a] * cap
    w = math.sqrt(om[0] ** 2 + om[1] ** 2 + om[2] ** 2)
    k = np.zeros(3)
    if w > 1e-12:
        for a in range(3):
            k[a] = om[a] / w
    kv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2]
    vpar = np.empty(3)
    vperp = np.empty(3)
    for a in range(3):
        vpar[a] = k[a] * kv
        vperp[a] = v[a] - vpar[a]
    kxv = np.empty(3)
    kxv[0] = k[1] * vperp[2] - k[2] * vperp[1]
    kxv[1] = k[2] * vperp[0] - k[0] * vperp[2]
    kxv[2] = k[0] * vperp[1] - k[1] * vperp[0]
    w_safe = w if w > 1e-12 else 1.0
    w0, w1, w2, w3 = w_ct[0], w_ct[1], w_ct[2], w_ct[3]
    u = np.empty(3)
    d = np.empty(3)
    for h in range(taus.shape[0]):
        tau = taus[h]
        th = w * tau
        if th < 1e-4:  # the series (turn.turn_extrapolate): exactly a straight line where w is 0
            sn = tau * (1.0 - th**2 / 6.0)
            cs = tau * th / 2.0
        else:
            sn = math.sin(th) / w_safe
            cs = (1.0 - math.cos(th)) / w_safe
        state = Pl[0, 0] + tau * Pl[1, 0] + (Pl[0, 1] + tau * Pl[1, 1]) * tau
        jerk = q * tau**5 / 20.0
        a_unc = Pl[2, 2] * tau**4 / 4.0
        iso = max(w0 * state + w1 * jerk + w3 * a_unc, 1e-12)
        cth, sth = math.cos(th), math.sin(th)
        for a in range(3):
            disp = vpar[a] * tau + vperp[a] * sn + kxv[a] * cs
            u[a] = disp - v[a] * tau  # the turn's displacement from the straight line
            d[a] = ml[a, 0] + disp + p_off[a] - pos[h, a]
        for a in range(3):
            for b in range(3):
                c_ct = (iso if a == b else 0.0) + w2 * u[a] * u[b]
                cov[h, a, b] = (1.0 - g) * cov[h, a, b] + g * c_ct + mix * d[a] * d[b]
        if gm > 0.0:
            for a in range(3):
                pos[h, a] += gm * d[a]
                vel[h, a] += gm * (vpar[a] + vperp[a] * cth + kxv[a] * sth - vel[h, a])
