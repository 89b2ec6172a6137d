"""Real-time figures of the issue on performance, as ratios against the reference measured in the same process:
the published VECTOR 64x2 velocity model run its authors' way (finite differences, the GRU in torch, Euler steps).

- streaming: the shipped model's ``update(t, p)`` + ``forecast()`` per new sample vs the reference's cost per
  forecast, one thread (target: 6x faster);
- batch: ``predict_batch`` of 1,024 windows, front end included, vs the reference's throughput, two threads
  (target: 2x);
- front end: a 20,000-sample flight filtered and smoothed (target: at most 0.2 s).

    python benchmarks/realtime.py [--vector ../shared/data/vector/sim/vel_white_64x2.pth] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import median_time  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.learned import load_vector  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402

DEFAULT_VECTOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "vector" / "sim" / "vel_white_64x2.pth"


def reference(ck, hist: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """The authors' pipeline on histories (B, 21, 3) already on the 0.1 s grid."""
    v = np.diff(hist, axis=1) / 0.1
    v = np.concatenate([v, v[:, -1:]], axis=1)
    x = (v - ck.stats["input_mean"]) @ ck.stats["L_matrix"].T
    with torch.no_grad():
        y, _ = ck.net(torch.as_tensor(x, dtype=torch.float32))
    vel = y.numpy() @ np.linalg.inv(ck.stats["L_matrix"].T) + ck.stats["input_mean"]
    return hist[:, -1:] + np.cumsum(vel * 0.1, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vector", default=str(DEFAULT_VECTOR))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if not Path(args.vector).is_file():
        sys.exit(f"the reference checkpoint {args.vector} is missing")
    ck = load_vector(args.vector)
    # flown at 100 Hz (the quadrotor's integration rate) and sampled at 10 Hz: integrating the vehicle at
    # 10 Hz itself diverges for some flights
    sim = simulate_flights(8, duration=60.0, rate=100.0, seed=2)
    rng = np.random.default_rng(0)
    t = sim.times[::10]
    P = sim.positions[:, ::10] + rng.normal(0, 0.05, sim.positions[:, ::10].shape)
    idx = rng.integers(0, t.shape[0] - 21, 1024)[:, None] + np.arange(21)
    which = rng.integers(0, 8, 1024)
    T, X = t[idx], P[which[:, None], idx]
    pred = Predictor.load()

    torch.set_num_threads(1)
    ref1 = median_time(lambda: reference(ck, X[:1]), args.repeat * 20)

    def stream() -> None:
        pred.reset()
        for k in range(60):
            pred.update(float(t[k]), P[0, k])
            if k >= 20:
                pred.forecast()

    ours1 = median_time(stream, args.repeat) / 40
    print(
        f"streaming, one thread: reference {ref1 * 1e3:.2f} ms per forecast, shipped model "
        f"{ours1 * 1e3:.2f} ms per update+forecast: {ref1 / ours1:.2f}x (target >= 6x)"
    )

    torch.set_num_threads(2)
    refb = median_time(lambda: reference(ck, X), args.repeat)
    oursb = median_time(lambda: pred.predict_batch(T, X), args.repeat)
    print(
        f"batch of 1024, two threads: reference {1024 / refb:,.0f} windows/s, shipped model "
        f"{1024 / oursb:,.0f} windows/s: {refb / oursb:.2f}x (target >= 2x)"
    )
    # on a shared two-core machine torch's two-thread run of the reference can be many times slower than
    # its one-thread run: print both, so that the ratio above can be read
    torch.set_num_threads(1)
    refb1 = median_time(lambda: reference(ck, X), args.repeat)
    print(f"  (the reference on one thread: {1024 / refb1:,.0f} windows/s; shipped model {refb1 / oursb:.2f}x that)")

    long = simulate_flights(1, duration=100.0, rate=200.0, kinds=("tour",), seed=3).track(
        0, noise_std=0.05, rng=np.random.default_rng(1)
    )
    fe = KalmanFrontEnd()
    tf = median_time(lambda: fe.smooth(long), args.repeat)
    print(f"front end: {len(long)} samples filtered and smoothed in {tf:.3f} s (target <= 0.2 s)")


if __name__ == "__main__":
    main()
