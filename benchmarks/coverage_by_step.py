"""How honest the forecast covariances are at every step: the share of windows whose truth lies inside the
68% / 95% / 99% ellipsoid (chi-square, 3 degrees of freedom) at each of the 10 forecast steps, per method and
input noise, on the recorded dev flights (the protocol: windows every 5th grid sample, noise seeded 0 + i for
the i-th flight, as ``evaluate`` draws it; the mean over families, each family once). The issue's figure is
the 95% one at step 10 (1 s) at 0.05 m.

    python benchmarks/coverage_by_step.py [--flights DIR] [--methods default,default+mirror,cv,ca]
        [--noise 0,0.05,0.1,0.2,0.3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _args import description, non_negatives  # noqa: E402
from _args import methods as method_list  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.evaluation import InputCorruption, flight_windows  # noqa: E402

#: chi-square quantiles of 3 degrees of freedom
LEVELS = {"68%": 3.526741, "95%": 7.814728, "99%": 11.344867}


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument(
        "--methods", type=method_list, default="default,default+mirror,cv,ca", help="comma-separated Predictor methods"
    )
    ap.add_argument("--noise", type=non_negatives, default="0,0.05,0.1,0.2,0.3", help="input noise levels (m)")
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    methods = args.methods
    fcs = {m: Predictor(m).forecaster for m in methods}
    noises = args.noise
    t0 = time.perf_counter()
    stats: dict[tuple[str, float], np.ndarray] = {}  # (method, sigma) -> (levels, families, steps)
    families: list[str] = []
    for sigma in noises:
        wins = [
            (fam, flight_windows(tr, InputCorruption(noise_std=sigma), seed=i, stride=5)[1])
            for i, (fam, tr) in enumerate(flights)
        ]
        for m, fc in fcs.items():
            d2: dict[str, list[np.ndarray]] = {}
            for fam, cw in wins:
                if len(cw) == 0:
                    continue
                f = fc.predict(cw.hist_t, cw.hist_p, cw.fut_t)
                e = f.positions - cw.fut_p
                d2.setdefault(fam, []).append(
                    np.einsum("whi,whi->wh", e, np.linalg.solve(f.position_cov, e[..., None])[..., 0])
                )
            per = np.array([[np.mean(np.concatenate(v) <= q, axis=0) for v in d2.values()] for q in LEVELS.values()])
            stats[(m, sigma)] = per
            families = list(d2)
    w = max(len(m) for m in methods) + 2
    print("coverage (%) of the 95% ellipsoid at each forecast step, mean over families")
    print(f"{'noise':<7}{'method':<{w}}" + "".join(f"{0.1 * k:>6.1f}" for k in range(1, 11)))
    for sigma in noises:
        for m in methods:
            print(f"{sigma:<7g}{m:<{w}}" + "".join(f"{100 * v:>6.1f}" for v in stats[(m, sigma)][1].mean(axis=0)))
    print("\nrange over the 10 steps of the coverage (%) of the 68% and 99% ellipsoids, mean over families")
    for sigma in noises:
        for m in methods:
            lo = stats[(m, sigma)].mean(axis=1)
            print(
                f"{sigma:<7g}{m:<{w}}68%: {100 * lo[0].min():5.1f}-{100 * lo[0].max():5.1f}   "
                f"99%: {100 * lo[2].min():5.1f}-{100 * lo[2].max():5.1f}"
            )
    print("\nrange over the 10 steps and the noise levels of the coverage (%) of the 95% ellipsoid, per family")
    print(f"{'method':<{w}}" + "".join(f"{f:>13}" for f in families))
    for m in methods:
        per = np.stack([stats[(m, sigma)][1] for sigma in noises])  # (noises, families, steps)
        cells = [f"{100 * per[:, j].min():5.1f}-{100 * per[:, j].max():5.1f}" for j in range(len(families))]
        print(f"{m:<{w}}" + "".join(f"{c:>13}" for c in cells))
    print(f"({len(flights)} flights, stride 5, {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
