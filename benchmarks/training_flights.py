"""Which simulated flights train the better model? The same network and budget trained on the ideal
curves, on the point-mass flights and on the quadrotor flights, then scored on the recorded dev flights.

The quadrotor issue asks: does a model trained on quadrotor-flown simulated flights score better on the
real dev flights than one trained on the ideal curves? Every variant sees the same references (one
seed), the same number of flights, the same configuration (the default ``ModelConfig()``: a 64x2 GRU on
velocity and acceleration, dropout 0.5, world frame; the five basic kinds: the first release's, not the
shipped model's) and the same number of epochs; only what flew the references differs. Scores: the
foundation protocol (mean over the six families of the per-window RMSE of the 1 s forecast, not told the
noise), the network alone.

    python benchmarks/training_flights.py [--flights 1500] [--epochs 6] [--threads 1] [--variants ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, natural_int, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj.evaluation import InputCorruption, evaluate  # noqa: E402
from hybridtraj.learned import LearnedForecaster  # noqa: E402
from hybridtraj.learned.model import ModelConfig  # noqa: E402
from hybridtraj.learned.pipeline import train_model  # noqa: E402
from hybridtraj.learned.train import TrainConfig  # noqa: E402

VARIANTS = {"ideal": (False, "quadrotor"), "pointmass": (True, "pointmass"), "quadrotor": (True, "quadrotor")}


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", type=positive_int, default=1500)
    ap.add_argument("--epochs", type=positive_int, default=6, help="the same number of epochs for every variant")
    ap.add_argument("--threads", type=positive_int, default=1)
    ap.add_argument("--seed", type=natural_int, default=0)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--dev", default=str(DEV_FLIGHTS))
    ap.add_argument("--out", default=None, help="folder for the checkpoints and results.json")
    args = ap.parse_args()
    dev = dev_flights(args.dev)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name in args.variants:
        flown, vehicle = VARIANTS[name]
        t0 = time.time()
        tc = TrainConfig(epochs=args.epochs, seed=args.seed, threads=args.threads)
        model = train_model(
            ModelConfig(),
            flights=args.flights,
            seed=args.seed,
            train_config=tc,
            progress=False,
            flown=flown,
            vehicle=vehicle,
            out=(out / f"{name}.npz") if out else None,
        )
        fc = LearnedForecaster(model)
        scores = {}
        for sigma in (0.0, 0.05, 0.2):
            ev = evaluate({name: fc}, dev, InputCorruption(noise_std=sigma), stride=5)
            scores[sigma] = ev.score(name)
        rows[name] = {
            "dev_rmse": scores,
            "epochs": len(model.info["history"]),
            "val_rmse_sim": model.info["best_val_rmse"],
            "minutes": (time.time() - t0) / 60,
        }
        print(
            f"{name:10s} dev RMSE {scores[0.0]:.3f} / {scores[0.05]:.3f} / {scores[0.2]:.3f} m at 0 / 0.05 / 0.2 m "
            f"({rows[name]['epochs']} epochs, sim val {rows[name]['val_rmse_sim']:.3f} m, "
            f"{rows[name]['minutes']:.1f} min)",
            flush=True,
        )
        if out:
            (out / "results.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
