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
import json
import math
import numbers
import os
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._paths import replacing
from ..exceptions import TrainingDivergedError, ValidationError
from ..metrics import CHI2_3DOF_95
from .checkpoint import _json_value
from .dataset import WindowSet
from .features import feature_size
from .model import LearnedModel, ModelConfig, Normalizer, displacements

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
]


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser and schedule. A value that does not fit raises ValueError naming the field.

    Parameters
    ----------
    epochs : int
        Most epochs (passes over the training windows), >= 1.
    batch_size : int
        Windows per optimiser step, >= 1.
    lr : float
        Adam's learning rate, > 0.
    step_size : int
        Epochs between StepLR's decays of the learning rate, >= 1.
    gamma : float
        Factor of each decay (StepLR's, and ``anneal_at``'s), in (0, 1].
    patience : int
        Epochs without a lower validation RMSE (by 1e-5 m) after which training stops, >= 0 (0 stops it, as 1
        does, at the first epoch without one; an epoch that lowers it never stops training).
    nll_weight : float
        Weight of the variance head's Gaussian negative log-likelihood in the loss, >= 0 (0: the head is
        not trained).
    seed : int
        Seed of torch (the initialisation, dropout) and of the order of the batches, 0 to 2**64 - 1 (the
        seeds torch takes).
    threads : int
        Threads torch runs on during training, >= 1.
    max_minutes : float or None
        Time budget (minutes), > 0: training stops after the epoch that passes it; None: no budget.
    anneal_at : float or None
        A fraction in (0, 1), with ``max_minutes``: once that share of the time budget has passed, the
        learning rate is multiplied by ``gamma`` once more, training goes on from the best weights so far
        and the early-stopping patience starts over: a budget too short for StepLR's first step (50
        epochs) still ends on a lower learning rate.
    anneal_epoch : int or None
        The same drop, after this many epochs instead of a share of the time budget (not with
        ``anneal_at``). A timed run depends on the machine's speed; its record says after which epoch the
        rate dropped (``annealed_after_epoch``) and how many epochs ran, and ``epochs`` and ``anneal_epoch``
        set to them, with the rest of the configuration, replay it epoch for epoch (bit for bit on the same
        CPU and torch build; tested). It must be at most ``epochs``: a drop after a later epoch would never come.
    ema : float or None
        A decay in (0, 1), None by default: an exponential moving average of the weights, updated after
        every optimiser step, is what the validation scores, early stopping keeps and annealing restarts
        from; the model returned carries the averaged weights. Its time constant is ``1 / (1 - ema)`` steps
        (0.9998: 5,000 steps, about one epoch of 1.4 million windows at batch 256).
    distill : float
        A weight in [0, 1), 0 by default; with teachers given to :func:`train`: the training target of
        every window is ``(1 - distill)`` times the true future displacement plus ``distill`` times the
        mean of the teachers' forecasts of the same window (knowledge distillation: one network learns
        what an ensemble says). Validation, early stopping and the variance head's errors stay on the truth.
    """

    epochs: int = 60
    batch_size: int = 256
    lr: float = 1e-3
    step_size: int = 50
    gamma: float = 0.1
    patience: int = 8
    nll_weight: float = 0.05
    seed: int = 0
    threads: int = 2
    max_minutes: float | None = None
    anneal_at: float | None = None
    anneal_epoch: int | None = None
    ema: float | None = None
    distill: float = 0.0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "step_size", "threads"):
            _integer(name, getattr(self, name), 1)
        _integer("patience", self.patience, 0)
        _integer("seed", self.seed, 0)
        if self.seed > _MAX_SEED:  # torch.manual_seed would refuse it, after the data were built
            raise ValueError(f"seed must be an integer in [0, 2**64 - 1], the seeds torch takes; got {self.seed!r}")
        _real("lr", self.lr, low=0.0, open_low=True)
        _real("gamma", self.gamma, low=0.0, high=1.0, open_low=True)
        _real("nll_weight", self.nll_weight, low=0.0)
        if self.max_minutes is not None:
            _real("max_minutes", self.max_minutes, low=0.0, open_low=True)
        if self.anneal_at is not None:
            _real("anneal_at", self.anneal_at, 0.0, 1.0, True, True, "a fraction in (0, 1)")
            if self.max_minutes is None:
                raise ValueError("anneal_at needs max_minutes (it is a share of the time budget); got max_minutes=None")
        if self.anneal_epoch is not None:
            _integer("anneal_epoch", self.anneal_epoch, 1)
            if self.anneal_epoch > self.epochs:
                raise ValueError(
                    f"anneal_epoch must be at most epochs ({self.epochs!r}): the rate drops after that epoch, "
                    f"which would never come; got anneal_epoch={self.anneal_epoch!r}"
                )
            if self.anneal_at is not None:
                raise ValueError(
                    "anneal_epoch and anneal_at are two ways to set one drop of the learning rate; got both "
                    f"(anneal_epoch={self.anneal_epoch!r}, anneal_at={self.anneal_at!r})"
                )
        if self.ema is not None:
            _real("ema", self.ema, 0.0, 1.0, True, True, "a decay in (0, 1) or None")
        _real("distill", self.distill, 0.0, 1.0, False, True, "a weight in [0, 1)")


#: The class itself, for the check of train()'s ``tc`` (the name ``TrainConfig`` of this module may be
#: rebound to a subclass, as the tests' fixture of the command line's one thread does).
_TRAIN_CONFIG = TrainConfig
#: The largest seed torch.manual_seed takes.
_MAX_SEED = 2**64 - 1


def write_record(path: str | os.PathLike[str], config: ModelConfig, info: dict[str, object]) -> None:
    """Write the JSON record of a model: its configuration and its ``info`` (NumPy scalars as numbers).

    The record is strict JSON: a number that is not finite (the NaN of an epoch that diverged) is written
    as ``null``, which every JSON reader takes, where ``NaN`` and ``Infinity`` are not JSON. The file is
    replaced whole (:func:`write_json`)."""
    write_json(path, {"config": config.to_dict(), **info})


def write_json(path: str | os.PathLike[str], value: object) -> None:
    """Write ``value`` as strict JSON (indented; non-finite numbers as ``null``, NumPy scalars as numbers) to
    ``path``: written beside it under a temporary name, flushed to disk and moved onto it, so that ``path``
    holds the old file or the whole new one, never part of one. Nothing is written if ``value`` cannot be."""
    text = json.dumps(_finite_or_none(value), indent=2, default=_json_value, allow_nan=False)
    with replacing(path) as tmp, tmp.open("x", encoding="utf-8") as fh:
        fh.write(text)


def _finite_or_none(value: object) -> object:
    """``value`` with every non-finite float (Python's or NumPy's) within its dicts, lists and tuples as None."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return None
    return value


