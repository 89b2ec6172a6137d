"""A multirotor that tracks a reference: point mass, thrust vector with limits, actuation lag, drag.

The vehicle's acceleration is its specific thrust vector ``u`` minus gravity and linear drag:

    p' = v,   v' = u - g e_z - c_d v,   u' = (sat(u_cmd) - u) / tau

The commanded thrust comes from a PD tracking law with acceleration feed-forward,
``u_cmd = a_ref + k_p (p_ref - p) + k_d (v_ref - v) + g e_z + c_d v_ref``, and is saturated as a real
multirotor's would be: the collective is limited to [0.2 g, thrust_to_weight * g] and the tilt from
vertical to ``max_tilt`` (the horizontal part is scaled down, altitude first). The first-order lag
``tau`` stands for the attitude loop and motor response. Every flight gets its own parameters, drawn
from ranges that span camera drones to racers; the simulation is vectorised over flights and
integrated semi-implicitly at the output rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray

__all__ = ["VehicleParams", "random_params", "racer_params", "fly"]

G = 9.81


@dataclass(frozen=True)
class VehicleParams:
    """Per-flight parameters, arrays of shape (F,).

    thrust_to_weight: maximum collective over weight; max_tilt: rad; tau: actuation lag (s);
    drag: linear drag coefficient (1/s); kp (1/s^2), kd (1/s): tracking gains.
    """

    thrust_to_weight: FloatArray
    max_tilt: FloatArray
    tau: FloatArray
    drag: FloatArray
    kp: FloatArray
    kd: FloatArray


def _draw(
    rng: np.random.Generator,
    F: int,
    wn: tuple[float, float],
    thrust_to_weight: tuple[float, float],
    tilt_deg: tuple[float, float],
    tau: tuple[float, float],
) -> VehicleParams:
    """Parameters drawn per flight, uniform in the ranges given (tracking bandwidth ``wn`` in rad/s, damping
    0.6-1, drag 0.05-0.4 1/s), in this order: the draws of a seed stay as they were."""
    w = rng.uniform(*wn, F)
    zeta = rng.uniform(0.6, 1.0, F)
    return VehicleParams(
        thrust_to_weight=rng.uniform(*thrust_to_weight, F),
        max_tilt=np.deg2rad(rng.uniform(*tilt_deg, F)),
        tau=rng.uniform(*tau, F),
        drag=rng.uniform(0.05, 0.4, F),
        kp=w**2,
        kd=2 * zeta * w,
    )


def random_params(rng: np.random.Generator, F: int) -> VehicleParams:
    """Parameters drawn per flight from the ranges of real multirotors: tracking bandwidth 1.5-4 rad/s, thrust
    1.6-3.5 times the weight, tilt up to 25-55 degrees, actuation lag 40-200 ms."""
    return _draw(rng, F, (1.5, 4.0), (1.6, 3.5), (25.0, 55.0), (0.04, 0.2))


def racer_params(rng: np.random.Generator, F: int) -> VehicleParams:
    """Parameters of racing quadrotors, drawn per flight: thrust 4-7 times the weight, tilt up to 60-80
    degrees, a faster actuation (30-100 ms) and tracking loop (3-6 rad/s) than :func:`random_params`' camera
    drones to sport quads. A level turn at hover's collective may pull g tan(max_tilt), 1.7-5.7 g (at most 1.4 g
    there), the collective allowing g sqrt(T/W^2 - 1) >= 3.9 g: the tight turns' 1-3 g, except a racer of
    little tilt on the steepest of them, which saturates as it would."""
    return _draw(rng, F, (3.0, 6.0), (4.0, 7.0), (60.0, 80.0), (0.03, 0.1))


def _saturate(u: FloatArray, prm: VehicleParams) -> FloatArray:
    """Limit collective thrust and tilt of thrust vectors u (F, 3)."""
    uz = np.clip(u[:, 2], 0.2 * G, prm.thrust_to_weight * G)
    horiz = u[:, :2]
    hn = np.linalg.norm(horiz, axis=1)
    # tilt limit and the collective limit on the total thrust
    h_tilt = uz * np.tan(prm.max_tilt)
    h_coll = np.sqrt(np.maximum((prm.thrust_to_weight * G) ** 2 - uz**2, 0.0))
    hmax = np.minimum(h_tilt, h_coll)
    scale = np.where(hn > hmax, hmax / np.maximum(hn, 1e-12), 1.0)
    return np.column_stack([horiz * scale[:, None], uz])


def fly(
    t: FloatArray, ref: tuple[FloatArray, FloatArray, FloatArray], prm: VehicleParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fly F vehicles along references (F, S, 3) on times ``t`` (S,); returns p, v, a (F, S, 3)."""
    rp, rv, ra = ref
    F, S, _ = rp.shape
    p = rp[:, 0].copy()
    v = rv[:, 0].copy()
    ez = np.array([0.0, 0.0, G])
    u = _saturate(ra[:, 0] + ez + prm.drag[:, None] * v, prm)
    P = np.empty((F, S, 3))
    V = np.empty((F, S, 3))
    A = np.empty((F, S, 3))
    kp, kd, cd = prm.kp[:, None], prm.kd[:, None], prm.drag[:, None]
    dts = np.diff(t, prepend=t[0])
    for k in range(S):
        dt = dts[k]
        cmd = ra[:, k] + kp * (rp[:, k] - p) + kd * (rv[:, k] - v) + ez + cd * rv[:, k]
        cmd = _saturate(cmd, prm)
        if dt > 0:
            alpha = 1.0 - np.exp(-dt / prm.tau)[:, None]  # exact first-order lag over the step
            u = u + alpha * (cmd - u)
        a = u - ez - cd * v
        if dt > 0:
            v = v + a * dt
            p = p + v * dt  # semi-implicit Euler
        P[:, k], V[:, k], A[:, k] = p, v, a
    return P, V, A
