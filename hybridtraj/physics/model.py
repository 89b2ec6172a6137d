"""The quadrotor as CasADi functions: continuous dynamics, an RK4 step, Jacobians, hover linearisation.

The equations are those of :mod:`hybridtraj.physics.dynamics` (state p, v, q, w; input collective c and
commanded body rates), written once more in CasADi's symbolic SX so that IPOPT gets exact derivatives.
:meth:`QuadrotorModel.hover_system` linearises at hover and returns a python-control state-space system
in error coordinates (small attitude angles instead of the quaternion), for analysis: the controller's
gains (:mod:`hybridtraj.physics.control`) are designed on each axis's double integrator and the rate
loop's time constant instead, not on this system.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import control
import numpy as np

from .._validation import FloatArray, check_int, check_positive
from ..exceptions import ValidationError
from .params import G, QuadrotorParams

Sym = Any  #: a CasADi expression (SX, or MX inside Opti); casadi has no usable static types

__all__ = ["QuadrotorModel", "NX", "NU"]

NX = 13  #: state size: p (3), v (3), q (4), w (3)
NU = 4  #: input size: collective (1), commanded body rates (3)


def _rotation(q: Sym) -> Sym:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _quat_rate(q: Sym, w: Sym) -> Sym:
    """q (x) (0, w) / 2."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return 0.5 * ca.vertcat(
        -qx * w[0] - qy * w[1] - qz * w[2],
        qw * w[0] + qy * w[2] - qz * w[1],
        qw * w[1] - qx * w[2] + qz * w[0],
        qw * w[2] + qx * w[1] - qy * w[0],
    )


