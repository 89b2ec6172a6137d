"""What the learned default's restart fallback guards against: the default without it, just after gaps.

A circle of 18 m radius at 5.4 m/s, 3 cm of noise, sampled at 10, 20 and 50 Hz for 80 s with a 1.5 s dropout
every 6 s (longer than the front end's ``max_gap``, so the filter restarts after each). The shipped default
runs on its modular path (``BlendedForecaster``, anchored, as ``Predictor.load()``) with
``hybridtraj.learned.forecaster.MIN_SPAN`` set to ``--min-span`` (0: no fallback; the package's 0.6 s: the
fallback as shipped); beside it the network alone and ``cv``. Prints, per rate, how often the 95% ellipsoid
at 1 s misses the truth at the first four samples after a gap, and the mean RMSE of the 1 s forecast and the
miss rate by time since the gap.

    python benchmarks/restart_fallback.py [--min-span 0]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, non_negative  # noqa: E402

import hybridtraj.learned.forecaster as learned_forecaster  # noqa: E402
from hybridtraj import Predictor  # noqa: E402
from hybridtraj._paths import default_model_path  # noqa: E402
from hybridtraj.baselines import KinematicForecaster  # noqa: E402
from hybridtraj.blend import BlendedForecaster  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.learned import LearnedForecaster, load_checkpoint  # noqa: E402

BINS = ((0.0, 0.15), (0.15, 0.3), (0.3, 0.45), (0.45, 0.6), (0.6, 0.8), (0.8, 1.0))


def circle(t: np.ndarray) -> np.ndarray:
    return np.column_stack([18 * np.cos(0.3 * t), 18 * np.sin(0.3 * t), 10 + 0.2 * np.sin(t)])


def gappy_samples(rate: float, duration: float = 80.0, seed: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, noisy positions and seconds since the last gap (inf before the first)."""
    n_run = int(6 * rate)  # samples between dropouts
    k = np.arange(int(duration * rate * 1.5))
    times = k / rate + 1.5 * (k // n_run)
    times = times[times < duration]
    starts = np.flatnonzero(np.diff(times) > 1.0) + 1
    last = np.maximum.accumulate(np.where(np.isin(np.arange(times.size), starts), np.arange(times.size), -1))
    since = np.where(last >= 0, times - times[np.maximum(last, 0)], np.inf)
    pos = circle(times) + np.random.default_rng(seed).normal(0, 0.03, (times.size, 3))
    return times, pos, since


def run(rate: float) -> np.ndarray:
    """Rows (since, then rmse and miss of default, network, cv) at every sample within 1 s of a gap."""
    model = load_checkpoint(str(default_model_path()))
    fe = KalmanFrontEnd()
    blend = BlendedForecaster(LearnedForecaster(model, fe, name="net"), KinematicForecaster("cv", fe), anchor=True)
    preds = [
        Predictor(forecaster=blend),
        Predictor(forecaster=LearnedForecaster(model, KalmanFrontEnd())),
        Predictor("cv"),
    ]
    times, pos, since = gappy_samples(rate)
    rows = []
    for i in range(times.size):
        for p in preds:
            p.update(times[i], pos[i])
        if i < 3 * rate or since[i] >= 1.0:
            continue
        row = [since[i]]
        for p in preds:
            f = p.forecast()
            err = f.positions - circle(f.times)
            e = err[-1]
            row += [
                float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))),
                float(e @ np.linalg.solve(f.position_cov[-1], e) > 7.815),
            ]
        rows.append(row)
    return np.array(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--min-span", type=non_negative, default=0.0, help="MIN_SPAN (s) to run with; 0: no fallback")
    args = ap.parse_args()
    learned_forecaster.MIN_SPAN = args.min_span
    print(f"MIN_SPAN = {args.min_span:g} s (the package's: 0.6 s); columns: default, network alone, cv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rate in (10.0, 20.0, 50.0):
            a = run(rate)
            first = a[:, 0] < 3.5 / rate
            print(
                f"{rate:.0f} Hz: 95% ellipsoid at 1 s misses the truth at the first four samples after a gap "
                f"({first.sum()}): {a[first, 2].mean():.1%} / {a[first, 4].mean():.1%} / {a[first, 6].mean():.1%}"
            )
            for lo, hi in BINS:
                m = (a[:, 0] >= lo) & (a[:, 0] < hi)
                print(
                    f"  {lo:.2f}-{hi:.2f} s after (n={m.sum():3d}): rmse {a[m, 1].mean():.3f} / {a[m, 3].mean():.3f} / "
                    f"{a[m, 5].mean():.3f} m, misses {a[m, 2].mean():.0%} / {a[m, 4].mean():.0%} / {a[m, 6].mean():.0%}"
                )


if __name__ == "__main__":
    main()
