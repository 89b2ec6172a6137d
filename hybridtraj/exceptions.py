"""Exceptions raised by hybridtraj.

Every class subclasses a built-in exception, so ``except ValueError`` keeps working for callers that
do not know this module.
"""

from __future__ import annotations

__all__ = ["ValidationError", "ModelNotAvailableError", "NotFittedError", "TrainingDivergedError"]


class ValidationError(ValueError):
    """An argument has the wrong shape, dtype, ordering or value.

    The message names the argument, what was expected and what arrived.
    """


class ModelNotAvailableError(FileNotFoundError):
    """A requested model (for example a shipped checkpoint) does not exist."""


class NotFittedError(RuntimeError):
    """A method that needs fitted state was called before ``fit``."""


class TrainingDivergedError(RuntimeError):
    """Training ran but gave no usable model: no epoch reached a finite validation error.

    A failure of the work, not of its arguments (which passed their checks): the command line exits with
    status 1 for it, not 2.
    """
