"""A PX4-like cascaded tracking controller, with gains designed in python-control.

Position -> velocity -> acceleration -> attitude -> body rates, each with the saturations of a real
autopilot:

    v_sp   = v_ref + k_p (p_ref - p), the correction <= 3 m/s     position loop (P)
    a_sp   = a_ref + k_v (v_sp - v)                                velocity loop (P, with feed-forward)
    f      = a_sp + g e_z + R D R^T v                              thrust vector (drag feed-forward)
    f      <- tilt and collective limits (altitude first)
    c      = f . b_z                                               collective along the body z axis
    w_cmd  = k_att * angle(b_z, f) * axis (body frame), yaw held   reduced attitude (P)
    w_cmd  <- rate limits

The translational gains (k_p k_v, k_v) come from an LQR on each axis of the double integrator the
drag feed-forward leaves (python-control ``lqr``), chosen for a closed-loop natural frequency
``bandwidth`` and ``damping``; the attitude gain places the poles of the angle loop, closed around the first-order rate
loop of time constant tau, at the damping ``attitude_damping``: tau s^2 + s + k_att = 0 gives
k_att = 1 / (4 zeta^2 tau). Every function works on a batch of F vehicles.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from .._validation import FloatArray, as_float_array, check_positive
from ..exceptions import ValidationError
from .dynamics import drag_acceleration, rotation, yaw_of
from .params import G, QuadrotorParams

__all__ = ["ControllerGains", "design_gains", "random_gains", "control_inputs", "thrust_inputs", "saturate_thrust"]

MIN_COLLECTIVE = 0.1 * G  #: the controller never asks for less collective than this (m/s^2)
MAX_CORRECTION = 3.0  #: the position loop adds at most this speed to the reference velocity (m/s)


@dataclass(frozen=True)
class ControllerGains:
    """Gains of :func:`control_inputs`, one per vehicle.

    Attributes
    ----------
    position : (F,) ndarray
        Position-loop gain (1/s): velocity correction per metre of position error.
    velocity : (F,) ndarray
        Velocity-loop gain (1/s): acceleration per m/s of velocity error.
    attitude : (F,) ndarray
        Reduced-attitude gain (1/s): commanded body rate per radian of tilt error.
    yaw : (F,) ndarray
        Yaw gain (1/s): commanded body z rate per radian of yaw error.
    """

    position: FloatArray
    velocity: FloatArray
    attitude: FloatArray
    yaw: FloatArray


def design_gains(
    params: QuadrotorParams,
    bandwidth: float | FloatArray = 2.5,
    damping: float | FloatArray = 0.85,
    attitude_damping: float = 0.8,
) -> ControllerGains:
    """Design the cascade's gains for each vehicle of ``params`` (see module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        One vehicle or a batch of F.
    bandwidth : float or (F,) array_like
        Closed-loop natural frequency of the translational loops (rad/s), positive.
    damping : float or (F,) array_like
        Damping ratio of the translational loops, in [1/sqrt(2), 5] (from 1/sqrt(2) the LQR weights stay
        non-negative).
    attitude_damping : float
        Damping ratio of the attitude loop closed around the rate loop, in [0.3, 3].

    Returns
    -------
    ControllerGains
        Arrays of shape (F,) (F = 1 for a single vehicle); the yaw gain is 1 (1/s).
    """
    if not isinstance(params, QuadrotorParams):
        raise TypeError(f"params must be a QuadrotorParams; got {type(params).__name__}")
    attitude_damping = check_positive("attitude_damping", attitude_damping)
    F = params.batch or 1
    prm = params.broadcast(F)
    wn_in, zeta_in = as_float_array("bandwidth", bandwidth), as_float_array("damping", damping)
    for name, arr in (("bandwidth", wn_in), ("damping", zeta_in)):
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (F,)):
            raise ValidationError(
                f"{name} must be a number or an array of shape ({F},) (one per vehicle); got {arr.shape}"
            )
    wn = np.broadcast_to(wn_in, (F,))
    zeta = np.broadcast_to(zeta_in, (F,))
    if np.any(wn <= 0) or not np.all(np.isfinite(wn)):
        raise ValidationError(f"bandwidth must be positive and finite; got {bandwidth!r}")
    if not np.all(np.isfinite(zeta)) or np.any(zeta < 1 / np.sqrt(2)) or np.any(zeta > 5):
        raise ValidationError(f"damping must lie in [0.7071, 5]; got {damping!r}")
    if not 0.3 <= attitude_damping <= 3:
        raise ValidationError(f"attitude_damping must lie in [0.3, 3]; got {attitude_damping!r}")
    kp = np.empty(F)
    kv = np.empty(F)
    B = np.array([[0.0], [1.0]])
    # per-axis translational model (p, v): a double integrator, because the controller feeds the drag
    # forward (control_inputs), so the closed loop it sees has none; Q gives s^2 + 2 zeta wn s + wn^2.
    # (Designed on the drag-damped plant, the loop's damping came out below the one asked: 0.686 for 0.75
    # with a drag of 0.2 / s.)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    for i in range(F):
        Q = np.diag([wn[i] ** 4, 2 * wn[i] ** 2 * (2 * zeta[i] ** 2 - 1)])
        K, _, _ = control.lqr(A, B, Q, np.eye(1))
        kp[i], kv[i] = K[0, 0], K[0, 1]
    k_att = 1.0 / (4 * attitude_damping**2 * np.asarray(prm.rate_time_constant, dtype=float))
    return ControllerGains(position=kp / kv, velocity=kv, attitude=k_att, yaw=np.full(F, 1.0))


def random_gains(rng: np.random.Generator, params: QuadrotorParams) -> ControllerGains:
    """Gains for tuned-by-hand autopilots: bandwidth 1.5-4 rad/s, damping 0.75-1 per vehicle.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the draws (uniform).
    params : QuadrotorParams
        One vehicle or a batch of F.

    Returns
    -------
    ControllerGains
        From :func:`design_gains` with the drawn bandwidths and dampings, arrays of shape (F,).
    """
    F = params.batch or 1
    return design_gains(params, rng.uniform(1.5, 4.0, F), rng.uniform(0.75, 1.0, F))


def saturate_thrust(f: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Limit thrust vectors f (F, 3) (m/s^2) to the tilt and collective limits, altitude first."""
    cmax = np.asarray(params.max_collective, dtype=float)
    fz = np.clip(f[:, 2], MIN_COLLECTIVE, cmax)
    h = f[:, :2]
    hn = np.linalg.norm(h, axis=1)
    hmax = np.minimum(fz * np.tan(params.max_tilt), np.sqrt(np.maximum(cmax**2 - fz**2, 0.0)))
    scale = np.where(hn > hmax, hmax / np.maximum(hn, 1e-12), 1.0)
    return np.column_stack([h * scale[:, None], fz])


