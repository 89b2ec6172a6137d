"""The learned models' 95% ellipsoids at input noise beyond their training windows' (0.3 m): GNSS grade.

The protocol's windows of the recorded flights (../shared/data/flights; 2 s of history at 0.1 s, every 0.5 s)
with 0.2 to 5 m of Gaussian noise on the inputs, not told to the predictors. Prints, per method, the share of
windows whose truth lies inside the 95% ellipsoid 0.1 s, 0.5 s and 1 s ahead (pooled over all windows) and
the mean RMSE of the 1 s forecast (mean over families). Where the front end's noise estimate is above the
training range, the learned forecasters floor each step's variance at the front end's state propagated
without process noise (``LearnedForecaster.noise_limit``); before (``--without-floor``), at 2 m, the default
held 65% of truths 0.1 s ahead.

    python benchmarks/beyond_training_noise.py [--flights DIR] [--methods cv,default,ensemble] [--without-floor]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _args import description, methods  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.evaluation import InputCorruption, flight_windows  # noqa: E402

NOISE = (0.2, 0.3, 0.5, 1.0, 2.0, 5.0)
STEPS = (0, 4, 9)  # 0.1 s, 0.5 s, 1 s ahead


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument(
        "--methods",
        type=methods,
        default="cv,default,default+mirror,ensemble",
        help="comma-separated Predictor methods",
    )
    ap.add_argument("--without-floor", action="store_true", help="as before the floor: no noise limit")
    args = ap.parse_args()
    if args.without_floor:
        import hybridtraj.learned.forecaster as learned_forecaster

        learned_forecaster.trained_noise = lambda model: float("inf")  # read when each forecaster is built
    flights = dev_flights(args.flights)
    preds = {m: Predictor(m) for m in args.methods}
    print("coverage of the 95% ellipsoid 0.1 / 0.5 / 1 s ahead, and mean RMSE at 1 s (m), noise not told")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for sigma in NOISE:
            inside = {m: [] for m in preds}
            rmse: dict[str, dict[str, list[float]]] = {m: {} for m in preds}
            for i, (family, track) in enumerate(flights):
                _, w = flight_windows(track, InputCorruption(noise_std=sigma), seed=i)
                if w.hist_t.shape[0] == 0:
                    continue
                for m, pred in preds.items():
                    f = pred.predict_batch(w.hist_t, w.hist_p, at=w.fut_t)
                    e = w.fut_p - f.positions
                    d2 = np.einsum("whi,whij,whj->wh", e, np.linalg.inv(f.position_cov), e)
                    inside[m].append(d2[:, STEPS] <= 7.815)
                    rmse[m].setdefault(family, []).extend(np.sqrt(np.mean(np.sum(e**2, axis=-1), axis=-1)))
            cells = []
            for m in preds:
                cov = np.concatenate(inside[m]).mean(axis=0)
                score = np.mean([np.mean(v) for v in rmse[m].values()])
                cells.append(f"{m} {'/'.join(f'{c:.2f}' for c in cov)} {score:.3f}")
            print(f"{sigma:4.2f} m: " + "   ".join(cells))


if __name__ == "__main__":
    main()
