"""The learned models on tight level circles beyond their training flights: error and 95% coverage 1 s ahead.

Circles of 5 m radius at 0.5-3 g of centripetal acceleration (5-12 m/s), 2 s of history at 10 Hz with 5 cm
of noise, 200 histories each at random phases; prints, per load, the mean per-window RMSE of the 1 s
forecast and the share of histories whose truth 1 s ahead lies inside the forecast's 95% ellipsoid, for the
shipped default, the ensemble, ``cv``, ``ct`` and any checkpoints given. Among the simulated training flights
the agile circles and figure-eights peak at 3-15 m/s^2 (up to 1.5 g) and the racing lines at up to 40 m/s^2,
briefly, in single turns and brakes: a sustained turn of 2-3 g, more than a third of the circle in the
forecast's second, is beyond them, and there the network's variance head says too little.

    python benchmarks/tight_turns.py [--model a.npz,b.npz] [--histories 200]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_files, positive_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402

LOADS = (0.5, 1.0, 1.5, 2.0, 3.0)
RADIUS = 5.0
NOISE = 0.05


def circle_figures(pred: Predictor, g_load: float, histories: int, seed: int = 0) -> tuple[float, float]:
    """Mean per-window RMSE (m) of the 1 s forecast and the 95% coverage 1 s ahead on circles of
    :data:`RADIUS` at ``g_load`` g, ``histories`` random phases (the same draws for every model)."""
    rng = np.random.default_rng(seed)
    w = np.sqrt(g_load * 9.81 / RADIUS)
    q = chi2.ppf(0.95, 3)
    t = 0.1 * np.arange(21)
    rmse, inside = [], []
    for _ in range(histories):
        phase = rng.uniform(0.0, 2.0 * np.pi)

        def truth(s: np.ndarray, phase: float = phase) -> np.ndarray:
            a = w * s + phase
            return np.stack([RADIUS * np.cos(a), RADIUS * np.sin(a), np.full_like(s, 10.0)], axis=-1)

        f = pred.predict(t, truth(t) + rng.normal(0.0, NOISE, (t.size, 3)))
        err = f.positions - truth(f.times)
        rmse.append(float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))))
        d = err[-1]
        inside.append(bool(d @ np.linalg.solve(f.position_cov[-1], d) <= q))
    return float(np.mean(rmse)), float(np.mean(inside))


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--model", type=existing_files, default="", help="comma-separated checkpoints to compare as well")
    ap.add_argument("--histories", type=positive_int, default=200, help="histories per load (default 200)")
    args = ap.parse_args()
    models = {m: Predictor.load(m) for m in args.model}
    models.update(
        {
            "default": Predictor.load(),
            "ensemble": Predictor.load(ensemble=True),
            "cv": Predictor("cv"),
            "ct": Predictor("ct"),
        }
    )
    w = max(len(m) for m in models) + 16
    print(
        f"circles of {RADIUS:g} m, 10 Hz, {NOISE * 100:g} cm noise: mean RMSE of the 1 s forecast / 95% coverage at 1 s"
    )
    print(f"{'load':<16}" + "".join(f"{m:>{w}}" for m in models))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for g in LOADS:
            speed = np.sqrt(g * 9.81 * RADIUS)
            cells = []
            for p in models.values():
                rmse, cover = circle_figures(p, g, args.histories)
                cells.append(f"{rmse:.3f} m / {100 * cover:5.1f}%")
            print(f"{g:g} g, {speed:4.1f} m/s".ljust(16) + "".join(f"{c:>{w}}" for c in cells))


if __name__ == "__main__":
    main()
