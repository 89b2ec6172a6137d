"""Training as functions of explicit arguments (the network holds no training logic).

The default recipe is the VECTOR paper's: Adam at 1e-3, StepLR (step 50, gamma 0.1), dropout 0.5,
early stopping on a validation split by flight. The loss is the protocol's own figure, the mean over
windows of the per-window RMSE of the 3-D position error, plus (with an uncertainty head) a Gaussian
negative log-likelihood of the detached errors that trains the variance head without pulling on the
mean. After training, one factor scales the variances so that the 95% ellipsoid 1 s ahead holds 95%
of the validation truths.

Torch is imported by the functions that run the network, not by this module: importing it (and
:mod:`hybridtraj.learned`, which re-exports :func:`train`) stays cheap for inference.
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import TrainingDivergedError, ValidationError
from .dataset import WindowSet
from .features import feature_size
from .model import LearnedModel, ModelConfig, Normalizer, displacements
from .records import write_json, write_record
from .scoring import calibrate_variance, check_teachers, predict_windows, teacher_displacements, tensors, window_rmse
from .train_config import TrainConfig

if TYPE_CHECKING:
    from collections.abc import Sequence

    import torch

__all__ = [
    "TrainConfig",
    "train",
    "position_loss",
    "predict_windows",
    "window_rmse",
    "calibrate_variance",
    "teacher_displacements",
    "check_teachers",
    "config_differences",
    "write_record",
    "write_json",
]

#: The class itself, for the check of train()'s ``tc`` (the name ``TrainConfig`` of this module may be
#: rebound to a subclass, as the tests' fixture of the command line's one thread does).
_TRAIN_CONFIG = TrainConfig


def position_loss(
    disp: torch.Tensor,
    logvar: torch.Tensor | None,
    target: torch.Tensor,
    nll_weight: float,
    truth: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(total loss, mean per-window RMSE) for predicted and target displacements (B, H, 3).

    ``truth`` (B, H, 3), where the target is not the truth (distillation): the variance head learns the
    errors against it, since the covariance must describe where the truth lies."""
    import torch

    err = disp - target
    rmse = torch.sqrt(torch.mean(torch.sum(err * err, dim=-1), dim=-1) + 1e-8).mean()
    if logvar is None or nll_weight == 0:
        return rmse, rmse
    e = (err if truth is None else disp - truth).detach()
    eh2 = e[..., 0] ** 2 + e[..., 1] ** 2
    ev2 = e[..., 2] ** 2
    lh, lv = logvar[..., 0], logvar[..., 1]
    nll = 0.5 * (eh2 * torch.exp(-lh) + 2 * lh) + 0.5 * (ev2 * torch.exp(-lv) + lv)
    return rmse + nll_weight * nll.mean(), rmse


def _assign(dst: Sequence[torch.Tensor], src: Sequence[torch.Tensor]) -> None:
    import torch

    with torch.no_grad():
        for a, b in zip(dst, src, strict=True):
            a.copy_(b)


