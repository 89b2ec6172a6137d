"""The reproducible path from a seed to a shipped model: simulate flights, cut windows, train, save.

    hybridtraj simulate --flights 5000 --seed 0 --out flights.npz
    hybridtraj train --flights 5000 --seed 0 --max-minutes 40 --vehicle quadrotor --out model.npz --record model.json

Only the project's simulated flights are used; nothing of the recorded flights takes part.
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .._paths import default_model_path, ensemble_model_paths, same_file
from .._validation import check_int, check_share
from ..estimators import KalmanFrontEnd
from ..exceptions import ValidationError
from ..guard import envelope_statistics
from ..synth import KINDS, SimulatedFlights, simulate_flights
from .checkpoint import load_checkpoint, save_checkpoint
from .dataset import MAX_NOISE, WindowSet, build_windows, concat_windows, grid_every, split_flights
from .flights_file import _read_flights, load_flights, save_flights
from .model import LearnedModel, ModelConfig
from .train import (
    _TRAIN_CONFIG,
    TrainConfig,
    check_teachers,
    config_differences,
    train,
    window_rmse,
    write_json,
    write_record,
)

__all__ = [
    "save_flights",
    "load_flights",
    "make_datasets",
    "train_model",
    "TRAIN_VEHICLES",
    "PAPER_GRID",
    "run_grid",
    "environment",
]

#: What may fly the training references: one of the simulator's vehicles, or "mixed", a fleet of both
#: (the first half of the flights flown by the point mass, the rest by the quadrotor, on references of
#: their own).
TRAIN_VEHICLES = ("quadrotor", "pointmass", "mixed")
#: Added to the seed for the quadrotor half of a mixed fleet, so that its references differ from the
#: point mass half's (one seed gives both vehicles the same references).
MIXED_SEED_OFFSET = 1_000_003
#: The simulated truth is kept on the windows' 0.1 s grid (every 10th sample of the 100 Hz integration):
#: the same windows as slicing the full-rate flights, in a tenth of the memory.
GRID_EVERY = 10

#: The VECTOR paper's 24 configurations: input (positions, velocities) x normalisation (max, whitening)
#: x size (64x2, 128x3, 256x5) x dataset. The paper's two datasets were simulation and simulation plus
#: real flights; the project trains on simulation only, so its two are the ideal curves and the same
#: references flown by the multirotor model.
PAPER_GRID = [
    (features, norm, size, dataset)
    for dataset in ("ideal", "flown")
    for features in ("pos", "vel")
    for norm in ("max", "white")
    for size in ((64, 2), (128, 3), (256, 5))
]


def resolve_teachers(teachers: list[str | os.PathLike[str]] | None) -> list[Path]:
    """Checkpoint paths for the names given to ``train_model(teachers=...)``: ``"ensemble"`` expands to
    the shipped ensemble's members; anything else is a path, which must exist."""
    out: list[Path] = []
    for t in teachers or ():
        if str(t) == "ensemble":
            out.extend(Path(str(m)) for m in ensemble_model_paths())
            continue
        p = Path(t)
        if not p.is_file():
            raise ValidationError(f"teachers: expected a checkpoint file; got {str(t)!r}, which does not exist")
        out.append(p)
    return out


def load_init(config: ModelConfig, init: str | os.PathLike[str]) -> tuple[LearnedModel, dict[str, Any]]:
    """The checkpoint ``train_model(init=...)`` fine-tunes (``"default"``: the shipped default), checked to be
    a model of ``config``, and what a record says of it: its file's name and hash, and the data, recipe and
    lineage its own record holds. ValidationError for a missing file, no checkpoint or another configuration."""
    path = Path(str(default_model_path())) if str(init) == "default" else Path(init)
    if not path.is_file():
        raise ValidationError(f"init: expected a checkpoint file or 'default'; got {str(init)!r}, which does not exist")
    model = load_checkpoint(path)
    diff = config_differences(model.config, config)
    if diff:
        raise ValidationError(
            f"init: {path.name} is a model of another configuration than the one to train ("
            + ", ".join(f"{f}: {getattr(model.config, f)!r} there, {getattr(config, f)!r} here" for f in diff)
            + "); give the options it was trained with"
        )
    own = model.info
    meta: dict[str, Any] = {
        "checkpoint": path.name,
        "argument": str(init),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        **{k: own[k] for k in ("data", "train_config", "minutes", "best_val_rmse", "init") if k in own},
    }
    return model, meta


