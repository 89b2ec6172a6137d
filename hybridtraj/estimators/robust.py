"""A robust prior for the first sample of a history, so that an outlier among the first samples is
rejected by the innovation gate instead of becoming the initial state.

A Theil-Sen-like line through the first ``m`` samples, in 3-D: the velocity is the medoid of the
pairwise slope vectors (the one closest, in summed distance, to all the others) and the position at the
first time the medoid of z_i - v (t_i - t_0). Medoids of vectors turn with the frame, so the prior (and
with it the forecast) is rotation-equivariant, which per-axis medians are not. With m = 5 it tolerates
one outlier among them (two of five would break it; the gate then still has the rest of the history).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel_array
from .._validation import FloatArray
from ._start_kernels import SUPPORT_GATE, robust_start

__all__ = ["robust_initial_state"]

#: Prior standard deviations of the robust start: position (m), velocity (m/s), acceleration (m/s^2).
#: Wide enough for a vehicle accelerating hard over the first samples, narrow enough to gate a 2 m outlier.
START_STD = (0.5, 3.0, 15.0)
#: Samples of the line fit (one outlier among them is tolerated).
START_SAMPLES = 5
#: The line's own error adds to START_STD: this factor times the noise variance times the least-squares
#: line's inverse normal matrix (the medoid is a less efficient estimator than least squares, the noise
#: level comes from few samples, and the filter then uses the same samples again).
START_SLOPE_INFLATION = 4.0
#: Velocity deviation (m/s) of a start without a slope: from one sample, or where the line's slope would be
#: less sure than this (samples too close in time for their noise); the velocity starts at zero then, as
#: without the gate (``kalman.DEFAULT_INIT_STD``).
START_NO_SLOPE_STD = 15.0
_NO_SLOPE_VAR = START_NO_SLOPE_STD**2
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
    max_gap: float = math.inf,
    compiled: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Prior mean (B, 3, order) and covariance (B, order, order) at each history's first time.

    The line is fitted to the first ``m`` observed samples before the first step longer than ``max_gap``
    (where the filter restarts). Its covariance is START_STD's plus the line's own error (see
    :data:`START_SLOPE_INFLATION`), so that samples close in time for their noise do not claim a velocity
    they cannot tell; where the slope would be less sure than :data:`START_NO_SLOPE_STD` (and from a single
    sample) the velocity starts at zero with that deviation.

    Float64 ``times`` (B, N), ``z`` (B, N, 3) and ``noise_std`` (B,), with a boolean ``observed`` (B, N) or
    none, go through the compiled kernel (:func:`~hybridtraj.estimators._start_kernels.robust_start`)
    unless ``compiled`` is False; anything else (and ``compiled=False``) through the NumPy reference,
    which gives the same numbers.
    """
    if compiled and _compilable(times, z, noise_std, order, observed, m):
        B = times.shape[0]
        mean = np.empty((B, 3, order))
        cov = np.empty((B, order, order))
        mask = _NO_MASK if observed is None else observed
        robust_start(  # one compilation (_jit.kernel_array)
            kernel_array(times),
            kernel_array(z),
            kernel_array(noise_std),
            kernel_array(mask),
            observed is not None,
            int(m),
            _START_VAR[order],
            START_SLOPE_INFLATION,
            _NO_SLOPE_VAR,
            float(max_gap),
            mean,
            cov,
        )
        return mean, cov
    return _robust_initial_state_numpy(times, z, noise_std, order, observed, m, max_gap)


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
    max_gap: float = math.inf,
) -> tuple[FloatArray, FloatArray]:
    """The NumPy reference of :func:`robust_initial_state`, vectorised over the histories that fit equally
    many samples."""
    B, N = times.shape
    noise_std = np.broadcast_to(np.asarray(noise_std, dtype=np.float64).reshape(-1), (B,))
    obs = np.ones((B, N), dtype=bool) if observed is None else np.asarray(observed, dtype=bool)
    first = np.argsort(~obs, axis=1, kind="stable")[:, : min(m, N)]
    t = np.take_along_axis(times, first, axis=1)
    p = np.take_along_axis(z, first[..., None], axis=1)
    # a step longer than max_gap between fitted observed samples is the filter's first restart: the fit
    # ends before it
    o = np.take_along_axis(obs, first, axis=1)
    step = (np.diff(t, axis=1) > max_gap) & o[:, 1:]
    # only observed samples are fitted (an unobserved row's z is a placeholder): fewer where fewer are
    # observed, and the first row where none is (a filter's first sample must be observed)
    counts = np.maximum(np.sum(o, axis=1), 1)
    if step.shape[1]:
        counts = np.where(step.any(axis=1), np.minimum(1 + np.argmax(step, axis=1), counts), counts)
    mean = np.zeros((B, 3, order))
    cov = np.zeros((B, order, order))
    for k in np.unique(counts):
        rows = np.flatnonzero(counts == k)
        mean[rows], cov[rows] = _line_start(times[rows, :1], t[rows, :k], p[rows, :k], noise_std[rows], order)
    return mean, cov


