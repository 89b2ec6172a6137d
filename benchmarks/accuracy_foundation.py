"""Accuracy targets of the foundation issue, on the recorded dev flights (../shared/data/flights).

Prints, for input noise 0, 0.05 and 0.2 m, the mean over the six families of the per-window RMSE of the
1 s forecast for the project's cv / ca / ct / poly (not told the noise), the two references of the issue
(raw constant velocity from the last difference; a constant-acceleration Kalman filter + RTS smoother
that IS told the noise, followed by constant-velocity extrapolation), the 95% coverage at 1 s, and the
RMSE ratios under dropped/jittered samples and outliers.

    python benchmarks/accuracy_foundation.py [--flights DIR] [--stride 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.evaluation import (  # noqa: E402
    InputCorruption,
    dirty_input_report,
    evaluate,
)
from hybridtraj.types import Forecast  # noqa: E402


class RawCV:
    """Constant velocity from the last finite difference (the issue's raw reference)."""

    name = "raw-cv"
    min_samples = 2

    def predict(self, t, p, ft):  # noqa: ANN001, ANN201
        v = (p[:, -1] - p[:, -2]) / (t[:, -1] - t[:, -2])[:, None]
        pos = p[:, -1][:, None] + v[:, None] * (ft - t[:, -1:])[..., None]
        return Forecast(ft, pos, np.broadcast_to(v[:, None], pos.shape), None, self.name)


class ToldCV:
    """The issue's reference: CA Kalman filter told the true noise, fixed jerk density, CV extrapolation."""

    min_samples = 2

    def __init__(self, sigma: float, q: float) -> None:
        self.fc = KinematicForecaster(
            "cv", KalmanFrontEnd(process_density=q, noise_std=max(sigma, 1e-3), gate_probability=None)
        )
        self.name = f"told-q{q:g}"

    def predict(self, t, p, ft):  # noqa: ANN001, ANN201
        return self.fc.predict(t, p, ft)


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--stride", type=positive_int, default=5)
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    ours = {
        "cv": KinematicForecaster("cv"),
        "ca": KinematicForecaster("ca"),
        "ct": KinematicForecaster("ct"),
        "poly": PolynomialForecaster(2),
    }
    t0 = time.time()
    clean = {}
    for sigma in (0.0, 0.05, 0.2):
        fcs = dict(ours)
        fcs["raw-cv"] = RawCV()
        for q in (10.0, 100.0):
            r = ToldCV(sigma, q)
            fcs[r.name] = r
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride)
        clean[sigma] = ev
        print(ev.table(("rmse",)))
        print(ev.table(("coverage",)).split("\n", 1)[1].replace("method", "coverage@1s", 1))
        best_ref = min(ev.score(n) for n in fcs if n.startswith("told"))
        print(f"cv / best told-noise reference = {ev.score('cv') / best_ref:.4f}\n")
    base = clean[0.05]
    for line in dirty_input_report(ours, flights, base, stride=args.stride):
        print(line)
    print(f"\n({len(flights)} flights, stride {args.stride}, {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
