"""The ``quadrotor`` forecaster: fit the model to the recent history, then fly it forward.

For each history: the front end estimates the noise level (and gives a starting point); the
moving-horizon estimator (:mod:`hybridtraj.physics.mhe`) fits the quadrotor's state and inputs to the
last ``window`` seconds under the vehicle's limits; the rollout (:mod:`hybridtraj.physics.rollout`)
flies the fitted vehicle over the horizon under a relaxing manoeuvre. The covariance of every forecast
point has two parts: the fit's Gauss-Newton posterior of the current position, velocity and
acceleration carried through the physical rollout by 18 sigma points (plus and minus along each
eigenvector: deterministic, and it turns with the data), and the future manoeuvre's own spread in closed
form (Singer's model); their sum times ``covariance_scale`` (fitted on simulated flights).

In streaming use (one history at a time, each a little later than the last) the fit is warm-started
from the previous solution, shifted by the elapsed intervals.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray, check_int, check_positive
from ..estimators.frontend import KalmanFrontEnd
from ..estimators.motion import process_noise, transition_matrix
from ..exceptions import ValidationError
from ..types import Forecast
from .control import ControllerGains, design_gains
from .mhe import MheSolution, MovingHorizonEstimator, bin_measurements, knot_index
from .params import QuadrotorParams
from .rollout import manoeuvre_variance, rollout

__all__ = ["QuadrotorForecaster", "QuadrotorFit", "DEFAULT_MANOEUVRE_TIME", "DEFAULT_COVARIANCE_SCALE"]

#: Time constant of the manoeuvre process (s), chosen on simulated quadrotor flights whose "true"
#: tracks carry jitter and (a tenth of them) quantised heights (``python -m hybridtraj.physics.tune``:
#: 0.3 / 0.45 / 0.6 s gave a mean RMSE over noise 0, 0.05 and 0.2 m of 0.561 / 0.580 / 0.604 m with a
#: 2 cm model mismatch and 0.556 / 0.566 / 0.585 m with 4 cm; cv 0.607 m).
DEFAULT_MANOEUVRE_TIME = 0.3
#: Factor on the covariance, fitted on the same flights (95% of truths in the 95% ellipsoid at 0.05 m).
DEFAULT_COVARIANCE_SCALE = 1.57
#: Position mismatch (m) between the nominal model and a real vehicle, added to the noise in the fit
#: (chosen with the time constant, above).
MODEL_MISMATCH = 0.04
#: Fewest knots with samples for a fit (0.7 s of a 1 s window: shorter fits were ill-posed, their answer
#: sensitive to rounding); a shorter history is forecast from the front end's state.
MIN_BINS = 8
#: Samples farther than this many (noise + mismatch) deviations from the smoothed track are outliers.
OUTLIER_GATE = 6.0
#: The least deviation (m) the outlier gate assumes: its track is the smoothed state of the nearest knot carried
#: to each sample at constant acceleration, a few mm off a manoeuvring vehicle half an interval away, so a
#: precise history (a front end told of mm noise, ``model_mismatch=0``) keeps its samples.
OUTLIER_FLOOR = 0.01
#: The least deviation (m) the fit weighs a position with: a front end told of no noise gives 1 um, and with
#: ``model_mismatch=0`` the fit's cost was scaled by 1e12, so that IPOPT stopped at its iteration limit on 17
#: of 59 fits of a noise-free stream (their forecasts fell back to the front end's state); 1 mm: none.
FIT_SIGMA_FLOOR = 1e-3
#: The longest rollout step (s): the forecast is interpolated linearly between the steps (the rollout
#: substeps a rate loop faster than the step allows, :func:`~hybridtraj.physics.rollout.rollout`).
MAX_DT = 0.1
#: The nominal vehicle of the forecaster: the tracked drone is unknown, so its limits are generous
#: (a racer's tilt and rates), its drag and rate loop those of a typical multirotor.
NOMINAL = QuadrotorParams(thrust_to_weight=4.0, max_tilt=float(np.deg2rad(70.0)), max_rate=15.0)


@dataclass(frozen=True)
class QuadrotorFit:
    """The fits of B histories: the last knot's position, velocity and acceleration relative to each
    history's last sample ``state`` (B, 3, 3) (rows p, v, a), their Gauss-Newton ``covariances``
    (B, 9, 9), the manoeuvre deviation used per history ``manoeuvre_stds`` (B,) (m/s^2), and the
    ``solutions`` (None where the history was too short to fit, or the fit did not converge, and the
    front end's smoothed state stood in)."""

    state: FloatArray
    covariances: FloatArray
    manoeuvre_stds: FloatArray
    solutions: list[MheSolution | None]


class QuadrotorForecaster:
    """Moving-horizon fit of a quadrotor, then a physical rollout (see module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        The nominal vehicle (its drag and limits); the tracked drone's own are unknown.
    window : float
        Seconds of history fitted.
    intervals : int
        Input intervals over the window.
    manoeuvre_std : float, optional
        Standard deviation of the manoeuvre process (m/s^2); None (default) adapts it to each history
        (:meth:`manoeuvre_stds`).
    manoeuvre_time : float, optional
        Time constant of the manoeuvre process (s); None takes :data:`DEFAULT_MANOEUVRE_TIME`.
    fit_time : float, optional
        Time constant of the manoeuvre prior in the fit only (s); None (default): ``manoeuvre_time``. The
        rollout still relaxes the acceleration with ``manoeuvre_time``. The prior pulls the acceleration at
        the window's end, which few samples pin down, towards steady flight: with 0.3 s a sustained turn's
        fitted acceleration is about a third of the truth's, and lags. A longer one (1-3 s) follows
        sustained turns (simulated circles, noise-free: 0.507 m with 3 s against 0.793 m, cv 0.625 m) but
        lets noise into the acceleration of straight flight, and on the recorded dev flights it is worse
        at 0.05 m noise (0.994 m with 1 s, 1.031 m with 3 s, against 0.946 m). The covariance scale was
        fitted with the default.
    dt : float
        Step of the rollout (s), at most :data:`MAX_DT`.
    covariance_scale : float
        Factor on the covariance.
    model_mismatch : float
        Position error (m) the nominal model is allowed beside the measurement noise in the fit (the two
        together at least :data:`FIT_SIGMA_FLOOR`).
    frontend : KalmanFrontEnd, optional
        Estimates the noise level and the starting point of each fit; a constant-acceleration one
        (``model="ca"``, the default).
    """

    name = "quadrotor"
    min_samples = 5
    #: a stream's fit starts from the previous solution, shifted (see :meth:`set_frame`)
    warm_starts = True

    def __init__(
        self,
        params: QuadrotorParams = NOMINAL,
        *,
        window: float = 1.0,
        intervals: int = 10,
        manoeuvre_std: float | None = None,
        manoeuvre_time: float | None = None,
        fit_time: float | None = None,
        dt: float = 0.05,
        covariance_scale: float = DEFAULT_COVARIANCE_SCALE,
        model_mismatch: float = MODEL_MISMATCH,
        frontend: KalmanFrontEnd | None = None,
    ) -> None:
        self.params = params
        if frontend is not None and not isinstance(frontend, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {type(frontend).__name__}")
        if check_int("intervals", intervals, 2) + 1 < MIN_BINS:  # before the (slow) build of the fit
            raise ValidationError(
                f"intervals must be at least {MIN_BINS - 1} (a fit needs {MIN_BINS} knots with samples); "
                f"got {intervals}"
            )
        self.fixed_std = None if manoeuvre_std is None else check_positive("manoeuvre_std", manoeuvre_std)
        self.manoeuvre_time = check_positive(
            "manoeuvre_time", DEFAULT_MANOEUVRE_TIME if manoeuvre_time is None else manoeuvre_time
        )
        self.fit_time = check_positive("fit_time", self.manoeuvre_time if fit_time is None else fit_time)
        self.mhe = MovingHorizonEstimator(
            params,
            window=window,
            intervals=intervals,
            manoeuvre_std=2.0 if manoeuvre_std is None else manoeuvre_std,  # overridden per fit when adaptive
            manoeuvre_time=self.fit_time,
        )
        self.dt = check_positive("dt", dt)
        if self.dt > MAX_DT:
            raise ValidationError(
                f"dt must be at most {MAX_DT} s (the forecast is interpolated linearly between the rollout's "
                f"steps); got {dt!r}"
            )
        self.covariance_scale = check_positive("covariance_scale", covariance_scale)
        self.model_mismatch = check_positive("model_mismatch", model_mismatch, allow_zero=True)
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        self._check_frontend()
        g = design_gains(params)  # the rollout's attitude loop (designed once: an LQR per call is not free)
        self._gains = tuple(float(getattr(g, k)[0]) for k in g.__dataclass_fields__)
        self._last: tuple[float, FloatArray, MheSolution] | None = None  # (t_end, last position, solution)
        self._frame: tuple[FloatArray, FloatArray] | None = None  # set_frame's offsets for the next call
        self._warned = False  # whether the window's knots were found too sparse (warned once)
        self._warned_fit = False  # whether a fit that did not converge was reported (warned once)

    def __repr__(self) -> str:
        return (
            f"QuadrotorForecaster(window={self.mhe.window:g}, intervals={self.mhe.intervals}, "
            f"manoeuvre_std={self.fixed_std}, manoeuvre_time={self.manoeuvre_time:g}, fit_time={self.fit_time:g})"
        )

    @property
    def min_history(self) -> float:
        """Seconds of history the fit needs (its window; the Predictor refuses a shorter ``history``)."""
        return float(self.mhe.window)

    def reset(self) -> None:
        """Forget the warm start."""
        self._last = None
        self._frame = None

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Say that the histories of the next call are given relative to times ``t_ref`` (B,) and positions
        ``p_ref`` (B, 3), as :class:`~hybridtraj.predictor.Predictor` gives them (relative to each history's
        last sample): the warm start of a stream then knows how much time has passed since the previous
        fit, and shifts the previous solution by the intervals elapsed. Used by the next call only.

        Parameters
        ----------
        t_ref : (B,) array_like
            Absolute time (s) that each history's times of the next call are relative to.
        p_ref : (B, 3) array_like
            Absolute position (m) that each history's positions of the next call are relative to.
        """
        self._frame = (np.asarray(t_ref, dtype=np.float64).reshape(-1), np.asarray(p_ref, dtype=np.float64))

    def fit(self, times: FloatArray, positions: FloatArray) -> QuadrotorFit:
        """Fit every history (see :class:`QuadrotorFit`; where a history covers fewer than :data:`MIN_BINS`
        knots, or IPOPT does not converge, the front end's smoothed state stands in for the fit).

        A single history (B = 1) warm-starts from the previous call's fit and keeps its own for the next;
        a batch neither uses nor keeps one.

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times (s), N >= 5 when the front end estimates the noise.
        positions : (B, N, 3) ndarray
            Measured positions (m).

        Returns
        -------
        QuadrotorFit
            The state at the window's end relative to each history's last sample, with covariances.
        """
        B = times.shape[0]
        # work relative to each history's last sample: Unix times and far-away positions cost no precision
        t_loc, p_loc = times[:, -1].copy(), positions[:, -1].copy()
        times = times - t_loc[:, None]
        positions = positions - p_loc[:, None]
        # where those last samples are in absolute terms, for the warm start of a stream (see set_frame)
        t_abs, p_abs = t_loc, p_loc
        frame, self._frame = self._frame, None
        if frame is not None and frame[0].shape == (B,):
            t_abs, p_abs = t_loc + frame[0], p_loc + frame[1]
        sigma = self.frontend.noise_variance(times, positions)
        density = self.frontend.select_density(times, positions, sigma)
        h = self.mhe.window / self.mhe.intervals
        knots = times[:, -1:] - self.mhe.window + h * np.arange(self.mhe.intervals + 1)
        at = np.maximum(knots, times[:, :1])  # where the smoothed states are (a short history starts later)
        sm, smc = self.frontend.smooth_at(times, positions, at, noise_std=sigma, density=density)
        stds = self.manoeuvre_stds(density)
        fit_stds = self.manoeuvre_stds(density, self.fit_time)
        before = np.sum(knot_index(times, knots[:, :1], h) < 0, axis=1)  # samples before the window's first bin
        arrivals = self._arrivals(times, positions, before, knots[:, 0], sigma, density)
        # the model cannot follow a real drone to the millimetre: its mismatch adds to the noise
        sigma_fit = np.maximum(np.sqrt(sigma**2 + self.model_mismatch**2), FIT_SIGMA_FLOOR)
        out = np.empty((B, 3, 3))
        covs = np.empty((B, 9, 9))
        sols: list[MheSolution | None] = []
        for b in range(B):
            t, p_last = times[b], positions[b, -1]
            rel = positions[b] - p_last
            m = sm[b]  # (M + 1, 3, n)
            # outliers: samples far from the smoothed track (nearest knot, second order) are left out
            k = np.clip(knot_index(t, knots[b, 0], h), 0, self.mhe.intervals)
            dt_k = (t - at[b, k])[:, None]
            pred = m[k, :, 0] + m[k, :, 1] * dt_k
            if m.shape[-1] == 3:
                pred = pred + 0.5 * m[k, :, 2] * dt_k**2
            gate = OUTLIER_GATE * max(float(sigma_fit[b]), OUTLIER_FLOOR)
            keep = np.linalg.norm(positions[b] - pred, axis=1) <= gate
            # (the last sample too: it stays the frame's origin, but a wild one is no measurement of the fit;
            # in a stream every outlier is the last sample when it arrives)
            y, d, w = bin_measurements(t[keep], rel[keep], float(t[-1]), self.mhe.window, self.mhe.intervals)
            acc = m[..., 2] if m.shape[-1] == 3 else np.zeros(m.shape[:2])
            z0 = self.mhe.initial_guess(m[..., 1], acc, m[..., 0] - p_last)
            if B == 1 and self._last is not None:
                t_prev, p_prev, sol_prev = self._last
                elapsed = float(t_abs[b] - t_prev)
                steps = int(round(elapsed / h))
                if 0 <= steps < self.mhe.intervals and abs(elapsed - steps * h) < 0.25 * h:
                    z0 = self.mhe.shift(sol_prev, steps)
                    z0[0:3] += p_prev - p_abs[b]  # into the new frame (relative to the new last sample)
            sol = None
            if np.count_nonzero(w) < MIN_BINS and t[-1] - t[0] >= self.mhe.window and not self._warned:
                self._warned = True  # once per forecaster: a stream would say it at every sample
                warnings.warn(
                    f"QuadrotorForecaster: only {np.count_nonzero(w)} of the {self.mhe.intervals + 1} knots of the "
                    f"{self.mhe.window:g} s window hold samples (at least {MIN_BINS} are needed): the samples are "
                    "too sparse for the window's intervals, and the front end's state stands in for the fit; "
                    "give a longer window or fewer intervals",
                    stacklevel=3,
                )
            if np.count_nonzero(w) >= MIN_BINS:
                ab = arrivals[b]
                arr = None if ab is None else (ab[0] - np.r_[p_last, 0, 0, 0], ab[1])
                sol, cov = self.mhe.fit(y, d, w, float(sigma_fit[b]), z0, arr, float(fit_stds[b]))
                if not sol.success:
                    sol = None
                    if not self._warned_fit:
                        self._warned_fit = True  # once per forecaster, as above
                        stats = self.mhe.last_stats or {}
                        warnings.warn(
                            f"QuadrotorForecaster: IPOPT stopped without converging ({stats.get('status')} after "
                            f"{stats.get('iterations')} iterations, max_iter={self.mhe.max_iter}) on a history: the "
                            "front end's state (and covariance) stands in for the fit there, and wherever it happens "
                            "again (QuadrotorFit.solutions holds None for each; said once per forecaster)",
                            RuntimeWarning,
                            stacklevel=3,
                        )
            if sol is None:
                # too short a history for the fit to see a velocity, or IPOPT did not converge: the front
                # end's smoothed state (and covariance) stands in, and the next fit starts cold
                sols.append(None)
                if B == 1:
                    self._last = None
                out[b, 0], out[b, 1], out[b, 2] = m[-1, :, 0], m[-1, :, 1], acc[-1]
                n = smc.shape[-1]
                P = np.zeros((3, 3))
                P[:n, :n] = smc[b, -1]
                covs[b] = np.kron(P, np.eye(3)) + 1e-12 * np.eye(9)
                continue
            sols.append(sol)
            out[b, 0], out[b, 1], out[b, 2] = sol.states[-1, 0:3], sol.states[-1, 3:6], sol.accelerations[-1]
            covs[b] = cov
            if B == 1:
                self._last = (float(t_abs[b]), p_abs[b].copy(), sol)
        if B != 1:
            self._last = None  # a batch is no stream: nothing to warm-start from
        return QuadrotorFit(out, covs, stds, sols)

    def manoeuvre_stds(self, density: FloatArray, time: float | None = None) -> FloatArray:
        """Per history, the manoeuvre process's standard deviation (m/s^2): fixed if ``manoeuvre_std`` was
        given, else from the jerk density q the front end chose for that history: an Ornstein-Uhlenbeck
        acceleration of time constant T (``time``; default ``manoeuvre_time``) whose increments match that
        density has s^2 = q T / 2, clipped to [0.2, 50] m/s^2.

        Parameters
        ----------
        density : (B,) ndarray
            The process density the front end chose per history (m^2/s^5 for its "ca" model).
        time : float, optional
            Time constant T of the manoeuvre process (s); None: ``manoeuvre_time``.

        Returns
        -------
        (B,) ndarray
            Standard deviations (m/s^2).
        """
        if self.fixed_std is not None:
            return np.full(density.shape, self.fixed_std)
        T = self.manoeuvre_time if time is None else time
        return np.clip(np.sqrt(density * T / 2.0), 0.2, 50.0)

    def _arrivals(
        self,
        times: FloatArray,
        positions: FloatArray,
        counts: np.ndarray,
        at: FloatArray,
        sigma: FloatArray,
        density: FloatArray,
    ) -> list[tuple[FloatArray, FloatArray] | None]:
        """Per history, the front end's filtered (p, v) (6,) and covariance (6, 6) at time ``at`` from its
        first ``counts`` samples only (None where fewer than 3), rows with equally many filtered together."""
        B = times.shape[0]
        out: list[tuple[FloatArray, FloatArray] | None] = [None] * B
        order = self.frontend.order
        for n in np.unique(counts):
            if n < 3:
                continue
            rows = np.flatnonzero(counts == n)
            st = self.frontend.filter_last(times[rows, :n], positions[rows, :n], sigma[rows], density[rows])
            dt = at[rows] - st.time
            Fm = transition_matrix(dt, order)
            Qm = process_noise(dt, order, 1.0) * density[rows][:, None, None]
            m = np.einsum("bij,bkj->bki", Fm, st.mean)  # (G, 3, n)
            P = Fm @ st.cov @ np.swapaxes(Fm, 1, 2) + Qm
            for g, b in enumerate(rows):
                mean = np.concatenate([m[g, :, 0], m[g, :, 1]])
                cov = np.kron(P[g, :2, :2], np.eye(3))  # the axes share the per-axis covariance
                out[b] = (mean, cov + 1e-12 * np.eye(6))
        return out

    def _check_frontend(self) -> None:
        """Refuse a front end other than constant acceleration (checked again at every forecast, so one
        swapped in after construction is held to it too)."""
        if getattr(self.frontend, "model", "ca") != "ca":
            raise ValidationError(
                "frontend must be a constant-acceleration front end (model='ca'): the fit starts from its "
                "acceleration and reads its density as a jerk density (m^2/s^5) for the manoeuvre process; got "
                f"model={self.frontend.model!r}"
            )

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`).

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples` (5).
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), strictly increasing along each row, after the row's last sample time.

        Returns
        -------
        Forecast
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), ``position_cov`` (B, H, 3, 3).
        """
        self._check_frontend()
        B = times.shape[0]
        if times.shape[1] < self.min_samples:
            raise ValidationError(
                f"times must hold at least {self.min_samples} samples per history; got {times.shape[1]}"
            )
        if B == 0:  # no history: an empty forecast, as the kinematic forecasters give (the rollout needs one)
            H = future_times.shape[-1]
            return Forecast(future_times, np.zeros((0, H, 3)), np.zeros((0, H, 3)), np.zeros((0, H, 3, 3)), self.name)
        fitted = self.fit(times, positions)
        state, covs, stds = fitted.state, fitted.covariances, fitted.manoeuvre_stds
        tau = future_times - times[:, -1:]
        # sigma points of the fitted (p, v, a): the centre and +-sqrt(9 lambda_i) along each eigenvector
        lam, vec = np.linalg.eigh(covs)
        spread = vec * np.sqrt(9 * np.maximum(lam, 0.0))[:, None, :]  # (B, 9, 9), columns are the offsets
        offsets = np.concatenate([np.zeros((B, 1, 9)), spread.transpose(0, 2, 1), -spread.transpose(0, 2, 1)], axis=1)
        S = offsets.shape[1]
        draws = (state.reshape(B, 1, 9) + offsets).reshape(B * S, 3, 3)
        n = draws.shape[0]
        gains = ControllerGains(*(np.broadcast_to(v, (n,)) for v in self._gains))
        T, P, V = rollout(
            draws[:, 0],
            draws[:, 1],
            draws[:, 2],
            self.params,
            duration=float(tau.max()),
            dt=self.dt,
            manoeuvre_time=self.manoeuvre_time,
            gains=gains,
        )
        P = P.reshape(B, S, -1, 3)
        V = V.reshape(B, S, -1, 3)
        # interpolate every path at the requested times
        k = np.clip(tau / self.dt, 0, len(T) - 1)
        k0 = np.minimum(np.floor(k).astype(int), max(len(T) - 2, 0))
        k1 = np.minimum(k0 + 1, len(T) - 1)
        w = (k - k0)[:, None, :, None]
        bi = np.arange(B)[:, None, None]
        si = np.arange(S)[None, :, None]

        def at(X: FloatArray) -> FloatArray:  # (B, S, K, 3) -> (B, S, H, 3)
            return (1 - w) * X[bi, si, k0[:, None]] + w * X[bi, si, k1[:, None]]

        Ph, Vh = at(P), at(V)
        nominal = Ph[:, 0]
        dev = Ph[:, 1:] - nominal[:, None]
        cov = np.einsum("bshi,bshj->bhij", dev, dev) / (S - 1)
        cov = cov + manoeuvre_variance(tau, 1.0, self.manoeuvre_time)[..., None, None] * (stds**2)[
            :, None, None, None
        ] * np.eye(3)
        cov = self.covariance_scale * 0.5 * (cov + np.swapaxes(cov, -1, -2)) + 1e-9 * np.eye(3)
        pos = nominal + positions[:, -1][:, None]
        return Forecast(future_times, pos, Vh[:, 0], cov, self.name)
