"""Accuracy targets of the learned-forecaster issue, on the recorded dev flights.

For input noise 0, 0.05 and 0.2 m: the mean over the six families of the per-window RMSE of the 1 s
forecast (the predictors are not told the noise) for a learned checkpoint (the shipped default unless
--model), its blend with cv (alone and averaged with its mirror image, ``Predictor.load(mirror=True)``),
the shipped ensemble (``Predictor.load(ensemble=True)``, or the checkpoints of --ensemble),
the classical forecasters, and the published VECTOR checkpoints (their authors' pipeline and behind our
front end); the 95% coverage at 1 s; and, per family, the ratio of the
learned model to the best classical forecaster (the issue allows at most 1.05).

    python benchmarks/accuracy_learned.py [--model M.npz] [--vector DIR] [--flights DIR] [--stride 5] [--sim 120]
        [--ensemble A.npz,B.npz]

and, for comparison, the default and cv on ``--sim`` simulated flights that trained nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_file, existing_files, natural_int, positive_int  # noqa: E402
from _dev import DEV_FLIGHTS, SHARED, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.evaluation import (  # noqa: E402
    InputCorruption,
    dirty_input_report,
    evaluate,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--model", type=existing_file, default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--vector", default=str(SHARED / "vector"), help="published checkpoints ('' to skip)")
    ap.add_argument("--stride", type=positive_int, default=5)
    ap.add_argument(
        "--sim", type=natural_int, default=120, help="held-out simulated flights to score as well (0: none)"
    )
    ap.add_argument(
        "--ensemble",
        type=existing_files,
        default=None,
        help="comma-separated checkpoints to score as an ensemble (default: the shipped ensemble, without --model; "
        "'' for none)",
    )
    args = ap.parse_args()
    flights = dev_flights(args.flights)
    learned = Predictor.load(args.model, fallback=None).forecaster
    cv = KinematicForecaster("cv")
    fcs = {
        "learned": learned,
        "default": Predictor.load(args.model).forecaster,  # what Predictor.load() forecasts with (fused)
        "default+mirror": Predictor.load(args.model, mirror=True).forecaster,  # averaged with its mirror image
    }
    members = _ensemble_members(args.ensemble, args.model)
    if members:
        fcs["ensemble"] = Predictor.load(members).forecaster
        fcs["ensemble+mirror"] = Predictor.load(members, mirror=True).forecaster
    fcs |= {
        "cv": cv,
        "ca": KinematicForecaster("ca"),
        "ct": KinematicForecaster("ct"),
        "poly": PolynomialForecaster(2),
    }
    if args.vector and Path(args.vector).is_dir():
        from hybridtraj.learned import VectorForecaster, load_vector

        for sub, name in (("mixed", "vel_max_128x3"), ("sim", "vel_white_64x2")):
            p = Path(args.vector) / sub / f"{name}.pth"
            if p.is_file():
                ck = load_vector(p)
                fcs[f"V-{sub}-{name}"] = VectorForecaster(ck)
                fcs[f"V-{sub}-{name}+kf"] = VectorForecaster(ck, KalmanFrontEnd())
    t0 = time.time()
    base = None
    targets = {0.0: 0.45, 0.05: 0.60, 0.2: 0.90}
    for sigma, target in targets.items():
        ev = evaluate(fcs, flights, InputCorruption(noise_std=sigma), stride=args.stride)
        print(ev.table(("rmse",)))
        print(ev.table(("coverage",)).split("\n", 1)[1].replace("method", "coverage@1s", 1))
        for m in [n for n in fcs if n.startswith(("learned", "default", "ensemble"))]:
            fam = ev.family_metric(m)
            best = {f: min(ev.family_metric(c)[f] for c in ("cv", "ca", "ct", "poly")) for f in fam}
            worst = max(fam[f] / best[f] for f in fam)
            ratios = ", ".join(f"{f} {fam[f] / best[f]:.3f}" for f in fam)
            ok = "met" if ev.score(m) <= target else "NOT met"
            print(
                f"{m}: {ev.score(m):.3f} m (target <= {target} m: {ok}); vs best classical per family: {ratios}; "
                f"worst {worst:.3f} (<= 1.05: {'met' if worst <= 1.05 else 'NOT met'})"
            )
        print()
        if sigma == 0.05:
            base = ev
    dirty = {m: fcs[m] for m in ("learned", "default", "ensemble", "cv") if m in fcs}
    for line in dirty_input_report(dirty, flights, base, stride=args.stride):
        print(line)
    print(f"({len(flights)} flights, stride {args.stride}, {time.time() - t0:.0f} s)")
    if args.sim:
        print()
        print(sim_gap(fcs, args.sim, args.stride, _trained_kinds(args.model)))


def _ensemble_members(named: list[str] | None, model: str | None) -> list[str]:
    """The checkpoints of the ensemble to score: those named, else the shipped ensemble when the shipped model
    is scored (none when it has no members beside the default)."""
    from hybridtraj._paths import ensemble_model_paths

    if named is not None:
        return named
    shipped = [str(p) for p in ensemble_model_paths()]
    return shipped if model is None and len(shipped) > 1 else []


def _trained_kinds(path: str | None) -> tuple[str, ...]:
    """The kinds of simulated flight that trained the model at ``path`` (None: the shipped one), from its record."""
    from hybridtraj._paths import default_model_path
    from hybridtraj.learned import load_checkpoint
    from hybridtraj.synth import KINDS

    kinds = load_checkpoint(str(path or default_model_path())).info.get("data", {}).get("kinds")
    return tuple(kinds) if kinds else KINDS  # a record without kinds: the simulator's default mix


def sim_gap(fcs: dict, n: int, stride: int, kinds: tuple[str, ...]) -> str:
    """The same protocol on ``n`` simulated flights no model trained on (seed 777, 30 s each, in equal shares of
    the ``kinds`` that trained the model, point-mass flown): how much better it does on the motion it was taught."""
    from hybridtraj.synth import simulate_flights

    sim = simulate_flights(n, duration=30.0, kinds=kinds, vehicle="pointmass", seed=777)
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(n)]
    lines = [f"held-out simulated flights ({n}, seed 777, the model's kinds {','.join(kinds)}; mean over kinds):"]
    for sigma in (0.0, 0.05, 0.2):
        ev = evaluate({m: fcs[m] for m in ("default", "cv")}, flights, InputCorruption(noise_std=sigma), stride=stride)
        d, c = ev.score("default"), ev.score("cv")
        lines.append(f"  noise {sigma:.2f} m: default {d:.3f} m, cv {c:.3f} m, default / cv {d / c:.3f}")
        for m in ("default", "cv"):  # per kind: which simulated motion is as hard as which recorded family
            fam = ev.family_metric(m)
            lines.append(f"    {m:<8}" + ", ".join(f"{k} {v:.3f}" for k, v in fam.items()))
    return "\n".join(lines)


if __name__ == "__main__":
    main()