def control_inputs(
    x: FloatArray,
    p_ref: FloatArray,
    v_ref: FloatArray,
    a_ref: FloatArray,
    gains: ControllerGains,
    params: QuadrotorParams,
    yaw_ref: FloatArray | float = 0.0,
) -> FloatArray:
    """Inputs (F, 4) (collective, commanded body rates) for states (F, 13) tracking the references (F, 3)."""
    p, v, q = x[:, 0:3], x[:, 3:6], x[:, 6:10]
    corr = gains.position[:, None] * (p_ref - p)
    n = np.linalg.norm(corr, axis=1, keepdims=True)
    v_sp = v_ref + corr * np.minimum(1.0, MAX_CORRECTION / np.maximum(n, 1e-12))
    a_sp = a_ref + gains.velocity[:, None] * (v_sp - v)
    f = a_sp + np.array([0.0, 0.0, G]) + drag_acceleration(rotation(q), v, params)
    return thrust_inputs(q, saturate_thrust(f, params), gains, params, yaw_ref)


def thrust_inputs(
    q: FloatArray,
    f: FloatArray,
    gains: ControllerGains,
    params: QuadrotorParams,
    yaw_ref: FloatArray | float | None = 0.0,
) -> FloatArray:
    """Inputs (F, 4) that turn attitudes q (F, 4) towards thrust vectors f (F, 3) (already saturated):
    the collective along the current body z axis, and the reduced-attitude rate command (yaw held at
    ``yaw_ref``, or left free with None)."""
    R = rotation(q)
    bz = R[:, :, 2]
    fn = np.linalg.norm(f, axis=1)
    bz_des = f / fn[:, None]
    c = np.clip(np.sum(f * bz, axis=1), MIN_COLLECTIVE, params.max_collective)
    axis = np.cross(bz, bz_des)
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, np.sum(bz * bz_des, axis=1))
    axis_w = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    rate = np.einsum("fji,fj->fi", R, axis_w) * (gains.attitude * angle)[:, None]
    if yaw_ref is not None:
        yaw_err = np.angle(np.exp(1j * (np.asarray(yaw_ref) - yaw_of(q))))
        rate[:, 2] += gains.yaw * yaw_err
    lim = np.broadcast_to(np.asarray(params.max_rate, dtype=float), (len(q),))[:, None]  # one vehicle, or F
    return np.column_stack([c, np.clip(rate, -lim, lim)])
