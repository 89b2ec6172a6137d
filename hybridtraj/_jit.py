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
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

__all__ = ["njit", "KERNEL_MODULES", "PARALLEL_LOCK"]

#: Held around every call of a ``parallel=True`` kernel: numba's default threading layer (workqueue)
#: aborts the process when two threads launch parallel kernels at once, so concurrent callers take turns
#: (they would share the same cores anyway).
PARALLEL_LOCK = threading.Lock()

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


# numba's own thread pool (workqueue) is safe across fork, where GNU OpenMP, which numba otherwise picks
# on Linux, is not (a child process forked after a parallel kernel can hang); PARALLEL_LOCK makes it safe
# across threads. A user's NUMBA_THREADING_LAYER is left alone.
if not os.environ.get("NUMBA_THREADING_LAYER"):
    numba.config.THREADING_LAYER = "workqueue"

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
