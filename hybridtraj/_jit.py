"""Compiled kernels: numba's ``njit`` with the project's settings.

The hot loops of the library (the constant-acceleration Kalman filter and RTS smoother, the GRU's
recurrence) are written once, in the subset of Python that numba compiles, and compiled on first use
(cached on disk next to the module, so a process pays the compilation once per installation). With the
environment variable ``NUMBA_DISABLE_JIT=1`` the same functions run as plain Python: slow, but the same
arithmetic, which is how a kernel can be stepped through in a debugger.

Floating point: kernels are compiled without ``fastmath`` unless they say otherwise, so additions and
products are not reassociated or contracted into fused multiply-adds, and the numbers are those of the
same expressions evaluated by Python.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

__all__ = ["njit"]

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F | None = None, **options: Any) -> Any:
    """``numba.njit`` with on-disk caching and the GIL released; usable as ``@njit`` or ``@njit(...)``."""
    opts = {"cache": True, "nogil": True, **options}
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)
