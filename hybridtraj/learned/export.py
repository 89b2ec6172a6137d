"""ONNX export of a learned model: normalisation, network and trapezoidal integration in one graph.

The graph takes the features (B, 21, F) and the filtered velocity v0 (B, 3), float32, and returns the
displacements from the filtered position (B, 10, 3), the velocities (B, 10, 3) and, with an uncertainty
head, the log-variances (B, 10, 2), exactly as :func:`~hybridtraj.learned.model.displacements`.
``onnxruntime`` can then run the network without torch. For a model of ``frame="heading"`` the graph,
like that map, works in each history's heading frame: turn the features and v0 in with
:func:`~hybridtraj.learned.features.rotate_features` and :func:`~hybridtraj.learned.features.to_heading`,
and the outputs back with :func:`~hybridtraj.learned.features.from_heading`.

The ``logvar`` output is the head's raw log-variance, before calibration: the forecaster's horizontal and
vertical position variances are ``exp(logvar) * variance_scale``. The graph's metadata (``metadata_props``)
stores that factor as ``variance_scale``, and ``frame``, ``features`` and ``hybridtraj_version`` beside it.
"""

from __future__ import annotations

import numbers
import os
import warnings
from pathlib import Path

import torch

from .._paths import replacing
from ..exceptions import ValidationError
from .model import LearnedModel, displacements

__all__ = ["export_onnx", "MIN_OPSET"]

#: The oldest ONNX operator set the graph can be written in (CumSum, of the trapezoidal integration).
MIN_OPSET = 11


class _Graph(torch.nn.Module):
    def __init__(self, model: LearnedModel) -> None:
        super().__init__()
        self.model = model
        self.net = model.net  # registered, so its weights are exported

    def forward(self, x: torch.Tensor, v0: torch.Tensor):  # noqa: ANN201
        d, v, lv = displacements(self.model, x, v0)
        return (d, v) if lv is None else (d, v, lv)


def export_onnx(model: LearnedModel, path: str | os.PathLike[str], opset: int = 17) -> Path:
    """Write ``model`` as an ONNX graph with a dynamic batch axis; returns the path.

    Models on the cv baseline (or absolute) only: a quadrotor baseline is computed outside the network
    (an optimisation per history), so the graph alone could not reproduce the forecast.

    The graph's ``logvar`` is not calibrated: multiply ``exp(logvar)`` by ``model.variance_scale``, which
    the file's ``metadata_props`` hold as ``variance_scale`` (see the module docstring).

    ``opset``: the ONNX operator set, an integer >= :data:`MIN_OPSET` (the integration's CumSum needs 11)
    and at most the newest the installed torch exports (23 for torch 2.13). An existing file at ``path`` is
    replaced whole: the graph is written beside it under a temporary name and moved onto it.
    """
    if isinstance(opset, bool) or not isinstance(opset, numbers.Integral) or opset < MIN_OPSET:
        raise ValidationError(
            f"opset must be an integer >= {MIN_OPSET} (the graph's CumSum needs opset 11); got {opset!r:.40}"
        )
    if model.config.residual and model.config.baseline != "cv":
        raise ValidationError(
            f"export_onnx handles models on the cv baseline; this one corrects the {model.config.baseline!r} "
            "baseline, which is computed outside the network"
        )
    newest = _newest_opset()
    if newest is not None and opset > newest:  # torch would print its whole graph and raise a bare RuntimeError
        raise ValidationError(
            f"opset must be at most {newest}, the newest the installed torch ({torch.__version__}) exports; "
            f"got {opset!r:.40}"
        )
    p = Path(path)
    # written under a temporary name beside it and moved onto it (as save_checkpoint does): ``path`` holds the
    # old graph or the new one, never part of one, nor the new one without its metadata
    with replacing(p) as tmp:
        _write(model, tmp, int(opset))
    return p


def _newest_opset() -> int | None:
    """The newest operator set the installed torch exports (None where it does not say)."""
    newest = getattr(getattr(torch.onnx, "_constants", None), "ONNX_MAX_OPSET", None)
    return newest if isinstance(newest, int) else None


def _write(model: LearnedModel, p: Path, opset: int) -> None:
    """The graph of ``model`` and its metadata at ``p``."""
    model.net.eval()
    graph = _Graph(model).eval()
    F = model.net.gru1.input_size
    x = torch.zeros(2, 21, F)
    v0 = torch.zeros(2, 3)
    outs = ["displacement", "velocity"] + (["logvar"] if model.config.uncertainty else [])
    dyn = {"features": {0: "batch"}, "v0": {0: "batch"}, **{o: {0: "batch"} for o in outs}}
    with torch.no_grad(), warnings.catch_warnings():
        # two warnings of the legacy exporter that do not apply to this graph: the normaliser's constants are
        # constants (TracerWarning on torch.as_tensor), and the GRU's initial state is built inside the graph,
        # so the dynamic batch axis holds (tests/test_learned_export.py runs batches of 1, 7 and 300)
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message="Exporting a model to ONNX with a batch_size other than 1")
        torch.onnx.export(
            graph,
            (x, v0),
            str(p),
            input_names=["features", "v0"],
            output_names=outs,
            dynamic_axes=dyn,
            opset_version=opset,
            dynamo=False,
        )
    import onnx  # torch's exporter needs it: installed wherever export works

    from .._version import __version__

    graph_file = onnx.load(str(p))
    props = {
        "variance_scale": repr(float(model.variance_scale)),
        "frame": model.config.frame,
        "features": model.config.features,
        "hybridtraj_version": __version__,
    }
    for key, value in props.items():
        entry = graph_file.metadata_props.add()
        entry.key, entry.value = key, value
    p.write_bytes(graph_file.SerializeToString())
