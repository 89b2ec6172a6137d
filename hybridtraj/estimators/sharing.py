"""Front-end passes shared by the forecasters of one forecast.

The shipped model blends a network with a constant-velocity forecast, and both run behind the same
:class:`~hybridtraj.estimators.KalmanFrontEnd`: without sharing, the noise estimate, the bank of filters
that selects the process density and the filter itself would run twice over the same histories. Inside
a :func:`shared_passes` block each front end remembers what it computed, keyed on the front end itself
and on the *content* of its inputs (equal arrays, not only the same objects), and hands the same result
to a second caller: the forecasts are those of separate passes (to rounding, where a result is taken
from a pass that also evaluates a grid; see :meth:`KalmanFrontEnd.smooth_at`).

Nothing outlives the block, so a result can never be stale, and the block is local to the thread (a
:class:`contextvars.ContextVar`), so concurrent forecasts do not see each other's passes.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

import numpy as np

__all__ = ["shared_passes", "lookup", "remember"]

_Entry = tuple[object, str, tuple[np.ndarray, ...], Any]
_ACTIVE: ContextVar[list[_Entry] | None] = ContextVar("hybridtraj_shared_passes", default=None)


@contextmanager
def shared_passes() -> Iterator[None]:
    """Within the block, front-end passes over equal inputs are computed once (a nested block joins the
    enclosing one)."""
    if _ACTIVE.get() is not None:
        yield
        return
    token = _ACTIVE.set([])
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a is b or (a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b)))


def lookup(owner: object, kind: str, key: tuple[np.ndarray, ...]) -> Any:
    """The result ``owner`` remembered for ``kind`` on inputs equal to ``key``, or None (also outside a
    :func:`shared_passes` block)."""
    entries = _ACTIVE.get()
    if not entries:
        return None
    for o, k, ks, value in entries:
        if o is owner and k == kind and len(ks) == len(key) and all(_same(a, b) for a, b in zip(ks, key, strict=True)):
            return value
    return None


def remember(owner: object, kind: str, key: tuple[np.ndarray, ...], value: Any) -> None:
    """Keep ``value`` for later :func:`lookup` calls in the current block (nothing outside a block)."""
    entries = _ACTIVE.get()
    if entries is not None:
        entries.append((owner, kind, key, value))


def active() -> bool:
    """Whether a :func:`shared_passes` block is open."""
    return _ACTIVE.get() is not None
