"""Absolute, residual-on-cv and residual-on-quadrotor: which learned variant forecasts best?

The quadrotor issue asks whether the GRU correcting the quadrotor model's rollout (the hybrid) beats
the GRU correcting constant velocity by at least 10% on the agile families (blackbird, uzhfpv, gazebo)
at 0.05 m noise. The three variants are trained here on the same simulated quadrotor flights (one
seed), with the same configuration otherwise (the first release's: a 64x2 GRU on velocity, acceleration
and the noise and density levels, dropout 0.5, world frame, the five basic kinds; not the shipped model's
heading frame, dropout 0.1 and eight kinds) and the same number of epochs, and
scored on the recorded dev flights with the foundation protocol (the network alone, not blended).
The quadrotor baseline costs a moving-horizon fit per window, which is what bounds the data size on a
CPU.

    python benchmarks/residual_baseline.py [--flights 300] [--epochs 8] [--threads 1] [--stride 5]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, natural_int, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj.evaluation import InputCorruption, evaluate  # noqa: E402
from hybridtraj.learned import LearnedForecaster  # noqa: E402
from hybridtraj.learned.model import ModelConfig  # noqa: E402
from hybridtraj.learned.pipeline import make_datasets  # noqa: E402
from hybridtraj.learned.train import TrainConfig, train  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402

AGILE = ("blackbird", "uzhfpv", "gazebo")
VARIANTS = {
    "absolute": ModelConfig(features="vel+acc+levels", residual=False),
    "residual-cv": ModelConfig(features="vel+acc+levels", residual=True, baseline="cv"),
    "residual-ct": ModelConfig(features="vel+acc+levels", residual=True, baseline="ct"),
    "residual-quadrotor": ModelConfig(features="vel+acc+levels", residual=True, baseline="quadrotor"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", type=positive_int, default=300)
    ap.add_argument("--epochs", type=positive_int, default=8)
    ap.add_argument("--threads", type=positive_int, default=1)
    ap.add_argument("--seed", type=natural_int, default=0)
    ap.add_argument("--stride", type=positive_int, default=5, help="dev-flight windows every this many grid samples")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--dev", default=str(DEV_FLIGHTS))
    ap.add_argument("--out", default=None, help="folder for checkpoints and results.json")
    args = ap.parse_args()
    dev = dev_flights(args.dev)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    sim = simulate_flights(args.flights, seed=args.seed, vehicle="quadrotor")
    rows: dict[str, dict[str, object]] = {}
    for name in args.variants:
        cfg = VARIANTS[name]
        t0 = time.time()
        ws, vs, _ = make_datasets(sim, cfg, seed=args.seed, progress=False)
        prep = (time.time() - t0) / 60
        model = train(
            cfg, ws, vs, TrainConfig(epochs=args.epochs, seed=args.seed, threads=args.threads), progress=False
        )
        if out:
            from hybridtraj.learned.checkpoint import save_checkpoint

            save_checkpoint(model, out / f"{name}.npz")
        fc = LearnedForecaster(model)
        res: dict[str, object] = {
            "epochs": len(model.info["history"]),
            "prep_minutes": prep,
            "val_rmse_sim": model.info["best_val_rmse"],
        }
        for sigma in (0.0, 0.05, 0.2):
            ev = evaluate({name: fc}, dev, InputCorruption(noise_std=sigma), stride=args.stride)
            fam = ev.family_metric(name)
            res[str(sigma)] = {
                "mean": ev.score(name),
                "agile": float(np.mean([fam[f] for f in AGILE if f in fam])),
                "families": fam,
            }
        res["minutes"] = (time.time() - t0) / 60
        rows[name] = res
        r = {s: res[s] for s in ("0.0", "0.05", "0.2")}
        print(
            f"{name:19s} mean {r['0.0']['mean']:.3f} / {r['0.05']['mean']:.3f} / {r['0.2']['mean']:.3f} m, "  # type: ignore[index]
            f"agile {r['0.0']['agile']:.3f} / {r['0.05']['agile']:.3f} / {r['0.2']['agile']:.3f} m "  # type: ignore[index]
            f"at 0 / 0.05 / 0.2 m ({res['epochs']} epochs, data {prep:.1f} min, all {res['minutes']:.1f} min)",
            flush=True,
        )
        if out:
            (out / "results.json").write_text(json.dumps(rows, indent=2))
    if "residual-cv" in rows and "residual-quadrotor" in rows:
        a = rows["residual-cv"]["0.05"]["agile"]  # type: ignore[index]
        b = rows["residual-quadrotor"]["0.05"]["agile"]  # type: ignore[index]
        print(f"hybrid vs residual-on-cv on the agile families at 0.05 m: {100 * (1 - b / a):+.1f}% (target >= +10%)")


if __name__ == "__main__":
    main()
