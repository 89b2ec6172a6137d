"""Rauch-Tung-Striebel smoothing of a :class:`~hybridtraj.estimators.kalman.FilterResult`: the compiled
textbook recursion for constant-acceleration tracks, and for other orders the two backward recursions
solved by recursive doubling (vectorised over time)."""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from ._ca_kernels import ca_smooth
from .kalman import FilterResult
from .motion import transition_matrix

__all__ = ["rts_smooth"]


def _suffix_compose(A: FloatArray, bx: FloatArray, bP: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Compose the maps f_k(x) = A_k x + bx_k and g_k(X) = A_k X A_k^T + bP_k from each k to the end.

    Returns the composite maps G_k = f_k o f_{k+1} o ... o f_{M-1} (and likewise for g) as (A, bx, bP)
    arrays of the input shapes, by recursive doubling over the time axis (axis 1): log2(M) vectorised
    steps instead of M scalar ones. The two recursions share their matrices A, which are composed once.
    ``A`` is (B, M, n, n); ``bx`` is (B, M, 3, n) for means (one row per axis), ``bP`` (B, M, n, n).
    """
    A = A.copy()
    bx = bx.copy()
    bP = bP.copy()
    M = A.shape[1]
    span = 1
    while span < M:
        A1 = A[:, : M - span]  # the maps at k, and (below) those that follow each k by ``span``
        A1t = np.swapaxes(A1, -1, -2)
        nbx = bx[:, span:] @ A1t + bx[:, : M - span]  # row per axis: (A1 b)^T = b^T A1^T
        nbP = A1 @ bP[:, span:] @ A1t + bP[:, : M - span]
        A[:, : M - span] = A1 @ A[:, span:]
        bx[:, : M - span] = nbx
        bP[:, : M - span] = nbP
        span *= 2
    return A, bx, bP


def rts_smooth(result: FilterResult, compiled: bool = True) -> tuple[FloatArray, FloatArray]:
    """Rauch-Tung-Striebel smoother over a :class:`FilterResult`.

    Constant-acceleration results (n = 3) go through the compiled recursion
    (:func:`~hybridtraj.estimators._ca_kernels.ca_smooth`) unless ``compiled`` is False; otherwise:

    The gains C_k depend on the covariances alone, so they are computed for all steps at once. The
    two backward recursions are affine in the smoothed quantity,

        xs_k = C_k xs_{k+1} + (x_k - C_k x-_{k+1}),
        Ps_k = C_k Ps_{k+1} C_k^T + (P_k - C_k P-_{k+1} C_k^T),

    so they are solved by composing those maps with recursive doubling (vectorised over time) rather
    than by a Python loop: the same numbers, up to rounding, in log2(N) array operations.

    Parameters
    ----------
    result : FilterResult
        The forward filter's output for B tracks of N samples (:func:`~hybridtraj.estimators.kalman_filter`).
        The smoother does not bridge the steps its ``breaks`` mark (restarts and forced acceptances).
    compiled : bool
        Use the compiled recursion for constant-acceleration results (n = 3); False runs the NumPy
        recursive doubling, which gives the same numbers up to rounding.

    Returns
    -------
    x_smooth : (B, N, 3, n)
    P_smooth : (B, N, n, n)
    """
    xf, Pf, xp, Pp = result.x_filt, result.P_filt, result.x_pred, result.P_pred
    B, N, _, n = xf.shape
    if N == 1:
        return xf.copy(), Pf.copy()
    if n == 3 and compiled:
        xs, Ps = np.empty_like(xf), np.empty_like(Pf)
        ca_smooth(
            *(np.ascontiguousarray(a, dtype=np.float64) for a in (xf, Pf, xp, Pp, result.dt)),
            np.ascontiguousarray(result.breaks),
            xs,
            Ps,
        )
        return xs, Ps
    F = transition_matrix(result.dt[:, 1:], n)  # (B, N-1, n, n): step k -> k+1
    # C_k^T = (P-_{k+1})^-1 F_{k+1} P_k   (both covariances symmetric)
    FP = F @ Pf[:, :-1]
    try:
        Ct = np.linalg.solve(Pp[:, 1:], FP)
    except np.linalg.LinAlgError:  # a prior singular to working precision: no bridging there
        Ct = np.zeros_like(FP)
        for b, k in np.ndindex(*Ct.shape[:2]):
            try:
                Ct[b, k] = np.linalg.solve(Pp[b, k + 1], FP[b, k])
            except np.linalg.LinAlgError:
                pass
    Ct[result.breaks[:, 1:]] = 0.0  # never smooth across a restart or a forced acceptance
    C = np.swapaxes(Ct, -1, -2)
    bx = xf[:, :-1] - xp[:, 1:] @ Ct  # x_k - C_k x-_{k+1}, one row per axis
    bP = Pf[:, :-1] - C @ Pp[:, 1:] @ Ct
    GA, Gx, GP = _suffix_compose(C, bx, bP)
    GAt = np.swapaxes(GA, -1, -2)
    xs = np.empty_like(xf)
    xs[:, -1] = xf[:, -1]
    xs[:, :-1] = xf[:, -1, None] @ GAt + Gx
    Ps = np.empty_like(Pf)
    Ps[:, -1] = Pf[:, -1]
    Ps[:, :-1] = GA @ Pf[:, -1, None] @ GAt + GP
    Ps = 0.5 * (Ps + np.swapaxes(Ps, -1, -2))
    return xs, Ps
