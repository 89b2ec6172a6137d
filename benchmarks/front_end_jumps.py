"""The front end through jumps and outlier bursts: forecasts 1 s ahead from 2 s histories (cv by default).

Histories of 21 samples at 10 Hz with 3 cm of noise, on random constant-acceleration tracks; in each case a
persistent jump of 1.5-5 m (the forecast is scored against the jumped truth), outliers of 5-10 m before or
after it, or a burst of outliers with the track coming back. Prints, per case, the mean, median and 90th
percentile of the forecast's RMSE (m) and the share over 1 m, for each method asked for (every method sees
the same histories). Run it with ``PYTHONPATH`` at another checkout to compare versions.

    python benchmarks/front_end_jumps.py [--trials 400] [--methods cv,default]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, methods, positive_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402

CASES = ("jump", "outlier+jump", "2 outliers+jump", "jump+outlier after", "burst3 (back)", "burst4 (back)")


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--trials", type=positive_int, default=400)
    ap.add_argument("--methods", type=methods, default="cv", help="comma-separated Predictor methods")
    args = ap.parse_args()
    preds = {m: Predictor(m) for m in args.methods}
    rng = np.random.default_rng(0)
    t = np.arange(21) * 0.1
    ft = t[-1] + np.arange(1, 11) * 0.1
    errors: dict[str, dict[str, list[float]]] = {m: {c: [] for c in CASES} for m in preds}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(args.trials):
            v, a = rng.normal(0, 3, 3), rng.normal(0, 1, 3)
            tt = np.r_[t, ft]
            truth = np.outer(tt, v) + 0.5 * np.outer(tt**2, a) + [0.0, 0.0, 10.0]
            for case in CASES:
                p = truth[:21] + rng.normal(0, 0.03, (21, 3))
                fut = truth[21:].copy()
                k = int(rng.integers(8, 19))
                d = rng.normal(size=3)
                d *= rng.uniform(1.5, 5.0) / np.linalg.norm(d)
                o = rng.normal(size=3)
                o *= rng.uniform(5.0, 10.0) / np.linalg.norm(o)
                if case == "jump":
                    p[k:] += d
                    fut += d
                elif case == "outlier+jump":
                    p[k:] += d
                    fut += d
                    p[k - 1] += o
                elif case == "2 outliers+jump":
                    p[k:] += d
                    fut += d
                    p[k - 2] += o
                    p[k - 1] -= o
                elif case == "jump+outlier after":
                    k = min(k, 17)
                    p[k:] += d
                    fut += d
                    p[k + 1] += o
                elif case == "burst3 (back)":
                    k = min(k, 17)
                    p[k : k + 3] += o
                else:
                    k = min(k, 16)
                    p[k : k + 4] += o
                for m, pred in preds.items():
                    f = pred.predict(t, p, at=ft)
                    errors[m][case].append(float(np.sqrt(np.mean(np.sum((f.positions - fut) ** 2, axis=1)))))
    for m, by_case in errors.items():
        print(f"{m} forecast RMSE 1 s ahead (m), {args.trials} histories per case")
        for case, e in by_case.items():
            a = np.array(e)
            print(
                f"{case:20s} mean {a.mean():6.3f}  median {np.median(a):6.3f}  p90 {np.quantile(a, 0.9):6.3f}  "
                f">1 m {np.mean(a > 1.0):5.1%}"
            )


if __name__ == "__main__":
    main()