def load_teachers(config: ModelConfig, paths: list[Path]) -> list[LearnedModel]:
    """The teacher checkpoints at ``paths``, checked to read the features of ``config`` in its frame
    (ValidationError otherwise, or for a file that is no checkpoint)."""
    models = [load_checkpoint(p) for p in paths]
    try:
        check_teachers(config, models)
    except ValueError as exc:
        raise ValidationError(f"teachers: {exc}") from None
    return models


def environment() -> dict[str, Any]:
    """What a record says of the code and machine that trained a model: the package's version and, run from
    a git checkout, its commit (``dirty`` where the working tree differs from it; None elsewhere), the
    versions of Python, NumPy, torch and numba, and the CPU. A replay (``--epochs E --anneal-epoch K``) gives
    the same weights bit for bit only with the same code, builds and CPU: the data's windows change with the
    front end's code, and the arithmetic's rounding with the CPU's and the libraries' kernels."""
    import torch

    from .. import __version__

    try:
        import numba

        numba_version: str | None = numba.__version__
    except ImportError:  # pragma: no cover - numba is a dependency
        numba_version = None
    root = Path(__file__).resolve().parents[2]  # the checkout holding hybridtraj/, where it is one
    commit: str | None = None
    dirty: bool | None = None
    try:
        top = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        lines = top.stdout.split()
        if top.returncode == 0 and len(lines) == 2 and Path(lines[0]).resolve() == root:
            commit = lines[1]
            status = subprocess.run(
                ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "hybridtraj"],
                capture_output=True,
                text=True,
                timeout=10,
            )
            dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):  # no git, or it hung: the commit is not known
        pass
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:  # Linux: the model name, as lscpu gives it
            names = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    return {
        "hybridtraj": __version__,
        "commit": commit,
        "dirty": dirty,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "numba": numba_version,
        "platform": f"{sys.platform}-{platform.machine()}",
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
    }


def make_datasets(
    sim: SimulatedFlights,
    config: ModelConfig,
    *,
    seed: int = 0,
    stride: int = 5,
    frontend: KalmanFrontEnd | None = None,
    progress: bool = False,
    stamp_error_share: float = 0.0,
) -> tuple[WindowSet, WindowSet, WindowSet]:
    """Train / validation / test windows, split 80 / 10 / 10 by flight (``stamp_error_share``: see
    :func:`~hybridtraj.learned.dataset.build_windows`; on every split alike)."""
    fe = frontend if frontend is not None else KalmanFrontEnd()
    tr, va, te = split_flights(len(sim), seed=seed)
    base = config.baseline if config.residual else "cv"
    kw: dict[str, Any] = {"baseline": base, "frame": config.frame, "stamp_error_share": stamp_error_share}
    return (
        build_windows(sim, tr, fe, config.features, stride=stride, seed=seed + 1, progress=progress, **kw),
        build_windows(sim, va, fe, config.features, stride=2 * stride, seed=seed + 2, **kw),
        build_windows(sim, te, fe, config.features, stride=2 * stride, seed=seed + 3, **kw),
    )


