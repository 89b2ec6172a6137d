"""Simulated flights on disk: :func:`save_flights` writes what ``hybridtraj simulate`` simulated, with its
seed and whether a vehicle flew it; :func:`load_flights` reads it back (no pickle) and checks every array."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from .._paths import replacing
from .._validation import check_int, describe
from ..exceptions import ValidationError
from ..physics.params import QuadrotorParams
from ..synth import SimulatedFlights
from ..synth.flights import ALL_KINDS, VEHICLES
from ..synth.vehicle import VehicleParams
from .checkpoint import read_npz

__all__ = ["save_flights", "load_flights"]


def save_flights(sim: SimulatedFlights, path: str | os.PathLike[str], seed: int, *, flown: bool = True) -> Path:
    """Write simulated flights (float32 truth, 0.1 s grid... as simulated) and their parameters to ``.npz``.

    ``seed`` and ``flown`` are what :func:`~hybridtraj.synth.simulate_flights` was given (``flown=False``:
    the ideal curves, which no vehicle flew); they are stored in the metadata with ``sim.vehicle``, the
    vehicle whose parameters were drawn, so that a model trained on the file can record them. The file is
    replaced whole (written under a temporary name beside it, then moved onto it).

    The truth is stored as float32: windows cut from the file differ from those of the same flights
    simulated in memory (``hybridtraj train --flights N --seed S``) by that rounding (micrometres in the
    targets), so a model trained on the file is close to, not bit for bit, the one trained from the seed."""
    seed = check_int("seed", seed, 0)  # what load_flights accepts back (and JSON can write: a Python int)
    if not isinstance(flown, (bool, np.bool_)):
        raise ValidationError(f"flown must be True or False; got {describe(flown)}")
    p = Path(path)
    if p.suffix != ".npz":
        p = p.with_name(p.name + ".npz")  # what numpy would write anyway
    prm = {f"param_{k}": np.broadcast_to(v, (len(sim),)) for k, v in asdict(sim.params).items()}
    meta = json.dumps(
        {
            "format": "hybridtraj-flights-1",
            "seed": seed,
            "flights": len(sim),
            "vehicle": sim.vehicle,
            "flown": bool(flown),
        }
    )
    arrays: dict[str, Any] = dict(
        times=sim.times,
        positions=sim.positions.astype(np.float32),
        velocities=sim.velocities.astype(np.float32),
        accelerations=sim.accelerations.astype(np.float32),
        kinds=sim.kinds.astype("U16"),
        metadata=np.frombuffer(meta.encode(), dtype=np.uint8),
        **prm,
    )
    # written beside the file under a temporary name and moved onto it: the old file or the whole new one
    with replacing(p) as tmp, tmp.open("xb") as fh:
        np.savez_compressed(fh, **arrays)
    return p


def load_flights(path: str | os.PathLike[str]) -> SimulatedFlights:
    """Read flights written by :func:`save_flights` (no pickle); a ValidationError names a file that is
    missing, damaged, or not such a file, and the array that does not fit: ``times`` (S,) finite and
    increasing, ``positions``, ``velocities``, ``accelerations`` (F, S, 3) finite, ``kinds`` (F,) reference
    shapes, every ``param_*`` of the vehicle (F,) finite real numbers."""
    return _read_flights(path)[0]


def _read_flights(path: str | os.PathLike[str]) -> tuple[SimulatedFlights, dict[str, Any]]:
    """:func:`load_flights`, and the file's metadata (its ``seed``, ``vehicle``, ``flown`` where stored)."""
    p = Path(path)
    if not p.is_file():
        what = "a directory" if p.is_dir() else "which does not exist"
        raise ValidationError(f"flights file: expected a file written by `hybridtraj simulate`; got {str(p)!r}, "
                              f"{what}")  # fmt: skip
    arrays = read_npz(p, "flights file (written by `hybridtraj simulate`)", ValidationError)
    meta: dict[str, Any] = {}
    if "metadata" in arrays:
        try:
            meta = json.loads(bytes(arrays["metadata"]).decode())
        except (UnicodeDecodeError, json.JSONDecodeError, TypeError, ValueError) as exc:
            raise ValidationError(f"{p.name}: its metadata is corrupt ({exc})") from None
        except RecursionError:
            raise ValidationError(f"{p.name}: its metadata is corrupt (JSON nested too deeply to read)") from None
    fmt = meta.get("format", "hybridtraj-flights-1") if isinstance(meta, dict) else None
    need = ("times", "positions", "velocities", "accelerations", "kinds")
    missing = [k for k in need if k not in arrays]
    if fmt != "hybridtraj-flights-1" or missing:
        # the format only where the file names one (a file without metadata is read as of the first format)
        said = [f"format {fmt!r}"] if "metadata" in arrays else []
        said += [f"missing {', '.join(missing)}"] if missing else []
        if "__metadata__" in arrays:  # what save_checkpoint writes
            said.append("it looks like a model checkpoint")
        raise ValidationError(f"{p.name} is not a flights file written by `hybridtraj simulate` ({'; '.join(said)})")
    vehicle = meta.get("vehicle", "pointmass")  # files written before the quadrotor existed
    if vehicle not in VEHICLES:
        raise ValidationError(f"{p.name}: the metadata's vehicle must be one of {VEHICLES}; got {vehicle!r:.60}")
    for key, ok, what in (
        ("seed", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0, "a non-negative integer"),
        ("flown", lambda v: isinstance(v, bool), "true or false"),
    ):
        if key in meta and not ok(meta[key]):
            raise ValidationError(f"{p.name}: the metadata's {key} must be {what}; got {meta[key]!r:.60}")
    _check_flight_arrays(p.name, arrays)
    values = {k[6:]: arrays[k] for k in arrays if k.startswith("param_")}
    kind = QuadrotorParams if vehicle == "quadrotor" else VehicleParams
    absent = [f"param_{f.name}" for f in fields(kind) if f.name not in values]
    if absent:  # the quadrotor's would otherwise be its defaults, not the flights' vehicles
        raise ValidationError(
            f"{p.name}: the {vehicle} flights' parameters must all be stored (one array per parameter); "
            f"missing {', '.join(absent)}"
        )
    prm: VehicleParams | QuadrotorParams
    try:
        prm = QuadrotorParams(**values) if vehicle == "quadrotor" else VehicleParams(**values)
        sim = SimulatedFlights(
            arrays["times"].astype(float),
            arrays["positions"].astype(float),
            arrays["velocities"].astype(float),
            arrays["accelerations"].astype(float),
            arrays["kinds"].astype(str),
            prm,
            vehicle,
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ValidationError):
            raise ValidationError(f"{p.name}: {exc}") from None
        raise ValidationError(f"{p.name}: the flights do not fit together ({type(exc).__name__}: {exc})") from None
    return sim, meta


