"""Checkpoints: one ``.npz`` file of named float arrays plus a JSON metadata entry.

Loading uses ``numpy.load(..., allow_pickle=False)``: no pickle is ever executed, whatever the file
holds. The metadata records the format version, the model configuration, the normalisation, the output
and variance scales, and what data and recipe trained the model. A missing, truncated, foreign or
tampered file raises :class:`CheckpointError` saying which. Neither saving nor loading needs torch: the
weights are checked against the names and shapes the configuration implies
(:meth:`~hybridtraj.learned.model.ModelConfig.parameter_shapes`) and kept as NumPy arrays.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..exceptions import ModelNotAvailableError, ValidationError
from .features import feature_size
from .model import LearnedModel, ModelConfig, Normalizer

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "FORMAT"]

FORMAT = "hybridtraj-checkpoint-1"
_META = "__metadata__"


class CheckpointError(ValidationError):
    """A checkpoint file is truncated, corrupt, foreign, or does not match its metadata."""


def save_checkpoint(model: LearnedModel, path: str | os.PathLike[str]) -> Path:
    """Write ``model`` to ``path`` (``.npz``): its weights as float32 arrays and its metadata; returns the path."""
    p = Path(path)
    arrays: dict[str, np.ndarray] = dict(model.weights)
    meta = {
        "format": FORMAT,
        "hybridtraj_version": __version__,
        "config": model.config.to_dict(),
        "normalizer": model.normalizer.to_dict(),
        "output_scale": model.output_scale,
        "variance_scale": model.variance_scale,
        "info": model.info,
    }
    arrays[_META] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return p


def _read(p: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not p.is_file():
        raise ModelNotAvailableError(f"path must name an existing checkpoint file; got {str(p)!r}")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise CheckpointError(
            f"{p.name} is not a readable hybridtraj checkpoint (truncated or not an .npz archive: {exc})"
        ) from None
    if _META not in arrays:
        raise CheckpointError(f"{p.name} has no hybridtraj metadata: a foreign file, not a hybridtraj checkpoint")
    try:
        meta = json.loads(arrays.pop(_META).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{p.name}: its metadata is corrupt ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else meta
        raise CheckpointError(f"{p.name}: unknown checkpoint format {found!r}; expected {FORMAT!r}")
    return meta, arrays


def load_checkpoint(path: str | os.PathLike[str]) -> LearnedModel:
    """Read a checkpoint written by :func:`save_checkpoint` (no pickle is executed, torch is not imported).

    The model holds the weights as float32 arrays; its torch network is built only when ``model.net`` is
    first used (training, ``engine="torch"``, ONNX export).
    """
    p = Path(path)
    meta, arrays = _read(p)
    try:
        config = ModelConfig(**meta["config"])
        normalizer = Normalizer.from_dict(meta["normalizer"])
        F = feature_size(config.features)
        if normalizer.mode not in ("max", "white"):
            raise CheckpointError(f"{p.name}: normalisation mode must be 'max' or 'white'; got {normalizer.mode!r}")
        if normalizer.mean.shape != (F,) or normalizer.matrix.shape != (F, F):
            raise CheckpointError(
                f"{p.name}: the normaliser must have a mean of shape ({F},) and a matrix of shape ({F}, {F}) for "
                f"features {config.features!r}; got {normalizer.mean.shape} and {normalizer.matrix.shape}"
            )
        values = np.concatenate([normalizer.mean, normalizer.matrix.ravel(), [normalizer.scale]])
        if not np.all(np.isfinite(values)) or not normalizer.scale > 0:
            raise CheckpointError(f"{p.name}: the normaliser holds non-finite values or a non-positive scale")
        for key in ("output_scale", "variance_scale"):
            v = float(meta[key])
            if not (np.isfinite(v) and v > 0):
                raise CheckpointError(f"{p.name}: {key} must be a positive finite number; got {meta[key]!r}")
        output_scale, variance_scale = float(meta["output_scale"]), float(meta["variance_scale"])
        info = dict(meta.get("info", {}))
        try:
            return LearnedModel(config, normalizer, output_scale, None, variance_scale, info, weights=arrays)
        except ValueError as exc:  # the weights do not fit the configuration
            raise CheckpointError(f"{p.name}: {exc}") from None
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"{p.name}: the metadata does not describe a valid model ({type(exc).__name__}: {exc})"
        ) from None
