"""Importer for the published VECTOR checkpoints (Nacar et al.), as ordinary forecasters.

A checkpoint is a PyTorch ``state_dict`` (``gru1.*`` encoder, ``gru2.*`` decoder, ``fc.*`` head) read
with ``torch.load(weights_only=True)`` (no arbitrary pickle runs), plus a ``{pos,vel}_stats.npz`` with
``input_mean``, ``L_matrix`` (already the whitening matrix) and ``max_velocity`` / ``max_length``.

Two ways to run a velocity model:

- ``frontend=None``, the authors' way: the 2 s history on the 0.1 s grid (linearly resampled if the
  samples are not on it), velocities as finite differences with the last one repeated, the model's 10
  velocities integrated by Euler steps from the last measured position;
- with a :class:`~hybridtraj.estimators.KalmanFrontEnd`: the smoothed velocities of the front end as
  inputs, integration from the filtered last position.

Position models (``pos_*``) take the 21 absolute positions and predict the 10 future positions.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import torch

from .._validation import FloatArray
from ..estimators import KalmanFrontEnd
from ..exceptions import ModelNotAvailableError, ValidationError
from ..types import Forecast
from .checkpoint import CheckpointError, read_npz
from .features import HISTORY_STEPS, STEP, window_features
from .model import single_thread
from .network import TrajectoryRNN

__all__ = ["VectorCheckpoint", "load_vector", "VectorForecaster"]

_NAME = re.compile(r"(?P<kind>pos|vel)_(?P<norm>max|white)_(?P<h>\d+)x(?P<l>\d+)\.pth$")


class VectorCheckpoint:
    """A published model: its network, kind ("pos" or "vel"), normalisation and statistics.

    Parameters
    ----------
    net : TrajectoryRNN
        The network, with the published weights (3 input features, 10 output steps).
    kind : {"pos", "vel"}
        A position model (21 positions in, 10 positions out, m) or a velocity model (velocities, m/s).
    norm : {"max", "white"}
        Its normalisation: division by ``max_velocity`` (or ``max_length``), or whitening by ``input_mean``
        and ``L_matrix``; outputs are mapped back by the same statistics.
    stats : dict of str to ndarray
        The statistics file's arrays: ``input_mean`` (3,) and ``L_matrix`` (3, 3) for "white",
        ``max_velocity`` (vel) or ``max_length`` (pos) for "max".
    name : str
        The checkpoint's name (its file name without the suffix, such as "vel_white_64x2").
    """

    def __init__(self, net: TrajectoryRNN, kind: str, norm: str, stats: dict[str, np.ndarray], name: str) -> None:
        self.net, self.kind, self.norm, self.stats, self.name = net, kind, norm, stats, name
        self.hidden_size, self.num_layers = net.hidden_size, net.num_layers

    def normalise(self, x: FloatArray) -> FloatArray:
        """Inputs x (..., 3) in physical units (m or m/s), normalised as the network reads them.

        Parameters
        ----------
        x : (..., 3) ndarray
            Positions (m) for a "pos" model, velocities (m/s) for "vel".
        """
        if self.norm == "max":
            return x / self._max
        return (x - self.stats["input_mean"]) @ self.stats["L_matrix"].T

    def denormalise(self, y: FloatArray) -> FloatArray:
        """Network outputs y (..., 3) back in physical units (the inverse of :meth:`normalise`).

        Parameters
        ----------
        y : (..., 3) ndarray
            Normalised outputs of the network.
        """
        if self.norm == "max":
            return y * self._max
        return y @ np.linalg.inv(self.stats["L_matrix"].T) + self.stats["input_mean"]

    @property
    def _max(self) -> float:
        key = "max_velocity" if self.kind == "vel" else "max_length"
        return float(np.asarray(self.stats[key]).reshape(-1)[0])

    def run(self, x: FloatArray) -> FloatArray:
        """Raw outputs (B, 10, 3) in physical units for inputs (B, 21, 3) in physical units.

        Parameters
        ----------
        x : (B, 21, 3) ndarray
            The history on the 0.1 s grid: positions (m) for a "pos" model, velocities (m/s) for "vel".
        """
        with torch.no_grad(), single_thread():
            y, _ = self.net(torch.as_tensor(self.normalise(x), dtype=torch.float32))
        return self.denormalise(y.numpy().astype(np.float64))


def load_vector(path: str | os.PathLike[str], stats: str | os.PathLike[str] | None = None) -> VectorCheckpoint:
    """Load ``{pos,vel}_{max,white}_{H}x{L}.pth`` and its stats file (by default beside it).

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint, a weights-only PyTorch ``state_dict`` whose file name says its kind, normalisation
        and size (such as ``vel_white_64x2.pth``).
    stats : str, os.PathLike or None
        Its statistics file (``.npz``); None: ``{kind}_stats.npz`` beside ``path``.

    Returns
    -------
    VectorCheckpoint

    Raises
    ------
    ModelNotAvailableError
        The checkpoint or its statistics file is missing.
    CheckpointError
        The file name, the weights or the statistics are not those of a VECTOR model.
    """
    p = Path(path)
    m = _NAME.search(p.name)
    if m is None:
        raise CheckpointError(f"path must name a VECTOR checkpoint like vel_white_64x2.pth; got {p.name!r}")
    if not p.is_file():
        raise ModelNotAvailableError(f"no VECTOR checkpoint at {str(p)!r}")
    kind, norm = m["kind"], m["norm"]
    sp = Path(stats) if stats is not None else p.with_name(f"{kind}_stats.npz")
    if not sp.is_file():
        raise ModelNotAvailableError(f"the statistics file {str(sp)!r} of {p.name} is missing")
    try:
        with warnings.catch_warnings():  # (a plain pickle of another protocol: refused below, if not tensors)
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            sd = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many types for bad files
        raise CheckpointError(
            f"{p.name} is not a loadable weights-only PyTorch state_dict ({_load_failure(p, exc)}); nothing in it "
            "was executed"
        ) from None
    if not isinstance(sd, dict) or "gru1.weight_hh_l0" not in sd or "fc.weight" not in sd:
        raise CheckpointError(f"{p.name} does not hold VECTOR weights (gru1.*, gru2.*, fc.*)")
    bad = [str(k) for k, v in sd.items() if not (isinstance(v, torch.Tensor) and v.is_floating_point())]
    if bad:
        raise CheckpointError(f"{p.name}: every entry must be a floating-point tensor; not so: {', '.join(bad[:5])}")
    w_hh = sd["gru1.weight_hh_l0"]
    if w_hh.ndim != 2 or w_hh.shape[1] < 1 or w_hh.shape[0] != 3 * w_hh.shape[1]:
        raise CheckpointError(
            f"{p.name}: gru1.weight_hh_l0 must have shape (3 H, H) for a GRU of width H; got {tuple(w_hh.shape)}"
        )
    H = int(w_hh.shape[1])
    L = len([k for k in sd if re.fullmatch(r"gru1\.weight_hh_l\d+", str(k))])
    if (H, L) != (int(m["h"]), int(m["l"])):  # the name says the size: a renamed file is not what it says
        raise CheckpointError(
            f"{p.name}: its name says a {int(m['h'])}x{int(m['l'])} network; the weights are of a {H}x{L} one"
        )
    net = TrajectoryRNN(3, H, L, horizon=10, dropout=0.5)
    try:
        net.load_state_dict(sd)
    except (RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{p.name}: weights do not fit a {H}x{L} VECTOR network ({exc})") from None
    # checked as the network holds them (float32): a float64 1e300 is finite in the file, infinite here
    bad = [k for k, v in net.state_dict().items() if not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointError(
            f"{p.name}: the weights must be finite in float32, in which the network runs; not so (non-finite or "
            f"beyond float32's range): {', '.join(bad[:5])}"
        )
    net.eval()
    raw = read_npz(sp, "VECTOR statistics file")
    odd = [f"{k} ({v.dtype})" for k, v in raw.items() if v.dtype.kind not in "biuf"]
    if odd:
        raise CheckpointError(
            f"{sp.name}: every entry of a VECTOR statistics file must hold real numbers; got {', '.join(odd[:5])}"
        )
    st = {k: np.asarray(v, dtype=np.float64) for k, v in raw.items()}
    need = {"white": ("input_mean", "L_matrix"), "max": ("max_velocity" if kind == "vel" else "max_length",)}[norm]
    missing = [k for k in need if k not in st]
    if missing:
        raise CheckpointError(f"{sp.name} lacks {', '.join(missing)}, which a {norm!r} {kind} model needs")
    f32, tiny = float(np.finfo(np.float32).max), float(np.finfo(np.float32).tiny)
    if norm == "max":  # the inputs are divided by it in float32: a denormal one would make them infinite
        v = st[need[0]]
        if v.size != 1 or not (np.isfinite(v).all() and tiny <= float(v.reshape(-1)[0]) <= f32):
            raise CheckpointError(
                f"{sp.name}: {need[0]} must be one positive finite number, within float32's normal range "
                f"[{tiny:.3g}, {f32:.3g}] in which the network reads its inputs; got {v!r}"
            )
    shapes_ok = norm == "max" or (st["input_mean"].shape == (3,) and st["L_matrix"].shape == (3, 3))
    if not shapes_ok or not all(np.all(np.isfinite(st[k])) for k in need):
        raise CheckpointError(f"{sp.name}: the statistics must be finite, input_mean (3,) and L_matrix (3, 3)")
    big = [k for k in need if float(np.max(np.abs(st[k]))) > f32]
    if big:
        raise CheckpointError(
            f"{sp.name}: {', '.join(big)} must be finite in float32 (|value| <= {f32:.3g}), in which the network "
            f"reads its inputs; got values up to {max(float(np.max(np.abs(st[k]))) for k in big):.3g}"
        )
    if norm == "white" and not np.linalg.cond(st["L_matrix"]) < 1e12:
        raise CheckpointError(f"{sp.name}: L_matrix must be invertible (the outputs are whitened by it)")
    return VectorCheckpoint(net, kind, norm, st, p.stem)


def _load_failure(p: Path, exc: Exception) -> str:
    """Why ``torch.load(p, weights_only=True)`` failed, in one short line: torch's own message, without its
    advice to load the file with ``weights_only=False`` or to allowlist its globals, which would run whatever
    the file's pickle calls (a hostile file's payload)."""
    text = str(exc)
    if "WeightsUnpickler error:" in text:  # the weights-only unpickler refused an opcode or a global
        why = text.split("WeightsUnpickler error:", 1)[1].strip().split(". ")[0].split("\n")[0]
        return f"it holds something other than tensors, which a weights-only load refuses: {why[:160]}"
    if p.stat().st_size == 0:
        return "the file is empty"
    first = text.strip().split("\n")[0] or "the data ends early"
    return f"truncated, corrupt or not a PyTorch file: {type(exc).__name__}: {first[:160]}"


def _grid_history(times: FloatArray, positions: FloatArray) -> FloatArray:
    """The last 2 s on the 0.1 s grid ending at the last sample (linear interpolation), (B, 21, 3).

    A history that spans less than 2 s is extended backwards along the line through its first two samples
    (a constant velocity), so that the network reads the first finite-difference velocity there rather than
    a standstill (interpolation alone would hold the first sample: zero velocity)."""
    grid = times[:, -1:] - STEP * np.arange(HISTORY_STEPS - 1, -1, -1)[None, :]
    out = np.empty((times.shape[0], HISTORY_STEPS, 3))
    for b in range(times.shape[0]):
        for a in range(3):
            out[b, :, a] = np.interp(grid[b], times[b], positions[b, :, a])
    early = grid < times[:, :1]
    if early.any():
        v_first = (positions[:, 1] - positions[:, 0]) / (times[:, 1] - times[:, 0])[:, None]
        back = positions[:, :1] + (grid - times[:, :1])[..., None] * v_first[:, None]
        out = np.where(early[..., None], back, out)
    return out


class VectorForecaster:
    """A published VECTOR model as a forecaster (see the module docstring for the two modes).

    The covariance is not part of the published models; it is filled with a constant-velocity figure
    (the history's velocity spread) so the contract holds, and is not calibrated.

    Parameters
    ----------
    checkpoint : VectorCheckpoint
        The published model (:func:`load_vector`).
    frontend : KalmanFrontEnd or None
        None: the authors' way (finite differences of the resampled history); a front end: its smoothed
        velocities as inputs (velocity models only).
    """

    min_samples = 5

    def __init__(self, checkpoint: VectorCheckpoint, frontend: KalmanFrontEnd | None = None) -> None:
        if frontend is not None and checkpoint.kind == "pos":
            raise ValidationError(
                f"frontend: a position model ({checkpoint.name}) reads raw positions, which no front end feeds; "
                "give frontend=None (the authors' way) or a velocity model"
            )
        self.ckpt = checkpoint
        self.frontend = frontend
        mode = "filtered" if frontend is not None else "authors"
        self.name = f"vector-{checkpoint.name}-{mode}"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories at the network's grid (t_last + 0.1 k); other times are interpolated, and
        times past its end (1 s) continue at the last forecast velocity.

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing sample times of each history (s), N >= :attr:`min_samples` (5).
        positions : (B, N, 3) ndarray
            Measured positions (m).
        future_times : (B, H) ndarray
            Forecast times (s), strictly increasing along each row, after the row's last sample time.

        Returns
        -------
        Forecast
            A batch forecast: ``positions`` and ``velocities`` (B, H, 3), an uncalibrated isotropic
            ``position_cov`` (B, H, 3, 3).
        """
        t0 = times[:, -1:]
        if self.ckpt.kind == "pos":
            hist = _grid_history(times, positions)
            fut = self.ckpt.run(hist)  # (B, 10, 3) absolute
            origin = hist[:, -1]
            vel = np.diff(np.concatenate([origin[:, None], fut], axis=1), axis=1) / STEP
        elif self.frontend is None:
            hist = _grid_history(times, positions)
            v = np.diff(hist, axis=1) / STEP
            v = np.concatenate([v, v[:, -1:]], axis=1)  # the last difference repeated: 21 inputs
            vel = self.ckpt.run(v)
            origin = hist[:, -1]
            fut = origin[:, None] + np.cumsum(vel * STEP, axis=1)  # Euler steps
        else:
            f = window_features(self.frontend, times - t0, positions - positions[:, -1:], "vel")
            vel = self.ckpt.run(f.x)
            origin = f.origin + positions[:, -1]
            fut = origin[:, None] + np.cumsum(vel * STEP, axis=1)
        B, H = fut.shape[:2]
        tg = STEP * np.arange(0, H + 1)
        path = np.concatenate([origin[:, None], fut], axis=1)
        vpath = np.concatenate([vel[:, :1], vel], axis=1)
        end = tg[-1]
        tau = np.clip(future_times - t0, 0, end)
        pos = np.empty(tau.shape + (3,))
        vv = np.empty_like(pos)
        for b in range(B):
            for a in range(3):
                pos[b, :, a] = np.interp(tau[b], tg, path[b, :, a])
                vv[b, :, a] = np.interp(tau[b], tg, vpath[b, :, a])
        # past the network's horizon: on at its last velocity, as LearnedForecaster does
        pos += np.maximum(future_times - t0 - end, 0.0)[..., None] * vel[:, -1:, :]
        spread = np.var(np.diff(positions, axis=1) / np.diff(times, axis=1)[..., None], axis=(1, 2)) + 1e-6
        var = spread[:, None] * (future_times - t0) ** 2 + 1e-4
        cov = var[..., None, None] * np.eye(3)
        return Forecast(future_times, pos, vv, cov, self.name)