def train_model(
    config: ModelConfig,
    *,
    flights: int = 5000,
    flights_path: str | None = None,
    seed: int = 0,
    stride: int = 5,
    train_config: TrainConfig = TrainConfig(),
    out: str | os.PathLike[str] | None = None,
    record: str | os.PathLike[str] | None = None,
    progress: bool = True,
    flown: bool = True,
    vehicle: str = "quadrotor",
    kinds: tuple[str, ...] | None = None,
    stamp_error_share: float = 0.0,
    teachers: list[str | os.PathLike[str]] | None = None,
    init: str | os.PathLike[str] | None = None,
) -> LearnedModel:
    """Simulate (or read) flights, build windows, train, calibrate, and optionally save.

    ``init``: fine-tune this checkpoint (``"default"``: the shipped default) instead of training from a fresh
    initialisation (:func:`~hybridtraj.learned.train.train`'s ``init``; ``config`` must be its
    configuration); the record's ``init`` says which file it was (name, SHA-256) and what its own record
    said of its data and recipe.

    ``teachers``: checkpoints whose mean forecast enters the training targets with the weight
    ``train_config.distill`` (:class:`~hybridtraj.learned.train.TrainConfig`); the name ``"ensemble"``
    stands for the shipped ensemble's members (:func:`hybridtraj._paths.ensemble_model_paths`).

    ``stamp_error_share``: the share of flights whose inputs carry time-stamp errors
    (:func:`~hybridtraj.learned.dataset.stamp_errors`; 0: none; the shipped default: 0.125).

    ``flown``, ``vehicle`` and ``kinds`` (None: the simulator's default mix) go to
    :func:`~hybridtraj.synth.simulate_flights` (ignored with ``flights_path``). ``vehicle="mixed"``
    trains on a fleet of both vehicles (:data:`TRAIN_VEHICLES`), each split 80 / 10 / 10 by flight.

    With ``flights_path``, the record's ``data`` says what the file says of its flights: ``seed``, the
    simulation's (None where the file does not store it), ``flown`` and ``vehicle`` (None for the ideal
    curves, which no vehicle flew; ``flown`` None for files written before it was stored), and
    ``split_seed``, the ``seed`` given here (the split's, the truth jitter's and the input noise's). The
    file's times must cut into training windows (:func:`~hybridtraj.learned.dataset.grid_every`).
    ``out`` and ``record`` must be different files; both are checked before any work.
    """
    if not isinstance(config, ModelConfig):  # before hours of simulation, not after them
        raise TypeError(f"config must be a ModelConfig; got {type(config).__name__}")
    if not isinstance(train_config, _TRAIN_CONFIG):
        raise TypeError(f"train_config must be a TrainConfig; got {type(train_config).__name__}")
    if vehicle not in TRAIN_VEHICLES:
        raise ValidationError(f"vehicle must be one of {TRAIN_VEHICLES}; got {vehicle!r}")
    check_share("stamp_error_share", stamp_error_share, include_one=True)
    check_int("stride", stride, 1)
    check_int("seed", seed, 0)
    check_int("flights", flights, 1)
    if record is not None and Path(record).is_dir():
        raise ValidationError(f"record must name a file to write; got {str(record)!r}, a directory")
    if out is not None and Path(out).is_dir():
        raise ValidationError(f"out must name a checkpoint file to write; got {str(out)!r}, a directory")
    if out is not None and record is not None and same_file(out, record):
        raise ValidationError(
            f"record must name another file than out (the record would overwrite the checkpoint); got both {str(out)!r}"
        )
    if vehicle == "mixed" and (flights_path or not flown):
        raise ValidationError(
            "vehicle='mixed' simulates its own fleet of flown references; got "
            + (f"flights_path={flights_path!r}" if flights_path else "flown=False")
        )
    kinds = kinds or KINDS
    teacher_paths = resolve_teachers(teachers)
    if train_config.distill > 0 and not teacher_paths:
        raise ValidationError(f"distill={train_config.distill!r} needs teachers; got {teachers!r}")
    if teacher_paths and train_config.distill == 0:
        raise ValidationError(f"teachers need distill > 0 (they would be ignored); got teachers={teachers!r}")
    teacher_models = load_teachers(config, teacher_paths)  # before hours of simulation, not after
    init_model, init_meta = (None, None) if init is None else load_init(config, init)
    t0 = time.time()
    file_meta: dict[str, Any] = {}
    if flights_path:
        sim, file_meta = _read_flights(flights_path)
        grid_every(sim.times, f"{Path(flights_path).name}: its times")  # windows can be cut from them
        sims = [sim]
    elif vehicle == "mixed":
        if flights < 6:
            raise ValidationError(f"a mixed fleet needs at least 6 flights (3 per vehicle); got {flights}")
        half = flights // 2
        sims = [
            simulate_flights(half, seed=seed, vehicle="pointmass", kinds=kinds, every=GRID_EVERY),
            simulate_flights(
                flights - half, seed=seed + MIXED_SEED_OFFSET, vehicle="quadrotor", kinds=kinds, every=GRID_EVERY
            ),
        ]
    else:
        sims = [simulate_flights(flights, seed=seed, flown=flown, vehicle=vehicle, kinds=kinds, every=GRID_EVERY)]
    parts = [
        make_datasets(
            sim,
            config,
            seed=seed + k * MIXED_SEED_OFFSET,
            stride=stride,
            progress=progress,
            stamp_error_share=stamp_error_share,
        )
        for k, sim in enumerate(sims)
    ]
    # the flights of each simulation after those of the ones before it, alike in every split (one id, one flight)
    offsets = [sum(len(sim) for sim in sims[:k]) for k in range(len(sims))]
    ws, vs, ts = (
        parts[0] if len(parts) == 1 else tuple(concat_windows([p[i] for p in parts], offsets) for i in range(3))
    )
    data_minutes = (time.time() - t0) / 60
    if flights_path:  # what the file says of its flights: its own seed, and whether (and what) flew them
        file_flown = file_meta.get("flown")  # None: a file written before this was stored
        data_source = {
            "source": flights_path,
            "flown": file_flown,
            "vehicle": None if file_flown is False else sims[0].vehicle,
            "flights": len(sims[0]),
            "seed": file_meta.get("seed"),  # the simulation's
            "split_seed": seed,  # the split's, the jitter's and the input noise's
        }
    else:
        data_source = {
            "source": "hybridtraj.synth.simulate_flights",
            "flown": flown,
            "vehicle": "mixed" if len(sims) > 1 else (sims[0].vehicle if flown else None),
            "flights": sum(len(sim) for sim in sims),
            "seed": seed,
        }
    info: dict[str, Any] = {
        "data": {
            **data_source,
            "stride": stride,
            "split": "80/10/10 by flight",
            "kinds": sorted(set(str(k) for sim in sims for k in sim.kinds)),
            "kind_counts": dict(sorted(Counter(str(k) for sim in sims for k in sim.kinds).items())),
            "preparation_minutes": data_minutes,
            "max_noise": MAX_NOISE,  # of build_windows, which window_sets calls with its default
        }
    }
    info["data"]["envelope"] = envelope_statistics(ws.x, ws.noise, config.features)  # for the guard's bounds
    if stamp_error_share > 0:  # recorded only when used, so records of models trained without them read as before
        info["data"]["stamp_error_share"] = stamp_error_share
    if teacher_paths:
        info["distill"] = {
            "weight": train_config.distill,
            "teachers": [p.name for p in teacher_paths],  # identified by their hashes; as given below
            "teachers_argument": [str(t) for t in teachers or ()],
            "teacher_sha256": [hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in teacher_paths],
            "note": "train_rmse in the history is against the blended target; val_rmse against the truth",
        }
    if init_meta is not None:
        info["init"] = init_meta
    info["environment"] = environment()
    if len(sims) > 1:
        info["data"]["flights_per_vehicle"] = {sim.vehicle: len(sim) for sim in sims}
    del sims, parts
    t1 = time.time()
    model = train(
        config, ws, vs, train_config, progress=progress, info=info, teachers=teacher_models or None, init=init_model
    )
    if teacher_paths:
        model.info["distill"]["teacher_minutes"] = (  # type: ignore[index]
            (time.time() - t1) / 60 - float(model.info["minutes"])  # type: ignore[arg-type]
        )
    model.info["test_rmse_sim"] = window_rmse(model, ts)
    model.info["test_windows"] = len(ts)
    if out is not None:
        save_checkpoint(model, out)
    if record is not None:
        Path(record).parent.mkdir(parents=True, exist_ok=True)
        write_record(record, model.config, model.info)  # NumPy scalars (a stride of np.int64) as numbers
    return model


