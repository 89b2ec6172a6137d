"""Moving-horizon estimation of a quadrotor's state and inputs from recent positions (CasADi Opti, IPOPT).

A non-cooperative drone's inputs are unknown, so they are estimated with its state. Over the last
``window`` seconds, split into M intervals of length h, the unknowns are the state at the window's start
(position, velocity, the tilt of the body z axis) and, per interval, the collective and the roll and
pitch rates (the model is symmetric about the body z axis, so yaw and yaw rate are a gauge: they are
fixed at zero). The rate loop is taken as ideal at this resolution (``QuadrotorModel.rate_dynamics``)
and the states at the M + 1 knots follow by RK4 (single shooting). The fit minimises

    sum_k  w_k |p_k + v_k d_k - y_k|^2 / sigma^2                            the positions seen
  + |a_0|^2 / s^2 + sum_k |a_k - phi a_(k-1)|^2 / (s^2 (1 - phi^2))          the manoeuvre prior
  + sum_k |w_k|^2 / w_max^2                                                 small rates preferred
  + |L0 ((p_0, v_0) - x_arrival)|^2                                         the arrival cost

where y_k is the median of the samples within h/2 of knot k (d_k their mean offset from the knot, w_k
their count; empty bins weigh nothing) and a_k the vehicle's acceleration at knot k. Outliers are
removed before the fit (by the caller, against the front end's smoothed track): a robust loss here made
IPOPT wander on real flights, where the plain least-squares problem converges in a few iterations. The
prior says that a multirotor's acceleration is a manoeuvre that comes and goes: an Ornstein-Uhlenbeck
process of standard deviation s and time constant T (phi = exp(-h / T)). It is what shrinks the
estimated acceleration towards steady flight when the positions are too noisy to tell, and it is the
same process the rollout continues. The arrival cost (L0^T L0 the inverse covariance) carries what the
history before the window says about the first knot, as a filter sums it up: the window stays short (the
fit fast) without discarding the older samples. The collective, the rates and the tilt are held to the
vehicle's limits at every knot.

The problem is built once (``Opti.to_function``), so a fit is one call; streaming use warm-starts it
from the previous solution shifted by the elapsed intervals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .._validation import FloatArray, check_finite, check_int, check_positive
from ..exceptions import ValidationError
from .dynamics import rotation
from .model import QuadrotorModel
from .params import G, QuadrotorParams
from .rollout import attitude_for

Sym = Any  #: a CasADi expression (SX, or MX inside Opti); casadi has no usable static types

__all__ = ["MovingHorizonEstimator", "MheSolution", "bin_measurements", "knot_index"]


_ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class MheSolution:
    """One fit of :meth:`MovingHorizonEstimator.fit` (which returns the covariance beside it).

    Attributes
    ----------
    z : (nz,) ndarray
        The decision vector (:attr:`MovingHorizonEstimator.nz`).
    states : (M + 1, 10) ndarray
        The knot states: position (m), velocity (m/s), quaternion (w, x, y, z).
    inputs : (M, 3) ndarray
        Per interval: collective (m/s^2), roll rate and pitch rate (rad/s).
    accelerations : (M + 1, 3) ndarray
        The vehicle's acceleration at each knot (m/s^2).
    success : bool
        Whether IPOPT converged (to its tolerance or an acceptable level) to a finite solution.
    """

    z: FloatArray
    states: FloatArray
    inputs: FloatArray
    accelerations: FloatArray
    success: bool


def knot_index(times: FloatArray, first: float | FloatArray, h: float) -> np.ndarray:
    """The nearest knot of each time, a sample half-way between two going to the later one. (The margin,
    1e-4 of an interval, keeps rounding from flipping such ties, so shifting all times by a constant,
    even to Unix times where a double resolves only ~0.5 us, changes nothing.)"""
    return np.floor((times - first) / h + 0.5 + 1e-4).astype(int)


def bin_measurements(
    times: FloatArray, positions: FloatArray, t_end: float, window: float, intervals: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Median position (M + 1, 3), mean time offset (M + 1,) and count (M + 1,) of the samples within half
    an interval of each knot t_end - window + k h (samples outside the window are ignored)."""
    check_int("intervals", intervals, 1)
    window = check_positive("window", window)
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    if times.ndim != 1 or positions.shape != (times.shape[0], 3):
        raise ValidationError(
            f"times must have shape (N,) and positions (N, 3) to match; got {times.shape} and {positions.shape}"
        )
    check_finite("times", times)
    check_finite("positions", positions)
    h = window / intervals
    knots = t_end - window + h * np.arange(intervals + 1)
    k = knot_index(times, knots[0], h)
    ok = (k >= 0) & (k <= intervals)  # (knot_index's margin decides a sample half an interval out, as it does)
    y = np.zeros((intervals + 1, 3))
    d = np.zeros(intervals + 1)
    n = np.zeros(intervals + 1)
    for j in np.unique(k[ok]):
        sel = ok & (k == j)
        y[j] = np.median(positions[sel], axis=0)
        d[j] = float(np.mean(times[sel] - knots[j]))
        n[j] = float(sel.sum())
    return y, d, n


