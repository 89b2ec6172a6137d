"""Checkpoints: one ``.npz`` file of named float arrays plus a JSON metadata entry.

Loading reads the archive with :class:`~hybridtraj.learned._npz.NpzArchive`: no pickle is ever executed,
whatever the file holds, and nothing is decompressed or allocated before the metadata has said what the
file must hold. The metadata records the format, the version of hybridtraj that wrote it, the model
configuration, the normalisation, the output and variance scales, and what data and recipe trained the
model. A truncated, foreign, tampered or newer file raises :class:`CheckpointError` saying which (a
missing one :class:`~hybridtraj.exceptions.ModelNotAvailableError`, a FileNotFoundError).
Neither saving nor loading needs torch: the weights are checked against the names and shapes the
configuration implies (:meth:`~hybridtraj.learned.model.ModelConfig.parameter_shapes`), from the archive's
entries and their headers before any is read, and kept as float32 NumPy arrays, which must be finite
(values, scales and normaliser alike are checked in float32, the precision the network runs in).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._paths import replacing
from .._version import __version__
from ..exceptions import ModelNotAvailableError, ValidationError
from ._npz import NpzArchive
from ._npz import read_npz as _read_npz
from .features import feature_size
from .model import LearnedModel, ModelConfig, Normalizer, _checked_weights, names_message

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "FORMAT", "VARIANCE_SCALE_RANGE"]

FORMAT = "hybridtraj-checkpoint-1"
_FORMAT_NAME = re.compile(r"hybridtraj-checkpoint-(\d+)")
_VERSION = re.compile(r"(\d+)\.(\d+)(\.\d+)?\S*")
_META = "__metadata__"
#: The most bytes of metadata a checkpoint may hold (the shipped models' hold 5-7 kB).
MAX_METADATA_BYTES = 4 * 2**20
#: The range a variance scale must lie in (the shipped models': 1.08-1.21); outside it the head's variances
#: would be scaled to nothing (a denormal 1e-320 gave a 9e-323 m^2 covariance) or to no information.
VARIANCE_SCALE_RANGE = (1e-6, 1e6)
_F32_MAX = float(np.finfo(np.float32).max)
_F32_TINY = float(np.finfo(np.float32).tiny)


class CheckpointError(ValidationError):
    """A checkpoint file is truncated, corrupt, foreign, or does not match its metadata."""


def _json_value(value: object) -> object:
    """``json.dumps``' fallback: NumPy scalars as the Python numbers they hold (np.float32, np.int64, ...)."""
    if isinstance(value, np.generic) and value.dtype.kind in "biuf":
        return value.item()
    raise TypeError(f"a {type(value).__name__} ({value!r:.60}), which JSON cannot hold")


def _odd_keys(value: object) -> list[object]:
    """The first key that is not a str of a dict within ``value`` (dicts, lists, tuples), in a list of one,
    or an empty list (a dict met twice, as in a circular structure, is looked into once)."""
    stack, seen = [value], set()
    while stack:
        v = stack.pop()
        if isinstance(v, (dict, list, tuple)):
            if id(v) in seen:
                continue
            seen.add(id(v))
        if isinstance(v, dict):
            for k, item in v.items():
                if not isinstance(k, str):
                    return [k]
                stack.append(item)
        elif isinstance(v, (list, tuple)):
            stack.extend(v)
    return []


def save_checkpoint(model: LearnedModel, path: str | os.PathLike[str]) -> Path:
    """Write ``model`` to ``path`` (``.npz``): its weights as float32 arrays and its metadata; returns the path.

    A model that :func:`load_checkpoint` would refuse (non-finite weights or scales, a normaliser that
    does not fit the configuration, metadata that JSON cannot hold, or a key in the ``info`` that is not a
    string, which JSON would turn into one) raises :class:`CheckpointError` and
    nothing is written. The file is written beside ``path`` under a temporary name, flushed to disk and
    then moved onto it, so that ``path`` holds the old checkpoint or the new one, never part of one, even
    after a crash of the machine; a symbolic link at ``path`` is written through (its target replaced).
    NumPy scalars among the scales and the ``info`` are stored as the numbers they hold.

    Parameters
    ----------
    model : LearnedModel
        The model to save (its weights, configuration, normaliser, scales and ``info``).
    path : str or os.PathLike
        The file to write (missing parent directories are created); an existing file is replaced.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    CheckpointError
        The model cannot be saved as a checkpoint that loads (nothing is written).
    """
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
    odd = _odd_keys(meta)
    if odd:
        raise CheckpointError(
            f"the model to save as {p.name}: its metadata cannot be written as JSON and read back: JSON object "
            f"keys are strings, and the key {_short(odd[0], 60)} ({type(odd[0]).__name__}) would come back as "
            "another"
        )
    try:
        text = json.dumps(meta, default=_json_value)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"the model to save as {p.name}: its metadata cannot be written as JSON: {exc}") from None
    arrays[_META] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    with replacing(p) as tmp, tmp.open("xb") as fh:  # the old checkpoint or the whole new one, never part
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return p


