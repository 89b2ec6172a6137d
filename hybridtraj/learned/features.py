"""Inputs of the learned forecaster, computed the same way for training and for inference.

A history (any timing) goes through the Kalman front end, which reports its smoothed state on the
0.1 s grid of the last 2 s: t_last - 0.1 (20 ... 0). Each grid step gives the features

    kind "vel":      velocity                                              (3)
    kind "pos":      position relative to the last smoothed position       (3)
    kind "vel+acc":  velocity, acceleration, relative position             (9)
    kind "vel+acc+levels": the nine above, and log10 of the noise level and of the process density
                     the front end estimated for the history (the same at every step)   (11)

(all in m, m/s, m/s^2). The network is never told the noise: the levels are the front end's estimates.
The baseline is constant velocity from the last filtered state, the origin of the forecast is the last
filtered position. Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from ..estimators import KalmanFrontEnd

__all__ = ["FEATURE_KINDS", "WindowFeatures", "window_features", "feature_size", "STEP", "HISTORY_STEPS"]

FEATURE_KINDS = ("vel", "pos", "vel+acc", "vel+acc+levels")
#: Grid spacing of the network (s) and number of history grid points (2 s).
STEP = 0.1
HISTORY_STEPS = 21


def feature_size(kind: str) -> int:
    """Features per step of a feature kind."""
    sizes = {"vel": 3, "pos": 3, "vel+acc": 9, "vel+acc+levels": 11}
    if kind not in sizes:
        raise ValueError(f"kind must be one of {FEATURE_KINDS}; got {kind!r}")
    return sizes[kind]


@dataclass(frozen=True)
class WindowFeatures:
    """Per-history inputs and the physical baseline.

    ``x`` (B, 21, F) features; ``origin`` (B, 3) last filtered position; ``velocity`` (B, 3) last
    filtered velocity; ``time`` (B,) last sample time; ``origin_var`` (B,) and ``velocity_var`` (B,)
    the filter's variance of the origin and of the velocity (per axis).
    """

    x: FloatArray
    origin: FloatArray
    velocity: FloatArray
    time: FloatArray
    origin_var: FloatArray
    velocity_var: FloatArray


def window_features(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray, kind: str) -> WindowFeatures:
    """Features of B histories (times (B, N), positions (B, N, 3)), vectorised."""
    t_last = times[:, -1]
    grid = t_last[:, None] - STEP * np.arange(HISTORY_STEPS - 1, -1, -1)[None, :]
    std = frontend.noise_variance(times, positions)
    q = frontend.select_density(times, positions, std)
    mean, cov = frontend.smooth_at(times, positions, grid, std, q)  # (B, 21, 3, n), (B, 21, n, n)
    pos, vel = mean[..., 0], mean[..., 1]
    acc = mean[..., 2] if mean.shape[-1] > 2 else np.zeros_like(pos)
    origin = pos[:, -1]
    rel = pos - origin[:, None]
    if kind == "vel":
        x = vel
    elif kind == "pos":
        x = rel
    elif kind == "vel+acc":
        x = np.concatenate([vel, acc, rel], axis=-1)
    elif kind == "vel+acc+levels":
        lv = np.stack([np.log10(std), np.log10(q)], axis=-1)[:, None].repeat(HISTORY_STEPS, axis=1)
        x = np.concatenate([vel, acc, rel, lv], axis=-1)
    else:
        raise ValueError(f"kind must be one of {FEATURE_KINDS}; got {kind!r}")
    return WindowFeatures(x, origin, vel[:, -1], t_last, cov[:, -1, 0, 0], cov[:, -1, 1, 1])
