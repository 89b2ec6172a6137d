"""Learned forecasters: the only subpackage that imports torch, and only where a network runs in it.

The VECTOR encoder-decoder (:class:`TrajectoryRNN`), features computed by the Kalman front end,
windows from the project's simulated flights, training functions, safe checkpoints, the shipped
default model, and an importer for the published VECTOR checkpoints.

Loading a checkpoint and forecasting with a GRU network need no torch (the NumPy engine runs it), so
importing this package does not import torch: the names whose modules import torch when they load
(:class:`TrajectoryRNN`, the VECTOR importer) are resolved on first use (PEP 562), and training imports
torch when it runs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .._paths import default_model_path
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .features import FEATURE_KINDS, window_features
from .forecaster import LearnedForecaster
from .model import LearnedModel, ModelConfig, Normalizer
from .numpy_rnn import gru_encoder_decoder

# imported here, not lazily: loading the submodule ``train`` sets the package's attribute ``train`` to
# that module, so the function must be bound after it (train.py imports torch only when training runs)
from .train import TrainConfig, train

if TYPE_CHECKING:
    from .network import TrajectoryRNN
    from .vector import VectorCheckpoint, VectorForecaster, load_vector

__all__ = [
    "CheckpointError",
    "load_checkpoint",
    "save_checkpoint",
    "FEATURE_KINDS",
    "window_features",
    "LearnedForecaster",
    "LearnedModel",
    "ModelConfig",
    "Normalizer",
    "TrajectoryRNN",
    "gru_encoder_decoder",
    "TrainConfig",
    "train",
    "VectorCheckpoint",
    "VectorForecaster",
    "load_vector",
    "default_model_path",
]

#: Names whose modules import torch when they load, and those modules.
_LAZY = {
    "TrajectoryRNN": ".network",
    "VectorCheckpoint": ".vector",
    "VectorForecaster": ".vector",
    "load_vector": ".vector",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value  # later look-ups are plain attribute reads
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
