"""Measurement models: what a tracker's sensor does to a true flight.

All functions take and return plain arrays and a seeded ``numpy.random.Generator``; none mutates its
input. Apply them in the order a sensor would: sample (drop, jitter), then add noise and outliers.
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray, check_int, check_positive, check_rng, check_share, check_times
from ..exceptions import ValidationError

__all__ = ["add_noise", "add_outliers", "drop_samples", "jitter_times"]


def add_noise(positions: FloatArray, noise_std: float, rng: np.random.Generator) -> FloatArray:
    """Independent Gaussian noise of ``noise_std`` metres on every coordinate."""
    check_positive("noise_std", noise_std, allow_zero=True)
    check_rng(rng)
    return positions + rng.normal(0.0, noise_std, size=np.shape(positions))


def add_outliers(positions: FloatArray, fraction: float, distance: float, rng: np.random.Generator) -> FloatArray:
    """Replace a share ``fraction`` of samples (along axis -2) by points ``distance`` m away in a random direction."""
    check_share("fraction", fraction, include_one=True, word="a probability")
    check_positive("distance", distance, allow_zero=True)
    check_rng(rng)
    p = np.array(positions, dtype=np.float64, copy=True)
    hit = rng.random(p.shape[:-1]) < fraction
    d = rng.normal(size=p.shape)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    p[hit] += distance * d[hit]
    return p


def drop_samples(n: int, fraction: float, rng: np.random.Generator, keep_ends: bool = True) -> np.ndarray:
    """Indices of the samples kept when each of ``n`` is dropped with probability ``fraction``."""
    n = check_int("n", n, 0)
    check_share("fraction", fraction, include_one=True, word="a probability")
    check_rng(rng)
    keep = rng.random(n) >= fraction
    if keep_ends and n:
        keep[0] = keep[-1] = True
    return np.flatnonzero(keep)


def jitter_times(times: FloatArray, jitter: float, rng: np.random.Generator) -> FloatArray:
    """Sample times moved by up to +-``jitter`` s (uniform), clipped to [t_0, t_last].

    ``jitter`` must be less than half the smallest spacing, so that the times stay strictly increasing.
    """
    check_positive("jitter", jitter, allow_zero=True)
    check_rng(rng)
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValidationError(f"times must be a 1-D array of at least one sample time (s); got shape {t.shape}")
    check_times("times", t)  # finite and strictly increasing, or the spacing below means nothing
    if t.size > 1:
        half = 0.5 * float(np.min(np.diff(t)))
        if jitter >= half:
            raise ValidationError(
                f"jitter must be less than half the smallest sample spacing ({half:.3g} s); got {jitter} s"
            )
    j = t + rng.uniform(-jitter, jitter, size=t.shape)
    return np.clip(j, t[0], t[-1])
