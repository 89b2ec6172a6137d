"""A NumPy forward pass of the encoder-decoder GRU, independent of torch.

It reads the same parameter names as :class:`~hybridtraj.learned.network.TrajectoryRNN` (unidirectional
GRU cells) and computes, per layer and step, PyTorch's GRU equations

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h

so it serves as an independent check of the published checkpoints' forward pass
(:func:`gru_encoder_decoder`, float64), and as the inference path that needs no torch
(:class:`NumpyGRUNet`, float32 like the network, used by the learned forecaster). The inference path
prepares the weights once: the input projection of every step is one matrix product per layer, the
decoder's first layer (whose input is zero) needs none, both biases of the r and z gates are summed, and
the r and z columns are halved so that sigmoid(a) = 0.5 + 0.5 tanh(a / 2) costs one tanh (halving is
exact in binary floating point).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray

__all__ = ["gru_encoder_decoder", "NumpyGRUNet"]

F32 = NDArray[np.float32]

#: Entries (rows x inner size) of the left factor per matrix product in :class:`NumpyGRUNet`: OpenBLAS
#: keeps products this small on one thread, and on a shared two-core machine a threaded product of these
#: small matrices is several times slower (see ``single_thread`` in :mod:`~hybridtraj.learned.model`).
_BLOCK = 64 * 64


def _matmul(a: F32, w: F32) -> F32:
    """a (B, K) @ w (K, M), in blocks of rows of at most ``_BLOCK`` entries."""
    rows = max(1, _BLOCK // a.shape[1])
    if a.shape[0] <= rows:
        return a @ w
    out = np.empty((a.shape[0], w.shape[1]), dtype=np.float32)
    for i in range(0, a.shape[0], rows):
        np.matmul(a[i : i + rows], w, out=out[i : i + rows])
    return out


def _sigmoid(x: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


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
    """Outputs (B, horizon, 3) of the VECTOR encoder-decoder for inputs x (B, T, I), in float64."""
    w = {k: np.asarray(v, dtype=np.float64) for k, v in weights.items()}
    L = len([k for k in w if k.startswith("gru1.weight_hh_l")])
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

    def run(self, gi: F32, h: F32) -> tuple[F32, F32]:
        """Outputs (B, T, H) and the last state (B, H) from the input projections gi (B or 1, T, 3H)."""
        H = self.b_hn.shape[0]
        T = gi.shape[1]
        out = np.empty((h.shape[0], T, H), dtype=np.float32)
        w_h, b_hn = self.w_h, self.b_hn
        tanh = np.tanh
        for t in range(T):
            g = gi[:, t]
            gh = _matmul(h, w_h)
            rz = tanh(g[:, : 2 * H] + gh[:, : 2 * H])
            rz *= 0.5
            rz += 0.5  # sigmoid of the full pre-activation (the columns were halved)
            r, z = rz[:, :H], rz[:, H:]
            n = tanh(g[:, 2 * H :] + r * (gh[:, 2 * H :] + b_hn))
            h = n + z * (h - n)  # (1 - z) n + z h
            out[:, t] = h
        return out, h


class NumpyGRUNet:
    """The encoder-decoder GRU with its output heads in NumPy float32, for inference without torch.

    Parameters
    ----------
    weights : mapping of str to array
        The parameters of a unidirectional :class:`~hybridtraj.learned.network.TrajectoryRNN` with GRU
        cells, by their torch names (``net.state_dict()``, or a checkpoint's arrays).
    horizon : int
        Decoder steps.

    Calling it on inputs x (B, T, I) returns what the torch network returns: outputs (B, horizon, 3)
    and log-variances (B, horizon, 2) or None, float32 (equal to the torch forward pass to float32
    rounding).
    """

    def __init__(self, weights: Mapping[str, FloatArray], horizon: int) -> None:
        w = {k: np.asarray(v) for k, v in weights.items()}
        if any(k.endswith("_reverse") for k in w):
            raise ValueError("NumpyGRUNet handles unidirectional GRU networks; got a bidirectional one")
        L = len([k for k in w if k.startswith("gru1.weight_hh_l")])
        if L == 0 or "gru2.weight_hh_l0" not in w or w["gru1.weight_hh_l0"].shape[0] % 3:
            raise ValueError("NumpyGRUNet needs the weights of a GRU encoder-decoder (gru1.*, gru2.*, fc.*)")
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

    def __call__(self, x: F32) -> tuple[F32, F32 | None]:
        seq = np.asarray(x, dtype=np.float32)
        B = seq.shape[0]
        H = self.fc_w.shape[0]
        states = []
        for layer in self.encoder:
            seq, h = layer.run(self._project(seq, layer), np.zeros((B, H), dtype=np.float32))
            states.append(h)
        first = self.decoder[0]
        gi = np.broadcast_to(first.b_in, (1, self.horizon, first.b_in.shape[0]))  # zero input: bias only
        seq, _ = first.run(gi, states[0])
        for layer, h0 in zip(self.decoder[1:], states[1:], strict=True):
            seq, _ = layer.run(self._project(seq, layer), h0)
        flat = seq.reshape(-1, H)
        y = (_matmul(flat, self.fc_w) + self.fc_b).reshape(B, self.horizon, 3)
        if self.var_w is None or self.var_b is None:
            return y, None
        return y, (_matmul(flat, self.var_w) + self.var_b).reshape(B, self.horizon, -1)

    @staticmethod
    def _project(seq: F32, layer: _Layer) -> F32:
        """Input projections of every step at once, (B, T, 3H)."""
        B, T, _ = seq.shape
        return (_matmul(seq.reshape(B * T, -1), layer.w_in) + layer.b_in).reshape(B, T, -1)