def run_grid(
    out_dir: str | os.PathLike[str],
    *,
    flights: int = 5000,
    seed: int = 0,
    stride: int = 5,
    train_config: TrainConfig = TrainConfig(),
    progress: bool = True,
) -> list[dict[str, object]]:
    """Train the paper's 24 configurations (:data:`PAPER_GRID`) and write their checkpoints (each with its
    training history in its ``info``) and a summary ``grid.json`` (rewritten whole after each one) to
    ``out_dir``. The paper's models predict absolute velocities or positions; here they sit behind the
    project's front end. Hours on two CPU cores at the default sizes."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, object]] = []
    for dataset in ("ideal", "flown"):
        sim = simulate_flights(flights, seed=seed, flown=dataset == "flown", every=GRID_EVERY)
        for features in ("pos", "vel"):
            base = ModelConfig(features=features, residual=False, uncertainty=False)
            ws, vs, ts = make_datasets(sim, base, seed=seed, stride=stride)
            for f_, norm, (h, layers), d_ in PAPER_GRID:
                if f_ != features or d_ != dataset:
                    continue
                cfg = ModelConfig(
                    features=features,
                    hidden_size=h,
                    num_layers=layers,
                    normalisation=norm,
                    residual=False,
                    uncertainty=False,
                )
                name = f"{dataset}_{features}_{norm}_{h}x{layers}"
                model = train(cfg, ws, vs, train_config, progress=progress, info={"grid": name})
                rmse = window_rmse(model, ts)
                save_checkpoint(model, out / f"{name}.npz")
                rows.append(
                    {
                        "name": name,
                        "config": cfg.to_dict(),
                        "test_rmse_sim": rmse,
                        "minutes": model.info["minutes"],
                        "epochs": len(model.info["history"]),  # type: ignore[arg-type]  # a list
                    }
                )
                write_json(out / "grid.json", rows)  # replaced whole after each configuration
    return rows
