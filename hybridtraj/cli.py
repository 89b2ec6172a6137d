"""The ``hybridtraj`` command line.

hybridtraj demo                     forecasts on flights the package simulates: table and plot
hybridtraj compare LOG ...          the evaluation protocol on recorded logs (ULog, ROS bags, CSV, TUM, EuRoC)
hybridtraj predict LOG --out F.csv  a forecast at every sample of a log, streaming, as a node would
hybridtraj simulate --out F.npz     simulated training flights, reproducible from a seed
hybridtraj train --out M.npz        train a learned forecaster on simulated flights
hybridtraj grid --out DIR           the VECTOR paper's 24 training configurations
hybridtraj export --onnx M.onnx     a learned model as ONNX
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from .evaluation import NED_FAMILIES, Evaluation, InputCorruption, evaluate, flight_family, load_flight, resample
from .exceptions import ModelNotAvailableError, ValidationError
from .forecaster import Forecaster
from .predictor import METHODS, Predictor
from .types import Track

if TYPE_CHECKING:
    from .learned.train import TrainConfig

__all__ = ["main"]


def _forecasters(names: Sequence[str]) -> dict[str, Forecaster]:
    out: dict[str, Forecaster] = {}
    for n in names:
        out[n] = Predictor(n).forecaster
    return out


def _integer_arg(minimum: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer of at least ``minimum`` (``what`` words it in the message)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}; got {v}")
        return v

    return parse


def _number_arg(what: str, *, positive: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number that is non-negative (or ``positive``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number; got {text!r}") from None
        if not ((v > 0 if positive else v >= 0) and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"expected {what}; got {text}")
        return v

    return parse


_positive_int = _integer_arg(1, "a positive integer")
_seed = _integer_arg(0, "a non-negative integer")
_finite_non_negative = _number_arg("a finite non-negative number")
_positive_number = _number_arg("a positive finite number", positive=True)


def _output(path: str | None, option: str, *, folder: bool = False, plot: bool = False) -> None:
    """Refuse, before any work, an output ``path`` that cannot be written: a directory where a file is
    wanted, a parent that cannot be created, a plot format matplotlib does not write."""
    if path is None:
        return
    if not path:  # Path("") is the current folder: "got a directory" would mislead
        raise SystemExit(
            f"hybridtraj: {option}: expected a {'folder' if folder else 'file to write'}; got an empty path"
        )
    p = Path(path)
    try:
        is_dir, exists = p.is_dir(), p.exists()
    except OSError as exc:  # a name the file system refuses (too long, ...): said as the other refusals are
        raise SystemExit(f"hybridtraj: {option} {path}: cannot be written ({exc.strerror})") from None
    if not folder and is_dir:
        raise SystemExit(f"hybridtraj: {option} {path}: expected a file to write; got a directory")
    if folder and exists and not is_dir:
        raise SystemExit(f"hybridtraj: {option} {path}: expected a folder; got a file")
    if plot and p.suffix:
        from matplotlib.backend_bases import FigureCanvasBase

        kinds = FigureCanvasBase.get_supported_filetypes()
        if p.suffix[1:].lower() not in kinds:
            raise SystemExit(
                f"hybridtraj: {option} {path}: expected a suffix matplotlib writes ({', '.join(sorted(kinds))}); "
                f"got {p.suffix!r}"
            )
        if p.suffix[1:].lower() == "pgf":  # matplotlib lists it, but writes it only through a TeX system
            import shutil

            import matplotlib

            tex = matplotlib.rcParams["pgf.texsystem"]
            if shutil.which(tex) is None:
                raise SystemExit(f"hybridtraj: {option} {path}: a .pgf figure needs {tex}, which is not installed")
    parent = p if folder else p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"hybridtraj: {option} {path}: cannot create {str(parent)!r} ({exc.strerror})") from None
    if not os.access(parent, os.W_OK):
        raise SystemExit(f"hybridtraj: {option} {path}: {str(parent)!r} is not writable")


def _available_methods() -> list[str]:
    """The built-in methods this installation can run ("default" needs the shipped model), without
    "default+mirror" and "ensemble" (the same model again, with its mirror image or beside other networks, at
    two or more times the cost: only when asked for)."""
    from ._paths import default_model_path

    return [
        m
        for m in METHODS
        if m not in ("default+mirror", "ensemble") and (m != "default" or default_model_path().is_file())
    ]


def _methods_arg(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in METHODS]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise argparse.ArgumentTypeError(f"--methods names each method once; got {', '.join(twice)} twice")
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"--methods takes a comma-separated list from {', '.join(METHODS)}; got {text!r}"
        )
    return names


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
        from .plotting import plot_evaluation

        for out in plot_evaluation(ev, flights, forecasters, args.plot, title=title):
            print(f"wrote {out}")


def _cmd_demo(args: argparse.Namespace) -> int:
    args.methods = args.methods or _available_methods()
    from .synth import KINDS, simulate_flights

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
    tracks = _load_logs(args.logs, args.topic or [], time_scale=args.time_scale, index=args.index, families=families)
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


def _families(paths: Sequence[str]) -> list[str]:
    """The family of each log for the per-family tables: the prefix of its name before the first underscore
    (:func:`~hybridtraj.evaluation.flight_family`), where the name is the file's stem or, for files of one
    name in several directories (EuRoC's ``<sequence>/mav0/<sensor>/data.csv``), the nearest directory
    whose name tells it from the others."""
    ps = [Path(p).resolve() for p in paths]
    out = []
    for p in ps:
        others = [q for q in ps if q.name == p.name and q != p]
        name = p.stem
        for level, parent in enumerate(p.parents if others else ()):
            if all(level >= len(q.parents) or q.parents[level].name != parent.name for q in others):
                name = parent.name
                break
        out.append(flight_family(name))
    return out


def _load_logs(
    paths: Sequence[str],
    topics: Sequence[str],
    protocol_frames: bool = True,
    time_scale: float = 1.0,
    index: int | None = None,
    families: Sequence[str] | None = None,
) -> list[Track]:
    """Logs as tracks: flight CSVs (t,x,y,z) through load_flight, other formats through load_track.

    ``families`` (one per path; None: each file name's prefix) decide, with ``protocol_frames``, which flight
    CSVs are NED and turned into ENU: those whose reported family is NED, or whose file name's is.

    ``topics`` holds at most one ULog topic (for the ULog files) and one other topic (for the bags); each
    must be used by some log. A ULog topic's name given where no log is a ULog file is a bag's topic.
    ``time_scale`` (seconds per unit of the time column) applies to the CSV and TUM logs, and there must be one;
    ``index`` (the pose of a PoseArray topic) to the bags, and there must be one.
    """
    from .io import detect_format, load_track
    from .io.ulog import ULOG_TOPICS

    formats = {}
    for path in paths:
        try:
            formats[path] = detect_format(path)
        except (ValueError, TypeError, FileNotFoundError) as exc:
            raise SystemExit(f"hybridtraj: cannot read {path}: {exc}") from None
    any_ulog = "ulog" in formats.values()
    ulog_topics = [t for t in topics if t in ULOG_TOPICS and any_ulog]
    bag_topics = [t for t in topics if t not in ulog_topics]
    if len(ulog_topics) > 1 or len(bag_topics) > 1:
        _bad_options(f"--topic takes one ULog topic and one bag topic at most; got {', '.join(topics)}")
    any_bag = any(f in ("ros1", "ros2") for f in formats.values())
    if bag_topics and any_ulog and not any_bag:  # a ULog topic hybridtraj does not read, not a bag's
        _bad_options(
            f"--topic {bag_topics[0]} is not a ULog topic hybridtraj reads (and no log is a bag); ULog files give "
            f"a track from {' or '.join(ULOG_TOPICS)}"
        )
    if index is not None and not any_bag:
        _bad_options(f"--index {index} applies to none of the logs (bags with a geometry_msgs/msg/PoseArray topic)")
    if time_scale != 1.0 and not any(f in ("csv", "tum") for f in formats.values()):
        _bad_options(
            f"--time-scale {time_scale:g} applies to none of the logs (CSV and TUM logs have it; the others state "
            "their time unit)"
        )
    from .io.rosbag import IndexNotApplicable

    tracks: list[Track] = []
    used: set[str | None] = set()
    indexed = False
    for i, path in enumerate(paths):
        try:
            fmt = formats[path]
            scale = time_scale if fmt in ("csv", "tum") else 1.0
            choices = {"ulog": ulog_topics, "ros1": bag_topics, "ros2": bag_topics}.get(fmt, [])
            topic = choices[0] if choices else None
            used.add(topic)
            # for the protocol (compare), a flight CSV keeps the family rule of load_flight: NED families are
            # turned into ENU; a forecast of a log (predict) stays in the log's own frame
            if fmt == "csv" and protocol_frames:
                # NED by the family reported (EuRoC-style data.csv under ansfl/) or by the file's own name
                # (ansfl_vertical_1.csv under run1/, which the report names after its directory)
                named = None if families is None or families[i] not in NED_FAMILIES else families[i]
                tracks.append(load_flight(path, time_scale=scale, family=named))
            else:
                bag_index = index if fmt in ("ros1", "ros2") else None
                try:
                    tracks.append(load_track(path, topic, time_scale=scale, index=bag_index))
                    indexed |= bag_index is not None
                except IndexNotApplicable:  # a bag without a PoseArray topic: the index is another bag's
                    tracks.append(load_track(path, topic, time_scale=scale))
        except (ValueError, TypeError, FileNotFoundError) as exc:
            raise SystemExit(f"hybridtraj: cannot read {path}: {exc}") from None
    if unused := [t for t in topics if t not in used]:
        _bad_options(f"--topic {unused[0]} applies to none of the logs (ULog files and bags have topics)")
    if index is not None and not indexed:
        _bad_options(f"--index {index} applies to none of the logs (bags with a geometry_msgs/msg/PoseArray topic)")
    return tracks


def _bad_options(message: str) -> NoReturn:
    """End the command with status 2, as for any option that does not fit (status 1 is for a log or an
    output that cannot be used)."""
    print(f"hybridtraj: {message}", file=sys.stderr)
    raise SystemExit(2)


PREDICT_COLUMNS = ("t", "k", "t_forecast", "x", "y", "z", "sxx", "syy", "szz")


def _cmd_predict(args: argparse.Namespace) -> int:
    import warnings

    from tqdm import tqdm

    topics = [] if args.topic is None else [args.topic]
    (track,) = _load_logs([args.log], topics, protocol_frames=False, time_scale=args.time_scale, index=args.index)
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


def _below_one(text: str, zero_ok: bool) -> float:
    what = "a number in [0, 1)" if zero_ok else "a fraction in (0, 1)"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
    if not ((v >= 0.0 if zero_ok else v > 0.0) and v < 1.0):
        raise argparse.ArgumentTypeError(f"expected {what}; got {v:g}")
    return v


def _fraction(text: str) -> float:
    return _below_one(text, zero_ok=False)


def _unit_interval(text: str) -> float:
    return _below_one(text, zero_ok=True)


def _kinds(text: str) -> tuple[str, ...]:
    from .synth.flights import ALL_KINDS

    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in ALL_KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list from {','.join(ALL_KINDS)}; got {text!r}"
            + (f" ({', '.join(bad)} unknown)" if bad else "")
        )
    return kinds


def _time_scale_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--time-scale",
        type=_positive_number,
        default=1.0,
        help="seconds per unit of the time column of CSV and TUM logs (1e-9: nanoseconds; default 1)",
    )


def _index_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--index",
        type=_integer_arg(0, "a non-negative integer"),
        default=None,
        help="which pose of a bag's geometry_msgs/msg/PoseArray topic to read (one target of several; from 0)",
    )


def _kinds_option(parser: argparse.ArgumentParser) -> None:
    from .synth.flights import KINDS

    parser.add_argument(
        "--kinds",
        type=_kinds,
        default=None,
        help=f"reference shapes, comma-separated; a kind listed twice gets two shares (default: {','.join(KINDS)})",
    )


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .learned.pipeline import save_flights
    from .synth import KINDS, simulate_flights

    if args.ideal and args.vehicle is not None:
        print(
            "hybridtraj simulate: --ideal writes the ideal curves, which no vehicle flies; got --vehicle "
            f"{args.vehicle}",
            file=sys.stderr,
        )
        return 2
    from .learned.dataset import check_sampling

    check_sampling(args.rate, args.duration)  # flights that cannot be trained on are refused (status 2)
    args.vehicle = "quadrotor" if args.vehicle is None else args.vehicle
    sim = simulate_flights(
        args.flights,
        duration=args.duration,
        rate=args.rate,
        seed=args.seed,
        flown=not args.ideal,
        vehicle=args.vehicle,
        kinds=args.kinds or KINDS,
    )
    out = save_flights(sim, args.out, args.seed, flown=not args.ideal)
    how = "ideal curves" if args.ideal else f"flown by the {args.vehicle} model"
    print(f"wrote {len(sim)} flights of {args.duration:g} s at {args.rate:g} Hz ({how}) to {out}")
    return 0


def _train_config(command: str, kind: Callable[..., TrainConfig], **options: object) -> TrainConfig:
    """``kind(**options)`` (the TrainConfig class), or the end of ``command`` with status 2 and the refusal
    worded with the options' names (``--anneal-epoch`` for ``anneal_epoch``): values that each option's
    parser takes may still not fit together (``--anneal-epoch`` after the last of ``--epochs``) or exceed
    what torch takes (a ``--seed`` over 2**64 - 1)."""
    try:
        return kind(**options)
    except ValueError as exc:
        text = str(exc)
        for name in sorted(options, key=len, reverse=True):
            text = re.sub(rf"(?<![\w-]){name}(?!\w)", "--" + name.replace("_", "-"), text)
        print(f"hybridtraj {command}: {text}", file=sys.stderr)
        raise SystemExit(2) from None


def _cmd_train(args: argparse.Namespace) -> int:
    from .learned.model import ModelConfig
    from .learned.pipeline import train_model
    from .learned.train import TrainConfig

    cfg = ModelConfig(
        features=args.features,
        hidden_size=args.hidden,
        num_layers=args.layers,
        cell=args.cell,
        bidirectional=args.bidirectional,
        residual=not args.absolute,
        baseline=args.baseline,
        normalisation=args.normalisation,
        dropout=args.dropout,
        frame=args.frame,
        offset=args.offset,
    )
    if args.data is not None:
        given = [
            opt
            for opt, set_ in (
                ("--flights", args.flights is not None),
                ("--vehicle", args.vehicle is not None),
                ("--kinds", args.kinds is not None),
                ("--ideal", args.ideal),
            )
            if set_
        ]
        if given:
            print(
                f"hybridtraj train: --data trains on the flights in {args.data}; {', '.join(given)} would simulate "
                "other flights and would be ignored (leave them out, or leave out --data)",
                file=sys.stderr,
            )
            return 2
    if args.ideal and args.vehicle is not None:  # as simulate refuses it
        print(
            "hybridtraj train: --ideal trains on the ideal curves, which no vehicle flies; got --vehicle "
            f"{args.vehicle}",
            file=sys.stderr,
        )
        return 2
    args.flights = 5000 if args.flights is None else args.flights
    args.vehicle = "quadrotor" if args.vehicle is None else args.vehicle
    if args.anneal_at is not None and args.max_minutes is None:
        print("hybridtraj train: --anneal-at needs --max-minutes (it is a share of the time budget)", file=sys.stderr)
        return 2
    if args.anneal_at is not None and args.anneal_epoch is not None:
        print("hybridtraj train: --anneal-at and --anneal-epoch set the same drop; give one", file=sys.stderr)
        return 2
    if bool(args.teachers) != (args.distill > 0):
        print(
            "hybridtraj train: --teachers and --distill go together (distillation needs both); got "
            f"--teachers {','.join(args.teachers or []) or '(none)'} and --distill {args.distill:g}",
            file=sys.stderr,
        )
        return 2
    if args.teachers:
        from .learned.pipeline import load_teachers, resolve_teachers

        try:  # what train_model checks first, said here without a traceback
            load_teachers(cfg, resolve_teachers(args.teachers))
        except ValueError as exc:  # a missing file, no checkpoint (CheckpointError), another input
            print(f"hybridtraj train: {exc}", file=sys.stderr)
            return 2
    tc = _train_config(
        "train",
        TrainConfig,
        epochs=args.epochs,
        batch_size=args.batch_size,
        seed=args.seed,
        max_minutes=args.max_minutes,
        anneal_at=args.anneal_at,
        anneal_epoch=args.anneal_epoch,
        ema=args.ema,
        distill=args.distill,
        **({} if args.threads is None else {"threads": args.threads}),
    )
    model = train_model(
        cfg,
        flights=args.flights,
        flights_path=args.data,
        seed=args.seed,
        stride=args.stride,
        train_config=tc,
        out=args.out,
        record=args.record,
        progress=not args.quiet,
        flown=not args.ideal,
        vehicle=args.vehicle,
        kinds=args.kinds,
        stamp_error_share=args.stamp_errors,
        teachers=args.teachers,
    )
    print(
        f"trained {cfg.cell}{cfg.hidden_size}x{cfg.num_layers} in {model.info['minutes']:.1f} min: "
        f"validation RMSE {model.info['best_val_rmse']:.3f} m, test RMSE {model.info['test_rmse_sim']:.3f} m "
        f"(simulated flights); wrote {args.out}"
    )
    return 0


def _cmd_grid(args: argparse.Namespace) -> int:
    from .learned.pipeline import run_grid
    from .learned.train import TrainConfig

    tc = _train_config("grid", TrainConfig, epochs=args.epochs, seed=args.seed, max_minutes=args.max_minutes)
    rows = run_grid(args.out, flights=args.flights, seed=args.seed, train_config=tc, progress=not args.quiet)
    for r in rows:
        print(f"{r['name']:<28} test RMSE (simulated) {r['test_rmse_sim']:.3f} m  ({r['minutes']:.1f} min)")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from ._paths import default_model_path
    from .learned import load_checkpoint
    from .learned.export import export_onnx

    src = args.model or str(default_model_path())
    out = export_onnx(load_checkpoint(src), args.onnx)
    print(f"wrote {out} (from {src})")
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hybridtraj", description="Drone trajectory forecasts and comparisons.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser, plot_default: str | None) -> None:
        sp.add_argument(
            "--methods",
            type=_methods_arg,
            default=None,
            help="comma-separated methods (default: cv,ca,poly,quadrotor,default where available; default+mirror "
            "and ensemble only when named)",
        )
        sp.add_argument(
            "--noise",
            type=_finite_non_negative,
            default=0.05,
            help="standard deviation of the Gaussian noise added to the inputs (m; default 0.05)",
        )
        sp.add_argument("--seed", type=_seed, default=0)
        sp.add_argument("--json", default=None, help="write the figures as JSON here")
        sp.add_argument(
            "--plot",
            default=plot_default,
            help="write figures (PNG/PDF/SVG by the suffix): PATH gets the longest flight's busiest 12 s in 3-D "
            "with forecasts and the error against horizon; PATH with _time before the suffix (out.png -> "
            "out_time.png) gets that flight's 1 s error of every method and its true speed against time"
            + (f" (default {plot_default})" if plot_default else " (default: no figures)"),
        )

    d = sub.add_parser("demo", help="compare the forecasters on flights the package simulates")
    d.add_argument("--flights", type=_positive_int, default=2, help="flights of each kind (default 2)")
    common(d, "hybridtraj_demo.png")
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser("compare", help="the evaluation protocol on recorded logs (ULog, ROS bags, CSV, TUM, EuRoC)")
    c.add_argument("logs", nargs="+", help="log files or ROS 2 bag directories")
    c.add_argument(
        "--topic",
        action="append",
        default=None,
        help="topic of the bags, and/or (given again) vehicle_local_position or vehicle_odometry for ULog files",
    )
    c.add_argument(
        "--stride", type=_positive_int, default=1, help="grid samples between windows (default 1: every window)"
    )
    _time_scale_option(c)
    _index_option(c)
    common(c, None)
    c.set_defaults(func=_cmd_compare)

    pr = sub.add_parser("predict", help="a forecast at every sample of a log, streaming, written as CSV")
    pr.add_argument("log", help="log file or ROS 2 bag directory")
    pr.add_argument(
        "--out",
        required=True,
        help="CSV to write: " + ",".join(PREDICT_COLUMNS) + " (sxx, syy, szz: the position variances, m^2)",
    )
    pr.add_argument("--method", default="cv", choices=METHODS, help="forecaster (default: cv)")
    pr.add_argument("--topic", default=None, help="ULog topic or bag topic to read (ULog files and bags only)")
    _time_scale_option(pr)
    _index_option(pr)
    pr.set_defaults(func=_cmd_predict)

    s = sub.add_parser("simulate", help="write simulated flights to a .npz file")
    s.add_argument("--flights", type=_positive_int, default=5000, help="flights to simulate (default 5000)")
    s.add_argument(
        "--duration", type=_positive_number, default=60.0, help="seconds per flight (3 at least; default 60)"
    )
    s.add_argument("--rate", type=_positive_number, default=100.0, help="Hz (a multiple of 10; default 100)")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument(
        "--vehicle",
        default=None,
        choices=["quadrotor", "pointmass"],
        help="what flies the references (default quadrotor)",
    )
    _kinds_option(s)
    s.add_argument("--ideal", action="store_true", help="write the ideal curves, not flown ones")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_simulate)

    t = sub.add_parser("train", help="train a learned forecaster on simulated flights")
    t.add_argument("--out", required=True, help="checkpoint to write (.npz)")
    t.add_argument("--record", default=None, help="JSON record of configuration, data and metrics")
    t.add_argument(
        "--data",
        default=None,
        help="flights written by `hybridtraj simulate` (default: simulate; the file's float32 truth makes "
        "windows within micrometres of, not bit for bit, those of the same seed simulated here)",
    )
    t.add_argument("--flights", type=_positive_int, default=None, help="flights to simulate (default 5000)")
    t.add_argument("--stride", type=_positive_int, default=5, help="grid samples between training windows")
    t.add_argument(
        "--features", default="vel+acc+levels", choices=["vel", "pos", "vel+acc", "vel+acc+levels", "bank", "raw"]
    )
    t.add_argument("--hidden", type=_positive_int, default=64)
    t.add_argument("--layers", type=_positive_int, default=2)
    t.add_argument("--cell", default="gru", choices=["gru", "lstm"])
    t.add_argument("--bidirectional", action="store_true")
    t.add_argument("--absolute", action="store_true", help="predict absolute velocities, not residuals")
    t.add_argument("--baseline", default="cv", choices=["cv", "quadrotor"], help="what the residuals correct")
    t.add_argument("--normalisation", default="white", choices=["white", "max"])
    t.add_argument(
        "--epochs", type=_positive_int, default=200, help="most epochs (early stopping may end sooner; default 200)"
    )
    t.add_argument("--batch-size", type=_positive_int, default=256)
    t.add_argument("--max-minutes", type=_positive_number, default=None)
    t.add_argument("--threads", type=_positive_int, default=None, help="CPU threads torch trains with (default 2)")
    t.add_argument(
        "--anneal-at",
        type=_fraction,
        default=None,
        help="with --max-minutes: after this share of the budget, the learning rate drops by StepLR's gamma",
    )
    t.add_argument(
        "--anneal-epoch",
        type=_positive_int,
        default=None,
        help="the same drop after this many epochs: with --epochs, replays a timed run from its record "
        "(annealed_after_epoch, and the number of epochs in its history)",
    )
    t.add_argument(
        "--ema",
        type=_fraction,
        default=None,
        help="keep an exponential moving average of the weights with this decay per step (e.g. 0.9998), "
        "and validate, keep and return it",
    )
    t.add_argument(
        "--teachers",
        type=lambda s: [p for p in s.split(",") if p],
        default=None,
        metavar="A.npz,B.npz|ensemble",
        help="checkpoints whose mean forecast enters the training targets (distillation; 'ensemble': the "
        "shipped ensemble's members); needs --distill",
    )
    t.add_argument(
        "--distill",
        type=_unit_interval,
        default=0.0,
        metavar="W",
        help="with --teachers: the weight in [0, 1) of the teachers' mean forecast in every training target "
        "(the truth has 1 - W; default 0)",
    )
    t.add_argument(
        "--frame",
        default="world",
        choices=["world", "heading"],
        help="axes of the features: the world's, or each history's heading (yaw of its last velocity)",
    )
    t.add_argument("--dropout", type=_unit_interval, default=0.5, help="between stacked layers (the paper: 0.5)")
    t.add_argument(
        "--offset",
        action="store_true",
        help="a head that corrects the filtered start position (runs on the torch engine, not the fused pass)",
    )
    t.add_argument(
        "--stamp-errors",
        type=_unit_interval,
        default=0.0,
        metavar="SHARE",
        help="share of the flights whose input samples carry time-stamp errors (logged late or early: up to "
        "30-80 ms on 10-40%% of their samples; default 0)",
    )
    t.add_argument("--seed", type=_seed, default=0)
    t.add_argument("--quiet", action="store_true")
    t.add_argument("--ideal", action="store_true", help="train on the ideal curves, not the flown ones")
    t.add_argument(
        "--vehicle",
        default=None,
        choices=["quadrotor", "pointmass", "mixed"],
        help="what flies the references (default quadrotor; mixed: half the flights each)",
    )
    _kinds_option(t)
    t.set_defaults(func=_cmd_train)

    g = sub.add_parser("grid", help="train the VECTOR paper's 24 configurations (hours on a CPU)")
    g.add_argument("--out", required=True, help="folder for checkpoints and grid.json")
    g.add_argument("--flights", type=_positive_int, default=5000, help="flights to simulate (default 5000)")
    g.add_argument("--epochs", type=_positive_int, default=200, help="most epochs per configuration (default 200)")
    g.add_argument("--max-minutes", type=_positive_number, default=None, help="per configuration")
    g.add_argument("--seed", type=_seed, default=0)
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=_cmd_grid)

    x = sub.add_parser("export", help="write a learned model as ONNX")
    x.add_argument("--onnx", required=True, help="the .onnx file to write")
    x.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    x.set_defaults(func=_cmd_export)
    return p


_PACKAGE = Path(__file__).resolve().parent


def _warning_printer(command: str) -> Callable[..., None]:
    """``warnings.showwarning`` for a command: the library's own warnings (a log's invalid samples, a
    repaired time stamp) as one line that names the command, not Python's file, line and source line;
    any other warning as Python shows it."""
    default = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int, *rest: object) -> None:
        try:  # the library's own: a UserWarning it raised (not numpy's RuntimeWarning, nor a deprecation)
            ours = issubclass(category, UserWarning) and Path(filename).resolve().is_relative_to(_PACKAGE)
        except (OSError, ValueError, TypeError):
            ours = False
        if ours:
            print(f"hybridtraj {command}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, *rest)  # type: ignore[arg-type]

    return show


def main(argv: Sequence[str] | None = None, *, plain_warnings: bool | None = None) -> int:
    """Entry point of the console script: the command in ``argv`` (None: the command line's own).

    ``plain_warnings``: print the library's warnings as one line that names the command (None: when
    ``argv`` is None, i.e. run as the console script; a caller that passes ``argv`` keeps Python's
    warnings machinery, e.g. to catch them)."""
    args = _parser().parse_args(argv)
    plain = argv is None if plain_warnings is None else plain_warnings
    if not plain:
        return _run(args)
    with warnings.catch_warnings():
        warnings.showwarning = _warning_printer(args.command)
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its outputs checked first, the library's errors as a message."""
    try:
        # outputs that cannot be written are refused before the work, not after it
        _output(getattr(args, "json", None), "--json")
        _output(getattr(args, "plot", None), "--plot", plot=True)
        if getattr(args, "plot", None):  # and the companion figure beside it (out.png -> out_time.png)
            _output(str(_time_figure(args.plot)), f"--plot {args.plot}: its second figure,")
        _output(getattr(args, "out", None), "--out", folder=args.command == "grid")
        _output(getattr(args, "record", None), "--record")
        _output(getattr(args, "onnx", None), "--onnx")
        return int(args.func(args))
    except (ValidationError, ModelNotAvailableError) as exc:  # the library's own errors: a message, not a traceback
        print(f"hybridtraj {args.command}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output that could not be written after all (a full disk, a dangling link): status 1
        print(f"hybridtraj {args.command}: {exc}", file=sys.stderr)
        return 1


def _time_figure(plot: str) -> Path:
    """Where ``--plot PATH`` writes its second figure (plotting's name for it, ``.png`` added to a bare name as
    plotting saves one)."""
    from .plotting import time_figure_path

    p = time_figure_path(plot)
    return p if p.suffix else p.with_name(p.name + ".png")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
