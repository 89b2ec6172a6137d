"""Where the package keeps its data files (no heavy imports here)."""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["default_model_path", "ensemble_model_paths"]


def default_model_path() -> Traversable:
    """The shipped default checkpoint inside the installed package (check ``.is_file()``)."""
    return files("hybridtraj") / "learned" / "models" / "default.npz"


def ensemble_model_paths() -> list[Traversable]:
    """The members of the shipped ensemble: the default checkpoint, then the package's ``ensemble-*.npz``
    files in name order (only the default when there are none)."""
    models = files("hybridtraj") / "learned" / "models"
    extra = sorted(
        (f for f in models.iterdir() if f.name.startswith("ensemble-") and f.name.endswith(".npz") and f.is_file()),
        key=lambda f: f.name,
    )
    return [default_model_path(), *extra]
