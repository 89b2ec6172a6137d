"""A robust prior for the first sample of a history, so that an outlier among the first samples is
rejected by the innovation gate instead of becoming the initial state.

A Theil-Sen-like line through the first ``m`` samples, in 3-D: the velocity is the medoid of the
pairwise slope vectors (the one closest, in summed distance, to all the others) and the position at the
first time the medoid of z_i - v (t_i - t_0). Medoids of vectors turn with the frame, so the prior (and
with it the forecast) is rotation-equivariant, which per-axis medians are not. With m = 5 it tolerates
one outlier among them (two of five would break it; the gate then still has the rest of the history).
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from ._start_kernels import robust_start

__all__ = ["robust_initial_state"]

#: Prior standard deviations of the robust start: position (m), velocity (m/s), acceleration (m/s^2).
#: Wide enough for a vehicle accelerating hard over the first samples, narrow enough to gate a 2 m outlier.
START_STD = (0.5, 3.0, 15.0)
#: Samples of the line fit (one outlier among them is tolerated).
START_SAMPLES = 5
#: The squared START_STD of each order, the diagonal of the prior covariance less the position's noise.
_START_VAR = {n: np.array([s**2 for s in START_STD[:n]]) for n in (2, 3)}
#: Stands in for the ``observed`` mask when there is none (the kernel does not read it then).
_NO_MASK = np.zeros((0, 0), dtype=np.bool_)


def _medoid(x: FloatArray) -> FloatArray:
    """The member of each set x (B, K, 3) with the least summed distance to the others, (B, 3)."""
    diff = x[:, :, None] - x[:, None, :]
    d = np.sqrt(np.einsum("bija,bija->bij", diff, diff)).sum(axis=2)  # (B, K) summed distances
    return np.take_along_axis(x, np.argmin(d, axis=1)[:, None, None], axis=1)[:, 0]


def robust_initial_state(
    times: FloatArray,
    z: FloatArray,
    noise_std: FloatArray,
    order: int,
    observed: np.ndarray | None = None,
    m: int = START_SAMPLES,
    *,
    compiled: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Prior mean (B, 3, order) and covariance (B, order, order) at each history's first time.

    Float64 ``times`` (B, N), ``z`` (B, N, 3) and ``noise_std`` (B,), with a boolean ``observed`` (B, N) or
    none, go through the compiled kernel (:func:`~hybridtraj.estimators._start_kernels.robust_start`)
    unless ``compiled`` is False; anything else (and ``compiled=False``) through the NumPy reference,
    which gives the same numbers.
    """
    if compiled and _compilable(times, z, noise_std, order, observed, m):
        B = times.shape[0]
        mean = np.empty((B, 3, order))
        cov = np.empty((B, order, order))
        mask = _NO_MASK if observed is None else np.ascontiguousarray(observed)
        robust_start(
            np.ascontiguousarray(times),
            np.ascontiguousarray(z),
            np.ascontiguousarray(noise_std),
            mask,
            observed is not None,
            int(m),
            _START_VAR[order],
            mean,
            cov,
        )
        return mean, cov
    return _robust_initial_state_numpy(times, z, noise_std, order, observed, m)


def _compilable(
    times: FloatArray, z: FloatArray, noise_std: FloatArray, order: int, observed: np.ndarray | None, m: int
) -> bool:
    """Whether the arguments are of the kinds the kernel takes (the reference handles, or rejects, the rest)."""
    f64 = np.float64
    if not (isinstance(times, np.ndarray) and times.dtype == f64 and times.ndim == 2 and times.shape[1] >= 1):
        return False
    B, N = times.shape
    if not (isinstance(z, np.ndarray) and z.dtype == f64 and z.shape == (B, N, 3)):
        return False
    if not (isinstance(noise_std, np.ndarray) and noise_std.dtype == f64 and noise_std.shape == (B,)):
        return False
    if observed is not None and not (
        isinstance(observed, np.ndarray) and observed.dtype == np.bool_ and observed.shape == (B, N)
    ):
        return False
    integer = (int, np.integer)
    return isinstance(order, integer) and order in (2, 3) and isinstance(m, integer) and m >= 1


def _robust_initial_state_numpy(
    times: FloatArray,
    z: FloatArray,
    noise_std: FloatArray,
    order: int,
    observed: np.ndarray | None = None,
    m: int = START_SAMPLES,
) -> tuple[FloatArray, FloatArray]:
    """The NumPy reference of :func:`robust_initial_state`, vectorised over the batch."""
    B, N = times.shape
    if observed is not None:
        first = np.argsort(~observed, axis=1, kind="stable")[:, : min(m, N)]
        t = np.take_along_axis(times, first, axis=1)
        p = np.take_along_axis(z, first[..., None], axis=1)
    else:
        t, p = times[:, :m], z[:, :m]
    k = t.shape[1]
    i, j = np.triu_indices(k, 1)
    dt = (t[:, j] - t[:, i])[..., None]
    slopes = (p[:, j] - p[:, i]) / np.maximum(dt, 1e-12)  # (B, pairs, 3)
    v = _medoid(slopes) if k > 1 else np.zeros((B, 3))
    t0 = times[:, :1]
    p0 = _medoid(p - v[:, None] * (t - t0)[..., None])
    mean = np.zeros((B, 3, order))
    mean[..., 0] = p0
    mean[..., 1] = v
    cov = np.zeros((B, order, order))
    cov[:, 0, 0] = noise_std**2 + START_STD[0] ** 2
    for d in range(1, order):
        cov[:, d, d] = START_STD[d] ** 2
    return mean, cov
