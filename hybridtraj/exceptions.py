"""Exceptions raised by hybridtraj.

Every class subclasses a built-in exception, so ``except ValueError`` keeps working for callers that
do not know this module.
"""

from __future__ import annotations

__all__ = ["ValidationError", "ModelNotAvailableError", "NotFittedError"]


class ValidationError(ValueError):
    """An argument has the wrong shape, dtype, ordering or value.

    The message names the argument, what was expected and what arrived.
    """


class ModelNotAvailableError(FileNotFoundError):
    """A requested model (for example a shipped checkpoint) does not exist."""


class NotFittedError(RuntimeError):
    """A method that needs fitted state was called before ``fit``."""
