"""Where the package keeps its data files, and how it writes files whole (no heavy imports here)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

__all__ = ["default_model_path", "ensemble_model_paths", "replacing", "same_file"]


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


@contextmanager
def replacing(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Write a file whole or not at all: yields a temporary path beside ``path`` (a new name no other writer
    uses, with the permissions of any new file) for the caller to write; on success its data are flushed to
    disk and it is moved onto ``path`` (then the directory's entry flushed where the platform allows), so that
    ``path`` holds the old file or the whole new one, even after a crash of the machine; on failure it is
    removed and ``path`` left as it was. A symbolic link at ``path`` is written through (its target replaced,
    as ``open`` would write it). The parent folder is created."""
    p = Path(path)
    target = p.resolve() if p.is_symlink() else p
    target.parent.mkdir(parents=True, exist_ok=True)
    # the name's first 32 characters only: a file name near the file system's limit of 255 bytes is valid,
    # and the temporary one must be too
    tmp = target.parent / f".{target.name[:32]}.{os.getpid()}.{uuid.uuid4().hex}.tmp"
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDWR)  # (Windows syncs only a handle open for writing)
        try:
            os.fsync(fd)  # on disk before the rename: after a crash, the old file or the whole new one
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _sync_directory(target.parent)


def _sync_directory(folder: Path) -> None:
    """Flush the directory entry of a rename to disk, where the platform can (POSIX; not Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # a directory some file systems cannot sync: the rename stands, as on any other
        pass
    finally:
        os.close(fd)


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name one file: the same file on disk where both exist (a hard link or a symbolic
    link included, :func:`os.path.samefile`), else the same path once resolved (a file about to be written)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them is not there (or cannot be read): the same file only by its name
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, RuntimeError):
            return False
