"""Accuracy targets of the quadrotor issue, on the recorded dev flights (../shared/data/flights).

For input noise 0, 0.05 and 0.2 m: the mean over the six families of the per-window RMSE of the 1 s
forecast (not told the noise) for the ``quadrotor`` forecaster and the project's ``cv`` and ``ca``, the
ratio of ``quadrotor`` to the better of the two (the issue asks <= 1 at 0.05 and 0.2 m, <= 1.05 at 0),
the 95% coverage at 1 s, and the per-family table.

    python benchmarks/accuracy_physics.py [--flights DIR] [--stride 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj.baselines import KinematicForecaster  # noqa: E402
from hybridtraj.evaluation import InputCorruption, evaluate  # noqa: E402
from hybridtraj.physics import QuadrotorForecaster  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--stride", type=positive_int, default=5)
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    rows = []
    for sigma in (0.0, 0.05, 0.2):
        fcs = {"quadrotor": QuadrotorForecaster(), "cv": KinematicForecaster("cv"), "ca": KinematicForecaster("ca")}
        t0 = time.time()
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride)
        print(ev.table(("rmse", "coverage")))
        q, best = ev.score("quadrotor"), min(ev.score("cv"), ev.score("ca"))
        rows.append((sigma, q, ev.score("cv"), ev.score("ca"), q / best, ev.score("quadrotor", "coverage")))
        print(f"({sum(ev.windows.values())} windows, {time.time() - t0:.0f} s)\n", flush=True)
    print("noise   quadrotor      cv      ca   ratio to best  coverage")
    for sigma, q, cv, ca, r, cov in rows:
        limit = 1.05 if sigma == 0 else 1.0
        print(f"{sigma:5.2f}   {q:9.3f} {cv:7.3f} {ca:7.3f}   {r:6.3f} (<= {limit:.2f})  {100 * cov:6.1f}%")


if __name__ == "__main__":
    main()
