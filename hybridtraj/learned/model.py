"""A learned forecaster's configuration, normalisation and forward map from features to positions.

``LearnedModel`` bundles what a checkpoint stores: the configuration, the input normalisation, the
output scale and the network's weights. :func:`displacements` is the one forward map used by training
and the torch engine alike:

    out            = net(normalise(x))                           (B, H, 3), and log-variances (B, H, 2)
    v_k            = b_k + s out_k     (residual on a baseline)    or    s out_k   (absolute)
    d_k            = d_{k-1} + dt (v_{k-1} + v_k) / 2,   d_0 = 0, v_{-1} = v_0       (trapezoidal rule)
    d_k           += s dt o    (with ``offset``: o (B, 3) from the encoder's state, a start correction)

with v_0 the filtered velocity at the last sample, s the output scale and b_k the baseline's velocity
at step k: v_0 for the constant-velocity baseline ("cv"), the coordinated turn's velocity for "ct"
(:mod:`hybridtraj.baselines.turn`), the rollout of the fitted quadrotor model for "quadrotor"
(:mod:`hybridtraj.physics`); positions are the filtered last position plus d. The
log-variance head gives the horizontal and vertical position-error variance at every step. A model
of ``frame="heading"`` maps features in each history's heading frame to displacements in that frame
(:mod:`hybridtraj.learned.features`): its training windows are rotated so, and its forecasters rotate
the inputs in and the outputs back; this map itself is the same.

Nothing here imports torch at import time: a model loaded from a checkpoint holds its weights as NumPy
arrays, and the functions on tensors (:func:`displacements`, :func:`integrate`, :func:`single_thread`,
:meth:`Normalizer.apply`) import torch when called.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ValidationError
from .features import FEATURE_KINDS, FRAMES, STEP, feature_size
from .normalizer import Normalizer

if TYPE_CHECKING:
    import torch

    from .network import TrajectoryRNN

__all__ = [
    "ModelConfig",
    "Normalizer",
    "LearnedModel",
    "displacements",
    "integrate",
    "single_thread",
    "BASELINES",
]

#: Physical baselines a residual model can correct.
BASELINES = ("cv", "ct", "quadrotor")
#: The widest and deepest networks a configuration may describe (the VECTOR paper's largest is 256 x 5): a
#: checkpoint's metadata is read before its weights, and must not make the loader build millions of names.
MAX_HIDDEN_SIZE = 1024
MAX_LAYERS = 8


@contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one thread inside the block (restored after). The networks are small: on a shared
    two-core machine one thread is 15-90x faster than two for inference batches, whose matrices are tiny."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@dataclass(frozen=True)
class ModelConfig:
    """Everything that defines a learned forecaster's architecture and its inputs and outputs.

    A value that does not fit raises :class:`~hybridtraj.exceptions.ValidationError` (a ValueError) naming
    the field.

    Parameters
    ----------
    features : str
        The input features per 0.1 s history step, one of
        :data:`~hybridtraj.learned.features.FEATURE_KINDS` (see :mod:`hybridtraj.learned.features`).
    hidden_size : int
        Width of the encoder and decoder RNNs, 1 to :data:`MAX_HIDDEN_SIZE`.
    num_layers : int
        Depth of both RNNs, 1 to :data:`MAX_LAYERS`.
    cell : {"gru", "lstm"}
        Recurrent cell (NumPy runs a unidirectional GRU without an offset head; the others need torch).
    bidirectional : bool
        Bidirectional encoder.
    dropout : float
        Dropout between stacked layers, in [0, 1) (a 1-layer network has none).
    residual : bool
        The network outputs velocity residuals on the baseline (its head starts at zero, so an untrained
        network forecasts the baseline); False: absolute velocities.
    baseline : {"cv", "ct", "quadrotor"}
        The physical baseline a residual model corrects; "ct" and "quadrotor" need ``residual=True``.
    uncertainty : bool
        Add the head of the horizontal and vertical position-error log-variances.
    normalisation : {"white", "max"}
        Input normalisation (:class:`Normalizer`).
    horizon : int
        Forecast steps; must be 10 (1 s at 0.1 s).
    step : float
        Forecast grid step (s); must be 0.1, the grid of the features.
    frame : {"world", "heading"}
        Read the features in the world frame, or in each history's heading frame (rotated about the
        vertical so that the last filtered horizontal velocity points along +x).
    offset : bool
        Add the start-offset head: a correction to the filtered position the forecast starts from.
    """

    features: str = "vel+acc"
    hidden_size: int = 64
    num_layers: int = 2
    cell: str = "gru"
    bidirectional: bool = False
    dropout: float = 0.5
    residual: bool = True
    baseline: str = "cv"
    uncertainty: bool = True
    normalisation: str = "white"
    horizon: int = 10
    step: float = STEP
    frame: str = "world"
    offset: bool = False

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValidationError(f"frame must be one of {FRAMES}; got {self.frame!r}")
        if self.features not in FEATURE_KINDS:
            raise ValidationError(f"features must be one of {FEATURE_KINDS}; got {self.features!r}")
        if self.normalisation not in ("white", "max"):
            raise ValidationError(f"normalisation must be 'white' or 'max'; got {self.normalisation!r}")
        if self.baseline not in BASELINES:
            raise ValidationError(f"baseline must be one of {BASELINES}; got {self.baseline!r}")
        if self.baseline != "cv" and not self.residual:
            raise ValidationError(f"baseline {self.baseline!r} needs residual=True (an absolute model has no baseline)")
        if self.cell not in ("gru", "lstm"):
            raise ValidationError(f"cell must be 'gru' or 'lstm'; got {self.cell!r}")
        for name, most in (("hidden_size", MAX_HIDDEN_SIZE), ("num_layers", MAX_LAYERS)):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral) or v < 1:
                raise ValidationError(f"{name} must be a positive integer; got {v!r:.40}")
            if int(v) > most:
                raise ValidationError(f"{name} must be at most {most}; got {v!r:.40}")
            object.__setattr__(self, name, int(v))
        for name in ("bidirectional", "residual", "uncertainty", "offset"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValidationError(f"{name} must be True or False; got {type(v).__name__} {v!r}")
            object.__setattr__(self, name, bool(v))
        h = self.horizon
        if isinstance(h, (bool, np.bool_)) or not isinstance(h, numbers.Integral) or h != 10:
            raise ValidationError(
                f"horizon must be the integer 10 (the 1 s forecast at 0.1 s the datasets hold); got {h!r}"
            )
        object.__setattr__(self, "horizon", int(h))  # as hidden_size: a NumPy integer is stored as a Python one
        if isinstance(self.step, bool) or not isinstance(self.step, numbers.Real) or self.step != STEP:
            raise ValidationError(f"step must be {STEP} s (the grid of the features); got {self.step!r}")
        if isinstance(self.dropout, bool) or not isinstance(self.dropout, numbers.Real) or not 0 <= self.dropout < 1:
            raise ValidationError(f"dropout must be a number in [0, 1); got {self.dropout!r}")

    def to_dict(self) -> dict[str, object]:
        """The fields as a dict, field name to value (what a checkpoint's metadata stores)."""
        return asdict(self)

    def parameter_shapes(self) -> dict[str, tuple[int, ...]]:
        """Name and shape of every parameter of this configuration's network, in ``state_dict`` order,
        computed without torch (the network, :class:`~hybridtraj.learned.network.TrajectoryRNN`, is not built).

        A torch GRU (G = 3 gates) or LSTM (G = 4) of width H holds, per layer l and direction (name
        suffix "" and, for a bidirectional one, "_reverse"): ``weight_ih_l{l}`` (G H, I_l),
        ``weight_hh_l{l}`` (G H, H), ``bias_ih_l{l}`` and ``bias_hh_l{l}`` (G H,). I_0 is the input width
        (the features for the encoder ``gru1``, H for the decoder ``gru2``, which is unidirectional); a
        deeper layer reads the previous layer's outputs, H wide per direction. The heads are ``fc``
        (3, H) and (3,), with uncertainty ``var_head`` (2, H) and (2,), with offset ``offset_head`` (3, H) and (3,).
        """
        H = self.hidden_size
        G = 3 if self.cell == "gru" else 4
        shapes: dict[str, tuple[int, ...]] = {}
        rnns = (
            ("gru1", feature_size(self.features), ("", "_reverse") if self.bidirectional else ("",)),
            ("gru2", H, ("",)),
        )
        for prefix, input_size, directions in rnns:
            for layer in range(self.num_layers):
                width = input_size if layer == 0 else H * len(directions)
                for suffix in directions:
                    shapes[f"{prefix}.weight_ih_l{layer}{suffix}"] = (G * H, width)
                    shapes[f"{prefix}.weight_hh_l{layer}{suffix}"] = (G * H, H)
                    shapes[f"{prefix}.bias_ih_l{layer}{suffix}"] = (G * H,)
                    shapes[f"{prefix}.bias_hh_l{layer}{suffix}"] = (G * H,)
        shapes["fc.weight"], shapes["fc.bias"] = (3, H), (3,)
        if self.uncertainty:
            shapes["var_head.weight"], shapes["var_head.bias"] = (2, H), (2,)
        if self.offset:
            shapes["offset_head.weight"], shapes["offset_head.bias"] = (3, H), (3,)
        return shapes

    def build(self) -> TrajectoryRNN:
        """A freshly initialised network of this configuration (output layer zero: starts at the baseline).
        Imports torch."""
        import torch

        from .network import TrajectoryRNN

        net = TrajectoryRNN(
            feature_size(self.features),
            self.hidden_size,
            self.num_layers,
            self.horizon,
            self.dropout,
            self.cell,
            self.bidirectional,
            self.uncertainty,
            self.offset,
        )
        if self.residual:
            torch.nn.init.zeros_(net.fc.weight)
            torch.nn.init.zeros_(net.fc.bias)
        if net.offset_head is not None:  # no correction to start with
            torch.nn.init.zeros_(net.offset_head.weight)
            torch.nn.init.zeros_(net.offset_head.bias)
        return net


def names_message(expected: Mapping[str, object], given: Any, most: int = 5) -> str:
    """``missing [...], unexpected [...]`` for the names of ``given`` against those of ``expected``, each
    list cut to its first ``most`` names (a hostile file may hold millions)."""

    def cut(names: list[str]) -> str:
        more = f", and {len(names) - most} more" if len(names) > most else ""
        return f"{names[:most]}"[:-1] + more + "]"

    missing = sorted(set(expected) - set(given))
    extra = sorted(str(k) for k in set(given) - set(expected))
    return f"missing {cut(missing)}, unexpected {cut(extra)}"


def _checked_weights(config: ModelConfig, weights: Mapping[str, Any]) -> dict[str, NDArray[np.float32]]:
    """``weights`` as read-only float32 copies in ``state_dict`` order, after checking their names and
    shapes against :meth:`ModelConfig.parameter_shapes` and that they are floats finite in float32 (the
    check is made after the cast: a float64 value beyond float32's range would be infinite in the network)."""
    if not isinstance(weights, Mapping):
        raise TypeError(f"weights must be a mapping of parameter names to arrays; got {type(weights).__name__}")
    expected = config.parameter_shapes()
    if set(weights) != set(expected):
        raise ValueError(f"weights do not match the configuration ({names_message(expected, weights)})")
    out = {}
    for name, shape in expected.items():
        a = np.asarray(weights[name])
        if a.shape != shape or a.dtype.kind != "f":
            raise ValueError(f"weight {name} must be finite floats of shape {shape}; got {a.dtype} {a.shape}")
        with np.errstate(over="ignore"):
            a32 = a.astype(np.float32)  # a copy: the model's arrays are its own
        if not np.all(np.isfinite(a32)):
            why = (
                "non-finite values"
                if not np.all(np.isfinite(a))
                else f"values beyond float32's range (up to {float(np.max(np.abs(a))):.3g}; float32 holds "
                f"{float(np.finfo(np.float32).max):.3g}), infinite in the network"
            )
            raise ValueError(
                f"weight {name} must be finite floats of shape {shape}; got {a.dtype} {a.shape} with {why}"
            )
        a32.flags.writeable = False
        out[name] = a32
    return out


class LearnedModel:
    """A trained (or training) model: configuration, normalisation, output scale, network, and the
    calibration factor of its variances (1 until calibrated).

    The network is held in one of two forms. A model loaded from a checkpoint holds its ``weights``,
    float32 arrays by their torch parameter names, and needs no torch to forecast (the NumPy engine of
    :class:`~hybridtraj.learned.forecaster.LearnedForecaster` runs them); the torch module ``net`` is
    built from them on first access. A model given a torch network (training builds one) holds it, and
    its ``weights`` are read from it on demand.

    Parameters
    ----------
    config : ModelConfig
        Architecture, inputs and outputs.
    normalizer : Normalizer
        Input normalisation.
    output_scale : float
        Scale s of the network's outputs (m/s).
    net : TrajectoryRNN, optional
        The torch network, of the architecture of ``config``. Give either ``net`` or ``weights``.
    variance_scale : float
        Calibration factor of the head's variances.
    info : dict or None
        What data and recipe made the model (stored in checkpoints); None: empty.
    weights : mapping of str to array, optional
        The network's parameters by their torch names (``net.state_dict()`` as arrays, or a checkpoint's
        arrays), finite floats of the shapes of :meth:`ModelConfig.parameter_shapes`; kept as read-only
        float32 copies.

    Raises
    ------
    TypeError
        ``config`` is not a ModelConfig, ``net`` not a TrajectoryRNN, or ``weights`` not a mapping.
    ValueError
        Both or neither of ``net`` and ``weights`` given, or either does not match ``config``.
    """

    def __init__(
        self,
        config: ModelConfig,
        normalizer: Normalizer,
        output_scale: float,
        net: TrajectoryRNN | None = None,
        variance_scale: float = 1.0,
        info: dict[str, object] | None = None,
        *,
        weights: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(config, ModelConfig):
            raise TypeError(f"config must be a ModelConfig; got {type(config).__name__}")
        if (net is None) == (weights is None):
            got = "both" if net is not None else "neither"
            raise ValueError(f"give exactly one of net (a TrajectoryRNN) and weights (arrays by name); got {got}")
        self.config = config
        self.normalizer = normalizer
        self.output_scale = output_scale
        self.variance_scale = variance_scale
        self.info: dict[str, object] = {} if info is None else info
        self._params: TrajectoryRNN | dict[str, NDArray[np.float32]]
        if weights is not None:
            self._params = _checked_weights(config, weights)
        else:
            from .network import TrajectoryRNN  # a torch module was given: torch is loaded already

            if not isinstance(net, TrajectoryRNN):
                raise TypeError(f"net must be a TrajectoryRNN; got {type(net).__name__}")
            shapes = {k: tuple(v.shape) for k, v in net.state_dict().items()}
            expected = config.parameter_shapes()
            wrong = [k for k in {**expected, **shapes} if shapes.get(k) != expected.get(k)]
            if wrong:
                k = wrong[0]
                raise ValueError(
                    f"net must have the architecture of config (as config.build() makes it); parameter {k}: "
                    f"config needs shape {expected.get(k, 'none')}, the net has {shapes.get(k, 'none')}"
                )
            self._params = net

    def __repr__(self) -> str:
        held = "weights" if isinstance(self._params, dict) else "net"
        return f"LearnedModel({self.config!r}, output_scale={self.output_scale!r}, holds={held})"

    @property
    def net(self) -> TrajectoryRNN:
        """The torch network (imports torch). Built from the weights on first access, in evaluation mode,
        and kept: from then on it holds the parameters (training changes them in place)."""
        if isinstance(self._params, dict):
            import torch

            net = self.config.build()
            net.load_state_dict({k: torch.tensor(v) for k, v in self._params.items()})
            self._params = net.eval()
        return self._params

    @property
    def weights(self) -> dict[str, NDArray[np.float32]]:
        """The network's parameters as float32 arrays by their torch names, in ``state_dict`` order: the
        model's own read-only arrays, or, once it holds a torch network, a copy read from it."""
        if isinstance(self._params, dict):
            return dict(self._params)
        return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in self._params.state_dict().items()}


def integrate(v0: torch.Tensor, v: torch.Tensor, dt: float) -> torch.Tensor:
    """Trapezoidal displacement (B, H, 3) from the velocity at 0 (B, 3) and at the H steps (B, H, 3)."""
    import torch

    prev = torch.cat([v0[:, None], v[:, :-1]], dim=1)
    return torch.cumsum(0.5 * dt * (prev + v), dim=1)


def displacements(
    model: LearnedModel, x: torch.Tensor, v0: torch.Tensor, baseline: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Displacements from the last filtered position (B, H, 3), velocities (B, H, 3) and
    log-variances (B, H, 2) or None. ``baseline`` (B, H, 3): the baseline's velocities (None: v0)."""
    out, logvar, offset = model.net.forward_all(model.normalizer.apply(x))
    vel = model.output_scale * out
    if model.config.residual:
        vel = (v0[:, None] if baseline is None else baseline) + vel
    disp = integrate(v0, vel, model.config.step)
    if offset is not None:
        disp = disp + (model.output_scale * model.config.step) * offset[:, None]
    return disp, vel, logvar
