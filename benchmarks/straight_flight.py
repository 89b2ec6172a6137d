"""The learned models on fast straight flight at constant speed: how far each forecast falls behind 1 s ahead.

A straight line at 3-20 m/s, sampled at 20 Hz for 2 s with 2 cm of noise, at eight headings; prints the
mean along-track error (m, negative: behind) of the shipped default, the default with the means blended
(``anchor=False``), the ensemble, ``cv``, and any checkpoints given.

    python benchmarks/straight_flight.py [--model a.npz,b.npz]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_files  # noqa: E402

from hybridtraj import Predictor  # noqa: E402

SPEEDS = (3.0, 5.0, 8.0, 10.0, 12.0, 15.0, 20.0)


def along_track_error(pred: Predictor, speed: float, headings: int = 8, seed: int = 6) -> float:
    """Mean over ``headings`` of the along-track error (m) of the forecast 1 s ahead (negative: behind)."""
    errs = []
    for yaw in np.linspace(0.0, 2.0 * np.pi, headings, endpoint=False):
        rng = np.random.default_rng(seed)
        u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        t = np.arange(0.0, 2.05, 0.05)
        p = speed * t[:, None] * u + [0.0, 0.0, 10.0] + rng.normal(0.0, 0.02, (t.size, 3))
        f = pred.predict(t, p)
        errs.append(float((f.positions[-1] - (speed * f.times[-1] * u + [0.0, 0.0, 10.0])) @ u))
    return float(np.mean(errs))


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--model", type=existing_files, default="", help="comma-separated checkpoints to compare as well")
    args = ap.parse_args()
    models = {m: Predictor.load(m) for m in args.model}
    models.update(
        {
            "default": Predictor.load(),
            "anchor=False": Predictor.load(anchor=False),
            "ensemble": Predictor.load(ensemble=True),
            "cv": Predictor("cv"),
        }
    )
    w = max(len(m) for m in models) + 2
    print("along-track error 1 s ahead (m), straight flight at constant speed, 20 Hz, 2 cm noise")
    print(f"{'speed':<8}" + "".join(f"{m:>{w}}" for m in models))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for v in SPEEDS:
            print(f"{v:<8g}" + "".join(f"{along_track_error(p, v):>+{w}.2f}" for p in models.values()))


if __name__ == "__main__":
    main()
