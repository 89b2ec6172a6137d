"""The effect of input noise on every method: the figure that shows why the Kalman front end exists.

Gaussian noise of 0, 0.02, 0.05, 0.1, 0.2 and 0.3 m goes on the 2 s of input positions (the future
truth stays clean) and each method forecasts 1 s ahead:

- ``raw-cv``: constant velocity from the last finite difference, no filter (as in
  benchmarks/accuracy_foundation.py): its error grows like sigma * sqrt(2) / dt;
- ``cv``, ``ca``, ``poly``: the project's model-based forecasters (not told the noise);
- the published VECTOR velocity model the authors' way (finite differences in, Euler steps out) and
  the same network behind our Kalman front end, when ../shared/data/vector is present;
- the shipped learned model, when this installation has one.

It prints the RMSE (mean over families, metres) per method and noise level and writes the figure::

    python examples/noise_sweep.py                  # the flights of ../shared/data/flights
    python examples/noise_sweep.py my_log.csv --noise 0,0.1
    python examples/noise_sweep.py run.bag --topic /mocap/pose
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hybridtraj import ModelNotAvailableError, Predictor
from hybridtraj.evaluation import InputCorruption, evaluate, flight_family
from hybridtraj.forecaster import Forecaster
from hybridtraj.plotting import plot_noise_sweep
from hybridtraj.types import Forecast

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the examples' own _args
from _args import check_windows, figure, noise_levels, number, read_log  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
FLIGHTS = SHARED / "flights"
VECTOR = SHARED / "vector" / "sim" / "vel_white_64x2.pth"
NOISE = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3)


class RawCV:
    """Constant velocity from the last finite difference (benchmarks/accuracy_foundation.py)."""

    name = "raw-cv"
    min_samples = 2

    def predict(self, times: np.ndarray, positions: np.ndarray, future_times: np.ndarray) -> Forecast:
        v = (positions[:, -1] - positions[:, -2]) / (times[:, -1] - times[:, -2])[:, None]
        pos = positions[:, -1][:, None] + v[:, None] * (future_times - times[:, -1:])[..., None]
        return Forecast(future_times, pos, np.broadcast_to(v[:, None], pos.shape), None, self.name)


def forecasters(vector: Path | None) -> dict[str, Forecaster]:
    out: dict[str, Forecaster] = {"raw-cv": RawCV()}
    out.update({m: Predictor(m).forecaster for m in ("cv", "ca", "ct", "poly")})
    if vector is not None and vector.is_file():
        from hybridtraj.estimators import KalmanFrontEnd
        from hybridtraj.learned import VectorForecaster, load_vector

        ckpt = load_vector(vector)
        out[f"VECTOR {ckpt.name}, authors' way"] = VectorForecaster(ckpt)
        if ckpt.kind == "vel":  # a position model reads raw positions: no front end feeds it
            out[f"VECTOR {ckpt.name}, our front end"] = VectorForecaster(ckpt, KalmanFrontEnd())
    else:
        print(f"published VECTOR model skipped: no checkpoint at {vector}")
    try:
        out["learned"] = Predictor.load().forecaster
    except ModelNotAvailableError as exc:
        print(f"learned model skipped: {exc}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", help=f"log files or ROS 2 bag folders (default: the CSVs in {FLIGHTS})")
    ap.add_argument("--topic", default=None, help="pose topic of bags, or the ULog topic")
    ap.add_argument(
        "--noise", type=noise_levels, default=",".join(f"{v:g}" for v in NOISE), help="comma-separated noise levels (m)"
    )
    ap.add_argument(
        "--stride", type=number(1, integer=True), default=5, help="grid samples between windows; default 5 (0.5 s)"
    )
    ap.add_argument("--seed", type=number(0, integer=True), default=0)
    ap.add_argument("--vector", type=Path, default=VECTOR, help=f"published velocity checkpoint (default {VECTOR})")
    ap.add_argument("--plot", type=figure, default="noise_sweep.png", help="figure to write")
    ap.add_argument(
        "--threads", type=number(1, integer=True), default=1, help="torch threads for the networks (default 1)"
    )
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)  # small batches: one thread is fastest, and far faster on a busy machine

    paths = [Path(p) for p in args.logs] or sorted(FLIGHTS.glob("*.csv"))
    if not paths:
        ap.error(f"give log files (no flights found in {FLIGHTS})")
    levels = args.noise
    try:
        flights = [(flight_family(p), read_log(p, args.topic)) for p in paths]
    except (OSError, ValueError, TypeError) as exc:  # a missing or unreadable log: a message, not a traceback
        ap.error(f"cannot read a log: {exc}")
    check_windows(ap, paths, [tr for _, tr in flights])
    fcs = forecasters(args.vector)
    rmse: dict[str, list[float]] = {m: [] for m in fcs}
    for sigma in levels:
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride, seed=args.seed, progress=True)
        for m in fcs:
            rmse[m].append(ev.score(m, "rmse"))
    n_fam = len({f for f, _ in flights})
    print(
        f"RMSE of the 1 s forecast (m), mean over {n_fam} families of {len(flights)} logs, every {args.stride} samples"
    )
    width = max(len(m) for m in fcs) + 2
    print(f"{'noise (m)':<{width}}" + "".join(f"{v:>8g}" for v in levels))
    for m, row in rmse.items():
        print(f"{m:<{width}}" + "".join(f"{v:>8.3f}" for v in row))
    out = plot_noise_sweep(
        levels, rmse, args.plot, title=f"Forecast error against input noise ({n_fam} families, {len(flights)} logs)"
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
