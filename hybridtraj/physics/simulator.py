"""The quadrotor flown by the cascaded controller along references, vectorised over flights.

The controller runs at the output rate or faster (zero-order hold, as an autopilot's loop would: at
least 100 Hz, :data:`MAX_STEP`, and within two time constants of the rate loop, the reference interpolated
between output samples) and the rigid body is integrated with one RK4 step per control step. Flights start
on their reference, already tilted for the reference's acceleration, so there is no take-off transient.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import run_rows
from .._validation import FloatArray, check_int
from ..exceptions import ValidationError
from .control import ControllerGains, control_inputs, saturate_thrust
from .dynamics import rk4_step, state_derivative
from .params import G, QuadrotorParams

__all__ = ["QuadrotorFlights", "fly", "initial_states", "MAX_STEP"]

#: The implementations of :func:`fly` (see its ``engine``).
ENGINES = ("compiled", "numpy")

#: Longest integration and control step (s).
MAX_STEP = 0.01


@dataclass(frozen=True)
class QuadrotorFlights:
    """What :func:`fly` returns: the true states of F flights at S sample times.

    Attributes
    ----------
    times : (S,) ndarray
        Sample times (s).
    positions : (F, S, 3) ndarray
        Positions (m).
    velocities : (F, S, 3) ndarray
        Velocities (m/s).
    accelerations : (F, S, 3) ndarray
        Accelerations (m/s^2), the model's at each sample.
    attitudes : (F, S, 4) ndarray
        Unit quaternions (w, x, y, z) rotating body to world.
    rates : (F, S, 3) ndarray
        Body rates (rad/s).
    inputs : (F, S, 4) ndarray
        The inputs applied from each sample: collective thrust (m/s^2) and commanded body rates (rad/s).
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    attitudes: FloatArray
    rates: FloatArray
    inputs: FloatArray


def initial_states(p: FloatArray, v: FloatArray, a: FloatArray, params: QuadrotorParams) -> FloatArray:
    """States (F, 13) at p, v, tilted (yaw 0) so that the thrust gives acceleration a, rates zero."""
    f = saturate_thrust(a + np.array([0.0, 0.0, G]) + np.asarray(params.drag_xy, dtype=float)[:, None] * v, params)
    bz = f / np.linalg.norm(f, axis=1, keepdims=True)
    ez = np.array([0.0, 0.0, 1.0])
    axis = np.cross(ez, bz)
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, bz[:, 2])
    axis = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    x = np.zeros((p.shape[0], 13))
    x[:, 0:3], x[:, 3:6] = p, v
    x[:, 6] = np.cos(angle / 2)
    x[:, 7:10] = axis * np.sin(angle / 2)[:, None]
    return x