def _check_scale(name: str, key: str, v: object, low: float, high: float) -> None:
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and low <= float(v) <= high):
        raise CheckpointError(f"{name}: {key} must be a finite number in [{low:g}, {high:g}]; got {v!r}")


def _check_model(
    name: str,
    config: ModelConfig,
    normalizer: Normalizer,
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray] | None = None,
) -> None:
    """Raise CheckpointError (naming ``name``) unless the normaliser, the scales and the weights are usable:
    finite in float32, in which the network runs (a value beyond its range would be infinite there)."""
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
    for key, values in (("mean", normalizer.mean), ("matrix", normalizer.matrix)):
        if not np.all(np.isfinite(values)):
            raise CheckpointError(f"{name}: the normaliser's {key} holds non-finite values")
        if values.size and float(np.max(np.abs(values))) > _F32_MAX:
            raise CheckpointError(
                f"{name}: the normaliser's {key} must be finite in float32 (|value| <= {_F32_MAX:.3g}), in which "
                f"the network runs; got values up to {float(np.max(np.abs(values))):.3g}"
            )
    _check_scale(name, "the normaliser's scale", normalizer.scale, _F32_TINY, _F32_MAX)
    _check_scale(name, "output_scale", meta["output_scale"], _F32_TINY, _F32_MAX)
    _check_scale(name, "variance_scale", meta["variance_scale"], *VARIANCE_SCALE_RANGE)
    if arrays is not None:  # (a loaded model's weights are checked as the model is built from them)
        try:
            _checked_weights(config, arrays)
        except ValueError as exc:
            raise CheckpointError(f"{name}: {exc} (a diverged training?)") from None


def _metadata(z: NpzArchive) -> dict[str, Any]:
    """The metadata entry of an open checkpoint, parsed and checked for its format and version."""
    p = z.path
    if _META not in z.names:
        raise CheckpointError(f"{p.name} has no hybridtraj metadata: a foreign file, not a hybridtraj checkpoint")
    dtype, shape = z.header(_META)
    if dtype != np.uint8 or len(shape) != 1 or shape[0] > MAX_METADATA_BYTES:
        raise CheckpointError(
            f"{p.name}: its metadata is corrupt (expected at most {MAX_METADATA_BYTES} bytes of JSON as uint8; "
            f"got {dtype} of shape {shape})"
        )
    raw = z.read(_META)
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except ValueError as exc:  # undecodable, no JSON, or a number too long to read (int_max_str_digits)
        raise CheckpointError(f"{p.name}: its metadata is corrupt ({str(exc)[:200]})") from None
    except RecursionError:
        raise CheckpointError(f"{p.name}: its metadata is corrupt (JSON nested too deeply to read)") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else meta
        newer = ""
        m = _FORMAT_NAME.fullmatch(found) if isinstance(found, str) else None
        if m is not None and int(m[1]) > int(_FORMAT_NAME.fullmatch(FORMAT)[1]):  # type: ignore[index]
            newer = f" (written by a newer hybridtraj; this one, {__version__}, reads {FORMAT!r}: upgrade to load it)"
        raise CheckpointError(f"{p.name}: unknown checkpoint format {_short(found)}; expected {FORMAT!r}{newer}")
    version = meta.get("hybridtraj_version")
    m = _VERSION.fullmatch(version) if isinstance(version, str) else None
    if m is None:
        raise CheckpointError(
            f"{p.name}: the metadata's hybridtraj_version must be the version that wrote it, like {__version__!r}; "
            f"got {_short(version, 40)}" + (" (missing)" if "hybridtraj_version" not in meta else "")
        )
    if int(m[1]) > int(__version__.split(".")[0]):
        raise CheckpointError(
            f"{p.name} was written by hybridtraj {version}, a newer major version than this one ({__version__}): "
            "upgrade hybridtraj to load it"
        )
    return meta


#: What every checkpoint's metadata records (save_checkpoint writes them all; "info" may be absent).
_META_FIELDS = ("config", "normalizer", "output_scale", "variance_scale")
_NORMALIZER_FIELDS = ("mode", "mean", "matrix", "scale")
#: Configuration fields a checkpoint may lack, taking their defaults: a field added to ModelConfig after
#: checkpoints were written (the shipped ones among them) must be listed here, with a default that gives
#: the model those checkpoints hold, or they stop loading. Every field of today's ModelConfig is recorded
#: by every checkpoint written so far.
_OPTIONAL_CONFIG_FIELDS: tuple[str, ...] = ()