class QuadrotorModel:
    """CasADi functions of one quadrotor.

    Parameters
    ----------
    params : QuadrotorParams
        A single vehicle (float parameters).

    Attributes
    ----------
    dynamics : casadi.Function
        ``xdot = dynamics(x, u)``, x (13,), u (4,).
    rate_dynamics : casadi.Function
        The same with the rate loop taken as ideal: state (p, v, q) (10,), input (c, w) (4,). Positions
        seen a tenth of a second apart cannot resolve a rate loop of a few hundredths of a second, so
        the moving-horizon fit uses this one.
    """

    def __init__(self, params: QuadrotorParams = QuadrotorParams()) -> None:
        if not isinstance(params, QuadrotorParams):
            raise TypeError(f"params must be a QuadrotorParams; got {type(params).__name__}")
        if params.batch is not None:
            raise ValidationError(f"params must describe one vehicle (floats); got a batch of {params.batch}")
        self.params = params
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        self.dynamics = ca.Function("quadrotor", [x, u], [self._xdot(x, u)], ["x", "u"], ["xdot"])
        xr = ca.SX.sym("x", 10)
        self.rate_dynamics = ca.Function("quadrotor_rates", [xr, u], [self._xdot_rates(xr, u)], ["x", "u"], ["xdot"])
        self.jacobians = ca.Function(
            "quadrotor_jac", [x, u], [ca.jacobian(self._xdot(x, u), x), ca.jacobian(self._xdot(x, u), u)]
        )

    def __repr__(self) -> str:
        return f"QuadrotorModel({self.params!r})"

    # -- equations -------------------------------------------------------------------------------
    def _accel(self, v: Sym, q: Sym, c: Sym) -> Sym:
        p = self.params
        R = _rotation(q)
        vb = R.T @ v
        drag = R @ ca.vertcat(p.drag_xy * vb[0], p.drag_xy * vb[1], p.drag_z * vb[2])
        return R[:, 2] * c - drag - ca.vertcat(0, 0, G)

    def _xdot(self, x: Sym, u: Sym) -> Sym:
        v, q, w = x[3:6], x[6:10], x[10:13]
        wdot = (u[1:4] - w) / self.params.rate_time_constant
        return ca.vertcat(v, self._accel(v, q, u[0]), _quat_rate(q, w), wdot)

    def _xdot_rates(self, x: Sym, u: Sym) -> Sym:
        v, q = x[3:6], x[6:10]
        return ca.vertcat(v, self._accel(v, q, u[0]), _quat_rate(q, u[1:4]))

    # -- discretisation --------------------------------------------------------------------------
    @staticmethod
    def rk4(f: ca.Function, x: Sym, u: Sym, dt: float | ca.SX, substeps: int = 1) -> Sym:
        """``substeps`` classical Runge-Kutta steps of ``f`` over ``dt`` with ``u`` held (symbolic).

        Parameters
        ----------
        f : casadi.Function
            ``xdot = f(x, u)``, such as :attr:`dynamics` or :attr:`rate_dynamics`.
        x : casadi expression or array_like
            The state at the start of the step.
        u : casadi expression or array_like
            The input, held over the step.
        dt : float or casadi.SX
            Length of the whole step (s).
        substeps : int
            Number of RK4 steps of ``dt / substeps`` each.

        Returns
        -------
        casadi expression
            The state after ``dt``.
        """
        substeps = check_int("substeps", substeps, 1)
        if not isinstance(dt, (ca.SX, ca.MX)):
            dt = check_positive("dt", dt)
        h = dt / substeps
        for _ in range(substeps):
            k1 = f(x, u)
            k2 = f(x + 0.5 * h * k1, u)
            k3 = f(x + 0.5 * h * k2, u)
            k4 = f(x + h * k3, u)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    def step_function(self, dt: float, substeps: int = 1) -> ca.Function:
        """``x_next = F(x, u)``: an RK4 discretisation over ``dt`` of the full model.

        The quaternion of ``x_next`` is not renormalised (NumPy's
        :func:`~hybridtraj.physics.dynamics.rk4_step` renormalises it, so the two agree to rounding only
        after normalising this one's; they differ by its norm's drift, 6e-6 over 0.1 s at 6 rad/s).

        Parameters
        ----------
        dt : float
            Step (s).
        substeps : int
            RK4 steps within ``dt``.

        Returns
        -------
        casadi.Function
            ``x_next = F(x, u)``, x (13,), u (4,).
        """
        dt = check_positive("dt", dt)
        substeps = check_int("substeps", substeps, 1)
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        return ca.Function(
            "quadrotor_rk4", [x, u], [self.rk4(self.dynamics, x, u, dt, substeps)], ["x", "u"], ["x_next"]
        )

    # -- linearisation ---------------------------------------------------------------------------
    @staticmethod
    def hover_point(position: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """State and input of hover: level, at rest, collective g.

        Parameters
        ----------
        position : array_like (3,), optional
            Where the vehicle hovers (m); the origin by default.

        Returns
        -------
        x : (13,) ndarray
            The state: position, zero velocity, identity quaternion (1, 0, 0, 0), zero rates.
        u : (4,) ndarray
            The input: collective g (m/s^2), zero commanded rates.
        """
        x = np.zeros(NX)
        if position is not None:
            p = np.asarray(position, dtype=float)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValidationError(f"position must be 3 finite coordinates (m), shape (3,); got {p!r}")
            x[:3] = p
        x[6] = 1.0
        u = np.array([G, 0.0, 0.0, 0.0])
        return x, u

    def linearize(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Jacobians (A (13, 13), B (13, 4)) of the continuous dynamics at (x, u).

        Parameters
        ----------
        x : array_like (13,)
            State: position (m), velocity (m/s), quaternion (w, x, y, z), body rates (rad/s).
        u : array_like (4,)
            Input: collective (m/s^2), commanded body rates (rad/s).
        """
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        if x.shape != (NX,) or u.shape != (NU,):
            raise ValidationError(
                f"x must have shape ({NX},) (p, v, q, w) and u ({NU},) (collective, rates); got {x.shape} and {u.shape}"
            )
        A, B = self.jacobians(x, u)
        return np.asarray(A), np.asarray(B)

    def hover_system(self) -> control.StateSpace:
        """The linearisation at hover as a python-control system in error coordinates.

        State (12): position, velocity, small attitude angles (twice the quaternion's vector part:
        roll, pitch, yaw), body rates; input (4): collective, commanded rates; output: the position.
        """
        x0, u0 = self.hover_point()
        A, B = self.linearize(x0, u0)
        # x = T e around hover with dq_vec = dtheta / 2 (the quaternion's scalar part is second order)
        T = np.zeros((NX, 12))
        T[0:6, 0:6] = np.eye(6)
        T[7:10, 6:9] = 0.5 * np.eye(3)
        T[10:13, 9:12] = np.eye(3)
        Tpinv = np.linalg.pinv(T)
        Ae = Tpinv @ A @ T
        Be = Tpinv @ B
        C = np.zeros((3, 12))
        C[:, :3] = np.eye(3)
        return control.ss(Ae, Be, C, np.zeros((3, 4)))
