"""How the Kalman front end copes with glitches shorter than its ``min_outlier`` on precise tracks.

A known weakness, measured (README, "Known limitations"): on a track whose noise is a few millimetres, a
sample a few decimetres off along the track (a time-stamp error at speed, a motion-capture glitch) is
shorter than ``min_outlier`` (1 m), so the gate never rejects it. The filter follows it, and its
prediction for the next samples is then so far off that the gate rejects those, the correct ones. The
velocity at the last sample can come out tens of m/s wrong.

Synthetic 2 s histories at 0.1 s (seeded): speed 2-15 m/s along x, a lateral acceleration of up to
+-3 m/s^2, isotropic noise log-uniform from 1 to 10 mm, and either no glitch or one or two consecutive
samples, among the last 11, moved 0.1-0.8 m along the track. Printed per front end (the default, and
smaller ``min_outlier`` for comparison): the 3-D error of the filtered velocity at the last sample against
the true velocity (median, 90th and 99th percentiles, maximum, share over 2 and 5 m/s).

    python benchmarks/front_end_glitches.py [--windows 4000] [--seed 42]

Smaller ``min_outlier`` values fix these windows but cost the recorded PX4-Gazebo flights, whose samples
carry 20-65 ms stamp errors that the front end does better to follow (README).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, natural_int, positive_int  # noqa: E402

from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402


def histories(n: int, seed: int, glitches: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` histories (times (n, 21), positions (n, 21, 3)) and their true last velocities (n, 3)."""
    rng = np.random.default_rng(seed)
    t = np.tile(np.arange(21) * 0.1, (n, 1))
    speed = rng.uniform(2.0, 15.0, n)
    lateral = rng.uniform(-3.0, 3.0, n)
    p = np.zeros((n, 21, 3))
    p[:, :, 0] = speed[:, None] * t
    p[:, :, 1] = 0.5 * lateral[:, None] * t**2
    v_true = np.stack([speed, lateral * t[:, -1], np.zeros(n)], axis=1)
    sigma = np.exp(rng.uniform(np.log(0.001), np.log(0.01), n))
    p += rng.normal(size=p.shape) * sigma[:, None, None]
    count = rng.integers(1, 3, n)
    first = rng.integers(10, 21, n)
    size = rng.uniform(0.1, 0.8, n) * rng.choice([-1.0, 1.0], n)
    if glitches:
        for j in range(2):
            rows = np.flatnonzero((count > j) & (first + j < 21))
            p[rows, first[rows] + j, 0] += size[rows]
    return t, p, v_true


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--windows", type=positive_int, default=4000)
    ap.add_argument("--seed", type=natural_int, default=42)
    args = ap.parse_args()
    print("velocity error at the last sample (m/s), 3-D")
    print(
        f"{'front end':<28} {'glitches':<9} {'median':>7} {'p90':>7} {'p99':>7} {'max':>7} {'>2 m/s':>7} {'>5 m/s':>7}"
    )
    for label, fe in (
        ("default (min_outlier 1 m)", KalmanFrontEnd()),
        ("min_outlier 0.5 m", KalmanFrontEnd(min_outlier=0.5)),
        ("min_outlier 0.2 m", KalmanFrontEnd(min_outlier=0.2)),
        ("min_outlier 0", KalmanFrontEnd(min_outlier=0.0)),
    ):
        for glitches in (False, True):
            t, p, v_true = histories(args.windows, args.seed, glitches)
            e = np.linalg.norm(fe.filter_last(t, p).mean[:, :, 1] - v_true, axis=1)
            print(
                f"{label:<28} {'yes' if glitches else 'none':<9} {np.median(e):7.3f} {np.percentile(e, 90):7.3f} "
                f"{np.percentile(e, 99):7.3f} {e.max():7.2f} {np.mean(e > 2):7.1%} {np.mean(e > 5):7.1%}"
            )


if __name__ == "__main__":
    main()