class MovingHorizonEstimator:
    """Fit a quadrotor's state and inputs to the recent history (see module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        The nominal vehicle (one set of floats): its drag, and the limits the fit respects.
    window : float
        Length of the fitted history (s).
    intervals : int
        Number M of piecewise-constant input intervals over the window.
    manoeuvre_std : float
        Standard deviation s of the manoeuvre acceleration prior (m/s^2).
    manoeuvre_time : float
        Time constant T of the manoeuvre prior (s).
    max_iter : int
        IPOPT's iteration limit per fit.
    """

    def __init__(
        self,
        params: QuadrotorParams = QuadrotorParams(),
        *,
        window: float = 1.0,
        intervals: int = 10,
        manoeuvre_std: float = 2.0,
        manoeuvre_time: float = 0.5,
        max_iter: int = 60,
    ) -> None:
        self.model = QuadrotorModel(params)
        self.params = params
        self.window = check_positive("window", window)
        self.intervals = check_int("intervals", intervals, 2)
        self.manoeuvre_std = check_positive("manoeuvre_std", manoeuvre_std)
        self.manoeuvre_time = check_positive("manoeuvre_time", manoeuvre_time)
        self.max_iter = check_int("max_iter", max_iter, 1)
        #: IPOPT's ``return_status`` and ``iter_count`` of the latest :meth:`fit` (None before the first)
        self.last_stats: dict[str, object] | None = None
        self._build()

    def __repr__(self) -> str:
        return (
            f"MovingHorizonEstimator(window={self.window:g}, intervals={self.intervals}, "
            f"manoeuvre_std={self.manoeuvre_std:g}, manoeuvre_time={self.manoeuvre_time:g})"
        )

    @property
    def nz(self) -> int:
        """Size of the decision vector: p0 (3), v0 (3), tilt (2), then (c, w_x, w_y) per interval."""
        return 8 + 3 * self.intervals

    # -- symbolic problem ------------------------------------------------------------------------
    def _shoot(self, z: Sym) -> tuple[list, list, list]:
        """Knot states, inputs and accelerations of decision vector z (symbolic)."""
        M, h = self.intervals, self.window / self.intervals
        qx, qy = z[6], z[7]
        q0 = ca.vertcat(1, qx, qy, 0) / ca.sqrt(1 + qx * qx + qy * qy)  # tilt tan(angle/2) about (qx, qy)
        x = ca.vertcat(z[0:3], z[3:6], q0)
        states, inputs, accels = [x], [], []
        for k in range(M):
            uk = z[8 + 3 * k : 11 + 3 * k]
            u = ca.vertcat(uk[0], uk[1], uk[2], 0)
            inputs.append(uk)
            accels.append(self.model.rate_dynamics(x, u)[3:6])
            x = QuadrotorModel.rk4(self.model.rate_dynamics, x, u, h)
            # RK4 does not keep the quaternion's norm (1% lost over the window at 15 rad/s, the thrust 2%
            # short, since the rotation's formula assumes a unit quaternion, as the tilt bound does)
            x = ca.vertcat(x[0:6], x[6:10] / ca.norm_2(x[6:10]))
            states.append(x)
        u_last = ca.vertcat(inputs[-1][0], inputs[-1][1], inputs[-1][2], 0)
        accels.append(self.model.rate_dynamics(x, u_last)[3:6])
        return states, inputs, accels

    def _residuals(self, z: Sym, Y: Sym, D: Sym, W: Sym, sigma: Sym, X0: Sym, L0: Sym, s: Sym) -> tuple[Sym, Sym]:
        """Weighted residual vector (for Gauss-Newton) and the cost."""
        states, inputs, accels = self._shoot(z)
        M = self.intervals
        h = self.window / M
        phi = float(np.exp(-h / self.manoeuvre_time))
        meas, cost = [], 0
        for k in range(M + 1):
            e = (states[k][0:3] + states[k][3:6] * D[k] - Y[:, k]) / sigma
            r2 = ca.sumsqr(e)
            cost += W[k] * r2
            meas.append(ca.sqrt(W[k]) * e)
        prior = [accels[0] / s]
        for k in range(1, M + 1):
            prior.append((accels[k] - phi * accels[k - 1]) / (s * np.sqrt(1 - phi**2)))
        rates = [ca.vertcat(u[1], u[2]) / self.params.max_rate for u in inputs]
        arrival = L0 @ (z[0:6] - X0)
        r = ca.vertcat(*meas, *prior, *rates, arrival)
        cost += ca.sumsqr(ca.vertcat(*prior)) + ca.sumsqr(ca.vertcat(*rates)) + ca.sumsqr(arrival)
        return r, cost

    def _build(self) -> None:
        M, prm = self.intervals, self.params
        opti = ca.Opti()
        z = opti.variable(self.nz)
        Y = opti.parameter(3, M + 1)
        D = opti.parameter(M + 1)
        W = opti.parameter(M + 1)
        sigma = opti.parameter()
        X0 = opti.parameter(6)
        L0 = opti.parameter(6, 6)
        S = opti.parameter()
        _, cost = self._residuals(z, Y, D, W, sigma, X0, L0, S)
        opti.minimize(cost)
        cmin, cmax = 0.1 * G, float(prm.max_collective)
        tilt_cos = float(np.cos(prm.max_tilt))
        opti.subject_to(opti.bounded(-1.0, z[6:8], 1.0))  # tilts up to 90 degrees
        for k in range(M):
            opti.subject_to(opti.bounded(cmin, z[8 + 3 * k], cmax))
            opti.subject_to(opti.bounded(-prm.max_rate, z[9 + 3 * k : 11 + 3 * k], prm.max_rate))
        states, _, _ = self._shoot(z)
        for x in states:  # the body z axis's vertical component: 1 - 2 (qx^2 + qy^2) >= cos(max_tilt)
            opti.subject_to(1 - 2 * (x[7] ** 2 + x[8] ** 2) >= tilt_cos)
        opti.solver(
            "ipopt",
            {"print_time": False, "error_on_fail": False, "expand": True},
            {
                "print_level": 0,
                "sb": "yes",
                "max_iter": self.max_iter,
                "tol": 1e-6,
                "acceptable_tol": 1e-4,
                "acceptable_iter": 3,
                "mu_strategy": "adaptive",
            },
        )
        # a variable among the inputs of to_function is its initial guess
        self._solve = opti.to_function(
            "mhe", [Y, D, W, sigma, X0, L0, S, z], [z], ["Y", "D", "W", "sigma", "X0", "L0", "s", "z0"], ["z"]
        )
        # numeric helpers: knot states / accelerations, and the residual Jacobian for the covariance
        zs = ca.SX.sym("z", self.nz)
        st, inp, acc = self._shoot(zs)
        self._knots = ca.Function("knots", [zs], [ca.horzcat(*st).T, ca.horzcat(*acc).T])
        Ys, Ds, Ws, sg = ca.SX.sym("Y", 3, M + 1), ca.SX.sym("D", M + 1), ca.SX.sym("W", M + 1), ca.SX.sym("s")
        X0s, L0s, Ss = ca.SX.sym("X0", 6), ca.SX.sym("L0", 6, 6), ca.SX.sym("S")
        r, _ = self._residuals(zs, Ys, Ds, Ws, sg, X0s, L0s, Ss)
        term = ca.vertcat(st[-1][0:6], acc[-1])
        self._jac = ca.Function(
            "mhe_jac", [zs, Ys, Ds, Ws, sg, X0s, L0s, Ss], [ca.jacobian(r, zs), ca.jacobian(term, zs)]
        )

    # -- numeric use -----------------------------------------------------------------------------
    def initial_guess(self, velocity: FloatArray, acceleration: FloatArray, position: FloatArray) -> FloatArray:
        """A decision vector that follows smoothed knot states (M + 1, 3) each: the knot-0 position and
        velocity, the attitude that gives each knot's acceleration, the collective and the roll and pitch
        rates that turn one knot's attitude into the next (all within the vehicle's limits).

        Parameters
        ----------
        velocity : (M + 1, 3) ndarray
            Velocity at each knot (m/s).
        acceleration : (M + 1, 3) ndarray
            Acceleration at each knot (m/s^2).
        position : (M + 1, 3) ndarray
            Position at each knot (m); only the first knot's is used.

        Returns
        -------
        (nz,) ndarray
            A start ``z0`` for :meth:`fit`.
        """
        M, h = self.intervals, self.window / self.intervals
        prm = self.params
        d = np.array([prm.drag_xy, prm.drag_xy, prm.drag_z])
        f = acceleration + d * velocity + np.array([0.0, 0.0, G])  # thrust vectors, drag in the world frame
        fn = np.linalg.norm(f, axis=1)
        bz = f / np.maximum(fn, 1e-9)[:, None]
        cos_max = np.cos(float(prm.max_tilt)) + 1e-6
        z = np.zeros(self.nz)
        z[0:3], z[3:6] = position[0], velocity[0]
        tilt = np.arccos(np.clip(bz[0, 2], cos_max, 1.0))
        axis = np.array([-bz[0, 1], bz[0, 0]])
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.zeros(2)
        z[6:8] = axis * np.tan(tilt / 2)
        for k in range(M):
            # body rates ~ b_z x (b_z' - b_z) / h, in the (yaw-free) body frame of knot k: x, y parts
            w_world = np.cross(bz[k], bz[k + 1]) / h
            q = attitude_for(bz[k][None])[0]
            R = rotation(q)
            wb = R.T @ w_world
            z[8 + 3 * k] = np.clip(fn[k], 0.1 * G + 1e-3, float(prm.max_collective) - 1e-3)
            z[9 + 3 * k : 11 + 3 * k] = np.clip(wb[:2], -0.99 * prm.max_rate, 0.99 * prm.max_rate)
        return z

    def shift(self, sol: MheSolution, steps: int) -> FloatArray:
        """The previous solution moved ``steps`` intervals later: a warm start for the next fit.

        Parameters
        ----------
        sol : MheSolution
            The previous fit.
        steps : int
            Intervals elapsed since it, clipped to [0, M]; the last interval's inputs fill the end.

        Returns
        -------
        (nz,) ndarray
            A start ``z0`` for :meth:`fit`: the state at knot ``steps`` (yaw removed) and the inputs after it.
        """
        M = self.intervals
        steps = int(min(max(steps, 0), M))
        x = sol.states[steps]
        z = np.empty(self.nz)
        z[0:6] = x[0:6]
        q = x[6:10] / np.linalg.norm(x[6:10])
        # remove the yaw (the model is symmetric about the vertical): keep the body z axis only
        bz = np.array(
            [2 * (q[1] * q[3] + q[0] * q[2]), 2 * (q[2] * q[3] - q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2)]
        )
        tilt = np.arccos(np.clip(bz[2], -1, 1))
        axis = np.array([-bz[1], bz[0]])
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.zeros(2)
        z[6:8] = axis * np.tan(tilt / 2)
        u = np.vstack([sol.inputs[steps:], np.repeat(sol.inputs[-1:], steps, axis=0)])
        z[8:] = u.ravel()
        return z

    def fit(
        self,
        y: FloatArray,
        d: FloatArray,
        w: FloatArray,
        sigma: float,
        z0: FloatArray,
        arrival: tuple[FloatArray, FloatArray] | None = None,
        manoeuvre_std: float | None = None,
    ) -> tuple[MheSolution, FloatArray]:
        """Solve one fit from binned measurements (see :func:`bin_measurements`) and a start ``z0``.

        Parameters
        ----------
        y : (M + 1, 3) ndarray
            Median position of the samples at each knot (m).
        d : (M + 1,) array_like
            Mean time offset of those samples from their knot (s).
        w : (M + 1,) array_like
            Weight of each knot, its sample count (0: an empty bin, which weighs nothing).
        sigma : float
            Standard deviation of a position measurement (m), positive.
        z0 : (nz,) array_like
            Initial guess (:meth:`initial_guess` or :meth:`shift`).
        arrival : tuple of (6,) and (6, 6) array_like, optional
            The arrival cost: a prior mean and a symmetric positive definite covariance of the window's
            first position and velocity, summarising the history before the window (from a filter);
            None: none.
        manoeuvre_std : float, optional
            Overrides the estimator's ``manoeuvre_std`` (m/s^2) for this fit (an agile history wants a
            wider prior).

        Returns
        -------
        solution : MheSolution
            The fit (at ``z0`` where IPOPT returned a non-finite solution; ``success`` then False).
        covariance : (9, 9) ndarray
            Gauss-Newton covariance of the last knot's position, velocity and acceleration.
        """
        M1 = self.intervals + 1
        if arrival is None:
            X0, L0 = np.zeros(6), np.zeros((6, 6))
        else:
            X0, P0 = np.asarray(arrival[0], dtype=float), np.asarray(arrival[1], dtype=float)
            if X0.shape != (6,) or P0.shape != (6, 6):
                raise ValidationError(
                    f"arrival must be a mean (6,) and a covariance (6, 6); got {X0.shape} and {P0.shape}"
                )
            check_finite("arrival's mean", X0, "give a finite prior, or arrival=None")
            check_finite("arrival's covariance", P0, "give a finite prior, or arrival=None")
            # Cholesky reads one triangle only: an asymmetric matrix would pass unnoticed
            asym = float(np.max(np.abs(P0 - P0.T)))
            if asym > 1e-9 * max(1.0, float(np.max(np.abs(P0)))):
                raise ValidationError(
                    f"arrival's covariance must be symmetric positive definite; got an asymmetry of {asym:.3g} "
                    "(symmetrise it: 0.5 * (P + P.T))"
                )
            try:
                L0 = np.linalg.cholesky(np.linalg.inv(P0)).T  # L0^T L0 = P^-1
            except np.linalg.LinAlgError:
                raise ValidationError("arrival's covariance must be symmetric positive definite") from None
        y = np.asarray(y, dtype=float)
        if y.shape != (M1, 3):
            raise ValidationError(f"y must have shape ({M1}, 3); got {y.shape}")
        d, w, z0 = (np.asarray(a, dtype=float) for a in (d, w, z0))
        if d.shape != (M1,) or w.shape != (M1,) or z0.shape != (self.nz,):
            raise ValidationError(
                f"d and w must have shape ({M1},) and z0 ({self.nz},); got {d.shape}, {w.shape} and {z0.shape}"
            )
        # a NaN here makes IPOPT give up (or, in w, the covariance NaN beside a "successful" fit)
        for name, arr, hint in (
            ("y", y, "an empty bin takes any finite value and the weight 0"),
            ("d", d, "an empty bin takes 0"),
            ("w", w, "an empty bin takes the weight 0"),
            ("z0", z0, "start from initial_guess or shift"),
        ):
            check_finite(name, arr, hint)
        if np.any(w < 0):
            raise ValidationError(
                f"w must hold non-negative weights (sample counts); got {float(w[w < 0][0]):g} at index "
                f"{int(np.flatnonzero(w < 0)[0])}"
            )
        sigma = check_positive("sigma", sigma)
        s = self.manoeuvre_std if manoeuvre_std is None else check_positive("manoeuvre_std", manoeuvre_std)
        z = np.asarray(self._solve(y.T, d, w, sigma, X0, L0, s, z0)).ravel()
        stats = self._solve.stats()
        self.last_stats = {"status": stats.get("return_status"), "iterations": stats.get("iter_count")}
        ok = bool(np.all(np.isfinite(z))) and stats.get("return_status") in _ACCEPTED
        if not np.all(np.isfinite(z)):
            z = z0
        st, acc = self._knots(z)
        st, acc = np.asarray(st), np.asarray(acc)
        Jr, Jt = self._jac(z, y.T, d, w, sigma, X0, L0, s)
        Jr, Jt = np.asarray(Jr), np.asarray(Jt)
        H = Jr.T @ Jr + 1e-9 * np.eye(self.nz)
        cov = Jt @ np.linalg.solve(H, Jt.T)
        cov = 0.5 * (cov + cov.T)
        inputs = z[8:].reshape(self.intervals, 3)
        return MheSolution(z, st, inputs, acc, ok), cov
