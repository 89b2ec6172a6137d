"""How :class:`~hybridtraj.Predictor` builds its forecaster: a built-in method by name, or a learned model
loaded from the package or from checkpoints (:meth:`~hybridtraj.Predictor.load`)."""

from __future__ import annotations

import os
from typing import Any

from ._validation import describe
from .baselines import KinematicForecaster, PolynomialForecaster
from .baselines.kinematic import default_frontend
from .estimators import KalmanFrontEnd
from .exceptions import ModelNotAvailableError, ValidationError
from .forecaster import Forecaster

__all__ = ["METHODS", "build_method", "load_learned"]

#: Built-in method names ("default": the shipped learned model, loaded on first use; "default+mirror": the
#: same averaged with its mirror image, ``Predictor.load(mirror=True)``; "ensemble": the shipped ensemble,
#: ``Predictor.load(ensemble=True)``).
METHODS = ("cv", "ca", "ct", "poly", "quadrotor", "default", "default+mirror", "ensemble")


def build_method(method: str, noise_std: float | None, max_gap: float) -> tuple[Forecaster, object | None]:
    """The forecaster of a built-in ``method`` (:class:`~hybridtraj.Predictor`), and what its settings are read
    from (None: its own front end)."""
    if method in ("default", "default+mirror", "ensemble"):
        if noise_std is not None:
            raise ValidationError(f"noise_std cannot be given to the learned {method!r} method: it estimates the noise")
        return load_learned(
            None, fallback="cv", max_gap=max_gap, mirror=method == "default+mirror", ensemble=method == "ensemble"
        )  # an ensemble's members share one front end: the settings are read from it
    if method in ("cv", "ca", "ct"):
        return KinematicForecaster(method, default_frontend(method, noise_std, max_gap)), None
    if method == "poly":
        return PolynomialForecaster(degree=2, noise_std=noise_std, max_gap=max_gap), None
    if method == "quadrotor":
        from .physics.forecaster import QuadrotorForecaster  # imports casadi: only when asked for

        return QuadrotorForecaster(frontend=KalmanFrontEnd(noise_std=noise_std, max_gap=max_gap)), None
    raise ValidationError(f"method must be one of {', '.join(repr(m) for m in METHODS)}; got {describe(method)}")


def load_learned(
    path: Any,
    *,
    fallback: str | None,
    max_gap: float | None,
    mirror: bool,
    ensemble: bool,
    anchor: bool | None = None,
    guard: bool | None = None,
) -> tuple[Forecaster, KalmanFrontEnd]:
    """The forecaster of :meth:`hybridtraj.Predictor.load` (which documents the arguments), with the front end
    it runs behind (every member's, for an ensemble)."""
    from ._paths import default_model_path, ensemble_model_paths

    if fallback not in ("cv", None):
        raise ValidationError(f"fallback must be 'cv' or None; got {describe(fallback)}")
    if not isinstance(mirror, bool):
        raise ValidationError(f"mirror must be True or False; got {describe(mirror)}")
    if not isinstance(ensemble, bool):
        raise ValidationError(f"ensemble must be True or False; got {describe(ensemble)}")
    if anchor is not None and not isinstance(anchor, bool):
        raise ValidationError(f"anchor must be True, False or None; got {describe(anchor)}")
    if anchor and fallback is None:
        raise ValidationError("anchor=True anchors the blend with cv on the network's mean; it needs fallback='cv'")
    anchor = anchor is not False and fallback is not None
    if guard is not None and not isinstance(guard, bool):
        raise ValidationError(f"guard must be True, False or None; got {describe(guard)}")
    guard = fallback is not None if guard is None else guard
    if ensemble and path is not None:
        raise ValidationError(
            "ensemble=True loads the shipped ensemble and takes no path (pass a list of paths to load an "
            f"ensemble of your own checkpoints); got path={describe(path)}"
        )
    for one in path if isinstance(path, (list, tuple)) else [] if path is None else [path]:
        if not isinstance(one, (str, os.PathLike)) or not str(one):
            raise ValidationError(
                "path must be a checkpoint's file name (str or os.PathLike), a list or tuple of them, or None "
                f"for the shipped model; got {describe(one)}"
            )
    if path is None:
        ref = default_model_path()
        if not ref.is_file():
            raise ModelNotAvailableError(
                "this installation of hybridtraj ships no default model (hybridtraj/learned/models/default.npz "
                "is missing); train one with `hybridtraj train --out model.npz` and call "
                "Predictor.load('model.npz')"
            )
        paths, name = ([str(p) for p in ensemble_model_paths()], "ensemble") if ensemble else ([str(ref)], "default")
        if ensemble and len(paths) < 2:
            raise ModelNotAvailableError(
                "this installation of hybridtraj ships no ensemble members beside the default model "
                "(hybridtraj/learned/models/ensemble-*.npz); call Predictor.load() for the default alone"
            )
    elif isinstance(path, (list, tuple)):
        if len(path) < 2:
            raise ValidationError(f"an ensemble needs a list or tuple of at least two paths; got {len(path)}")
        paths, name = list(path), "learned-ensemble"
    else:
        paths, name = [path], "learned"
    frontend = KalmanFrontEnd(max_gap=1.0 if max_gap is None else max_gap)
    if len(paths) == 1:
        fc = _load_one(paths[0], name, frontend, fallback, mirror, anchor, guard)
    else:
        from .blend import EnsembleForecaster

        members = [_load_one(p, f"{name}[{i}]", frontend, fallback, mirror, anchor, guard) for i, p in enumerate(paths)]
        fc = EnsembleForecaster(members, name=f"{name}+mirror" if mirror else name)
    return fc, frontend


def _load_one(
    path: Any,
    name: str,
    frontend: KalmanFrontEnd,
    fallback: str | None,
    mirror: bool,
    anchor: bool = False,
    guard: bool = False,
) -> Forecaster:
    """The forecaster of :func:`load_learned` for one checkpoint (its training envelope's guard last, around the
    mirror's average)."""
    from .guard import envelope_bounds
    from .learned import CheckpointError, LearnedForecaster, load_checkpoint

    model = load_checkpoint(path)
    try:  # the guard's bounds from the model's own training windows, where its metadata holds them
        acceleration, speed = envelope_bounds(model.info)
    except ValidationError as e:
        raise CheckpointError(f"{path}: {e}") from None
    fc: Forecaster = LearnedForecaster(model, frontend, name=name if fallback is None else f"{name}-net")
    if fallback == "cv":
        from .blend import BlendedForecaster
        from .learned.fused import FusedForecaster, fusable

        if fusable(model, frontend):  # the same blend, in one compiled pass (the mirror, too)
            fc = FusedForecaster(
                model,
                frontend,
                name=f"{name}+mirror" if mirror else name,
                mirror=mirror,
                anchor=anchor,
                guard=guard,
                acceleration=acceleration,
                speed=speed,
            )
        else:
            fc = BlendedForecaster(fc, KinematicForecaster("cv", frontend), name=name, anchor=anchor)
    if mirror and not getattr(fc, "mirror", False):
        from .blend import MirrorAveragedForecaster

        fc = MirrorAveragedForecaster(fc, ("y",), name=f"{fc.name}+mirror")
    if guard and not getattr(fc, "guard", False):
        from .guard import EnvelopeGuard

        fc = EnvelopeGuard(fc, frontend, acceleration=acceleration, speed=speed)
    return fc
