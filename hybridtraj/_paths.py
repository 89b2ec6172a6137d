"""Where the package keeps its data files (no heavy imports here)."""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["default_model_path"]


def default_model_path() -> Traversable:
    """The shipped default checkpoint inside the installed package (check ``.is_file()``)."""
    return files("hybridtraj") / "learned" / "models" / "default.npz"
