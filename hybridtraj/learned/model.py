"""A learned forecaster's configuration, normalisation and forward map from features to positions.

``LearnedModel`` bundles what a checkpoint stores: the configuration, the input normalisation, the
output scale and the network. :func:`displacements` is the one forward map used by training and
inference alike:

    out            = net(normalise(x))                           (B, H, 3), and log-variances (B, H, 2)
    v_k            = b_k + s out_k     (residual on a baseline)    or    s out_k   (absolute)
    d_k            = d_{k-1} + dt (v_{k-1} + v_k) / 2,   d_0 = 0, v_{-1} = v_0       (trapezoidal rule)

with v_0 the filtered velocity at the last sample, s the output scale and b_k the baseline's velocity
at step k: v_0 for the constant-velocity baseline ("cv"), the rollout of the fitted quadrotor model
for "quadrotor" (:mod:`hybridtraj.physics`); positions are the filtered last position plus d. The
log-variance head gives the horizontal and vertical position-error variance at every step.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from .._validation import FloatArray
from .features import FEATURE_KINDS, STEP, feature_size
from .network import TrajectoryRNN

__all__ = ["ModelConfig", "Normalizer", "LearnedModel", "displacements", "single_thread", "BASELINES"]

#: Physical baselines a residual model can correct.
BASELINES = ("cv", "quadrotor")


@contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one thread inside the block (restored after). The networks are small: on a shared
    two-core machine one thread is 15-90x faster than two for inference batches, whose matrices are tiny."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@dataclass(frozen=True)
class ModelConfig:
    """Everything that defines a learned forecaster's architecture and its inputs and outputs."""

    features: str = "vel+acc"
    hidden_size: int = 64
    num_layers: int = 2
    cell: str = "gru"
    bidirectional: bool = False
    dropout: float = 0.5
    residual: bool = True
    baseline: str = "cv"
    uncertainty: bool = True
    normalisation: str = "white"
    horizon: int = 10
    step: float = STEP

    def __post_init__(self) -> None:
        if self.features not in FEATURE_KINDS:
            raise ValueError(f"features must be one of {FEATURE_KINDS}; got {self.features!r}")
        if self.normalisation not in ("white", "max"):
            raise ValueError(f"normalisation must be 'white' or 'max'; got {self.normalisation!r}")
        if self.baseline not in BASELINES:
            raise ValueError(f"baseline must be one of {BASELINES}; got {self.baseline!r}")
        if self.baseline != "cv" and not self.residual:
            raise ValueError(f"baseline {self.baseline!r} needs residual=True (an absolute model has no baseline)")
        if self.cell not in ("gru", "lstm"):
            raise ValueError(f"cell must be 'gru' or 'lstm'; got {self.cell!r}")
        for name in ("hidden_size", "num_layers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
        if self.horizon != 10:
            raise ValueError(f"horizon must be 10 (the 1 s forecast at 0.1 s the datasets hold); got {self.horizon!r}")
        if self.step != STEP:
            raise ValueError(f"step must be {STEP} s (the grid of the features); got {self.step!r}")
        if not (0.0 <= float(self.dropout) < 1.0):
            raise ValueError(f"dropout must be in [0, 1); got {self.dropout!r}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    def build(self) -> TrajectoryRNN:
        """A freshly initialised network of this configuration (output layer zero: starts at the baseline)."""
        net = TrajectoryRNN(
            feature_size(self.features),
            self.hidden_size,
            self.num_layers,
            self.horizon,
            self.dropout,
            self.cell,
            self.bidirectional,
            self.uncertainty,
        )
        if self.residual:
            torch.nn.init.zeros_(net.fc.weight)
            torch.nn.init.zeros_(net.fc.bias)
        return net


@dataclass(frozen=True)
class Normalizer:
    """Input normalisation: ``max`` divides by one scale, ``white`` maps x to (x - mean) @ W.T with
    W the inverse of the Cholesky factor of the feature covariance (as in the VECTOR paper)."""

    mode: str
    mean: FloatArray = field(default_factory=lambda: np.zeros(1))
    matrix: FloatArray = field(default_factory=lambda: np.eye(1))
    scale: float = 1.0

    @classmethod
    def fit(cls, x: FloatArray, mode: str) -> Normalizer:
        """Statistics of features x (..., F)."""
        flat = x.reshape(-1, x.shape[-1]).astype(np.float64)
        if mode == "max":
            return cls("max", np.zeros(flat.shape[1]), np.eye(flat.shape[1]), float(np.max(np.abs(flat))) or 1.0)
        mean = flat.mean(axis=0)
        cov = np.cov(flat, rowvar=False) + 1e-9 * np.eye(flat.shape[1])
        W = np.linalg.inv(np.linalg.cholesky(cov))
        return cls("white", mean, W, 1.0)

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "max":
            return x / self.scale
        m = torch.as_tensor(self.mean, dtype=x.dtype)
        W = torch.as_tensor(self.matrix, dtype=x.dtype)
        return (x - m) @ W.T

    def to_dict(self) -> dict[str, object]:
        return {
            "mode": self.mode,
            "mean": np.asarray(self.mean).tolist(),
            "matrix": np.asarray(self.matrix).tolist(),
            "scale": self.scale,
        }

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> Normalizer:
        return cls(
            str(d["mode"]), np.asarray(d["mean"], dtype=float), np.asarray(d["matrix"], dtype=float), float(d["scale"])
        )  # type: ignore[arg-type]


@dataclass
class LearnedModel:
    """A trained (or training) model: configuration, normalisation, output scale, network, and the
    calibration factor of its variances (1 until calibrated)."""

    config: ModelConfig
    normalizer: Normalizer
    output_scale: float
    net: TrajectoryRNN
    variance_scale: float = 1.0
    info: dict[str, object] = field(default_factory=dict)


def integrate(v0: torch.Tensor, v: torch.Tensor, dt: float) -> torch.Tensor:
    """Trapezoidal displacement (B, H, 3) from the velocity at 0 (B, 3) and at the H steps (B, H, 3)."""
    prev = torch.cat([v0[:, None], v[:, :-1]], dim=1)
    return torch.cumsum(0.5 * dt * (prev + v), dim=1)


def displacements(
    model: LearnedModel, x: torch.Tensor, v0: torch.Tensor, baseline: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Displacements from the last filtered position (B, H, 3), velocities (B, H, 3) and
    log-variances (B, H, 2) or None. ``baseline`` (B, H, 3): the baseline's velocities (None: v0)."""
    out, logvar = model.net(model.normalizer.apply(x))
    vel = model.output_scale * out
    if model.config.residual:
        vel = (v0[:, None] if baseline is None else baseline) + vel
    return integrate(v0, vel, model.config.step), vel, logvar
