"""The anchored blend (the default, ``Predictor.load()``) against blending the means (``anchor=False``).

Blending the network's forecast (p1, C1) with constant velocity (p2, C2) point by point, mean and
covariance (:class:`~hybridtraj.blend.BlendedForecaster`, weight w = tr C2 / (tr C1 + tr C2)), pulls the
mean towards ``cv`` with noisy input and costs accuracy (3.3% at 0.2 m for the shipped default, 0.965
against 0.934 m; measured 2026-12-24). Anchored (the default since 2026-12-14) the forecast keeps the
network's mean and reports the second moment of the same two-component mixture about it,

    C = w C1 + (1 - w) (C2 + (p2 - p1)(p2 - p1)^T),

so the ellipsoid still covers the physics forecast where the two part. Printed per noise level: the mean over
the six families of the per-window RMSE (m) and of the 95% coverage 1 s ahead, and the worst ratio to the
best classical forecaster per family, for the default (anchored), the means blended, the network alone,
and the shipped ensemble both ways; the issue's protocol on the recorded dev flights, not told the noise.

    python benchmarks/anchored_blend.py [--model M.npz] [--stride 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_file, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster  # noqa: E402
from hybridtraj.evaluation import InputCorruption, evaluate  # noqa: E402

CLASSICAL = ("cv", "ca", "ct", "poly")


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument(
        "--model", type=existing_file, default=None, help="checkpoint (default: the shipped model and ensemble)"
    )
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--stride", type=positive_int, default=5)
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    fcs = {
        "anchored (default)": Predictor.load(args.model).forecaster,
        "means blended": Predictor.load(args.model, anchor=False).forecaster,
        "network alone": Predictor.load(args.model, fallback=None).forecaster,
    }
    if args.model is None:
        fcs["ensemble"] = Predictor.load(ensemble=True).forecaster
        fcs["ensemble, means blended"] = Predictor.load(ensemble=True, anchor=False).forecaster
    learned = list(fcs)
    fcs |= {k: KinematicForecaster(k) for k in ("cv", "ca", "ct")} | {"poly": PolynomialForecaster(2)}
    print("mean RMSE (m) / mean coverage@1s / worst ratio to the best classical per family")
    print(f"{'noise':>6}  " + "  ".join(f"{k:>26}" for k in learned))
    for sigma in (0.0, 0.05, 0.2):
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride)
        best = {f: min(ev.family_metric(c)[f] for c in CLASSICAL) for f in ev.family_metric("cv")}
        cells = []
        for k in learned:
            worst = max(v / best[f] for f, v in ev.family_metric(k).items())
            cells.append(f"{ev.score(k):.3f} / {100 * ev.score(k, 'coverage'):.1f}% / {worst:.3f}")
        print(f"{sigma:>6.2f}  " + "  ".join(f"{c:>26}" for c in cells))


if __name__ == "__main__":
    main()
