"""Running a model over a set of windows (:class:`~hybridtraj.learned.dataset.WindowSet`) without gradients:
its forecasts, the protocol's score of them, the calibration of its variances and the teachers' mean forecast
of distillation. Torch is imported by the functions, not by this module."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..metrics import CHI2_3DOF_95
from .dataset import WindowSet
from .features import feature_size
from .model import LearnedModel, ModelConfig, displacements
from .train_config import check_integer, check_real

if TYPE_CHECKING:
    from collections.abc import Sequence

    import torch

__all__ = ["predict_windows", "window_rmse", "calibrate_variance", "teacher_displacements", "check_teachers", "tensors"]


def tensors(ws: WindowSet, config: ModelConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """The windows' features, current velocities, true displacements (W, H, 3) and, for a residual on a
    baseline other than cv, the baseline's velocities, as float32 tensors."""
    import torch

    x = torch.as_tensor(ws.x, dtype=torch.float32)
    v0 = torch.as_tensor(ws.velocity, dtype=torch.float32)
    d = torch.as_tensor(ws.target - ws.origin[:, None], dtype=torch.float32)
    if config.residual and config.baseline != "cv":
        if ws.baseline is None:
            raise ValueError(
                f"the model's baseline is {config.baseline!r} but the windows carry no baseline velocities "
                f"(build them with baseline={config.baseline!r})"
            )
        return x, v0, d, torch.as_tensor(ws.baseline, dtype=torch.float32)
    return x, v0, d, None


def predict_windows(model: LearnedModel, ws: WindowSet, batch: int = 4096) -> tuple[np.ndarray, np.ndarray | None]:
    """Displacements (W, H, 3) and log-variances (W, H, 2) or None, in evaluation mode (``batch`` windows
    at a time, >= 1)."""
    import torch

    check_integer("batch", batch, 1)
    x, v0, _, base = tensors(ws, model.config)
    model.net.eval()
    outs, lvs = [], []
    with torch.no_grad():
        for a in range(0, x.shape[0], batch):
            b = None if base is None else base[a : a + batch]
            d, _, lv = displacements(model, x[a : a + batch], v0[a : a + batch], b)
            outs.append(d.numpy())
            if lv is not None:
                lvs.append(lv.numpy())
    return np.concatenate(outs), (np.concatenate(lvs) if lvs else None)


def calibrate_variance(model: LearnedModel, ws: WindowSet, target: float = 0.95) -> float:
    """The factor on the head's variances that puts ``target`` (a share in (0, 1)) of the 1 s truths inside
    the 95% ellipsoid."""
    check_real("target", target, 0.0, 1.0, True, True, "a share in (0, 1)")
    disp, lv = predict_windows(model, ws)
    if lv is None:
        return 1.0
    e = disp[:, -1] - (ws.target[:, -1] - ws.origin)
    vh, vv = np.exp(lv[:, -1, 0]), np.exp(lv[:, -1, 1])
    m = (e[:, 0] ** 2 + e[:, 1] ** 2) / vh + e[:, 2] ** 2 / vv  # Mahalanobis distance at scale 1
    return float(np.quantile(m, target) / CHI2_3DOF_95)


def check_teachers(config: ModelConfig, teachers: Sequence[LearnedModel]) -> None:
    """Raise ValueError unless every teacher reads the features of ``config`` in its frame (a teacher's
    forecast of a window is only defined on the inputs it was trained on)."""
    for k, t in enumerate(teachers):
        if not isinstance(t, LearnedModel):
            raise TypeError(f"teachers[{k}] must be a LearnedModel; got {type(t).__name__}")
        if (t.config.features, t.config.frame) != (config.features, config.frame):
            raise ValueError(
                f"teachers[{k}] reads features {t.config.features!r} in frame {t.config.frame!r}; the model "
                f"trained reads {config.features!r} in frame {config.frame!r}"
            )


def teacher_displacements(teachers: Sequence[LearnedModel], ws: WindowSet, batch: int = 1024) -> np.ndarray:
    """The mean of the teachers' forecast displacements (W, H, 3) of the windows ``ws``.

    Every teacher must read the features the windows hold (the same ``features`` and ``frame``), or
    its forecasts would be of other inputs."""
    if not teachers:
        raise ValueError("teachers must hold at least one model; got none")
    check_integer("batch", batch, 1)
    width = ws.x.shape[-1]
    total = np.zeros(ws.target.shape, dtype=np.float64)
    for k, t in enumerate(teachers):
        if not isinstance(t, LearnedModel):
            raise TypeError(f"teachers[{k}] must be a LearnedModel; got {type(t).__name__}")
        if feature_size(t.config.features) != width:
            raise ValueError(
                f"teachers[{k}] reads features {t.config.features!r} ({feature_size(t.config.features)} wide) "
                f"but the windows hold {width} features"
            )
        disp, _ = predict_windows(t, ws, batch)
        total += disp
    return (total / len(teachers)).astype(np.float32)


def window_rmse(model: LearnedModel, ws: WindowSet) -> float:
    """Mean per-window RMSE (m) of ``model``'s forecasts of ``ws``: the protocol's score, what validation and
    the simulated test score. Computed here rather than by :func:`hybridtraj.metrics.rmse`, which refuses
    non-finite forecasts: the NaN of a diverged epoch must reach the training loop as a NaN score."""
    pd, _ = predict_windows(model, ws)
    e = pd - (ws.target - ws.origin[:, None])
    return float(np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1))))
