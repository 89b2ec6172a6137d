"""Inputs of the learned forecaster, computed the same way for training and for inference.

A history (any timing) goes through the Kalman front end, which reports its smoothed state on the
0.1 s grid of the last 2 s: t_last - 0.1 (20 ... 0). Each grid step gives the features

    kind "vel":      velocity                                              (3)
    kind "pos":      position relative to the last smoothed position       (3)
    kind "vel+acc":  velocity, acceleration, relative position             (9)
    kind "vel+acc+levels": the nine above, and log10 of the noise level and of the process density
                     the front end estimated for the history (the same at every step)   (11)
    kind "bank":     velocity, acceleration and relative position of three smoothers: at the
                     density the front end selected, at a tenth of it and at ten times it
                     (a slower and a faster view of the same samples), then the two levels   (29)
    kind "raw":      velocity, acceleration, relative position, the samples' residual about the smoothed
                     track (the measured positions interpolated to the grid, minus the smoothed ones,
                     each axis clipped to +-4 noise levels, so that an outlier the filter rejected
                     stays bounded; zero before the first sample), then the two levels        (14)

(all in m, m/s, m/s^2). The network is never told the noise: the levels are the front end's estimates.
The baseline is constant velocity from the last filtered state, the origin of the forecast is the last
filtered position. Nothing here imports torch.

A model may read its features in the **heading frame** of each history (``ModelConfig(frame="heading")``):
rotated about the vertical so that the last filtered velocity's horizontal part points along +x
(:func:`heading`, :func:`to_heading`), its outputs rotated back (:func:`from_heading`). The rotation
takes the yaw out of the problem, which the world-frame models learn only through yaw augmentation. A
history with no horizontal velocity (below 1 mm/s) keeps the world axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from ..estimators import KalmanFrontEnd

__all__ = [
    "FEATURE_KINDS",
    "FRAMES",
    "WindowFeatures",
    "window_features",
    "feature_size",
    "heading",
    "to_heading",
    "from_heading",
    "rotate_features",
    "STEP",
    "HISTORY_STEPS",
]

FEATURE_KINDS = ("vel", "pos", "vel+acc", "vel+acc+levels", "bank", "raw")
#: Density factors of the three smoothers of the "bank" features, relative to the selected one.
BANK_FACTORS = (1.0, 0.1, 10.0)
#: Clip of the "raw" features' residuals, in noise levels.
RAW_CLIP = 4.0
#: Grid spacing of the network (s) and number of history grid points (2 s).
STEP = 0.1
HISTORY_STEPS = 21
#: Frames the features can be read in (see the module docstring).
FRAMES = ("world", "heading")
#: Horizontal speed (m/s) below which a history keeps the world axes.
MIN_HEADING_SPEED = 1e-3


def feature_size(kind: str) -> int:
    """Features per step of a feature kind."""
    sizes = {"vel": 3, "pos": 3, "vel+acc": 9, "vel+acc+levels": 11, "bank": 29, "raw": 14}
    if kind not in sizes:
        raise ValueError(f"kind must be one of {FEATURE_KINDS}; got {kind!r}")
    return sizes[kind]


@dataclass(frozen=True)
class WindowFeatures:
    """Per-history inputs and the physical baseline.

    ``x`` (B, 21, F) features; ``origin`` (B, 3) last filtered position; ``velocity`` (B, 3) last
    filtered velocity; ``time`` (B,) last sample time; ``origin_var`` (B,) and ``velocity_var`` (B,)
    the filter's variance of the origin and of the velocity (per axis); ``noise_std`` (B,) the front end's
    noise level (m); ``forced_at`` (B,) the time of the last sample the front end accepted by force (a jump;
    -inf if none).
    """

    x: FloatArray
    origin: FloatArray
    velocity: FloatArray
    time: FloatArray
    origin_var: FloatArray
    velocity_var: FloatArray
    noise_std: FloatArray
    forced_at: FloatArray


def _levels(std: FloatArray, q: FloatArray) -> FloatArray:
    """log10 of the noise levels and process densities (B,), as features (B, 21, 2)."""
    return np.stack([np.log10(std), np.log10(q)], axis=-1)[:, None].repeat(HISTORY_STEPS, axis=1)


def _interp_samples(times: FloatArray, positions: FloatArray, grid: FloatArray) -> FloatArray:
    """The measured positions (B, N, 3) at times (B, N), linearly interpolated per row to grid (B, M)
    (held at the first sample before it, at the last after it); returns (B, M, 3)."""
    N = times.shape[1]
    j = np.clip((times[:, None, :] <= grid[:, :, None]).sum(-1) - 1, 0, N - 2)  # times[j] <= g < times[j+1]
    rows = np.arange(times.shape[0])[:, None]
    t0, t1 = times[rows, j], times[rows, j + 1]
    w = np.clip((grid - t0) / (t1 - t0), 0.0, 1.0)[..., None]
    return positions[rows, j] * (1.0 - w) + positions[rows, j + 1] * w


def window_features(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray, kind: str) -> WindowFeatures:
    """Features of B histories (times (B, N), positions (B, N, 3)), vectorised.

    Parameters
    ----------
    frontend : KalmanFrontEnd
        The front end whose smoothed states, on the 0.1 s grid of the last 2 s, the features are made of.
    times : (B, N) ndarray
        Strictly increasing sample times (s), N >= 5 when the front end estimates the noise.
    positions : (B, N, 3) ndarray
        Measured positions (m).
    kind : str
        One of :data:`FEATURE_KINDS` (see the module docstring).

    Returns
    -------
    WindowFeatures
        ``x`` (B, 21, F) with F = :func:`feature_size` of ``kind``, and the last filtered state.
    """
    t_last = times[:, -1]
    grid = t_last[:, None] - STEP * np.arange(HISTORY_STEPS - 1, -1, -1)[None, :]
    std = frontend.noise_variance(times, positions)
    q = frontend.select_density(times, positions, std)
    mean, cov, forced_at = frontend.smooth_at_forced(times, positions, grid, std, q)  # (B,21,3,n), (B,21,n,n)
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
        x = np.concatenate([vel, acc, rel, _levels(std, q)], axis=-1)
    elif kind == "bank":
        parts = [vel, acc, rel]
        for factor in BANK_FACTORS[1:]:
            m_k, _ = frontend.smooth_at(times, positions, grid, std, q * factor)
            parts += [m_k[..., 1], m_k[..., 2], m_k[..., 0] - m_k[:, -1:, :, 0]]
        x = np.concatenate(parts + [_levels(std, q)], axis=-1)
    elif kind == "raw":
        lim = RAW_CLIP * np.maximum(std, frontend.noise_floor)[:, None, None]
        resid = np.clip(_interp_samples(times, positions, grid) - pos, -lim, lim)
        resid[grid < times[:, :1] - 1e-9] = 0.0  # no sample there: the state is the model's propagation
        x = np.concatenate([vel, acc, rel, resid, _levels(std, q)], axis=-1)
    else:
        raise ValueError(f"kind must be one of {FEATURE_KINDS}; got {kind!r}")
    return WindowFeatures(x, origin, vel[:, -1], t_last, cov[:, -1, 0, 0], cov[:, -1, 1, 1], std, forced_at)


def heading(velocity: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cosine and sine (B,) of the yaw of velocities (B, 3): (1, 0) below ``MIN_HEADING_SPEED``."""
    v = np.asarray(velocity, dtype=np.float64)
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed >= MIN_HEADING_SPEED
    safe = np.where(moving, speed, 1.0)
    return np.where(moving, v[:, 0] / safe, 1.0), np.where(moving, v[:, 1] / safe, 0.0)


def to_heading(a: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """Vectors a (B, ..., 3) from the world frame into the heading frames given by (c, s) (B,)."""
    c = c.reshape(c.shape + (1,) * (a.ndim - 2))
    s = s.reshape(s.shape + (1,) * (a.ndim - 2))
    out = np.array(a, dtype=np.result_type(a, np.float64), copy=True)
    out[..., 0] = c * a[..., 0] + s * a[..., 1]
    out[..., 1] = c * a[..., 1] - s * a[..., 0]
    return out


def from_heading(a: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """Vectors a (B, ..., 3) from the heading frames given by (c, s) (B,) back into the world frame."""
    return to_heading(a, c, -s)


def rotate_features(x: FloatArray, kind: str, c: FloatArray, s: FloatArray) -> FloatArray:
    """Features x (B, 21, F) of ``kind`` into the heading frames (c, s) (B,): every 3-vector channel
    (velocity, acceleration, relative position) is rotated, the levels are not."""
    out = np.array(x, copy=True)
    for lo in range(0, 3 * (feature_size(kind) // 3), 3):
        out[..., lo : lo + 3] = to_heading(x[..., lo : lo + 3], c, s)
    return out
