"""Learned against model-based forecasts on recorded logs.

Runs the evaluation protocol (every 5th window, Gaussian input noise) over one or more logs in any
format :func:`hybridtraj.load_track` reads (PX4 ULog, ROS 1/2 bags, CSV, TUM, EuRoC), with

- the model-based forecasters cv, ca and poly;
- the shipped learned model (``Predictor.load()``) and the shipped ensemble (``Predictor.load(ensemble=True)``),
  when this installation has them;
- the published VECTOR checkpoints (velocity input: the authors' way and behind our Kalman front end;
  position input: the authors' way), when ../shared/data/vector is present.

It prints RMSE, ADE, FDE (metres) and the 95% coverage per family of logs, and writes the figures of
``hybridtraj compare --plot``::

    python examples/compare_on_log.py                       # the flights of ../shared/data/flights
    python examples/compare_on_log.py flight.ulg run.bag --topic /mocap/pose --noise 0.02
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from hybridtraj import ModelNotAvailableError, Predictor
from hybridtraj.evaluation import InputCorruption, evaluate, flight_family
from hybridtraj.forecaster import Forecaster
from hybridtraj.plotting import plot_evaluation

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the examples' own _args
from _args import check_windows, figure, number, read_log  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
FLIGHTS = SHARED / "flights"
VECTOR = SHARED / "vector" / "sim"


def forecasters(vector_dir: Path | None, vector_models: Sequence[str]) -> dict[str, Forecaster]:
    """cv, ca, poly, the shipped learned model and ensemble if any, and the published VECTOR models if present."""
    out: dict[str, Forecaster] = {m: Predictor(m).forecaster for m in ("cv", "ca", "ct", "poly")}
    for name, kw in (("learned", {}), ("ensemble", {"ensemble": True})):
        try:
            out[name] = Predictor.load(**kw).forecaster
        except ModelNotAvailableError as exc:
            print(f"{name} skipped: {exc}")
    if vector_dir is None or not vector_dir.is_dir():
        print(f"published VECTOR models skipped: no folder {vector_dir}")
        return out
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.learned import VectorForecaster, load_vector

    for stem in vector_models:
        ckpt = load_vector(vector_dir / f"{stem}.pth")
        out[f"{stem} (authors)"] = VectorForecaster(ckpt)
        if ckpt.kind == "vel":
            out[f"{stem} (filtered)"] = VectorForecaster(ckpt, KalmanFrontEnd())
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", help=f"log files or ROS 2 bag folders (default: the CSVs in {FLIGHTS})")
    ap.add_argument("--topic", default=None, help="pose topic of bags, or the ULog topic")
    ap.add_argument("--noise", type=number(0), default=0.05, help="Gaussian noise on the inputs (m); default 0.05")
    ap.add_argument(
        "--stride", type=number(1, integer=True), default=5, help="grid samples between windows; default 5 (0.5 s)"
    )
    ap.add_argument("--seed", type=number(0, integer=True), default=0)
    ap.add_argument(
        "--vector", type=Path, default=VECTOR, help=f"folder of published VECTOR checkpoints (default {VECTOR})"
    )
    ap.add_argument(
        "--vector-models",
        default="vel_white_64x2,pos_white_64x2",
        help="comma-separated checkpoint names in --vector (default vel_white_64x2,pos_white_64x2)",
    )
    ap.add_argument(
        "--plot", type=figure, default="compare_on_log.png", help="figure (and its _time companion) to write"
    )
    ap.add_argument(
        "--threads", type=number(1, integer=True), default=1, help="torch threads for the networks (default 1)"
    )
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)  # small batches: one thread is fastest, and far faster on a busy machine

    paths = [Path(p) for p in args.logs] or sorted(FLIGHTS.glob("*.csv"))
    if not paths:
        ap.error(f"give log files (no flights found in {FLIGHTS})")
    try:
        flights = [(flight_family(p), read_log(p, args.topic)) for p in paths]
    except (OSError, ValueError, TypeError) as exc:  # a missing or unreadable log: a message, not a traceback
        ap.error(f"cannot read a log: {exc}")
    check_windows(ap, paths, [tr for _, tr in flights])
    fcs = forecasters(args.vector, [s.strip() for s in args.vector_models.split(",") if s.strip()])
    print(f"{len(flights)} logs, {len(fcs)} methods, input noise {args.noise} m, every {args.stride} grid samples")
    ev = evaluate(
        fcs, flights, InputCorruption(noise_std=args.noise), stride=args.stride, seed=args.seed, progress=True
    )
    print(ev.table(("rmse", "ade", "fde", "coverage")))
    print("\nmean over families (m):")
    for m in ev.methods:
        print(f"  {m:<28} RMSE {ev.score(m, 'rmse'):.3f}  ADE {ev.score(m, 'ade'):.3f}  FDE {ev.score(m, 'fde'):.3f}")
    for out in plot_evaluation(ev, flights, fcs, args.plot, title="learned against model-based forecasts"):
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