def _check_fields(name: str, meta: dict[str, Any]) -> None:
    """Raise CheckpointError (naming ``name``) unless the metadata holds every entry a checkpoint records:
    a configuration field that is missing would otherwise take its default, which for ``frame`` or
    ``residual`` is another model (metres off) whose weights have the same shapes."""
    bad = f"{name}: the metadata does not describe a valid model"
    missing = [k for k in _META_FIELDS if k not in meta]
    if missing:
        raise CheckpointError(f"{bad}: it lacks {missing}, which every checkpoint records (a damaged file?)")
    fields = [f.name for f in dataclasses.fields(ModelConfig)]
    required = [f for f in fields if f not in _OPTIONAL_CONFIG_FIELDS]
    for key, need in (("config", required), ("normalizer", list(_NORMALIZER_FIELDS)), ("info", [])):
        if key not in meta:  # ("info" only: the others were checked above)
            continue
        entry = meta[key]
        if not isinstance(entry, dict):
            raise CheckpointError(
                f"{bad}: its {key} must be a JSON object; got {type(entry).__name__} {_short(entry, 60)}"
            )
        missing = [k for k in need if k not in entry]
        if missing:
            raise CheckpointError(
                f"{bad}: its {key} lacks {missing[:5]}, which every checkpoint records (a damaged file?)"
            )
    unknown = sorted(str(k) for k in set(meta["config"]) - set(fields))
    if unknown:
        raise CheckpointError(
            f"{bad}: its config holds fields this hybridtraj ({__version__}) does not know: {_short(unknown[:5], 120)} "
            "(written by a newer hybridtraj? upgrade to load it)"
        )


def _short(value: object, most: int = 80) -> str:
    """``repr(value)``, cut to ``most`` characters (a hostile file's value may be megabytes long)."""
    text = repr(value)
    return text if len(text) <= most else text[: most - 3] + "..."


def read_npz(p: Path, what: str, error: type[ValidationError] | None = None) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``p`` (no pickle, nothing allocated that the file does not
    back), or ``error`` (CheckpointError by default) naming the file as not a readable ``what``."""
    return _read_npz(p, what, CheckpointError if error is None else error)


def load_checkpoint(path: str | os.PathLike[str]) -> LearnedModel:
    """Read a checkpoint written by :func:`save_checkpoint` (no pickle is executed, torch is not imported).

    The metadata is read first: its format and version, then the configuration (whose sizes are bounded,
    see :class:`~hybridtraj.learned.model.ModelConfig`), which says what weights the file must hold; the
    archive's entries and the dtypes and shapes their headers declare are checked against them before any
    weight is decompressed. The model holds the weights as float32 arrays (which must be finite: a float64
    value beyond float32's range is refused, not turned into an infinity); its torch network is built only
    when ``model.net`` is first used (training, ``engine="torch"``, ONNX export).

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint file (``.npz``).

    Returns
    -------
    LearnedModel
        The model, holding its weights as read-only float32 arrays.

    Raises
    ------
    ModelNotAvailableError
        No file at ``path``.
    CheckpointError
        The file is truncated, corrupt, foreign, newer than this hybridtraj, or does not match its metadata,
        or its metadata lacks an entry every checkpoint records (such as a field of the configuration,
        which is not taken to be its default: a missing ``frame`` would make the shipped model another).
    """
    p = Path(path)
    if not p.is_file():
        raise ModelNotAvailableError(f"path must name an existing checkpoint file; got {str(p)!r}")
    with NpzArchive(p, "checkpoint", CheckpointError) as z:
        meta = _metadata(z)
        _check_fields(p.name, meta)
        try:
            config = ModelConfig(**meta["config"])
            normalizer = Normalizer.from_dict(meta["normalizer"])
            _check_model(p.name, config, normalizer, meta)
            output_scale, variance_scale = float(meta["output_scale"]), float(meta["variance_scale"])
            info = dict(meta.get("info", {}))
        except CheckpointError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(
                f"{p.name}: the metadata does not describe a valid model ({type(exc).__name__}: {str(exc)[:300]})"
            ) from None
        expected = config.parameter_shapes()
        names = set(z.names) - {_META}
        if names != set(expected):
            raise CheckpointError(
                f"{p.name}: weights do not match the configuration ({names_message(expected, names)})"
            )
        for name, shape in expected.items():  # every header before any data
            dtype, got = z.header(name)
            if got != shape or dtype.kind != "f":
                raise CheckpointError(
                    f"{p.name}: weight {name} must be finite floats of shape {shape}; got {dtype} {got}"
                )
        arrays = {name: z.read(name) for name in expected}
    try:
        return LearnedModel(config, normalizer, output_scale, None, variance_scale, info, weights=arrays)
    except ValueError as exc:  # the weights do not fit the configuration
        raise CheckpointError(f"{p.name}: {exc}") from None
