"""The JSON records of trained models and training runs: strict JSON, written whole or not at all."""

from __future__ import annotations

import json
import math
import os

import numpy as np

from .._paths import replacing
from .checkpoint import _json_value
from .model import ModelConfig

__all__ = ["write_record", "write_json"]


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