def train(
    config: ModelConfig,
    train_set: WindowSet,
    val_set: WindowSet,
    tc: TrainConfig = TrainConfig(),
    *,
    progress: bool = True,
    record: str | Path | None = None,
    info: dict[str, object] | None = None,
    teachers: Sequence[LearnedModel] | None = None,
    init: LearnedModel | None = None,
) -> LearnedModel:
    """Train a model of ``config``; returns the best model on the validation set, calibrated. Torch runs
    on ``tc.threads`` threads meanwhile (its setting before the call is restored after it).

    Dropout acts between stacked layers: a 1-layer ``config`` with dropout > 0 is trained with none, and
    the model's configuration (and its record) says dropout 0, with a UserWarning.

    Parameters
    ----------
    config : ModelConfig
        Architecture, inputs and outputs of the model to train.
    train_set : WindowSet
        Training windows (:func:`~hybridtraj.learned.dataset.build_windows`), of ``config``'s features; at
        least one.
    val_set : WindowSet
        Validation windows (other flights'): they pick the best epoch, stop training early and calibrate
        the variances; at least one.
    tc : TrainConfig
        Optimiser and schedule.
    progress : bool
        Show a progress bar of the epochs (tqdm).
    record : str, pathlib.Path or None
        A JSON file to write the configuration and the model's ``info`` to (the training history included);
        None: none.
    info : dict or None
        What data and recipe made the model, copied into its ``info`` (stored in checkpoints), beside what
        training adds (``train_config``, ``history``, ``best_val_rmse`` and ``best_epoch``, the epoch whose weights are
        kept, ...). Each epoch of the history
        records its ``lr``, the rate it trained at.
    teachers : sequence of LearnedModel or None
        With ``tc.distill`` > 0 (and only then): models whose mean forecast of each training window enters
        its target (:class:`TrainConfig`); they must read the same features in the same frame as ``config``.
    init : LearnedModel or None
        Fine-tuning: training starts from this model's weights and keeps its input normalisation and output
        scale (fitted on the data that trained it), instead of a fresh initialisation and statistics of
        ``train_set``; its configuration must be ``config``'s (ValidationError otherwise). Its ``info`` is
        not copied: say what it was in ``info`` (:func:`~hybridtraj.learned.pipeline.train_model` records its
        name, hash and data). A lower ``tc.lr`` than the default's 1e-3 is the usual choice.

    Returns
    -------
    LearnedModel
        The weights of the best validation epoch, with ``variance_scale`` calibrated on ``val_set`` (1 without
        an uncertainty head).

    Raises
    ------
    ValidationError
        Empty window sets or windows of other features.
    TrainingDivergedError
        Training that diverged, where no epoch gave a finite validation RMSE (there is no best epoch to
        return). A ``RuntimeError``.
    """
    import torch

    if not isinstance(config, ModelConfig):
        raise TypeError(f"config must be a ModelConfig; got {type(config).__name__}")
    if not isinstance(tc, _TRAIN_CONFIG):
        raise TypeError(f"tc must be a TrainConfig; got {type(tc).__name__}")
    if tc.distill > 0 and not teachers:
        raise ValueError(f"distill={tc.distill!r} needs teachers; got {teachers!r}")
    if teachers and tc.distill == 0:
        raise ValueError(f"teachers were given but distill is 0 (they would be ignored); got {len(teachers)}")
    check_teachers(config, teachers or ())
    if config.num_layers == 1 and config.dropout > 0:
        warnings.warn(
            f"dropout {config.dropout:g} acts between stacked layers and a 1-layer network has none: trained, "
            "and recorded, with dropout 0",
            UserWarning,
            stacklevel=2,
        )
        config = replace(config, dropout=0.0)
    if init is not None:
        if not isinstance(init, LearnedModel):
            raise TypeError(f"init must be a LearnedModel; got {type(init).__name__}")
        diff = config_differences(init.config, config)
        if diff:
            raise ValidationError(
                "init must be a model of the configuration to train (its weights are where training starts); "
                + ", ".join(f"{f}: config {getattr(config, f)!r}, init {getattr(init.config, f)!r}" for f in diff)
            )
    for name, ws in (("train_set", train_set), ("val_set", val_set)):
        if len(ws) == 0:
            raise ValidationError(
                f"{name} must hold at least one window; got none (flights shorter than a window of 3.1 s, "
                "or a stride longer than the flights)"
            )
        width = feature_size(config.features)
        if ws.x.ndim != 3 or ws.x.shape[-1] != width:
            raise ValidationError(
                f"{name} must hold windows of the configuration's features {config.features!r} ({width} per "
                f"step); got windows of shape {ws.x.shape}"
            )
    threads = torch.get_num_threads()
    torch.set_num_threads(tc.threads)
    try:
        soft = None if not teachers else teacher_displacements(teachers, train_set)
        return _train(config, train_set, val_set, tc, progress=progress, record=record, info=info, soft=soft, init=init)
    finally:
        torch.set_num_threads(threads)


def _train(
    config: ModelConfig,
    train_set: WindowSet,
    val_set: WindowSet,
    tc: TrainConfig,
    *,
    progress: bool,
    record: str | Path | None,
    info: dict[str, object] | None,
    soft: np.ndarray | None = None,
    init: LearnedModel | None = None,
) -> LearnedModel:
    import torch

    torch.manual_seed(tc.seed)
    if init is not None:  # fine-tuning: the statistics its weights were trained to, and the weights themselves
        net = config.build()
        net.load_state_dict({k: torch.as_tensor(np.array(v)) for k, v in init.weights.items()})
        model = LearnedModel(config, init.normalizer, float(init.output_scale), net, 1.0, dict(info or {}))
    else:
        model = _fresh_model(config, train_set, info)
    _fit(model, config, train_set, val_set, tc, progress=progress, record=record, soft=soft, fine_tune=init is not None)
    return model


def config_differences(a: ModelConfig, b: ModelConfig) -> list[str]:
    """The fields in which two model configurations differ, the dropout of a 1-layer network not counted (it
    acts between stacked layers: one layer has none, whatever the field says)."""
    if a.num_layers == b.num_layers == 1:
        a, b = replace(a, dropout=0.0), replace(b, dropout=0.0)
    return [f for f in a.__dataclass_fields__ if getattr(a, f) != getattr(b, f)]


def _fresh_model(config: ModelConfig, train_set: WindowSet, info: dict[str, object] | None) -> LearnedModel:
    """A model of ``config`` with fresh weights, its normalisation and output scale fitted to ``train_set``."""
    norm = Normalizer.fit(train_set.x, config.normalisation)
    if config.residual:
        # residual velocities are small: scale them by the spread of the true future velocity change
        d_true = train_set.target - train_set.origin[:, None]
        v_mean = d_true[:, -1] / (config.horizon * config.step)
        ref = train_set.velocity if train_set.baseline is None else train_set.baseline.mean(axis=1)
        out_scale = float(np.std(v_mean - ref)) or 1.0
    else:
        out_scale = float(np.std(train_set.velocity)) or 1.0
    return LearnedModel(config, norm, out_scale, config.build(), 1.0, dict(info or {}))


