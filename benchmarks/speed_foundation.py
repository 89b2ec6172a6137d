"""Speed targets of the foundation issue (medians of repeated runs; machines are shared and noisy).

- filtering + RTS smoothing a 100 s flight at 200 Hz (20,000 samples): target well under 1 s;
- ``Predictor("cv").predict_batch`` of 1,000 windows (21 samples at 0.1 s): target under 50 ms;
- simulating 5,000 flights of 60 s at 100 Hz: target a few minutes (``--synth-flights 0`` skips it).

    python benchmarks/speed_foundation.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, natural_int, positive_int  # noqa: E402
from _timing import median_time  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--repeat", type=positive_int, default=7)
    ap.add_argument("--synth-flights", type=natural_int, default=5000, help="0: skip")
    args = ap.parse_args()
    sim = simulate_flights(1, duration=100.0, rate=200.0, kinds=("tour",), seed=3)
    tr = sim.track(0, noise_std=0.05, rng=np.random.default_rng(0))
    fe_auto = KalmanFrontEnd()
    fe_fixed = KalmanFrontEnd(process_density=100.0, noise_std=0.05)
    n = len(tr)
    t_auto = median_time(lambda: fe_auto.smooth(tr), args.repeat)
    t_fixed = median_time(lambda: fe_fixed.smooth(tr), args.repeat)
    print(
        f"smooth {n} samples, noise and process density estimated: {t_auto * 1e3:8.1f} ms  "
        "(foundation target < 1000 ms; the performance issue asks <= 200 ms: benchmarks/realtime.py)"
    )
    print(f"smooth {n} samples, both given:                        {t_fixed * 1e3:8.1f} ms")

    rng = np.random.default_rng(1)
    sim2 = simulate_flights(40, duration=20.0, rate=10.0, seed=4)
    starts = rng.integers(0, sim2.times.shape[0] - 21, size=1000)
    which = rng.integers(0, len(sim2), size=1000)
    idx = starts[:, None] + np.arange(21)
    T = sim2.times[idx]
    P = sim2.positions[which[:, None], idx] + rng.normal(0, 0.05, (1000, 21, 3))
    for m in ("cv", "ca", "poly"):
        pr = Predictor(m)
        tb = median_time(lambda pr=pr: pr.predict_batch(T, P), args.repeat)
        note = "  (target < 50 ms)" if m == "cv" else ""
        print(f"predict_batch 1000 windows, {m:<4}: {tb * 1e3:8.1f} ms{note}")
    pr = Predictor("cv")
    t1 = median_time(lambda: pr.predict(T[0], P[0]), args.repeat * 20)
    print(f"predict one window, cv:           {t1 * 1e3:8.2f} ms")
    if args.synth_flights:
        t0 = time.perf_counter()
        big = simulate_flights(args.synth_flights, duration=60.0, rate=100.0, seed=5)
        dt = time.perf_counter() - t0
        print(f"simulate {len(big)} flights of 60 s at 100 Hz: {dt:6.1f} s  (target: a few minutes)")


if __name__ == "__main__":
    main()
