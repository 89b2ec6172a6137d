"""The data and training commands: ``simulate`` (training flights, reproducible from a seed), ``train`` (a
learned forecaster), ``grid`` (the VECTOR paper's 24 configurations) and ``export`` (a learned model as
ONNX). torch is imported when one of them runs, not when the command line starts."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..learned.train import TrainConfig


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ..learned.pipeline import save_flights
    from ..synth import KINDS, simulate_flights

    if args.ideal and args.vehicle is not None:
        print(
            "hybridtraj simulate: --ideal writes the ideal curves, which no vehicle flies; got --vehicle "
            f"{args.vehicle}",
            file=sys.stderr,
        )
        return 2
    from ..learned.dataset import check_sampling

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
    from ..learned.model import ModelConfig
    from ..learned.pipeline import train_model
    from ..learned.train import TrainConfig

    if args.absolute and args.baseline is not None:  # an absolute model has no baseline: it would be ignored
        print(
            f"hybridtraj train: --baseline {args.baseline} is what residuals correct; --absolute predicts absolute "
            "velocities, which have no baseline (leave out one of the two)",
            file=sys.stderr,
        )
        return 2
    cfg = ModelConfig(
        features=args.features,
        hidden_size=args.hidden,
        num_layers=args.layers,
        cell=args.cell,
        bidirectional=args.bidirectional,
        residual=not args.absolute,
        baseline="cv" if args.baseline is None else args.baseline,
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
        from ..learned.pipeline import load_teachers, resolve_teachers

        try:  # what train_model checks first, said here without a traceback
            load_teachers(cfg, resolve_teachers(args.teachers))
        except ValueError as exc:  # a missing file, no checkpoint (CheckpointError), another input
            print(f"hybridtraj train: {exc}", file=sys.stderr)
            return 2
    if args.init is not None:
        from ..learned.pipeline import load_init

        try:  # what train_model checks first, said here without a traceback
            load_init(cfg, args.init)
        except ValueError as exc:  # a missing file, no checkpoint (CheckpointError), another configuration
            print(f"hybridtraj train: {exc}", file=sys.stderr)
            return 2
    tc = _train_config(
        "train",
        TrainConfig,
        epochs=args.epochs,
        lr=args.lr,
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
        init=args.init,
    )
    print(
        f"trained {cfg.cell}{cfg.hidden_size}x{cfg.num_layers} in {model.info['minutes']:.1f} min: "
        f"validation RMSE {model.info['best_val_rmse']:.3f} m, test RMSE {model.info['test_rmse_sim']:.3f} m "
        f"(simulated flights); wrote {args.out}"
    )
    return 0


def _cmd_grid(args: argparse.Namespace) -> int:
    from ..learned.pipeline import run_grid
    from ..learned.train import TrainConfig

    tc = _train_config(
        "grid",
        TrainConfig,
        epochs=args.epochs,
        seed=args.seed,
        max_minutes=args.max_minutes,
        **({} if args.threads is None else {"threads": args.threads}),
    )
    rows = run_grid(args.out, flights=args.flights, seed=args.seed, train_config=tc, progress=not args.quiet)
    for r in rows:
        print(f"{r['name']:<28} test RMSE (simulated) {r['test_rmse_sim']:.3f} m  ({r['minutes']:.1f} min)")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from .._paths import default_model_path
    from ..learned import load_checkpoint
    from ..learned.export import export_onnx

    src = args.model or str(default_model_path())
    out = export_onnx(load_checkpoint(src), args.onnx)
    print(f"wrote {out} (from {src})")
    return 0