def _line_start(
    t0: FloatArray, t: FloatArray, p: FloatArray, noise_std: FloatArray, order: int
) -> tuple[FloatArray, FloatArray]:
    """The start of histories whose first time is ``t0`` (B, 1) from samples ``t`` (B, k), ``p`` (B, k, 3)."""
    B, k = t.shape
    h = t - t0
    s0, s1, s2 = np.zeros(B), np.zeros(B), np.zeros(B)
    for s in range(k):  # in the kernel's order
        s0 = s0 + 1.0
        s1 = s1 + h[:, s]
        s2 = s2 + h[:, s] * h[:, s]
    det = s0 * s2 - s1 * s1
    w = START_SLOPE_INFLATION * noise_std * noise_std
    with np.errstate(divide="ignore", invalid="ignore"):
        vv = np.where(det > 0.0, w * s0 / det, np.inf)
    use = (vv <= _NO_SLOPE_VAR) if k > 1 else np.zeros(B, dtype=bool)
    v = np.zeros((B, 3))
    if k > 1 and use.any():
        i, j = np.triu_indices(k, 1)
        dt = (t[:, j] - t[:, i])[..., None]
        slopes = (p[:, j] - p[:, i]) / np.maximum(dt, 1e-12)  # (B, pairs, 3)
        v = np.where(use[:, None], _medoid(slopes), 0.0)
        if k > 2:  # the line must agree with most of its own samples (the kernel's SUPPORT_GATE)
            pl = _medoid(p - v[:, None] * h[..., None])
            with np.errstate(divide="ignore", invalid="ignore"):
                c00 = noise_std * noise_std + _START_VAR[order][0] + w * s2 / det
                c01 = -(w * s1 / det)
                c11 = _START_VAR[order][1] + vv
            e = p - (pl[:, None] + v[:, None] * h[..., None])
            var = c00[:, None] + 2.0 * h * c01[:, None] + h * h * c11[:, None] + (noise_std * noise_std)[:, None]
            inside = np.sum(np.sum(e * e, axis=-1) <= SUPPORT_GATE * var, axis=1)
            use = use & (2 * inside > k)
            v = np.where(use[:, None], v, 0.0)
    p0 = _medoid(p - v[:, None] * h[..., None])
    mean = np.zeros((B, 3, order))
    mean[..., 0] = p0
    mean[..., 1] = v
    cov = np.zeros((B, order, order))
    with np.errstate(divide="ignore", invalid="ignore"):
        cov[:, 0, 0] = np.where(
            use, noise_std * noise_std + _START_VAR[order][0] + w * s2 / det,
            noise_std * noise_std + _START_VAR[order][0] + _NO_SLOPE_VAR * (s2 / s0),
        )  # fmt: skip
        cov[:, 0, 1] = cov[:, 1, 0] = np.where(use, -(w * s1 / det), 0.0)
        cov[:, 1, 1] = np.where(use, _START_VAR[order][1] + vv, _START_VAR[order][1] + _NO_SLOPE_VAR)
    for d in range(2, order):
        cov[:, d, d] = _START_VAR[order][d]
    return mean, cov
