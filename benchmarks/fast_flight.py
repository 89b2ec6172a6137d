"""The learned models beyond their training speeds: error and 95% coverage 1 s ahead at 10-60 m/s.

Straight lines and level arcs at 1 g, at 10, 20, 30, 40 and 60 m/s (a fixed-wing UAV cruises at 20-30 m/s, a
racing quadrotor reaches 40 m/s and more), 2 s of history at 10 Hz with 5 cm of noise, at random headings and
phases; prints, per speed, the mean per-window RMSE of the 1 s forecast and the share of histories whose truth
1 s ahead lies inside the forecast's 95% ellipsoid, for the shipped default (with its training envelope's guard,
``hybridtraj.guard``, and without), ``cv``, ``ct`` and any checkpoints given. The training flights' steadiest
fast flight is their cruise legs, at 3-20 m/s (a sustained speed of at most 19.4 m/s on the noise-free windows
of 2,000 of their flights: ``hybridtraj.guard``); beyond the envelope the guard falls back on ``ct``, which
flies a line as a line and an arc as an arc.

    python benchmarks/fast_flight.py [--model a.npz,b.npz] [--histories 100]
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

SPEEDS = (10.0, 20.0, 30.0, 40.0, 60.0)
NOISE = 0.05


def figures(pred: Predictor, shape: str, speed: float, histories: int, seed: int = 0) -> tuple[float, float]:
    """Mean per-window RMSE (m) of the 1 s forecast and the 95% coverage 1 s ahead, on ``histories`` lines or
    1 g arcs (``shape``) at ``speed`` (the same draws for every model)."""
    rng = np.random.default_rng(seed)
    q = chi2.ppf(0.95, 3)
    t = 0.1 * np.arange(21)
    rmse, inside = [], []
    for _ in range(histories):
        yaw, phase = rng.uniform(0.0, 2.0 * np.pi, 2)
        radius = speed**2 / 9.81

        def truth(s: np.ndarray, yaw: float = yaw, phase: float = phase, radius: float = radius) -> np.ndarray:
            if shape == "line":
                return speed * s[:, None] * np.array([np.cos(yaw), np.sin(yaw), 0.0]) + [0.0, 0.0, 10.0]
            a = speed / radius * s + phase
            return np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(s, 10.0)], axis=-1)

        f = pred.predict(t, truth(t) + rng.normal(0.0, NOISE, (t.size, 3)))
        err = f.positions - truth(f.times)
        rmse.append(float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))))
        inside.append(bool(err[-1] @ np.linalg.solve(f.position_cov[-1], err[-1]) <= q))
    return float(np.mean(rmse)), float(np.mean(inside))


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--model", type=existing_files, default="", help="comma-separated checkpoints to compare as well")
    ap.add_argument("--histories", type=positive_int, default=100, help="histories per speed and shape (default 100)")
    args = ap.parse_args()
    models = {m: Predictor.load(m) for m in args.model}
    models.update(
        {
            "default": Predictor.load(),
            "default unguarded": Predictor.load(guard=False),
            "cv": Predictor("cv"),
            "ct": Predictor("ct"),
        }
    )
    w = max(len(m) for m in models) + 12
    print(f"10 Hz, {NOISE * 100:g} cm noise: mean RMSE of the 1 s forecast / 95% coverage at 1 s")
    print(f"{'flight':<18}" + "".join(f"{m:>{w}}" for m in models))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for shape in ("line", "arc"):
            for speed in SPEEDS:
                cells = []
                for p in models.values():
                    rmse, cover = figures(p, shape, speed, args.histories)
                    cells.append(f"{rmse:.3f} m / {100 * cover:5.1f}%")
                label = f"{shape} {speed:g} m/s" + (f", r {speed**2 / 9.81:.0f} m" if shape == "arc" else "")
                print(label.ljust(18) + "".join(f"{c:>{w}}" for c in cells))


if __name__ == "__main__":
    main()
