"""A long stream: 10^6 updates at 100 Hz through Predictor.update(), a forecast every 1,000 samples.

Prints the stream's length (bounded by the 2 s history), the Python heap growth (tracemalloc) and
whether every forecast covariance stayed symmetric positive definite.

    python benchmarks/stream_memory.py [--updates 1000000] [--method cv] [--every 1000]
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, method, positive_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--updates", type=positive_int, default=1_000_000)
    ap.add_argument("--method", type=method, default="cv", help="a Predictor method")
    ap.add_argument("--every", type=positive_int, default=1000)
    args = ap.parse_args()
    pred = Predictor(args.method)
    rng = np.random.default_rng(0)
    t0 = 1.7e9
    tracemalloc.start()
    base = None
    spd = True
    forecasts = 0
    longest = 0
    start = time.perf_counter()
    for k in range(args.updates):
        t = t0 + 0.01 * k
        ang = 0.3 * 0.01 * k
        p = np.array([20 * np.cos(ang), 20 * np.sin(ang), 10.0]) + rng.normal(0, 0.05, 3)
        if k % 9973 == 0:
            p[0] = np.nan  # a bad sample now and then: rejected, the stream unchanged
        try:
            pred.update(t, p)
        except ValueError:
            pass
        longest = max(longest, pred.stream_length)
        if k % args.every == 0 and pred.stream_length >= pred.min_samples:
            c = pred.forecast().position_cov
            spd &= bool(np.allclose(c, np.swapaxes(c, -1, -2)) and np.linalg.eigvalsh(c).min() > 0)
            forecasts += 1
        if k == 10_000:
            base = tracemalloc.get_traced_memory()[0]
    cur, peak = tracemalloc.get_traced_memory()
    dt = time.perf_counter() - start
    heap = (
        f"heap {cur / 1e6:.2f} MB now vs {base / 1e6:.2f} MB after 10^4 updates (peak {peak / 1e6:.2f} MB)"
        if base is not None
        else f"heap {cur / 1e6:.2f} MB (peak {peak / 1e6:.2f} MB; growth n/a: fewer than 10^4 updates)"
    )
    checked = f"covariances SPD throughout: {spd} ({forecasts} forecasts)" if forecasts else "no forecast made"
    length = f"stream length at most {longest} samples"
    print(f"{args.updates} updates ({args.method}): {length}; {heap}; {checked}; {dt:.0f} s")


if __name__ == "__main__":
    main()
