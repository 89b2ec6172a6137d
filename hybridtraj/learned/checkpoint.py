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
import math
import numbers
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..exceptions import ModelNotAvailableError, ValidationError
from .features import feature_size
from .model import LearnedModel, ModelConfig, Normalizer, _checked_weights

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "FORMAT"]

FORMAT = "hybridtraj-checkpoint-1"
_META = "__metadata__"


class CheckpointError(ValidationError):
    """A checkpoint file is truncated, corrupt, foreign, or does not match its metadata."""


def save_checkpoint(model: LearnedModel, path: str | os.PathLike[str]) -> Path:
    """Write ``model`` to ``path`` (``.npz``): its weights as float32 arrays and its metadata; returns the path.

    A model that :func:`load_checkpoint` would refuse (non-finite weights or scales, a normaliser that
    does not fit the configuration) raises :class:`CheckpointError` and nothing is written."""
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
    _check_model(f"the model to save as {p.name}", model.config, model.normalizer, meta, arrays)
    arrays[_META] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return p


def _check_model(
    name: str,
    config: ModelConfig,
    normalizer: Normalizer,
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray] | None = None,
) -> None:
    """Raise CheckpointError (naming ``name``) unless the normaliser, the scales and the weights are usable."""
    F = feature_size(config.features)
    if normalizer.mode not in ("max", "white"):
        raise CheckpointError(f"{name}: normalisation mode must be 'max' or 'white'; got {normalizer.mode!r}")
    if normalizer.mode != config.normalisation:
        raise CheckpointError(
            f"{name}: the normaliser's mode is {normalizer.mode!r} but the configuration's normalisation is "
            f"{config.normalisation!r}; the two must agree"
        )
    if normalizer.mean.shape != (F,) or normalizer.matrix.shape != (F, F):
        raise CheckpointError(
            f"{name}: the normaliser must have a mean of shape ({F},) and a matrix of shape ({F}, {F}) for "
            f"features {config.features!r}; got {normalizer.mean.shape} and {normalizer.matrix.shape}"
        )
    values = np.concatenate([normalizer.mean, normalizer.matrix.ravel(), [normalizer.scale]])
    if not np.all(np.isfinite(values)) or not normalizer.scale > 0:
        raise CheckpointError(f"{name}: the normaliser holds non-finite values or a non-positive scale")
    for key in ("output_scale", "variance_scale"):
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and float(v) > 0):
            raise CheckpointError(f"{name}: {key} must be a positive finite number; got {v!r}")
    if arrays is not None:  # (a loaded model's weights are checked as the model is built from them)
        try:
            _checked_weights(config, arrays)
        except ValueError as exc:
            raise CheckpointError(f"{name}: {exc} (a diverged training?)") from None


def _read(p: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not p.is_file():
        raise ModelNotAvailableError(f"path must name an existing checkpoint file; got {str(p)!r}")
    arrays = read_npz(p, "checkpoint")
    if _META not in arrays:
        raise CheckpointError(f"{p.name} has no hybridtraj metadata: a foreign file, not a hybridtraj checkpoint")
    raw = arrays.pop(_META)
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{p.name}: its metadata is corrupt ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else meta
        raise CheckpointError(f"{p.name}: unknown checkpoint format {found!r}; expected {FORMAT!r}")
    return meta, arrays


def read_npz(p: Path, what: str, error: type[ValidationError] | None = None) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``p`` (no pickle), or ``error`` (CheckpointError by default)
    naming the file as not a readable ``what``. The file is opened here, so that a damaged one is closed
    again at once (``numpy.load`` of a path leaves it open when the archive cannot be read)."""
    err = CheckpointError if error is None else error
    try:
        with p.open("rb") as fh:
            z = np.load(fh, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise err(
                    f"{p.name} is not a hybridtraj {what}: it holds a single {type(z).__name__}, not an .npz archive"
                )
            with z:
                arrays = {k: z[k] for k in z.files}
    except ValidationError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, TypeError) as exc:
        raise err(f"{p.name} is not a readable hybridtraj {what} (truncated or not an .npz archive: {exc})") from None
    for k, v in arrays.items():
        if not isinstance(v, np.ndarray):  # a zip member that is no .npy file comes back as bytes
            raise err(f"{p.name} is not a hybridtraj {what}: its entry {k!r} is not a NumPy array")
    return arrays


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
        _check_model(p.name, config, normalizer, meta)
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
