"""The VECTOR paper's out-of-distribution test: a lemniscate far from where any model was trained.

The flight is the figure of eight p(t) = c + r (cos(w t) v1 + sin(2 w t) v2) with c = (-100, 0, 10) m,
v1, v2 an orthonormal basis of the plane with normal (1, 1, 1), r = 3 m and w = 0.8 rad/s, 60 s at
100 Hz. Models fed absolute positions (the published ``pos_*`` checkpoints) have never seen x = -100 m;
models fed velocities (the published ``vel_*`` checkpoints, the project's cv and learned model) do not
see the position at all. Every window of the flight is forecast at 0 and 0.05 m input noise; the
published models run their authors' way (no filter in front). It prints the RMSE table (metres) and
writes the comparison figures for four of the methods::

    python examples/out_of_distribution.py
    python examples/out_of_distribution.py --vector path/to/checkpoints --duration 30
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hybridtraj import ModelNotAvailableError, Predictor, Track
from hybridtraj.evaluation import InputCorruption, evaluate
from hybridtraj.forecaster import Forecaster
from hybridtraj.plotting import plot_evaluation

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the examples' own _args
from _args import figure, noise_levels, number  # noqa: E402

VECTOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "vector"
CENTRE = np.array([-100.0, 0.0, 10.0])
NORMAL = np.array([1.0, 1.0, 1.0])


def lemniscate(
    duration: float = 60.0,
    rate: float = 100.0,
    centre: np.ndarray = CENTRE,
    normal: np.ndarray = NORMAL,
    radius: float = 3.0,
    omega: float = 0.8,
) -> Track:
    """p(t) = c + r (cos(w t) v1 + sin(2 w t) v2), with v1, v2 orthonormal and perpendicular to ``normal``."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v1 = np.cross(n, helper)
    v1 /= np.linalg.norm(v1)
    v2 = np.cross(n, v1)  # unit: n and v1 are orthonormal
    t = np.arange(int(round(duration * rate))) / rate
    p = centre + radius * (np.cos(omega * t)[:, None] * v1 + np.sin(2 * omega * t)[:, None] * v2)
    return Track(t, p, name="lemniscate")


def forecasters(vector: Path) -> tuple[dict[str, Forecaster], dict[str, str]]:
    """Ours (cv, the shipped learned model if any) and every published checkpoint under ``vector``."""
    fcs: dict[str, Forecaster] = {"cv": Predictor("cv").forecaster}
    inputs = {"cv": "velocity (our front end)"}
    try:
        fcs["learned"] = Predictor.load().forecaster
        inputs["learned"] = "velocity (our front end)"
    except ModelNotAvailableError as exc:
        print(f"learned model skipped: {exc}")
    files = sorted(vector.glob("*/*.pth")) if vector.is_dir() else []
    if not files:
        print(f"published VECTOR models skipped: no checkpoints under {vector}")
        return fcs, inputs
    from hybridtraj.learned import VectorForecaster, load_vector

    for f in files:
        ckpt = load_vector(f)
        name = f"{f.parent.name}/{f.stem}"
        fcs[name] = VectorForecaster(ckpt)  # the authors' way: no filter in front
        inputs[name] = "position" if ckpt.kind == "pos" else "velocity"
    return fcs, inputs


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vector", type=Path, default=VECTOR, help=f"folder of sim/ and mixed/ checkpoints ({VECTOR})")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of flight (default 60)")
    ap.add_argument(
        "--noise", type=noise_levels, default="0,0.05", help="comma-separated input noise levels (m); default 0,0.05"
    )
    ap.add_argument("--seed", type=number(0, integer=True), default=0)
    ap.add_argument(
        "--plot", type=figure, default="out_of_distribution.png", help="figure (and its _time companion) to write"
    )
    ap.add_argument(
        "--threads", type=number(1, integer=True), default=1, help="torch threads for the networks (default 1)"
    )
    args = ap.parse_args(argv)
    if not 3.1 <= args.duration < math.inf:  # inf: an OverflowError before
        ap.error(
            "--duration must be finite and at least 3.1 s (one window: 2 s of history and 1 s ahead); "
            f"got {args.duration}"
        )
    import torch

    torch.set_num_threads(args.threads)  # small batches: one thread is fastest, and far faster on a busy machine

    track = lemniscate(args.duration)
    flights = [("lemniscate", track)]
    speed = np.linalg.norm(np.diff(track.positions, axis=0), axis=1) / np.diff(track.times)
    print(
        f"lemniscate around {CENTRE.tolist()} m, normal {NORMAL.tolist()}, r = 3 m, w = 0.8 rad/s, "
        f"{track.duration:.0f} s at 100 Hz, speed {speed.min():.2f}-{speed.max():.2f} m/s"
    )
    fcs, inputs = forecasters(args.vector)
    levels = args.noise
    evs = {s: evaluate(fcs, flights, InputCorruption(noise_std=s), stride=1, seed=args.seed) for s in levels}
    width = max(len(m) for m in fcs) + 2
    print(f"\nRMSE of the 1 s forecast (m), every window ({next(iter(evs.values())).windows['lemniscate']})")
    print(f"{'method':<{width}}{'input':<26}" + "".join(f"{f'noise {s:g} m':>14}" for s in levels))
    for m in fcs:
        print(f"{m:<{width}}{inputs[m]:<26}" + "".join(f"{evs[s].score(m):>14.3f}" for s in levels))
    for folder in ("sim", "mixed"):
        for kind in ("position", "velocity"):
            rows = [m for m in fcs if m.startswith(f"{folder}/") and inputs[m] == kind]
            if rows:
                # the best at each noise level, named: it need not be the same model at every level
                best = ", ".join(
                    "{1:.3f} m at {0:g} m ({2})".format(s, *min((evs[s].score(m), m) for m in rows)) for s in levels
                )
                print(f"best published {folder}/ {kind}-input model per noise level: {best}")

    # the figures: ours against the smallest published position and velocity models, at the last noise level
    shown = [m for m in ("cv", "learned", "sim/pos_white_64x2", "sim/vel_white_64x2") if m in fcs]
    sub: dict[str, Forecaster] = {m: fcs[m] for m in shown}
    sigma = levels[-1]
    ev = evaluate(sub, flights, InputCorruption(noise_std=sigma), stride=1, seed=args.seed)
    for out in plot_evaluation(ev, flights, sub, args.plot, title="Out of distribution: a lemniscate at x = -100 m"):
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
