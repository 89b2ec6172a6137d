"""Fine-tuning a learned checkpoint on your own logs, and evaluating it on others.

The shipped model was trained on the project's simulated flights only. This script continues its
training on recorded logs (default: the EuRoC Machine Hall flights of ../shared/data/flights, the last
one held out for validation) at a low learning rate for a few epochs, saves the fine-tuned checkpoint,
and compares it with the original on held-out logs (default: the EuRoC Vicon Room flights) with the
evaluation protocol (every 5th window, 0.05 m input noise). Both are compared as networks behind the
Kalman front end (``Predictor.load(path)`` would blend each with constant velocity). Errors are in metres::

    python examples/finetune_on_logs.py
    python examples/finetune_on_logs.py --train a.csv b.ulg --val c.csv --test d.bag --topic /mocap/pose --model my.npz

Training windows are made the way :func:`hybridtraj.learned.dataset.build_windows` makes them from
simulated flights: resampled to 0.1 s, 21 + 10 samples, Gaussian noise of a level drawn per window
(none for a quarter, log-uniform from 5 mm to 0.3 m for the rest), then the model's own features from
the Kalman front end.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from hybridtraj import ModelNotAvailableError, Predictor
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.evaluation import InputCorruption, evaluate, flight_family, make_windows, resample
from hybridtraj.forecaster import Forecaster
from hybridtraj.plotting import plot_horizon
from hybridtraj.types import Track

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the examples' own _args
from _args import check_windows, figure, number, output_file, read_log  # noqa: E402

FLIGHTS = Path(__file__).resolve().parents[2] / "shared" / "data" / "flights"


def windows_from_logs(
    tracks: Sequence[Track],
    features: str,
    frontend: KalmanFrontEnd,
    *,
    stride: int = 5,
    max_noise: float = 0.3,
    zero_noise_share: float = 0.25,
    seed: int = 0,
    frame: str = "world",
):
    """A :class:`~hybridtraj.learned.dataset.WindowSet` from recorded tracks, as build_windows makes one.

    Positions are taken relative to each window's last input, as the learned forecaster does at
    inference, so that a log far from the origin costs no precision. ``frame="heading"`` (a model's
    ``config.frame``, the shipped model's): features, velocity and future positions about the origin are
    rotated into each window's heading frame, as build_windows does and as the model sees them at inference.
    """
    from hybridtraj.learned.dataset import WindowSet, sample_noise_levels
    from hybridtraj.learned.features import heading, rotate_features, to_heading, window_features

    rng = np.random.default_rng(seed)
    parts = []
    for k, track in enumerate(tracks):
        gt, gp = resample(track)
        win = make_windows(gt, gp, stride=stride)
        W = len(win)
        if W == 0:
            continue
        sigma = sample_noise_levels(rng, W, max_noise, zero_noise_share)
        hist_p = win.hist_p + rng.normal(size=win.hist_p.shape) * sigma[:, None, None]
        p0 = hist_p[:, -1:]
        f = window_features(frontend, win.hist_t - win.hist_t[:, -1:], hist_p - p0, features)
        x, velocity, target = f.x, f.velocity, win.fut_p - p0
        if frame == "heading":
            c, s = heading(velocity)
            x = rotate_features(x, features, c, s)
            target = f.origin[:, None] + to_heading(target - f.origin[:, None], c, s)
            velocity = to_heading(velocity, c, s)
        parts.append((x.astype(np.float32), f.origin, velocity, target, sigma, np.full(W, k)))
    if not parts:
        raise SystemExit("finetune_on_logs: no log is long enough for one window (3.1 s at 0.1 s)")
    return WindowSet(*(np.concatenate(a) for a in zip(*parts, strict=True)))


def finetune(
    model,
    train_set,
    val_set,
    *,
    epochs: int,
    lr: float,
    batch_size: int = 256,
    seed: int = 0,
    threads: int = 1,
    info=None,
):
    """Continue training ``model`` (:func:`hybridtraj.learned.train.train` with ``init``: its weights, input
    normalisation and output scale kept); keeps the best epoch on ``val_set``, the model itself where no epoch
    beats it, and recalibrates its variances. Returns the fine-tuned model and its history (epoch 0: before)."""
    from hybridtraj.learned import TrainConfig
    from hybridtraj.learned.train import train

    nll_weight = float(model.info.get("train_config", {}).get("nll_weight", 0.05))
    tc = TrainConfig(
        epochs=epochs, lr=lr, batch_size=batch_size, seed=seed, threads=threads, nll_weight=nll_weight, patience=epochs
    )
    config = model.config if model.config.num_layers > 1 else replace(model.config, dropout=0.0)  # one layer: none
    tuned = train(config, train_set, val_set, tc, progress=False, info=info, init=model)
    print(f"validation RMSE before fine-tuning: {tuned.info['init_val_rmse']:.3f} m")
    for h in tuned.info["history"]:
        print(f"epoch {h['epoch']}: training RMSE {h['train_rmse']:.3f} m, validation RMSE {h['val_rmse']:.3f} m")
    history = [{"epoch": 0, "val_rmse": tuned.info["init_val_rmse"]}] + [
        {k: h[k] for k in ("epoch", "train_rmse", "val_rmse")} for h in tuned.info["history"]
    ]
    return tuned, history


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=None, help="checkpoint to fine-tune (default: the shipped model)")
    ap.add_argument("--train", nargs="*", default=None, help=f"training logs (default: euroc_MH_* in {FLIGHTS})")
    ap.add_argument("--val", nargs="*", default=None, help="validation logs (default: the last training log)")
    ap.add_argument("--test", nargs="*", default=None, help=f"held-out logs (default: euroc_V* in {FLIGHTS})")
    ap.add_argument("--topic", default=None, help="pose topic of bags, or the ULog topic")
    ap.add_argument("--epochs", type=number(1, integer=True), default=2, help="epochs of fine-tuning (default 2)")
    ap.add_argument(
        "--lr", type=number(0, above=True), default=1e-4, help="learning rate (default 1e-4, a tenth of training's)"
    )
    ap.add_argument(
        "--stride", type=number(1, integer=True), default=5, help="grid samples between training windows (default 5)"
    )
    ap.add_argument("--noise", type=number(0), default=0.05, help="input noise of the evaluation (m); default 0.05")
    ap.add_argument("--seed", type=number(0, integer=True), default=0)
    ap.add_argument("--out", type=output_file, default="finetuned.npz", help="where to save the fine-tuned checkpoint")
    ap.add_argument("--plot", type=figure, default="finetune_on_logs.png", help="figure to write")
    ap.add_argument(
        "--threads",
        type=number(1, integer=True),
        default=1,
        help="torch threads (default 1: fastest for these small batches)",
    )
    args = ap.parse_args(argv)

    from hybridtraj.learned import LearnedForecaster, default_model_path, load_checkpoint, save_checkpoint

    path = Path(args.model) if args.model else Path(str(default_model_path()))
    try:
        original = load_checkpoint(path)
    except ModelNotAvailableError as exc:
        raise SystemExit(
            f"finetune_on_logs: no learned model to fine-tune ({exc}); pass --model PATH to a checkpoint "
            "written by `hybridtraj train`"
        ) from None
    import torch

    torch.set_num_threads(args.threads)

    train = [Path(p) for p in args.train] if args.train else sorted(FLIGHTS.glob("euroc_MH_*.csv"))
    test = [Path(p) for p in args.test] if args.test else sorted(FLIGHTS.glob("euroc_V*.csv"))
    if args.val:
        val = [Path(p) for p in args.val]
    else:
        train, val = train[:-1], train[-1:]
    if not train or not val or not test:
        ap.error(f"give --train (two logs at least, or --val) and --test logs (found none in {FLIGHTS})")
    print(f"fine-tuning {path.name} ({original.config.features}) on {', '.join(p.name for p in train)}")
    print(f"validation on {', '.join(p.name for p in val)}; evaluation on {', '.join(p.name for p in test)}")

    try:  # every log read before any work: a missing or unreadable one is a message, not a traceback
        train_tracks, val_tracks, test_tracks = (
            [read_log(p, args.topic) for p in paths] for paths in (train, val, test)
        )
    except (OSError, ValueError, TypeError) as exc:
        ap.error(f"cannot read a log: {exc}")
    check_windows(ap, test, test_tracks, "--test ")  # before the training (before: nan scores after it)

    t0 = time.time()
    frontend = KalmanFrontEnd()
    kind = original.config.features
    frame = original.config.frame
    train_set = windows_from_logs(train_tracks, kind, frontend, stride=args.stride, seed=args.seed, frame=frame)
    val_set = windows_from_logs(val_tracks, kind, frontend, stride=args.stride, seed=args.seed + 1, frame=frame)
    print(f"{len(train_set)} training and {len(val_set)} validation windows ({time.time() - t0:.0f} s)")
    what = {
        "init": {
            "checkpoint": path.name,
            **{k: original.info[k] for k in ("data", "train_config") if k in original.info},
        },
        "finetune": {
            "from": path.name,
            "logs": [p.name for p in train],
            "validation_logs": [p.name for p in val],
            "epochs": args.epochs,
            "lr": args.lr,
            "stride": args.stride,
        },
    }
    tuned, history = finetune(
        original, train_set, val_set, epochs=args.epochs, lr=args.lr, seed=args.seed, threads=args.threads, info=what
    )
    tuned.info["finetune"]["history"] = history
    print(f"wrote {save_checkpoint(tuned, args.out)}")

    fcs: dict[str, Forecaster] = {
        "cv": Predictor("cv").forecaster,
        "original": LearnedForecaster(original, KalmanFrontEnd(), name="original"),
        "fine-tuned": LearnedForecaster(tuned, KalmanFrontEnd(), name="fine-tuned"),
    }
    flights = [(flight_family(p), tr) for p, tr in zip(test, test_tracks, strict=True)]
    ev = evaluate(fcs, flights, InputCorruption(noise_std=args.noise), stride=5, seed=args.seed, progress=True)
    print(ev.table(("rmse", "fde", "coverage")))
    before, after = ev.score("original"), ev.score("fine-tuned")
    print(
        f"\nheld-out RMSE: cv {ev.score('cv'):.3f} m, original {before:.3f} m, fine-tuned {after:.3f} m "
        f"({100 * (after - before) / before:+.1f}%); 95% coverage {ev.score('original', 'coverage'):.3f} -> "
        f"{ev.score('fine-tuned', 'coverage'):.3f}"
    )
    out = plot_horizon(ev, args.plot, title=f"fine-tuned on {len(train)} logs, evaluated on {len(test)} others")
    print(f"wrote {out} ({time.time() - t0:.0f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
