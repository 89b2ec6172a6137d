"""The learned forecaster: Kalman front end -> features -> network -> integrated positions, with a
position covariance at every forecast point. Torch is imported only when the network runs in torch
(``engine="torch"``, or an LSTM or bidirectional network under "auto")."""

from __future__ import annotations

import math

import numpy as np

from .._validation import FloatArray, check_future_times, check_histories, check_name, describe
from ..baselines.kinematic import KinematicForecaster
from ..estimators import KalmanFrontEnd
from ..estimators.frontend import COINCIDE
from ..estimators.kalman import last_restart
from ..forecaster import Forecaster, needed_history, pass_frame, reset_forecasters, warm_starts
from ..types import Forecast
from .dataset import MAX_NOISE, baseline_forecaster, baseline_velocities
from .features import HISTORY_STEPS, STEP, from_heading, heading, rotate_features, to_heading, window_features
from .model import LearnedModel, displacements, single_thread
from .numpy_rnn import NumpyGRUNet

__all__ = ["LearnedForecaster", "ENGINES", "MIN_SPAN", "settled_span", "trained_noise"]

#: Seconds of samples since the front end's last (re)start (the history's first sample, or the first after a
#: step longer than its ``max_gap``) that a network forecast needs; over a shorter span the forecast is
#: constant velocity's. Just after a restart the network reads a grid of states from before the gap and a
#: velocity the filter does not know yet, and its variance head knows nothing of it: on a circle with 1.5 s
#: dropouts the shipped default's 95% ellipsoid at 1 s misses the truth at 18-38% of the first four samples
#: after a gap without it (cv 0%), and its error stays above cv's for 0.6 s, at 10, 20 and 50 Hz
#: (``benchmarks/restart_fallback.py``).
MIN_SPAN = 0.6


