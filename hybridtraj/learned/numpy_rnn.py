"""A NumPy forward pass of the encoder-decoder GRU, independent of torch.

It reads the same parameter names as :class:`~hybridtraj.learned.network.TrajectoryRNN` (unidirectional
GRU cells) and computes, per layer and step, PyTorch's GRU equations

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h

so it serves as an independent check of the published checkpoints' forward pass
(:func:`gru_encoder_decoder`, float64 NumPy), and as the inference path that needs no torch
(:class:`NumpyGRUNet`, float32 like the network, used by the learned forecaster): compiled kernels
(:mod:`hybridtraj._jit`) that run one window alone as matrix-vector products (``_forward``: the
streaming case) and more windows in blocks of :data:`TILE` run in lockstep, whose products go to the BLAS
as small matrix products (``_forward_tiled``: two to three times the throughput, as each step's weights
are read once per block instead of once per window); batches of ``PARALLEL_MIN_BATCH`` or more are split
over the cores. The two kernels agree to float32 rounding (their sums run in different orders), so a
window's outputs in a batch equal its outputs alone to about 1e-6, not bit for bit.

Both prepare the weights once: the decoder's first layer (whose input is zero) needs no input projection,
both biases of the r and z gates are summed, and the r and z columns are halved so that
sigmoid(a) = 0.5 + 0.5 tanh(a / 2) costs one tanh (halving is exact in binary floating point); tanh
itself is a rational approximation within 3.5e-7 (see ``_tanh32``). The outputs agree with torch's to
float32 rounding (about 1e-6; tested).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel_array, njit, run_rows
from .._validation import FloatArray

__all__ = ["gru_encoder_decoder", "NumpyGRUNet"]

F32 = NDArray[np.float32]

#: Batches from this size are split over the cores (:func:`~hybridtraj._jit.run_rows`).
PARALLEL_MIN_BATCH = 128


def _sigmoid(x: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _check_gru(w: Mapping[str, FloatArray], who: str) -> int:
    """The depth L of the GRU encoder-decoder whose parameters ``w`` are, after checking that every recurrent
    matrix of both RNNs is a GRU's, (3 H, H) of one width H (an LSTM's is (4 H, H)); ValueError otherwise."""
    L = len([k for k in w if k.startswith("gru1.weight_hh_l")])
    if L == 0 or "gru1.weight_hh_l0" not in w or "gru2.weight_hh_l0" not in w or "fc.weight" not in w:
        raise ValueError(f"{who} needs the weights of a GRU encoder-decoder (gru1.*, gru2.*, fc.*)")
    H = np.shape(w["gru1.weight_hh_l0"])[-1]
    for prefix in ("gru1", "gru2"):
        for layer in range(L):
            name = f"{prefix}.weight_hh_l{layer}"
            shape = np.shape(w[name]) if name in w else None
            if shape != (3 * H, H):
                raise ValueError(
                    f"weights: {who} handles GRU cells, whose {name} is (3 H, H) = ({3 * H}, {H}); got "
                    f"{'none' if shape is None else shape}" + (" (an LSTM's)" if shape == (4 * H, H) else "")
                )
    return L


def _gru_layer(
    x: FloatArray, h: FloatArray, w: Mapping[str, FloatArray], prefix: str, layer: int
) -> tuple[FloatArray, FloatArray]:
    """Run one GRU layer over x (B, T, I) from h (B, H); returns outputs (B, T, H) and the last state."""
    Wi, Wh = w[f"{prefix}.weight_ih_l{layer}"], w[f"{prefix}.weight_hh_l{layer}"]
    bi, bh = w[f"{prefix}.bias_ih_l{layer}"], w[f"{prefix}.bias_hh_l{layer}"]
    H = Wh.shape[1]
    gi_all = x @ Wi.T + bi  # (B, T, 3H): input projections of every step at once
    out = np.empty(x.shape[:2] + (H,))
    for t in range(x.shape[1]):
        gi = gi_all[:, t]
        gh = h @ Wh.T + bh
        r = _sigmoid(gi[:, :H] + gh[:, :H])
        z = _sigmoid(gi[:, H : 2 * H] + gh[:, H : 2 * H])
        n = np.tanh(gi[:, 2 * H :] + r * gh[:, 2 * H :])
        h = (1.0 - z) * n + z * h
        out[:, t] = h
    return out, h


def gru_encoder_decoder(weights: Mapping[str, FloatArray], x: FloatArray, horizon: int = 10) -> FloatArray:
    """Outputs (B, horizon, 3) of the VECTOR encoder-decoder for inputs x (B, T, I), in float64.

    The reference GRU recurrence, step by step (the linear head ``fc`` only, no log-variance head).

    Parameters
    ----------
    weights : mapping of str to array
        The parameters of a unidirectional GRU :class:`~hybridtraj.learned.network.TrajectoryRNN` by their
        torch names (``gru1.*``, ``gru2.*``, ``fc.*``).
    x : (B, T, I) array_like
        Normalised input features, T history steps of I features.
    horizon : int
        Decoder steps.
    """
    w = {k: np.asarray(v, dtype=np.float64) for k, v in weights.items()}
    if any(k.endswith("_reverse") for k in w):
        raise ValueError("gru_encoder_decoder handles unidirectional GRU networks; got a bidirectional one")
    L = _check_gru(w, "gru_encoder_decoder")
    H = w["gru1.weight_hh_l0"].shape[1]
    B = x.shape[0]
    seq = np.asarray(x, dtype=np.float64)
    states = []
    for layer in range(L):
        seq, h = _gru_layer(seq, np.zeros((B, H)), w, "gru1", layer)
        states.append(h)
    seq = np.zeros((B, horizon, H))
    for layer in range(L):
        seq, _ = _gru_layer(seq, states[layer], w, "gru2", layer)
    return seq @ w["fc.weight"].T + w["fc.bias"]


@dataclass(frozen=True)
class _Layer:
    """One GRU layer, prepared: input weights (I, 3H) and recurrent weights (H, 3H) with the r and z
    columns halved, the input bias with the r and z recurrent biases folded in (halved too), and the
    recurrent bias of the n gate, which sits inside r * (W_hn h + b_hn)."""

    w_in: F32
    w_h: F32
    b_in: F32
    b_hn: F32

    @classmethod
    def from_weights(cls, w: Mapping[str, FloatArray], prefix: str, layer: int) -> _Layer:
        Wi = np.asarray(w[f"{prefix}.weight_ih_l{layer}"], dtype=np.float64)
        Wh = np.asarray(w[f"{prefix}.weight_hh_l{layer}"], dtype=np.float64)
        bi = np.asarray(w[f"{prefix}.bias_ih_l{layer}"], dtype=np.float64)
        bh = np.asarray(w[f"{prefix}.bias_hh_l{layer}"], dtype=np.float64)
        H = Wh.shape[1]
        half = np.ones(3 * H)
        half[: 2 * H] = 0.5
        b_in = bi.copy()
        b_in[: 2 * H] += bh[: 2 * H]
        f32 = np.float32
        return cls(
            np.ascontiguousarray((Wi * half[:, None]).T, dtype=f32),
            np.ascontiguousarray((Wh * half[:, None]).T, dtype=f32),
            (b_in * half).astype(f32),
            bh[2 * H :].astype(f32),
        )


class NumpyGRUNet:
    """The encoder-decoder GRU with its output heads in NumPy float32, for inference without torch.

    Parameters
    ----------
    weights : mapping of str to array
        The parameters of a unidirectional :class:`~hybridtraj.learned.network.TrajectoryRNN` with GRU
        cells and no start-offset head, by their torch names (``net.state_dict()``, or a checkpoint's
        arrays); others raise ValueError (an LSTM's, a bidirectional encoder's, an ``offset_head``).
    horizon : int
        Decoder steps.

    Calling it on inputs x (B, T, I) returns what the torch network returns: outputs (B, horizon, 3)
    and log-variances (B, horizon, 2) or None, float32 (equal to the torch forward pass to float32
    rounding).
    """

    def __init__(self, weights: Mapping[str, NDArray[np.floating]], horizon: int) -> None:
        w = {k: np.asarray(v) for k, v in weights.items()}
        if any(k.endswith("_reverse") for k in w):
            raise ValueError("NumpyGRUNet handles unidirectional GRU networks; got a bidirectional one")
        if "offset_head.weight" in w:  # its outputs are those of net.forward, which the offset is not part of
            raise ValueError(
                "weights: NumpyGRUNet runs networks without a start-offset head; got offset_head.* (its correction "
                "would be dropped: run the torch module, LearnedForecaster(engine='torch'))"
            )
        L = _check_gru(w, "NumpyGRUNet")
        self.horizon = int(horizon)
        self.encoder = [_Layer.from_weights(w, "gru1", layer) for layer in range(L)]
        self.decoder = [_Layer.from_weights(w, "gru2", layer) for layer in range(L)]
        f32 = np.float32
        self.fc_w = np.ascontiguousarray(np.asarray(w["fc.weight"], dtype=np.float64).T, dtype=f32)
        self.fc_b = np.asarray(w["fc.bias"], dtype=f32)
        if "var_head.weight" in w:
            self.var_w: F32 | None = np.ascontiguousarray(np.asarray(w["var_head.weight"], dtype=np.float64).T, f32)
            self.var_b: F32 | None = np.asarray(w["var_head.bias"], dtype=f32)
        else:
            self.var_w = self.var_b = None
        H, V = self.fc_w.shape[0], 0 if self.var_w is None else self.var_w.shape[1]

        def stack(layers: list[_Layer], name: str, skip: int = 0) -> F32:
            parts = [getattr(layer, name) for layer in layers[skip:]]
            if not parts:
                return np.zeros((0, H, 3 * H), dtype=f32)
            return np.ascontiguousarray(np.stack(parts), dtype=f32)

        # the prepared weights as the compiled kernel (_forward) takes them
        self._packed = tuple(  # one compilation whatever the weights' origin (_jit.kernel_array)
            kernel_array(a, np.float32)
            for a in (
                self.encoder[0].w_in,
                stack(self.encoder, "w_in", 1),
                stack(self.encoder, "w_h"),
                stack(self.encoder, "b_in"),
                stack(self.encoder, "b_hn"),
                stack(self.decoder, "w_in", 1),
                stack(self.decoder, "w_h"),
                stack(self.decoder, "b_in"),
                stack(self.decoder, "b_hn"),
                self.fc_w,
                self.fc_b,
                np.zeros((H, 0), dtype=f32) if self.var_w is None else self.var_w,
                np.zeros(0, dtype=f32) if self.var_b is None else self.var_b,
            )
        )
        self._V = V

    def __call__(self, x: F32) -> tuple[F32, F32 | None]:
        seq = kernel_array(x, np.float32)
        if seq.ndim != 3 or seq.shape[2] != self._packed[0].shape[0]:
            raise ValueError(
                f"x must be (B, T, {self._packed[0].shape[0]}) inputs of this network; got shape {seq.shape}"
            )
        B = seq.shape[0]
        y = np.empty((B, self.horizon, 3), dtype=np.float32)
        lv = np.empty((B, self.horizon, self._V), dtype=np.float32)
        packed = self._packed

        kernel = _forward if B == 1 else _forward_tiled

        def work(lo: int, hi: int) -> None:
            kernel(seq[lo:hi], *packed, y[lo:hi], lv[lo:hi])

        run_rows(work, B, PARALLEL_MIN_BATCH // 2, chunk=CHUNK)
        return y, (lv if self._V else None)


# ------------------------------------------------------------------ compiled forward pass
_f32 = np.float32
_HALF = _f32(0.5)
#: Eigen's rational approximation of tanh on float32 (odd numerator of degree 13, even denominator of
#: degree 6, inputs clamped to +-7.9053...): within 3.5e-7 of tanh everywhere, and written as plain
#: arithmetic so that the compiler vectorises it, where a call to the C library's tanhf would not be.
_TANH_CLAMP = _f32(7.90531110763549805)
_TA = (
    _f32(4.89352455891786e-03),
    _f32(6.37261928875436e-04),
    _f32(1.48572235717979e-05),
    _f32(5.12229709037114e-08),
    _f32(-8.60467152213735e-11),
    _f32(2.00018790482477e-13),
    _f32(-2.76076847742355e-16),
)
_TB = (_f32(4.89352518554385e-03), _f32(2.26843463243900e-03), _f32(1.18534705686654e-04), _f32(1.19825839466702e-06))
_TA1, _TA3, _TA5, _TA7, _TA9, _TA11, _TA13 = _TA
_TB0, _TB2, _TB4, _TB6 = _TB


@njit(fastmath={"contract"}, error_model="numpy")
def _tanh32(x):
    x = min(max(x, -_TANH_CLAMP), _TANH_CLAMP)
    x2 = x * x
    p = x2 * _TA13 + _TA11
    p = x2 * p + _TA9
    p = x2 * p + _TA7
    p = x2 * p + _TA5
    p = x2 * p + _TA3
    p = x2 * p + _TA1
    q = x2 * _TB6 + _TB4
    q = x2 * q + _TB2
    q = x2 * q + _TB0
    return x * p / q


@njit(fastmath={"contract"}, error_model="numpy")
def _accumulate(v, w, out):
    """out += v @ w, eight rows of w per pass over out (fewer loads and stores of out)."""
    n, G = w.shape
    i = 0
    while i + 8 <= n:
        v0, v1, v2, v3, v4, v5, v6, v7 = v[i], v[i + 1], v[i + 2], v[i + 3], v[i + 4], v[i + 5], v[i + 6], v[i + 7]
        for j in range(G):
            out[j] += (v0 * w[i, j] + v1 * w[i + 1, j] + v2 * w[i + 2, j] + v3 * w[i + 3, j]) + (
                v4 * w[i + 4, j] + v5 * w[i + 5, j] + v6 * w[i + 6, j] + v7 * w[i + 7, j]
            )
        i += 8
    while i < n:
        vi = v[i]
        for j in range(G):
            out[j] += vi * w[i, j]
        i += 1


@njit(fastmath={"contract"}, error_model="numpy")
def _project(seq, w_in, b_in, gi):
    """gi[t] = seq[t] @ w_in + b_in for every step t."""
    T, I = seq.shape
    G = b_in.shape[0]
    for t in range(T):
        for j in range(G):
            gi[t, j] = b_in[j]
    for t in range(T):
        _accumulate(seq[t], w_in, gi[t])


@njit(fastmath={"contract"}, error_model="numpy")
def _recur(gi, h, w_h, b_hn, gh, out):
    """One prepared layer (see :class:`_Layer`) over the input projections gi (T, 3H) from the state h
    (H,), updated in place; writes the outputs (T, H)."""
    T = gi.shape[0]
    H = h.shape[0]
    for t in range(T):
        for j in range(3 * H):
            gh[j] = _f32(0.0)
        _accumulate(h, w_h, gh)
        for j in range(H):
            r = _HALF + _HALF * _tanh32(gi[t, j] + gh[j])
            z = _HALF + _HALF * _tanh32(gi[t, H + j] + gh[H + j])
            n = _tanh32(gi[t, 2 * H + j] + r * (gh[2 * H + j] + b_hn[j]))
            h[j] = n + z * (h[j] - n)
            out[t, j] = h[j]


@njit(fastmath={"contract"}, error_model="numpy")
def _head(seq, w, b, out):
    for k in range(seq.shape[0]):
        for c in range(b.shape[0]):
            out[k, c] = b[c]
        for i in range(seq.shape[1]):
            s = seq[k, i]
            for c in range(b.shape[0]):
                out[k, c] += s * w[i, c]


@njit(fastmath={"contract"}, error_model="numpy")
def _forward(x, e_w0, e_wi, e_wh, e_bi, e_bhn, d_wi, d_wh, d_bi, d_bhn, fc_w, fc_b, var_w, var_b, y, lv):
    """The encoder-decoder over windows x (B, T, I), one window at a time; writes y (B, K, 3) and, when
    ``var_w`` has columns, lv (B, K, V). Layer l >= 1 reads its input weights from ``e_wi[l - 1]``
    (``d_wi[l - 1]`` in the decoder), whose first layer has a zero input: its projections are the bias."""
    B, T, _ = x.shape
    L, H, G = e_wh.shape
    K = y.shape[1]
    states = np.zeros((L, H), dtype=np.float32)
    seq_e = np.empty((T, H), dtype=np.float32)
    gi_e = np.empty((T, G), dtype=np.float32)
    seq_d = np.empty((K, H), dtype=np.float32)
    gi_d = np.empty((K, G), dtype=np.float32)
    gh = np.empty(G, dtype=np.float32)
    for b in range(B):
        states[:] = _f32(0.0)
        _project(x[b], e_w0, e_bi[0], gi_e)
        _recur(gi_e, states[0], e_wh[0], e_bhn[0], gh, seq_e)
        for layer in range(1, L):
            _project(seq_e, e_wi[layer - 1], e_bi[layer], gi_e)
            _recur(gi_e, states[layer], e_wh[layer], e_bhn[layer], gh, seq_e)
        for k in range(K):
            for j in range(G):
                gi_d[k, j] = d_bi[0, j]
        _recur(gi_d, states[0], d_wh[0], d_bhn[0], gh, seq_d)
        for layer in range(1, L):
            _project(seq_d, d_wi[layer - 1], d_bi[layer], gi_d)
            _recur(gi_d, states[layer], d_wh[layer], d_bhn[layer], gh, seq_d)
        _head(seq_d, fc_w, fc_b, y[b])
        if var_w.shape[1] > 0:
            _head(seq_d, var_w, var_b, lv[b])


# ------------------------------------------------------------------ the batched forward pass
#: Windows run in lockstep by :func:`_forward_tiled`: each step's recurrent products are then one matrix
#: product of a (TILE, H) state block, which the BLAS (numba's ``np.dot``) runs at matrix-product speed,
#: where one window at a time is a matrix-vector product bound by loading the weights. 16 keeps the
#: products of a 64-unit network under OpenBLAS's threshold for threading (M N K < 262,144), so two
#: threads of :func:`~hybridtraj._jit.run_rows` do not contend for BLAS threads.
TILE = 16
#: Rows per slice a thread takes at a time (:func:`~hybridtraj._jit.run_rows`): a multiple of TILE, so
#: that the blocks, and so the numbers, are the same on any number of cores.
CHUNK = 4 * TILE


@njit(fastmath={"contract"}, error_model="numpy")
def _tile_gates(gi, b_in, gh, b_hn, h):
    """One step of a prepared layer for a block of windows: input products gi (nb, 3H) (their bias b_in
    not yet added), recurrent products gh = h @ w_h (nb, 3H); the states h (nb, H) updated in place."""
    nb, H = h.shape
    for b in range(nb):
        for j in range(H):
            r = _HALF + _HALF * _tanh32((gi[b, j] + b_in[j]) + gh[b, j])
            z = _HALF + _HALF * _tanh32((gi[b, H + j] + b_in[H + j]) + gh[b, H + j])
            n = _tanh32((gi[b, 2 * H + j] + b_in[2 * H + j]) + r * (gh[b, 2 * H + j] + b_hn[j]))
            h[b, j] = n + z * (h[b, j] - n)


@njit(fastmath={"contract"}, error_model="numpy")
def _tile_layer(inp, w_in, b_in, h, w_h, b_hn, out, zero_input):
    """A prepared layer over the steps of a block: inputs inp (T, nb, I) step-major (ignored when
    ``zero_input``), states h (nb, H) updated in place; writes the outputs out (T, nb, H), which may be inp
    itself (each step's input is read before its output is written)."""
    T = out.shape[0]
    nb, H = h.shape
    gi = np.zeros((nb, 3 * H), dtype=np.float32)
    gh = np.empty((nb, 3 * H), dtype=np.float32)
    for t in range(T):
        if not zero_input:
            np.dot(inp[t], w_in, gi)
        np.dot(h, w_h, gh)
        _tile_gates(gi, b_in, gh, b_hn, h)
        for b in range(nb):  # element by element: an array assigned to a slice costs seconds of compilation
            for j in range(H):
                out[t, b, j] = h[b, j]


@njit(fastmath={"contract"}, error_model="numpy")
def _tile_head(seq, w, b, out):
    """out[i, k] = seq[k, i] @ w + b for the decoder's outputs seq (K, nb, H) of a block."""
    K, nb, _ = seq.shape
    C = b.shape[0]
    o = np.empty((nb, C), dtype=np.float32)
    for k in range(K):
        np.dot(seq[k], w, o)
        for i in range(nb):
            for c in range(C):
                out[i, k, c] = o[i, c] + b[c]


@njit(fastmath={"contract"}, error_model="numpy")
def _forward_tiled(x, e_w0, e_wi, e_wh, e_bi, e_bhn, d_wi, d_wh, d_bi, d_bhn, fc_w, fc_b, var_w, var_b, y, lv):
    """:func:`_forward` for windows in blocks of :data:`TILE` run in lockstep (the same outputs to float32
    rounding: the products are summed in the BLAS's order)."""
    B, T, F = x.shape
    L, H, G = e_wh.shape
    K = y.shape[1]
    V = var_w.shape[1]
    for b0 in range(0, B, TILE):
        nb = min(TILE, B - b0)
        xin = np.empty((T, nb, F), dtype=np.float32)
        for b in range(nb):
            for t in range(T):
                for f in range(F):
                    xin[t, b, f] = x[b0 + b, t, f]
        states = np.zeros((L, nb, H), dtype=np.float32)
        seq_e = np.empty((T, nb, H), dtype=np.float32)
        _tile_layer(xin, e_w0, e_bi[0], states[0], e_wh[0], e_bhn[0], seq_e, False)
        for layer in range(1, L):
            _tile_layer(seq_e, e_wi[layer - 1], e_bi[layer], states[layer], e_wh[layer], e_bhn[layer], seq_e, False)
        seq_d = np.empty((K, nb, H), dtype=np.float32)
        _tile_layer(seq_d, d_wi[0] if L > 1 else e_wh[0], d_bi[0], states[0], d_wh[0], d_bhn[0], seq_d, True)
        for layer in range(1, L):
            _tile_layer(seq_d, d_wi[layer - 1], d_bi[layer], states[layer], d_wh[layer], d_bhn[layer], seq_d, False)
        _tile_head(seq_d, fc_w, fc_b, y[b0 : b0 + nb])
        if V > 0:
            _tile_head(seq_d, var_w, var_b, lv[b0 : b0 + nb])
