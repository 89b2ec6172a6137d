"""One wild sample among the first samples of a stream: how far it moves the forecast.

A stream at 20 Hz on a circle (5 m radius, 1 rad/s, 2 m up) with 2 cm of Gaussian noise; of its first N
samples the middle one is 100 m off. The script prints, per method and N, the largest difference (m) between
the forecast after those N samples and the forecast of the same stream without the wild sample (README,
"Known limitations": the noise estimate's residuals use each sample's four neighbours, so one outlier spoils
five of them, most of a short history's).

    python benchmarks/stream_start_outlier.py [--methods cv,default] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, methods, natural_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402

LENGTHS = (6, 8, 10, 14, 21, 41)


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--methods", type=methods, default="cv,default", help="comma-separated Predictor methods")
    ap.add_argument("--seed", type=natural_int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    t = np.arange(0.0, 4.0, 0.05)
    p = np.column_stack([5 * np.cos(t), 5 * np.sin(t), 2 + 0 * t]) + rng.normal(scale=0.02, size=(len(t), 3))
    print("largest difference (m) of the forecast with and without one sample 100 m off, in the middle of the")
    print("first N samples of a 20 Hz stream")
    print(f"{'method':<10}" + "".join(f"{'N=' + str(n):>9}" for n in LENGTHS))
    for m in args.methods:
        row = []
        for n in LENGTHS:
            wild, clean = Predictor(m), Predictor(m)
            for i in range(n):
                if i == n // 2:
                    wild.update(t[i], p[i] + [100.0, 0.0, 0.0])
                else:
                    wild.update(t[i], p[i])
                    clean.update(t[i], p[i])
            row.append(float(np.abs(wild.forecast().positions - clean.forecast().positions).max()))
        print(f"{m:<10}" + "".join(f"{x:>9.2f}" for x in row))


if __name__ == "__main__":
    main()