def trained_noise(model: LearnedModel) -> float:
    """The highest input-noise level (m) among the model's training windows: its record's
    ``info["data"]["max_noise"]`` where that is a finite non-negative number, else
    :data:`~hybridtraj.learned.dataset.MAX_NOISE`, the default of
    :func:`~hybridtraj.learned.dataset.build_windows` (every shipped model's)."""
    data = model.info.get("data") if isinstance(model.info, dict) else None
    value = data.get("max_noise") if isinstance(data, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        return MAX_NOISE  # (a NaN would never floor the variances, -1 always would)
    return float(value)


def settled_span(times: FloatArray, max_gap: float) -> FloatArray:
    """Per history (B, N), the seconds from its front end's last (re)start to its last sample: from the
    first sample, or from the first after the last step longer than ``max_gap``."""
    return times[:, -1] - times[np.arange(times.shape[0]), last_restart(times, max_gap)]


#: How the network runs at inference: "auto" (NumPy for unidirectional GRU networks, else torch),
#: "numpy" or "torch".
ENGINES = ("auto", "numpy", "torch")


def _interp_rows(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    """``np.interp(x[b], xp, fp[b, :, c])`` for every row b and channel c at once: x (B, H) within
    [xp[0], xp[-1]], xp (K,) increasing, fp (B, K, C); returns (B, H, C). The formula is np.interp's own,
    slope (fp[j+1] - fp[j]) / (xp[j+1] - xp[j]) times (x - xp[j]) plus fp[j], so the numbers are the same."""
    K = xp.shape[0]
    j = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, K - 2)  # xp[j] <= x < xp[j+1]
    rows = np.arange(x.shape[0])[:, None]
    f0, f1 = fp[rows, j], fp[rows, j + 1]  # (B, H, C)
    slope = (f1 - f0) / (xp[j + 1] - xp[j])[..., None]
    out = slope * (x - xp[j])[..., None] + f0
    return np.where((x == xp[-1])[..., None], fp[:, -1:], out)


class LearnedForecaster:
    """Forecaster protocol around a :class:`~hybridtraj.learned.model.LearnedModel`.

    Parameters
    ----------
    model : LearnedModel
        The trained model (see :func:`~hybridtraj.learned.checkpoint.load_checkpoint`).
    frontend : KalmanFrontEnd or None
        The filter feeding the network; None: ``KalmanFrontEnd()``, the default front end, which the
        shipped models were trained behind.
    name : str
        Method name in tables.
    engine : {"auto", "numpy", "torch"}
        How the network runs: "numpy" (:class:`~hybridtraj.learned.numpy_rnn.NumpyGRUNet`, float32, for
        unidirectional GRU networks without a start-offset head, built from ``model.weights`` as they are
        when the forecaster is built; needs no torch), "torch" (the module ``model.net`` itself, one
        thread), or "auto": NumPy where it applies, torch otherwise.
    restart_fallback : KinematicForecaster or None
        What forecasts a history whose samples since the front end's last (re)start span less than
        :data:`MIN_SPAN` (the first 0.6 s of a stream, or after a gap longer than the front end's
        ``max_gap``), or whose network inputs (the last 2 s) hold a sample the front end accepted by force
        (a jump the gate had to accept, where the smoother starts over: the states before it are the
        rejected samples' coasting predictions, metres off); None: ``KinematicForecaster("cv", frontend)``.

    Notes
    -----
    Forecasts at the network's own grid (t_last + 0.1 k, k = 1..10) come straight from it; other
    future times are interpolated along the forecast (linearly in position and variance), and times
    past its end continue at the last forecast velocity with the variance growing as tau^3.
    """

    min_samples = 5

    def __init__(
        self,
        model: LearnedModel,
        frontend: KalmanFrontEnd | None = None,
        name: str = "gru",
        engine: str = "auto",
        restart_fallback: KinematicForecaster | None = None,
    ) -> None:
        if not isinstance(model, LearnedModel):
            raise TypeError(f"model must be a LearnedModel; got {type(model).__name__}")
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}; got {engine!r}")
        c = model.config
        plain_gru = c.cell == "gru" and not c.bidirectional and not c.offset
        if engine == "numpy" and not plain_gru:
            kind = (
                "GRU with a start-offset head" if c.offset else f"{'bidirectional ' if c.bidirectional else ''}{c.cell}"
            )
            raise ValueError(
                f"engine 'numpy' runs unidirectional GRU networks without a start-offset head; this one is a "
                f"{kind} (use engine='torch' or 'auto')"
            )
        if frontend is not None and not isinstance(frontend, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {describe(frontend)}")
        check_name(name)  # it becomes every forecast's method
        self.model = model
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        self.name = name
        if restart_fallback is not None and not isinstance(restart_fallback, KinematicForecaster):
            raise TypeError(
                f"restart_fallback must be a KinematicForecaster or None; got {type(restart_fallback).__name__}"
            )
        #: what forecasts a history whose samples since the last restart span less than MIN_SPAN
        self.restart_fallback = (
            restart_fallback if restart_fallback is not None else KinematicForecaster("cv", self.frontend)
        )
        #: Above this noise level (m) of the front end's estimate, noisier than every training window, the
        #: variance head extrapolates (at 2 m of noise its 95% ellipsoid held 65% of truths 0.1 s ahead on the
        #: recorded flights): there each step's variance is at least the front end's state propagated without
        #: process noise, the origin's variance plus the velocity's times tau^2 (what a model without a head
        #: reports).
        self.noise_limit = trained_noise(model)
        self._baseline: Forecaster | None = None  # the non-cv baseline's forecaster, built on first use
        self.engine = engine
        self._numpy: NumpyGRUNet | None = None
        if engine != "torch" and plain_gru:
            self._numpy = NumpyGRUNet(model.weights, c.horizon)
            norm = model.normalizer
            self._norm_mean = np.asarray(norm.mean, dtype=np.float32)
            self._norm_matrix_t = np.ascontiguousarray(np.asarray(norm.matrix, dtype=np.float32).T)

    def reset(self) -> None:
        """Forget the warm start of a non-cv baseline (its optimisation starts from its last solution
        within a stream)."""
        reset_forecasters(self._baseline)

    def _baseline_forecaster(self) -> Forecaster | None:
        """The non-cv baseline's forecaster (None on the cv baseline): its optimisation problem is built on
        first use, once, and warm-starts in a stream."""
        c = self.model.config
        if c.residual and c.baseline != "cv" and self._baseline is None:
            self._baseline = baseline_forecaster(c.baseline, self.frontend)
        return self._baseline

    @property
    def min_history(self) -> float:
        """Seconds of history a network forecast needs: :data:`MIN_SPAN` (over a shorter history the
        forecast is always cv's), or the window of a non-cv baseline's fit if longer."""
        return max(MIN_SPAN, needed_history(self._baseline_forecaster()) or 0.0)

    @property
    def warm_starts(self) -> bool:
        """Whether a forecast starts from the previous call's solution (a quadrotor baseline's fit)."""
        return warm_starts(self._baseline_forecaster())

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Pass the frame of the next call's histories on to a non-cv baseline that warm-starts (see
        :meth:`~hybridtraj.physics.QuadrotorForecaster.set_frame`), as the Predictor gives it.

        Parameters
        ----------
        t_ref : (B,) array_like
            Absolute time (s) that each history's times of the next call are relative to.
        p_ref : (B, 3) array_like
            Absolute position (m) that each history's positions of the next call are relative to.
        """
        pass_frame(t_ref, p_ref, self._baseline_forecaster())

    def __repr__(self) -> str:
        c = self.model.config
        return (
            f"LearnedForecaster({c.cell}{c.hidden_size}x{c.num_layers}, features={c.features!r}, residual={c.residual})"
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
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), ``position_cov`` (B, H, 3, 3)
            (horizontal variance on x and y, vertical on z). Rows whose samples since the front end's last
            (re)start span less than :data:`MIN_SPAN` are ``restart_fallback``'s forecast.

        Raises
        ------
        ValidationError
            The histories or ``future_times`` do not fit the shapes above, are not finite, or not strictly
            increasing, or a forecast time is not after its history's last sample (named as such).
        """
        # checked here (a few percent of a forecast), not only by the Predictor: a forecast time at or before the
        # last sample would be read off the network's grid extrapolated backwards (a silent number, or a
        # covariance that is not positive semi-definite, named as the forecast's fault)
        times, positions = check_histories(times, positions)
        future_times = check_future_times(times[:, -1], future_times)
        # work relative to the last sample time and position, so absolute offsets cannot cost precision
        t0 = times[:, -1:]
        p0 = positions[:, -1:]
        f = window_features(self.frontend, times - t0, positions - p0, self.model.config.features)
        base = None
        baseline = self._baseline_forecaster()
        if baseline is not None:
            base = baseline_velocities(self.model.config.baseline, self.frontend, times, positions, forecaster=baseline)
        if self.model.config.frame == "heading":  # in each history's heading frame, and back
            c, s = heading(f.velocity)
            if base is not None:
                base = to_heading(base, c, s)
            xh = rotate_features(f.x, self.model.config.features, c, s)
            disp, vel, lv = self._network(xh, to_heading(f.velocity, c, s), base)
            disp, vel = from_heading(disp, c, s), from_heading(vel, c, s)
        else:
            disp, vel, lv = self._network(f.x, f.velocity, base)
        B, H, _ = disp.shape
        step = self.model.config.step
        tau_grid = step * np.arange(0, H + 1)
        if lv is not None:
            var = np.exp(lv) * self.model.variance_scale  # (B, H, 2)
            beyond = f.noise_std > self.noise_limit  # noisier than any training window: see noise_limit
            if beyond.any():
                floor = f.origin_var[:, None] + f.velocity_var[:, None] * tau_grid[None, 1:] ** 2
                var = np.where(beyond[:, None, None], np.maximum(var, floor[..., None]), var)
        else:
            var = (f.origin_var[:, None] + f.velocity_var[:, None] * tau_grid[None, 1:] ** 2)[..., None].repeat(2, -1)
        disp = np.concatenate([np.zeros((B, 1, 3)), disp], axis=1)
        vel = np.concatenate([f.velocity[:, None], vel], axis=1)
        var = np.concatenate([np.repeat(f.origin_var[:, None, None], 2, axis=2), var], axis=1)
        tau = future_times - t0  # (B, Hf)
        end = tau_grid[-1]
        # linear in position, velocity and variance along the forecast (the 8 channels at once)
        both = _interp_rows(np.minimum(tau, end), tau_grid, np.concatenate([disp, vel, var], axis=-1))
        pos_f, vel_f, var_f = both[..., :3], both[..., 3:6], both[..., 6:]
        beyond = tau > end
        if beyond.any():
            extra = np.where(beyond, tau - end, 0.0)[..., None]
            pos_f = pos_f + extra * vel[:, -1:, :]
            var_f = np.where(beyond[..., None], var_f * (np.maximum(tau, end) / end)[..., None] ** 3, var_f)
        cov = np.zeros(tau.shape + (3, 3))
        cov[..., 0, 0] = cov[..., 1, 1] = var_f[..., 0]
        cov[..., 2, 2] = var_f[..., 1]
        pos_abs = pos_f + (f.origin + p0[:, 0])[:, None]
        short = settled_span(times - t0, self.frontend.max_gap) < MIN_SPAN - 1e-9  # the front end's frame
        short |= f.forced_at > -STEP * (HISTORY_STEPS - 1) + COINCIDE  # a jump within the network's grid
        if short.any():  # too little since the last restart for the network: constant velocity (see MIN_SPAN)
            rows = np.flatnonzero(short)
            cv = self.restart_fallback.predict(times[rows] - t0[rows], positions[rows] - p0[rows], tau[rows])
            pos_abs[rows] = cv.positions + p0[rows]
            vel_f[rows] = cv.velocities
            cov[rows] = cv.position_cov
        return Forecast(future_times, pos_abs, vel_f, cov, self.name)

    def _network(
        self, x: FloatArray, v0: FloatArray, baseline: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Displacements (B, H, 3), velocities (B, H, 3) and log-variances (B, H, 2) or None, float64:
        :func:`~hybridtraj.learned.model.displacements` run by the engine (see the class docstring)."""
        if self._numpy is None:
            import torch

            self.model.net.eval()
            base = None if baseline is None else torch.as_tensor(baseline, dtype=torch.float32)
            with torch.no_grad(), single_thread():
                d, v, lv = displacements(
                    self.model, torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(v0, dtype=torch.float32), base
                )
            return (
                d.numpy().astype(np.float64),
                v.numpy().astype(np.float64),
                None if lv is None else lv.numpy().astype(np.float64),
            )
        m = self.model
        x32 = np.asarray(x, dtype=np.float32)
        if m.normalizer.mode == "max":
            xn = x32 / np.float32(m.normalizer.scale)
        else:
            xn = (x32 - self._norm_mean) @ self._norm_matrix_t
        out, lv32 = self._numpy(xn)
        vel = m.output_scale * out.astype(np.float64)
        if m.config.residual:
            vel = (v0[:, None] if baseline is None else baseline) + vel
        # trapezoidal rule from the filtered velocity (model.integrate)
        prev = np.concatenate([v0[:, None], vel[:, :-1]], axis=1)
        disp = np.cumsum(0.5 * m.config.step * (prev + vel), axis=1)
        return disp, vel, None if lv32 is None else lv32.astype(np.float64)
