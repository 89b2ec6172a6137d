"""The learned forecaster: Kalman front end -> features -> network -> integrated positions, with a
position covariance at every forecast point."""

from __future__ import annotations

import numpy as np
import torch

from .._validation import FloatArray
from ..estimators import KalmanFrontEnd
from ..types import Forecast
from .dataset import baseline_velocities
from .features import window_features
from .model import LearnedModel, displacements, single_thread

__all__ = ["LearnedForecaster"]


class LearnedForecaster:
    """Forecaster protocol around a :class:`~hybridtraj.learned.model.LearnedModel`.

    Parameters
    ----------
    model : LearnedModel
        The trained model (see :func:`~hybridtraj.learned.checkpoint.load_checkpoint`).
    frontend : KalmanFrontEnd or None
        The filter feeding the network; by default the one the model was trained behind.
    name : str
        Method name in tables.

    Forecasts at the network's own grid (t_last + 0.1 k, k = 1..10) come straight from it; other
    future times are interpolated along the forecast (linearly in position and variance), and times
    past its end continue at the last forecast velocity with the variance growing as tau^3.
    """

    min_samples = 5

    def __init__(self, model: LearnedModel, frontend: KalmanFrontEnd | None = None, name: str = "gru") -> None:
        if not isinstance(model, LearnedModel):
            raise TypeError(f"model must be a LearnedModel; got {type(model).__name__}")
        self.model = model
        self.frontend = frontend if frontend is not None else KalmanFrontEnd()
        self.name = name

    def __repr__(self) -> str:
        c = self.model.config
        return (
            f"LearnedForecaster({c.cell}{c.hidden_size}x{c.num_layers}, features={c.features!r}, residual={c.residual})"
        )

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        # work relative to the last sample time and position, so absolute offsets cannot cost precision
        t0 = times[:, -1:]
        p0 = positions[:, -1:]
        f = window_features(self.frontend, times - t0, positions - p0, self.model.config.features)
        base = None
        if self.model.config.residual and self.model.config.baseline != "cv":
            base = torch.as_tensor(
                baseline_velocities(self.model.config.baseline, self.frontend, times - t0, positions - p0),
                dtype=torch.float32,
            )
        self.model.net.eval()
        with torch.no_grad(), single_thread():
            d, v, lv = displacements(
                self.model,
                torch.as_tensor(f.x, dtype=torch.float32),
                torch.as_tensor(f.velocity, dtype=torch.float32),
                base,
            )
        disp = d.numpy().astype(np.float64)
        vel = v.numpy().astype(np.float64)
        B, H, _ = disp.shape
        step = self.model.config.step
        tau_grid = step * np.arange(0, H + 1)
        if lv is not None:
            var = np.exp(lv.numpy().astype(np.float64)) * self.model.variance_scale  # (B, H, 2)
        else:
            var = (f.origin_var[:, None] + f.velocity_var[:, None] * tau_grid[None, 1:] ** 2)[..., None].repeat(2, -1)
        disp = np.concatenate([np.zeros((B, 1, 3)), disp], axis=1)
        vel = np.concatenate([f.velocity[:, None], vel], axis=1)
        var = np.concatenate([np.repeat(f.origin_var[:, None, None], 2, axis=2), var], axis=1)
        tau = future_times - t0  # (B, Hf)
        pos_f = np.empty(tau.shape + (3,))
        vel_f = np.empty_like(pos_f)
        var_f = np.empty(tau.shape + (2,))
        end = tau_grid[-1]
        for b in range(B):  # np.interp is 1-D; B x 8 cheap calls
            tb = np.minimum(tau[b], end)
            for a in range(3):
                pos_f[b, :, a] = np.interp(tb, tau_grid, disp[b, :, a])
                vel_f[b, :, a] = np.interp(tb, tau_grid, vel[b, :, a])
            for a in range(2):
                var_f[b, :, a] = np.interp(tb, tau_grid, var[b, :, a])
        beyond = tau > end
        if beyond.any():
            extra = np.where(beyond, tau - end, 0.0)[..., None]
            pos_f = pos_f + extra * vel[:, -1:, :]
            var_f = np.where(beyond[..., None], var_f * (np.maximum(tau, end) / end)[..., None] ** 3, var_f)
        cov = np.zeros(tau.shape + (3, 3))
        cov[..., 0, 0] = cov[..., 1, 1] = var_f[..., 0]
        cov[..., 2, 2] = var_f[..., 1]
        pos_abs = pos_f + (f.origin + p0[:, 0])[:, None]
        return Forecast(future_times, pos_abs, vel_f, cov, self.name)
