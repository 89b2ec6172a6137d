"""Cost of one ``quadrotor`` forecast, fit included, on one core (the issue asks at most 30 ms).

A simulated quadrotor flight at 10 Hz with 0.05 m noise is streamed through ``Predictor("quadrotor")``:
each new sample is followed by ``forecast()``, so each fit is warm-started from the previous one (the
streaming use the issue describes). Also timed: a cold fit per window (a batch of independent
histories). Medians over the stream, after a warm-up.

    python benchmarks/quadrotor_speed.py [--samples 200]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _args import description, positive_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.physics import QuadrotorForecaster  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--samples", type=positive_int, default=200)
    args = ap.parse_args()
    sim = simulate_flights(1, duration=60.0, rate=100.0, seed=5, kinds=("tour",))
    tr = sim.track(0, noise_std=0.05, rng=np.random.default_rng(0))
    t, p = tr.times[::10], tr.positions[::10]
    pred = Predictor("quadrotor")
    stream = []
    for k in range(min(len(t), 25 + args.samples)):
        t0 = time.perf_counter()
        pred.update(t[k], p[k])
        if pred.stream_length >= 21:
            pred.forecast()
            if k >= 25:
                stream.append(time.perf_counter() - t0)
    fc = QuadrotorForecaster()
    cold = []
    for k in range(25, 25 + min(args.samples, 60)):
        h_t, h_p = t[k - 20 : k + 1][None], p[k - 20 : k + 1][None]
        fut = h_t[:, -1:] + 0.1 * np.arange(1, 11)
        fc.reset()
        t0 = time.perf_counter()
        fc.predict(h_t, h_p, fut)
        cold.append(time.perf_counter() - t0)
    ms = 1000 * np.median(stream)
    print(
        f"streaming update + forecast (warm start): median {ms:.1f} ms, p90 {1000 * np.percentile(stream, 90):.1f} ms "
        f"over {len(stream)} forecasts (target <= 30 ms)"
    )
    print(
        f"cold fit + forecast per window:          median {1000 * np.median(cold):.1f} ms, "
        f"p90 {1000 * np.percentile(cold, 90):.1f} ms over {len(cold)}"
    )


if __name__ == "__main__":
    main()
