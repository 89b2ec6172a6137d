"""One mid-size glitch in a precise stream: forecasts 1 s ahead in the 2 s after it.

A motion-capture-like stream (a circle of 2 m radius at 1 rad/s, 1 m up, 100 Hz, 8 s) with Gaussian noise of
1 mm, 1 cm or 5 cm carries one sample displaced by 0.2-5 m at t = 4 s. At every 5th sample of the 2 s from the
glitch on, the Predictor forecasts 1 s ahead; the script prints, per noise level, glitch size and method, the
mean and the largest 3D error (m) of those forecasts (the glitch size 0 is the same stream without it). The
front end never rejects an innovation shorter than ``min_outlier`` (README, "Known limitations"; each method's
default: 1 m for cv and the learned default, 0 for ca since 2026-12-24): ``--min-outlier`` sets it for the
kinematic methods, cv and ca (the learned ones keep their own front end, which they were trained behind, and
poly and quadrotor theirs).

    python benchmarks/stream_glitch.py [--methods cv,ca,default] [--min-outlier M] [--seed 1]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, methods, natural_int, non_negative  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.baselines import KinematicForecaster  # noqa: E402

RATE = 100.0
DURATION = 8.0
GLITCH_AT = 4.0
NOISES = (0.001, 0.01, 0.05)
GLITCHES = (0.0, 0.2, 0.5, 1.0, 5.0)


def circle(t: np.ndarray) -> np.ndarray:
    return np.column_stack([2.0 * np.cos(t), 2.0 * np.sin(t), np.ones_like(t)])


def predictor(method: str, min_outlier: float | None) -> Predictor:
    """``Predictor(method)``, with ``min_outlier`` (None: the method's own) on its front end if it is a kinematic
    forecaster's (cv, ca); the learned and other methods keep their own front ends."""
    pred = Predictor(method)
    fc = pred.forecaster
    if min_outlier is not None and isinstance(fc, KinematicForecaster):
        fc.frontend.min_outlier = min_outlier
    return pred


def after_glitch(method: str, noise: float, glitch: float, min_outlier: float | None, seed: int) -> tuple[float, float]:
    """Mean and largest error (m) of the 1 s forecasts made within 2 s after the glitch."""
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    rng = np.random.default_rng(seed)
    p = circle(t) + rng.normal(0.0, noise, (t.shape[0], 3))
    p[int(GLITCH_AT * RATE), 0] += glitch
    pred = predictor(method, min_outlier)
    errs = []
    for i, (ti, pi) in enumerate(zip(t, p, strict=True)):
        pred.update(ti, pi)
        if GLITCH_AT <= ti < GLITCH_AT + 2.0 and i % 5 == 0:
            f = pred.forecast()
            errs.append(float(np.linalg.norm(f.positions[-1] - circle(f.times[-1:])[0])))
    e = np.asarray(errs)
    return float(e.mean()), float(e.max())


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--methods", type=methods, default="cv,ca,default", help="comma-separated Predictor methods")
    ap.add_argument(
        "--min-outlier",
        type=non_negative,
        default=None,
        help="the kinematic methods' (cv, ca) front end's (m; default: their own; the others keep theirs)",
    )
    ap.add_argument("--seed", type=natural_int, default=1)
    args = ap.parse_args()
    said = "each method's default" if args.min_outlier is None else f"{args.min_outlier:g} m for cv and ca"
    print(f"1 s-ahead error (m) in the 2 s after one glitch, mean / max; min_outlier: {said}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for noise in NOISES:
            for glitch in GLITCHES:
                cells = []
                for m in args.methods:
                    mean, worst = after_glitch(m, noise, glitch, args.min_outlier, args.seed)
                    cells.append(f"{m} {mean:8.3f} / {worst:8.2f}")
                print(f"noise {noise:5.3f} m, glitch {glitch:3.1f} m:  " + "   ".join(cells))


if __name__ == "__main__":
    main()
