"""The evaluation commands: ``demo`` (the forecasters on flights the package simulates), ``compare`` (the
evaluation protocol on recorded logs) and ``predict`` (a forecast at every sample of a log, streaming)."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..evaluation import Evaluation, InputCorruption, evaluate, resample
from ..forecaster import Forecaster
from ..predictor import METHODS, Predictor
from ..types import Track
from ._logs import _families, _load_logs

#: The columns ``predict`` writes: the sample's time, the step, the forecast time, the position (m) and its
#: variances (m^2).
PREDICT_COLUMNS = ("t", "k", "t_forecast", "x", "y", "z", "sxx", "syy", "szz")


def _forecasters(names: Sequence[str]) -> dict[str, Forecaster]:
    out: dict[str, Forecaster] = {}
    for n in names:
        out[n] = Predictor(n).forecaster
    return out


def _available_methods() -> list[str]:
    """The built-in methods this installation can run ("default" needs the shipped model), without
    "default+mirror" and "ensemble" (the same model again, with its mirror image or beside other networks, at
    two or more times the cost: only when asked for)."""
    from .._paths import default_model_path

    return [
        m
        for m in METHODS
        if m not in ("default+mirror", "ensemble") and (m != "default" or default_model_path().is_file())
    ]


def _to_json(ev: Evaluation) -> dict[str, object]:
    methods = {}
    for m in ev.methods:
        fams = {f: ev.families[f][m].summary for f in ev.families}
        steps = np.mean([np.asarray(s["rmse_by_step"]) for s in fams.values()], axis=0)
        methods[m] = {
            "rmse": ev.score(m, "rmse"),
            "ade": ev.score(m, "ade"),
            "fde": ev.score(m, "fde"),
            "rmse_by_step": steps.tolist(),
            "coverage": ev.score(m, "coverage"),
            "families": fams,
        }
    return {
        "methods": methods,
        "windows": int(sum(ev.windows.values())),
        "windows_by_family": ev.windows,
        "noise_std": ev.corruption.noise_std,
    }


def _report(
    ev: Evaluation,
    args: argparse.Namespace,
    flights: list[tuple[str, Track]],
    forecasters: dict[str, Forecaster],
    title: str,
) -> None:
    print(ev.table(("rmse", "ade", "fde", "coverage")))
    print(ev.step_table())
    if args.json:
        Path(args.json).write_text(json.dumps(_to_json(ev), indent=2))
        print(f"wrote {args.json}")
    if args.plot:
        from ..plotting import plot_evaluation

        for out in plot_evaluation(ev, flights, forecasters, args.plot, title=title):
            print(f"wrote {out}")


def _cmd_demo(args: argparse.Namespace) -> int:
    args.methods = args.methods or _available_methods()
    from ..synth import KINDS, simulate_flights

    sim = simulate_flights(len(KINDS) * args.flights, duration=60.0, rate=100.0, seed=args.seed)
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(len(sim))]
    print(f"{len(flights)} simulated flights of 60 s at 100 Hz ({', '.join(KINDS)}), input noise {args.noise} m")
    fcs = _forecasters(args.methods)
    ev = evaluate(fcs, flights, InputCorruption(noise_std=args.noise), stride=5, seed=args.seed, progress=True)
    _report(ev, args, flights, fcs, "hybridtraj demo")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    args.methods = args.methods or _available_methods()
    families = _families(args.logs)
    tracks = _load_logs(
        args.logs,
        args.topic or [],
        time_scale=args.time_scale,
        index=args.index,
        families=families,
        keep_resets=args.keep_resets,
    )
    flights = list(zip(families, tracks, strict=True))
    fcs = _forecasters(args.methods)
    ev = evaluate(
        fcs, flights, InputCorruption(noise_std=args.noise), stride=args.stride, seed=args.seed, progress=True
    )
    if sum(ev.windows.values()) == 0:  # the logs cannot be used: status 1
        print(
            "hybridtraj compare: no log is long enough for one window (2 s of history and 1 s of forecast "
            "at 0.1 s); nothing to compare",
            file=sys.stderr,
        )
        return 1
    short = [f"{path} ({tr.times[-1] - tr.times[0]:.3g} s)" for path, tr in zip(args.logs, tracks, strict=True)]
    short = [s for s, tr in zip(short, tracks, strict=True) if resample(tr)[0].shape[0] < 31]
    if short:  # the others give the tables; say which logs they leave out
        warnings.warn(
            f"{len(short)} of {len(tracks)} logs are too short for one window (2 s of history "
            f"and 1 s of forecast at 0.1 s) and are left out of the tables: {', '.join(short)}",
            stacklevel=1,
        )
    _report(ev, args, flights, fcs, "hybridtraj compare")
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    topics = [] if args.topic is None else [args.topic]
    (track,) = _load_logs(
        [args.log],
        topics,
        protocol_frames=False,
        time_scale=args.time_scale,
        index=args.index,
        keep_resets=args.keep_resets,
    )
    predictor = Predictor(args.method)  # no shipped model for "default": a library error, status 2 (main)
    rows: list[np.ndarray] = []
    rejected = 0
    steps = np.arange(1, predictor.steps + 1, dtype=np.float64)
    for t, p in tqdm(zip(track.times, track.positions, strict=True), total=len(track), desc="forecasts", disable=None):
        try:
            predictor.update(float(t), p)
        except (ValueError, TypeError):
            rejected += 1  # a node would log the sample and carry on
            continue
        if predictor.stream_length < predictor.min_samples:
            continue  # warming up
        f = predictor.forecast()
        var = (
            np.full((f.horizon, 3), np.nan) if f.position_cov is None else np.diagonal(f.position_cov, axis1=1, axis2=2)
        )
        rows.append(np.column_stack([np.full(f.horizon, t), steps[: f.horizon], f.times, f.positions, var]))
    if rejected:
        warnings.warn(f"{args.log}: the stream rejected {rejected} of {len(track)} samples", stacklevel=1)
    if not rows:  # the log cannot be used: status 1, as compare's without a window
        print(
            f"hybridtraj predict: {args.log}: no forecast: {len(track)} samples ({rejected} rejected), and a "
            f"forecast needs {predictor.min_samples}; nothing written",
            file=sys.stderr,
        )
        return 1
    table = np.concatenate(rows)
    fmt = ["%.17g", "%d"] + ["%.17g"] * (len(PREDICT_COLUMNS) - 2)
    np.savetxt(args.out, table, fmt=fmt, delimiter=",", header=",".join(PREDICT_COLUMNS), comments="")
    print(
        f"{track.name}: {len(track)} samples, {len(rows)} forecasts of {predictor.steps} steps ({predictor.method}), "
        f"{rejected} samples rejected; wrote {args.out}"
    )
    return 0