def _fit(
    model: LearnedModel,
    config: ModelConfig,
    train_set: WindowSet,
    val_set: WindowSet,
    tc: TrainConfig,
    *,
    progress: bool,
    record: str | Path | None,
    soft: np.ndarray | None,
    fine_tune: bool = False,
) -> None:
    """Train ``model`` in place: keep the best validation epoch's weights, calibrate, fill its ``info``. With
    ``fine_tune`` the model's weights before training count as epoch 0 (``best_epoch`` 0: none was better), and
    ``info`` holds their validation RMSE, ``init_val_rmse``."""
    import torch

    opt = torch.optim.Adam(model.net.parameters(), lr=tc.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=tc.step_size, gamma=tc.gamma)
    x, v0, d, base = tensors(train_set, config)
    goal = d  # what the loss pulls towards: the truth, or its blend with the teachers' forecasts
    if soft is not None:
        w = float(tc.distill)
        goal = (1.0 - w) * d + w * torch.as_tensor(soft, dtype=torch.float32)
    gen = torch.Generator().manual_seed(tc.seed)
    best, best_state, best_epoch, bad, hist = np.inf, None, 0, 0, []
    start_val = None
    if fine_tune:  # the checkpoint is the epoch to beat: a fine-tune that never improves on it returns it
        start_val = window_rmse(model, val_set)
        best, best_state = start_val, copy.deepcopy(model.net.state_dict())
    annealed = False
    annealed_after: int | None = None
    params = list(model.net.parameters())
    ema = None if tc.ema is None else [p.detach().clone() for p in params]
    keep = 1.0 - float(tc.ema or 0.0)  # the share of each step's live weights the average takes
    t0 = time.time()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None  # type: ignore[assignment]
    bar = tqdm(total=tc.epochs, desc="epochs", disable=not progress) if tqdm is not None else None
    for epoch in range(tc.epochs):
        model.net.train()
        perm = torch.randperm(x.shape[0], generator=gen)
        tot, n = 0.0, 0
        for a in range(0, x.shape[0], tc.batch_size):
            idx = perm[a : a + tc.batch_size]
            disp, _, lv = displacements(model, x[idx], v0[idx], None if base is None else base[idx])
            truth = None if soft is None else d[idx]
            loss, rmse = position_loss(disp, lv, goal[idx], tc.nll_weight, truth)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.net.parameters(), 5.0)
            opt.step()
            if ema is not None:
                with torch.no_grad():
                    for e_, p_ in zip(ema, params, strict=True):
                        e_.lerp_(p_, keep)
            tot += float(rmse.detach()) * idx.shape[0]
            n += idx.shape[0]
        lr_now = float(opt.param_groups[0]["lr"])  # the rate this epoch trained at (before the scheduler's step)
        sched.step()
        live = None
        if ema is not None:  # score (and keep) the averaged weights; the optimiser goes on from the live ones
            live = [p.detach().clone() for p in params]
            _assign(params, ema)
        val = window_rmse(model, val_set)
        hist.append(
            {"epoch": epoch + 1, "train_rmse": tot / n, "val_rmse": val, "seconds": time.time() - t0, "lr": lr_now}
        )
        if bar is not None:
            bar.set_postfix(train=f"{tot / n:.3f}", val=f"{val:.3f}")
            bar.update(1)
        improved = val < best - 1e-5
        if improved:
            best, best_state, best_epoch, bad = val, copy.deepcopy(model.net.state_dict()), epoch + 1, 0
        else:
            bad += 1
        if live is not None:
            _assign(params, live)
        if tc.max_minutes is not None and time.time() - t0 > 60 * tc.max_minutes:
            break
        budget = None if tc.anneal_at is None or tc.max_minutes is None else 60 * tc.max_minutes * tc.anneal_at
        due = (budget is not None and time.time() - t0 > budget) or epoch + 1 == tc.anneal_epoch
        if due and not annealed:
            annealed, annealed_after = True, epoch + 1
            for group in opt.param_groups:
                group["lr"] *= tc.gamma
            if best_state is not None:  # go on from the best weights, at the lower rate
                model.net.load_state_dict(best_state)
                if ema is not None:
                    _assign(ema, params)
            bad = 0
            continue
        if not improved and bad >= tc.patience:  # patience 0: the first epoch without a lower RMSE stops
            break
    if bar is not None:
        bar.close()
    if best_state is None:  # every epoch's validation RMSE was NaN: there is no best model to return
        raise TrainingDivergedError(
            f"training diverged: no epoch gave a finite validation RMSE (val_rmse {[h['val_rmse'] for h in hist]}); "
            f"try a lower learning rate than lr={tc.lr!r}, or check the windows for extreme values"
        )
    model.net.load_state_dict(best_state)
    model.variance_scale = calibrate_variance(model, val_set) if config.uncertainty else 1.0
    model.info.update(
        {
            "train_config": asdict(tc),
            "history": hist,
            "best_val_rmse": best,
            "best_epoch": best_epoch,
            **({} if start_val is None else {"init_val_rmse": start_val}),
            "annealed_after_epoch": annealed_after,
            "train_windows": len(train_set),
            "val_windows": len(val_set),
            "minutes": (time.time() - t0) / 60,
        }
    )
    if record is not None:
        write_record(record, config, model.info)
