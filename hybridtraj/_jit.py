"""Compiled kernels: numba's ``njit`` with the project's settings, and batches split over threads.

The hot loops of the library (the Kalman filter of both models, the constant-acceleration RTS smoother, the robust start
and the noise estimate, the GRU's recurrence, the fused forecast of the shipped model) are written once, in
the subset of Python that numba compiles, and compiled on first use. With the environment variable
``NUMBA_DISABLE_JIT=1`` the same functions run as plain Python: slow, but the same arithmetic, which is
how a kernel can be stepped through in a debugger.

Caching: compiled code is kept on disk, so a process pays the compilation (seconds a kernel; the fused
forecast and everything it calls about 50 s on two cores) once per installation; :func:`kernel_array` hands
inputs over in one type, so that each kernel compiles once. numba checks a cached function against its own
source file only, not against the kernels of other modules it calls or the constants it took from them, so an
edited module could leave stale machine code in the cache (wrong numbers, or a crash). The kernels of this
package are therefore cached in a directory named after a hash of the whole package's source
(``~/.cache/hybridtraj/numba/<hash>``, or under ``$XDG_CACHE_HOME``): any edit starts a fresh cache. This is a
cache locator registered with numba for this package's files only; other numba code in the process is not
affected. A directory no process has used for 30 days is removed (a few MB each). Where that directory cannot
be created or written (a read-only home, a numba without the locator API), the kernels are compiled in every
process instead, not cached: numba's own fallback, next to the sources, could run stale code after an edit,
and fails outright where the sources are read-only too.

Threads: kernels release the GIL; :func:`run_rows` splits a large batch over plain Python threads that
live for one call, so there is no thread pool to be shared between callers or to break across ``fork``
(numba's own ``parallel=True`` layers are either unsafe with concurrent callers or with ``fork``).

Floating point: kernels are compiled without ``fastmath`` unless they say otherwise, so additions and
products are not reassociated or contracted into fused multiply-adds, and the numbers are those of the
same expressions evaluated by Python.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba
import numpy as np

__all__ = ["njit", "run_rows", "kernel_array", "CACHE_DIR"]

F = TypeVar("F", bound=Callable[..., Any])

_ROOT = Path(__file__).resolve().parent


def _cache_dir() -> Path | None:
    """The cache directory for this exact package source, created; None if it cannot be."""
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(_ROOT.rglob("*.py")):
        h.update(path.relative_to(_ROOT).as_posix().encode())
        try:
            h.update(path.read_bytes())
        except OSError:
            pass
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hybridtraj" / "numba"
    path = base / h.hexdigest()[:16]
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)  # in use: the pruning below keeps it
    except OSError:
        return None
    _prune(base, keep=path)
    return path if os.access(path, os.W_OK) else None


#: Cache directories of other sources unused for this long are removed (s).
_PRUNE_AFTER = 30 * 24 * 3600.0


def _prune(base: Path, keep: Path) -> None:
    """Remove the cache directories of other package sources that no process has used for a month."""
    now = time.time()
    try:
        entries = list(base.iterdir())
    except OSError:
        return
    for d in entries:
        try:
            if d != keep and d.is_dir() and now - d.stat().st_mtime > _PRUNE_AFTER:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            continue


#: Where this package's kernels are cached (None: nowhere, they are compiled in every process).
CACHE_DIR: Path | None = None


def _register_locator() -> None:
    """Put this package's kernels in :data:`CACHE_DIR` (a numba cache locator consulted first)."""
    global CACHE_DIR
    try:
        from numba.core import caching

        base = caching.UserProvidedCacheLocator
        locators = caching.CacheImpl._locator_classes
    except (ImportError, AttributeError):  # another numba: no cache (its default could run stale code)
        return
    target = _cache_dir()
    if target is None:
        return
    CACHE_DIR = target
    root: Path = target  # narrowed for the class below

    class _PackageLocator(base):  # type: ignore[misc, valid-type]
        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            rel = Path(py_file).resolve().parent.relative_to(_ROOT)
            self._cache_path = str(root / rel)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            try:
                Path(py_file).resolve().relative_to(_ROOT)
            except (ValueError, OSError):
                return None  # not this package's: numba's other locators decide
            return super(base, cls).from_function(py_func, py_file)  # type: ignore[misc]  # numba's base

    locators.insert(0, _PackageLocator)


_register_locator()


def njit(fn: F | None = None, **options: Any) -> Any:
    """``numba.njit`` with on-disk caching (in :data:`CACHE_DIR`, none without one) and the GIL released;
    usable as ``@njit`` or ``@njit(...)``."""
    opts = {"cache": CACHE_DIR is not None, "nogil": True, **options}
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)


def kernel_array(a: Any, dtype: Any = None) -> Any:
    """``a`` as a C-contiguous, writable array, for a kernel's input: ``a`` itself where it already is one
    (of ``dtype``), a copy otherwise.

    numba compiles a kernel once per combination of its arguments' types, and an array's layout and
    writeability are part of its type: a kernel called with a read-only array (a
    :class:`~hybridtraj.types.Track`'s, a loaded model's weights) and later with a writable one, or from
    Python and from another kernel (whose own arrays are writable), is compiled twice (seconds each; the
    test suite compiled 81 signatures before the inputs were handed over this way, 50 after). Every kernel
    input handed over this way keeps one compilation per kernel."""
    arr = np.ascontiguousarray(a, dtype=dtype)
    return arr if arr.flags.writeable else arr.copy()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_rows(work: Callable[[int, int], None], n_rows: int, min_rows: int = 32, chunk: int | None = None) -> None:
    """Call ``work(lo, hi)`` over consecutive slices covering ``range(n_rows)`` on one thread per core (at
    most one per ``min_rows`` rows), the first in the caller, the others short-lived (``work`` must release
    the GIL to gain anything: the compiled kernels do). The first exception of any slice is raised.

    ``chunk``: slices of that many rows (the last shorter), starting at multiples of it, handed out to the
    threads as each finishes its last, so that a core slowed by other work takes fewer; by default one slice
    per thread. Rows within a slice are in the same place relative to its start whatever the number of
    threads, so a kernel that processes rows in blocks dividing ``chunk`` gives the same numbers on any
    machine."""
    n = max(1, min(_cores(), n_rows // max(min_rows, 1)))
    if chunk is not None and chunk < 1:
        raise ValueError(f"chunk must be a positive number of rows; got {chunk}")
    if n == 1:
        work(0, n_rows)
        return
    if chunk is None:
        bounds = [round(i * n_rows / n) for i in range(n + 1)]
    else:
        bounds = list(range(0, n_rows, chunk)) + [n_rows]
    errors: list[BaseException] = []
    lock = threading.Lock()
    nxt = [0]

    def run() -> None:
        while not errors:
            with lock:
                i = nxt[0]
                nxt[0] += 1
            if i >= len(bounds) - 1:
                return
            try:
                work(bounds[i], bounds[i + 1])
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                errors.append(exc)

    threads = [threading.Thread(target=run, daemon=True) for _ in range(1, n)]
    for th in threads:
        th.start()
    run()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
