"""The front end's choice of process density by maximum likelihood ("auto", :class:`~hybridtraj.estimators.frontend.
KalmanFrontEnd`): a bank of filters with densities one decade apart runs as one batch, and the density of maximum
innovation likelihood is found per history, at the vertex of a parabola through the best three in log q."""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from .kalman import kalman_loglik
from .motion import KinematicModel
from .robust import robust_initial_state

__all__ = ["BANK_LOG10", "bank_density", "parabola_vertex"]

#: log10 of the process densities of the "auto" bank, for each model order.
BANK_LOG10 = {3: np.arange(0.0, 5.0), 2: np.arange(-2.0, 3.0)}


def bank_density(
    times: FloatArray,
    positions: FloatArray,
    std: FloatArray,
    order: int,
    *,
    gate: float | None,
    min_outlier: float,
    max_gap: float,
    responsiveness: float,
) -> FloatArray:
    """The maximum-likelihood process density of each of B histories times ``responsiveness``.

    Parameters
    ----------
    times : (B, N) ndarray
        Strictly increasing times (s), already checked.
    positions : (B, N, 3) ndarray
        Measured positions (m).
    std : (B,) ndarray
        Measurement noise standard deviation per history (m).
    order : {3, 2}
        States per axis ("ca", "cv").
    gate, min_outlier, max_gap
        The front end's outlier gate (a chi-square threshold or None) and restart settings.
    responsiveness : float
        The factor applied to the maximum-likelihood density.

    Returns
    -------
    (B,) ndarray
        Densities: m^2/s^5 for order 3, m^2/s^3 for order 2.
    """
    B = times.shape[0]
    grid = BANK_LOG10[order]
    K = grid.shape[0]
    initial = None
    if gate is not None:  # the robust start does not depend on q: compute it once per history
        m0, c0 = robust_initial_state(times, positions, std, order, max_gap=max_gap)
        initial = (np.repeat(m0, K, axis=0), np.repeat(c0, K, axis=0))
    std_k = np.repeat(std, K)
    ll = kalman_loglik(  # the bank needs the likelihoods only
        np.repeat(times, K, axis=0),
        np.repeat(positions, K, axis=0),
        KinematicModel(order, 1.0),
        std_k * std_k,
        q_scale=np.tile(10.0**grid, B),
        gate=gate,
        min_outlier=min_outlier,
        max_gap=max_gap,
        initial=initial,
        robust_restarts=gate is not None,
    ).reshape(B, K)
    return 10.0 ** parabola_vertex(ll, grid) * responsiveness


def parabola_vertex(ll: FloatArray, grid: FloatArray) -> FloatArray:
    """log10 q of the maximum likelihood per row of ``ll`` (B, K), the log-likelihoods at the densities
    ``10 ** grid`` (K >= 3, step 1 in log10 q), within the grid's range."""
    K = grid.shape[0]
    best = np.clip(np.argmax(ll, axis=1), 1, K - 2)
    rows = np.arange(ll.shape[0])
    lm, l0, lp = ll[rows, best - 1], ll[rows, best], ll[rows, best + 1]
    curv = lm - 2.0 * l0 + lp
    # vertex of the parabola through the three log-likelihoods (grid step 1 in log10 q). Where the three
    # bend no maximum (the best at an edge of the bank, the curve convex there), the density is the inner
    # point next to that edge, not the edge: a pull away from the extremes that is not the likelihood's,
    # and by design. Taking the edge itself (measured 2026-12-24, 37 of the 12,084 windows of the recorded
    # flights, all at the low edge, mostly at 0.2 m of noise) made the shipped model's forecasts worse:
    # 0.934 -> 0.951 m at 0.2 m, 1.050x -> 1.056x on dropped samples; its training windows were cut this way.
    shift = np.where(curv < 0, 0.5 * (lm - lp) / np.where(curv < 0, curv, -1.0), 0.0)
    log_q = grid[best] + np.clip(shift, -1.0, 1.0)
    return np.clip(log_q, grid[0], grid[-1])
