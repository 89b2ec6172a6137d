"""Input normalisation of a learned model, stored with it: ``max`` (one scale) or ``white`` (the inverse
Cholesky factor of the feature covariance), as in the VECTOR paper. Nothing here imports torch at import time
(:meth:`Normalizer.apply` imports it when called)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validation import FloatArray
from ..exceptions import ValidationError

if TYPE_CHECKING:
    import torch

__all__ = ["Normalizer"]


@dataclass(frozen=True)
class Normalizer:
    """Input normalisation: ``max`` divides by one scale, ``white`` maps x to (x - mean) @ W.T with
    W the inverse of the Cholesky factor of the feature covariance (as in the VECTOR paper).

    Parameters
    ----------
    mode : {"max", "white"}
        How features are normalised (not checked here: a checkpoint's is checked when it loads or saves).
    mean : (F,) ndarray
        Feature mean, subtracted by "white" (zeros for "max").
    matrix : (F, F) ndarray
        Whitening matrix W of "white" (the identity for "max").
    scale : float
        Divisor of "max": the largest absolute feature value, as :meth:`fit` finds it (1.0 for "white").
    """

    mode: str
    mean: FloatArray = field(default_factory=lambda: np.zeros(1))
    matrix: FloatArray = field(default_factory=lambda: np.eye(1))
    scale: float = 1.0

    @classmethod
    def fit(cls, x: FloatArray, mode: str) -> Normalizer:
        """Statistics of features x (..., F).

        Parameters
        ----------
        x : (..., F) ndarray
            Features, any leading shape (windows, steps).
        mode : {"max", "white"}
            "max": the largest absolute value (1.0 if all are zero); "white": the mean and the inverse
            Cholesky factor of the covariance (plus 1e-9 on its diagonal).
        """
        if mode not in ("max", "white"):
            raise ValidationError(f"mode must be 'max' or 'white'; got {mode!r}")
        flat = x.reshape(-1, x.shape[-1]).astype(np.float64)
        if mode == "max":
            return cls("max", np.zeros(flat.shape[1]), np.eye(flat.shape[1]), float(np.max(np.abs(flat))) or 1.0)
        mean = flat.mean(axis=0)
        cov = np.cov(flat, rowvar=False) + 1e-9 * np.eye(flat.shape[1])
        W = np.linalg.inv(np.linalg.cholesky(cov))
        return cls("white", mean, W, 1.0)

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised features, a tensor of the dtype of x (..., F). Imports torch.

        Parameters
        ----------
        x : torch.Tensor (..., F)
            Features.
        """
        import torch

        if self.mode == "max":
            return x / self.scale
        m = torch.as_tensor(self.mean, dtype=x.dtype)
        W = torch.as_tensor(self.matrix, dtype=x.dtype)
        return (x - m) @ W.T

    def to_dict(self) -> dict[str, object]:
        """The normaliser as JSON-ready values: mode, mean and matrix as nested lists, scale."""
        return {
            "mode": self.mode,
            "mean": np.asarray(self.mean).tolist(),
            "matrix": np.asarray(self.matrix).tolist(),
            "scale": self.scale,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Normalizer:
        """The normaliser that :meth:`to_dict` described.

        Parameters
        ----------
        d : mapping
            Its keys "mode", "mean", "matrix" and "scale", as :meth:`to_dict` writes them.
        """
        return cls(
            str(d["mode"]), np.asarray(d["mean"], dtype=float), np.asarray(d["matrix"], dtype=float), float(d["scale"])
        )
