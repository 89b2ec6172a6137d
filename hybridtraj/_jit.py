"""Compiled kernels: numba's ``njit`` with the project's settings.

The hot loops of the library (the constant-acceleration Kalman filter and RTS smoother, the robust start
and the noise estimate, the GRU's recurrence, the fused forecast of the shipped model) are written once, in
the subset of Python that numba compiles, and compiled on first use. With the environment variable
``NUMBA_DISABLE_JIT=1`` the same functions run as plain Python: slow, but the same arithmetic, which is
how a kernel can be stepped through in a debugger.

Caching: compiled code is kept on disk, so a process pays the compilation (seconds; the fused forecast
about ten) once per installation. numba checks a cached function against its own source file only, not
against the kernels of other modules it calls, so an edited callee could leave a caller's stale machine
code in the cache (a crash, not just a wrong number). Unless ``NUMBA_CACHE_DIR`` is set, the cache
therefore lives in a directory named after a hash of every kernel module's source
(``~/.cache/hybridtraj/numba/<hash>``, or under ``$XDG_CACHE_HOME``): any edit starts a fresh cache.

Floating point: kernels are compiled without ``fastmath`` unless they say otherwise, so additions and
products are not reassociated or contracted into fused multiply-adds, and the numbers are those of the
same expressions evaluated by Python.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

__all__ = ["njit", "KERNEL_MODULES"]

F = TypeVar("F", bound=Callable[..., Any])

#: Modules (relative to the package) holding compiled kernels: their sources key the cache directory.
KERNEL_MODULES = (
    "_jit.py",
    "_checks.py",
    "estimators/_ca_kernels.py",
    "estimators/_start_kernels.py",
    "learned/numpy_rnn.py",
    "learned/fused.py",
)


def _cache_dir() -> Path | None:
    """The cache directory for this exact set of kernel sources, created; None if it cannot be."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_MODULES:
        try:
            h.update((root / name).read_bytes())
        except OSError:
            h.update(name.encode())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hybridtraj" / "numba"
    path = base / h.hexdigest()[:16]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK) else None


if not os.environ.get("NUMBA_CACHE_DIR"):
    _dir = _cache_dir()
    if _dir is not None:
        numba.config.CACHE_DIR = str(_dir)


def njit(fn: F | None = None, **options: Any) -> Any:
    """``numba.njit`` with on-disk caching and the GIL released; usable as ``@njit`` or ``@njit(...)``."""
    opts = {"cache": True, "nogil": True, **options}
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)
