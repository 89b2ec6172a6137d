"""Learned forecasters: the only subpackage that imports torch.

The VECTOR encoder-decoder (:class:`TrajectoryRNN`), features computed by the Kalman front end,
windows from the project's simulated flights, training functions, safe checkpoints, the shipped
default model, and an importer for the published VECTOR checkpoints.
"""

from .._paths import default_model_path
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .features import FEATURE_KINDS, window_features
from .forecaster import LearnedForecaster
from .model import LearnedModel, ModelConfig, Normalizer
from .network import TrajectoryRNN
from .numpy_rnn import gru_encoder_decoder
from .train import TrainConfig, train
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