def _integer(name: str, value: object, low: int) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is an integer (not a bool) of at least ``low``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < low:
        kind = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {kind}; got {value!r}")


def _real(
    name: str,
    value: object,
    low: float,
    high: float = math.inf,
    open_low: bool = False,
    open_high: bool = False,
    what: str | None = None,
) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is a finite real number (not a bool or a string)
    within the interval from ``low`` to ``high`` (open at either end as asked); ``what`` words the
    expectation in the message."""
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Real) and math.isfinite(value)
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = (v > low if open_low else v >= low) and (v < high if open_high else v <= high)
    if not ok:
        lo, hi = "(" if open_low else "[", ")" if open_high else "]"
        where = f"{lo}{low:g}, {high:g}{hi}" if math.isfinite(high) else f"{lo}{low:g}, inf)"
        raise ValueError(f"{name} must be {what or 'a finite number in ' + where}; got {value!r}")


def _tensors(
    ws: WindowSet, config: ModelConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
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


def predict_windows(model: LearnedModel, ws: WindowSet, batch: int = 4096) -> tuple[np.ndarray, np.ndarray | None]:
    """Displacements (W, H, 3) and log-variances (W, H, 2) or None, in evaluation mode (``batch`` windows
    at a time, >= 1)."""
    import torch

    _integer("batch", batch, 1)
    x, v0, _, base = _tensors(ws, model.config)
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
    _real("target", target, 0.0, 1.0, True, True, "a share in (0, 1)")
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
    _integer("batch", batch, 1)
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


def window_rmse(model: LearnedModel, ws: WindowSet) -> float:
    """Mean per-window RMSE (m) of ``model``'s forecasts of ``ws``: the protocol's score, what validation and
    the simulated test score."""
    pd, _ = predict_windows(model, ws)
    e = pd - (ws.target - ws.origin[:, None])
    return float(np.mean(np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1))))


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
    x, v0, d, base = _tensors(train_set, config)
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
