"""Experiment (not shipped): the network's mean with the blend's uncertainty, on the recorded dev flights.

The shipped default blends the network's forecast (p1, C1) with constant velocity (p2, C2) point by point,
mean and covariance (:class:`~hybridtraj.blend.BlendedForecaster`, weight w = tr C2 / (tr C1 + tr C2)).
With noisy input that pulls the mean towards ``cv`` and costs accuracy (3.7% at 0.2 m for the 15,000-flight
default). Here the forecast keeps the network's mean and reports the second moment of the same two-component
mixture about it,

    C = w C1 + (1 - w) (C2 + (p2 - p1)(p2 - p1)^T),

so the ellipsoid still covers the physics forecast where the two part. Printed per noise level: the mean over
the six families of the per-window RMSE (m) and of the 95% coverage 1 s ahead, for the default, the network
alone and this variant; the issue's protocol, not told the noise.

    python benchmarks/anchored_blend.py [--model M.npz] [--stride 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.baselines import KinematicForecaster  # noqa: E402
from hybridtraj.evaluation import InputCorruption, evaluate  # noqa: E402
from hybridtraj.types import Forecast  # noqa: E402


class AnchoredBlend:
    """The primary's mean with the mixture's second moment about it (see module docstring)."""

    def __init__(self, primary, fallback, name: str = "anchored") -> None:  # noqa: ANN001
        self.primary, self.fallback, self.name = primary, fallback, name
        self.min_samples = max(primary.min_samples, fallback.min_samples)

    def predict(self, times, positions, future_times) -> Forecast:  # noqa: ANN001
        a = self.primary.predict(times, positions, future_times)
        b = self.fallback.predict(times, positions, future_times)
        t1 = np.trace(a.position_cov, axis1=-2, axis2=-1)
        t2 = np.trace(b.position_cov, axis1=-2, axis2=-1)
        w = (t2 / (t1 + t2))[..., None, None]
        d = (b.positions - a.positions)[..., :, None]
        cov = w * a.position_cov + (1.0 - w) * (b.position_cov + d * np.swapaxes(d, -1, -2))
        return Forecast(a.times, a.positions, a.velocities, cov, self.name)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--stride", type=int, default=5)
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    net = Predictor.load(args.model, fallback=None).forecaster
    fcs = {
        "default": Predictor.load(args.model).forecaster,
        "network alone": net,
        "anchored": AnchoredBlend(net, KinematicForecaster("cv", net.frontend)),
    }
    print(f"{'noise':>6}  " + "  ".join(f"{k:>22}" for k in fcs) + "   (mean RMSE m / mean coverage@1s)")
    for sigma in (0.0, 0.05, 0.2):
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride)
        cells = [f"{ev.score(k):.3f} / {100 * ev.score(k, 'coverage'):.1f}%" for k in fcs]
        print(f"{sigma:>6.2f}  " + "  ".join(f"{c:>22}" for c in cells))


if __name__ == "__main__":
    main()