def _check_flight_arrays(name: str, arrays: dict[str, np.ndarray]) -> None:
    """Raise ValidationError naming the file ``name`` and the array of a flights file that does not fit."""
    t = arrays["times"]
    if t.dtype.kind not in "iuf" or t.ndim != 1 or t.shape[0] < 1:
        raise ValidationError(f"{name}: times must be real numbers of shape (S,), S >= 1; got {t.dtype} {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        bad = (
            "non-finite"
            if not np.all(np.isfinite(t))
            else f"not increasing at sample {int(np.argmax(np.diff(t) <= 0)) + 1}"
        )
        raise ValidationError(f"{name}: times must be finite and strictly increasing; got {bad}")
    P = arrays["positions"]
    F, S = (P.shape[0] if P.ndim == 3 else -1), t.shape[0]
    for key in ("positions", "velocities", "accelerations"):
        a = arrays[key]
        if a.dtype.kind not in "iuf" or a.ndim != 3 or a.shape[1:] != (S, 3) or a.shape[0] != F or F < 1:
            want = f"({F}, {S}, 3)" if F >= 1 else f"(F, {S}, 3), F >= 1"
            raise ValidationError(
                f"{name}: {key} must be real numbers of shape {want} (flights, the samples of times, xyz); got "
                f"{a.dtype} {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            f, k, _ = np.argwhere(~np.isfinite(a))[0]
            raise ValidationError(f"{name}: {key} must be finite; got a non-finite value in flight {f} at sample {k}")
    kinds = arrays["kinds"]
    if kinds.dtype.kind not in "US" or kinds.shape != (F,):
        raise ValidationError(f"{name}: kinds must be {F} strings (one per flight); got {kinds.dtype} {kinds.shape}")
    unknown = sorted(set(kinds.astype(str).tolist()) - set(ALL_KINDS))
    if unknown:
        raise ValidationError(f"{name}: kinds must be reference shapes from {ALL_KINDS}; got {unknown[:5]}")
    for key in sorted(k for k in arrays if k.startswith("param_")):
        a = arrays[key]
        if a.dtype.kind not in "iuf" or a.shape != (F,):
            raise ValidationError(f"{name}: {key} must be {F} real numbers (one per flight); got {a.dtype} {a.shape}")
        if not np.all(np.isfinite(a)):
            f = int(np.argmax(~np.isfinite(a)))
            raise ValidationError(f"{name}: {key} must be finite; got {a[f]} for flight {f}")
