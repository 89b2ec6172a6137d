"""The optimiser and schedule of :func:`~hybridtraj.learned.train.train`, and the checks of its numbers."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["TrainConfig", "check_integer", "check_real"]

#: The largest seed torch.manual_seed takes.
_MAX_SEED = 2**64 - 1


def check_integer(name: str, value: object, low: int) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is an integer (not a bool) of at least ``low``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < low:
        kind = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {kind}; got {value!r}")


def check_real(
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
            check_integer(name, getattr(self, name), 1)
        check_integer("patience", self.patience, 0)
        check_integer("seed", self.seed, 0)
        if self.seed > _MAX_SEED:  # torch.manual_seed would refuse it, after the data were built
            raise ValueError(f"seed must be an integer in [0, 2**64 - 1], the seeds torch takes; got {self.seed!r}")
        check_real("lr", self.lr, low=0.0, open_low=True)
        check_real("gamma", self.gamma, low=0.0, high=1.0, open_low=True)
        check_real("nll_weight", self.nll_weight, low=0.0)
        if self.max_minutes is not None:
            check_real("max_minutes", self.max_minutes, low=0.0, open_low=True)
        if self.anneal_at is not None:
            check_real("anneal_at", self.anneal_at, 0.0, 1.0, True, True, "a fraction in (0, 1)")
            if self.max_minutes is None:
                raise ValueError("anneal_at needs max_minutes (it is a share of the time budget); got max_minutes=None")
        if self.anneal_epoch is not None:
            check_integer("anneal_epoch", self.anneal_epoch, 1)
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
            check_real("ema", self.ema, 0.0, 1.0, True, True, "a decay in (0, 1) or None")
        check_real("distill", self.distill, 0.0, 1.0, False, True, "a weight in [0, 1)")
