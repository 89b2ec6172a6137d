"""A NumPy forward pass of the encoder-decoder GRU, independent of torch.

It reads the same parameter names as :class:`~hybridtraj.learned.network.TrajectoryRNN` (unidirectional
GRU cells) and computes, per layer and step, PyTorch's GRU equations

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h

so it serves as an independent check of the published checkpoints' forward pass, and as an inference
path that needs no torch.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .._validation import FloatArray

__all__ = ["gru_encoder_decoder"]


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