def fly(
    t: FloatArray,
    reference: tuple[FloatArray, FloatArray, FloatArray],
    params: QuadrotorParams,
    gains: ControllerGains,
    substeps: int = 1,
    engine: str = "compiled",
) -> QuadrotorFlights:
    """Fly F quadrotors along references (p, v, a), each (F, S, 3), sampled on ``t`` (S,), uniform.

    Parameters
    ----------
    t : (S,) ndarray
        Uniform, increasing sample times (s).
    reference : tuple of 3 (F, S, 3) ndarrays
        Finite reference positions (m), velocities (m/s) and accelerations (m/s^2) at ``t``; each flight
        starts on its reference.
    params : QuadrotorParams
        One vehicle (the same for every flight) or a batch of F.
    gains : ControllerGains
        Gains of the F vehicles, as :func:`~hybridtraj.physics.design_gains` returns them.
    substeps : int
        Control and RK4 steps per output step, at least (more where the output step is longer than
        :data:`MAX_STEP` or than twice the fastest rate loop's time constant, beyond which RK4 on the rate
        loop diverges).
    engine : {"compiled", "numpy"}
        ``"compiled"`` (default) flies each flight in a compiled loop (:mod:`hybridtraj.physics._fly_kernel`,
        the flights split over the cores); ``"numpy"`` runs the same equations vectorised over the flights
        in NumPy, the reference (the two agree to rounding), many times slower for a few flights.

    Returns
    -------
    QuadrotorFlights
        The true states at ``t`` (the accelerations are the model's, at each sample).
    """
    check_int("substeps", substeps, 1)
    if engine not in ENGINES:
        raise ValidationError(f"engine must be one of {', '.join(map(repr, ENGINES))}; got {engine!r}")
    rp, rv, ra = reference
    F, S, _ = rp.shape
    if t.shape != (S,):
        raise ValidationError(f"t must have shape ({S},) to match the references; got {t.shape}")
    prm = params.broadcast(F)
    if gains.position.shape != (F,):
        raise ValidationError(f"gains must hold {F} vehicles; got {gains.position.shape[0]}")
    dt = float(t[1] - t[0]) if S > 1 else 0.0
    if S > 1 and not (dt > 0 and np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12 * max(1.0, abs(float(t[-1]))))):
        raise ValidationError(f"t must be uniform and increasing (the steps are integrated as {dt:g} s); got steps "
                              f"from {float(np.min(np.diff(t))):g} to {float(np.max(np.diff(t))):g} s")  # fmt: skip
    if rv.shape != rp.shape or ra.shape != rp.shape:
        raise ValidationError(
            f"reference must be positions, velocities and accelerations of one shape {rp.shape}; got "
            f"{rp.shape}, {rv.shape} and {ra.shape}"
        )
    for name, ref in zip(("positions", "velocities", "accelerations"), reference, strict=True):
        if not np.all(np.isfinite(ref)):
            raise ValidationError(f"reference {name} must be finite; got a non-finite value")
    # the autopilot's loop runs at least at 1 / MAX_STEP whatever the output rate (a 10 Hz output would
    # otherwise hold the attitude command for 0.1 s and integrate a 20 ms rate loop in one RK4 step), and
    # within two time constants of the fastest rate loop: RK4 on its pole -1/tau is stable to about 2.8 tau
    # (a 3 ms loop, which the parameters allow, blew up to 1e300 m at 100 Hz), as the rollout substeps it
    step = min(MAX_STEP, 2.0 * float(np.min(np.asarray(prm.rate_time_constant, dtype=float))))
    n = max(substeps, int(np.ceil(dt / step - 1e-9))) if dt > 0 else 1
    h = dt / n
    out = {k: np.empty((F, S, m)) for k, m in (("p", 3), ("v", 3), ("a", 3), ("q", 4), ("w", 3), ("u", 4))}
    x = initial_states(rp[:, 0], rv[:, 0], ra[:, 0], prm)
    if engine == "compiled":
        from ._fly_kernel import fly_rows

        names = ("drag_xy", "drag_z", "rate_time_constant", "max_collective", "max_tilt", "max_rate")
        table = np.ascontiguousarray(np.column_stack([np.asarray(getattr(prm, k), dtype=float) for k in names]))
        k_table = np.ascontiguousarray(
            np.column_stack(
                [np.asarray(getattr(gains, k), dtype=float) for k in ("position", "velocity", "attitude", "yaw")]
            )
        )
        refs = [np.ascontiguousarray(r, dtype=float) for r in (rp, rv, ra)]
        x0 = np.ascontiguousarray(x)

        def work(lo: int, hi: int) -> None:
            fly_rows(
                lo, hi, *refs, x0, n, h, table, k_table, out["p"], out["v"], out["a"], out["q"], out["w"], out["u"]
            )

        run_rows(work, F, min_rows=4)
        return QuadrotorFlights(t, out["p"], out["v"], out["a"], out["q"], out["w"], out["u"])
    for k in range(S):
        u = control_inputs(x, rp[:, k], rv[:, k], ra[:, k], gains, prm)
        xd = state_derivative(x, u, prm)
        out["p"][:, k], out["v"][:, k], out["a"][:, k] = x[:, 0:3], x[:, 3:6], xd[:, 3:6]
        out["q"][:, k], out["w"][:, k], out["u"][:, k] = x[:, 6:10], x[:, 10:13], u
        if k + 1 < S:
            for j in range(n):
                if j > 0:  # the reference between samples, linearly interpolated
                    f = j / n
                    r = [(1 - f) * ref[:, k] + f * ref[:, k + 1] for ref in (rp, rv, ra)]
                    u = control_inputs(x, r[0], r[1], r[2], gains, prm)
                x = rk4_step(x, u, h, prm)
    return QuadrotorFlights(t, out["p"], out["v"], out["a"], out["q"], out["w"], out["u"])
