"""One or two wild samples among the first samples of a stream: how far they move the forecast.

A stream at 20 Hz on a circle (5 m radius, 1 rad/s, 2 m up) with 2 cm of Gaussian noise; one of its first N
samples is 100 m off. The script prints, per method and N, the largest difference (m) between the forecast
after those N samples and the forecast of the same stream without the wild sample, with the wild sample in
the middle of the N, and the largest over every place but the last (where the two forecasts would start at
different times). The noise estimate's residuals use each sample's four neighbours, so one outlier spoils
five of them, most of a short history's; since 2026-12-25 the estimate leaves such a sample out
(:mod:`hybridtraj.estimators.noise`), and before, the middle column read 16.7 / 13.9 / 14.1 / 1.6 m for `cv`
at N = 6 / 8 / 10 / 14 (the largest over the places 20.6 / 17.5 / 16.5 / 1.8 m).

The second table does the same with two samples 100 m off (along x and against y), at a third and two thirds
of the N / the largest over every pair of places but the last. From 8 to 15 samples the estimate leaves such a
pair out (since the evening of 2026-12-25); before, `cv` read 18.18 / 17.16 / 2.06 / 1.78 m at a third and two
thirds for N = 8 / 10 / 14 / 15 (the largest over the pairs 24.67 / 18.82 / 24.13 / 2.21 m), the default 18.18 /
17.16 / 4.48 / 4.25 m.

    python benchmarks/stream_start_outlier.py [--methods cv,default] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, methods, natural_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402

LENGTHS = (6, 8, 10, 14, 21, 41)
PAIR_LENGTHS = (7, 8, 10, 14, 15, 21)
OFFSETS = (np.array([100.0, 0.0, 0.0]), np.array([0.0, -100.0, 0.0]))


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--methods", type=methods, default="cv,default", help="comma-separated Predictor methods")
    ap.add_argument("--seed", type=natural_int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    t = np.arange(0.0, 4.0, 0.05)
    p = np.column_stack([5 * np.cos(t), 5 * np.sin(t), 2 + 0 * t]) + rng.normal(scale=0.02, size=(len(t), 3))
    print("largest difference (m) of the forecast with and without one sample 100 m off among the first N")
    print("samples of a 20 Hz stream: that sample in the middle of them / the largest over its places but the last")

    def one(m: str, n: int) -> str:
        diffs = [_difference(m, t, p, n, wild) for wild in range(n - 1)]
        return f"{diffs[n // 2]:.2f} / {max(diffs):.2f}"

    def two(m: str, n: int) -> str:
        diffs = {(i, j): _difference(m, t, p, n, i, j) for i in range(n - 1) for j in range(i + 1, n - 1)}
        return f"{diffs[n // 3, 2 * n // 3]:.2f} / {max(diffs.values()):.2f}"

    _table(args.methods, LENGTHS, one, 13)
    print()
    print("the same with two samples 100 m off: at a third and two thirds / the largest over every pair of places")
    print("but the last")
    _table(args.methods, PAIR_LENGTHS, two, 15)


def _table(names: list[str], lengths: tuple[int, ...], cell: Callable[[str, int], str], width: int) -> None:
    """A row per method, a column per N, each cell ``cell(method, N)``."""
    print(f"{'method':<10}" + "".join(f"{'N=' + str(n):>{width}}" for n in lengths))
    for m in names:
        print(f"{m:<10}" + "".join(f"{cell(m, n):>{width}}" for n in lengths))


def _difference(method: str, t: np.ndarray, p: np.ndarray, n: int, *at: int) -> float:
    """The largest difference of the forecasts after the first n samples with and without the samples ``at``
    100 m off (without: those samples left out)."""
    wild, clean = Predictor(method), Predictor(method)
    for i in range(n):
        if i in at:
            wild.update(t[i], p[i] + OFFSETS[at.index(i)])
        else:
            wild.update(t[i], p[i])
            clean.update(t[i], p[i])
    return float(np.abs(wild.forecast().positions - clean.forecast().positions).max())


if __name__ == "__main__":
    main()
