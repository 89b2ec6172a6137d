"""What input noise costs the learned forecaster, on the motion it was taught and on the recorded flights.

Measurements behind the account of the noisy targets of the learned-forecaster issue (docs/learned_experiments.md):

1. The shipped default, cv and any ``--model`` checkpoints (e.g. networks trained on one regime of motion)
   on held-out simulated flights (seed 778, 12 per kind, 30 s each, point-mass flown) and on the recorded dev
   flights, at input noise 0, 0.05 and 0.2 m (per-window RMSE of the 1 s forecast, mean per kind/family).
2. Statistics of the 0.1 s truth (speed, |a| and jerk from finite differences, the autocorrelation of the
   acceleration, the turn rate above 2 m/s) of the recorded racing families and of simulated racing lines.
3. On the slow recorded families, least-squares lines and parabolas over the last 5-21 samples, extrapolated:
   how far simple smoothing gets at 0.05 m of noise.
4. Time-stamp errors of the recorded tracks: each sample's offset along the track from a cubic through its six
   neighbours (in seconds, where faster than 1 m/s), and the default (and ``--model``) per gazebo flight.

    python benchmarks/noise_cost.py [--model A.npz,B.npz] [--flights DIR] [--skip-sim]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_files  # noqa: E402
from _dev import DEV_FLIGHTS, dev_flights  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.baselines import KinematicForecaster, PolynomialForecaster  # noqa: E402
from hybridtraj.evaluation import InputCorruption, evaluate, flight_windows, resample  # noqa: E402
from hybridtraj.synth import simulate_flights  # noqa: E402

SIM_KINDS = ("dash", "agile", "race", "stick", "tour", "sweep", "circle", "hover", "line")
RACING = ("blackbird", "uzhfpv")
SLOW = ("crazyflie", "euroc")


def truth_stats(p: np.ndarray, dt: float = 0.1) -> dict[str, float]:
    """Medians of speed, |a| and jerk of a 0.1 s track, the acceleration's autocorrelation at 0.2 / 0.5 / 1 s."""
    v = (p[2:] - p[:-2]) / (2 * dt)
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    j = np.diff(a, axis=0) / dt
    ac = a - a.mean(0)
    den = float((ac * ac).sum(1).mean())
    out = {
        "speed": float(np.median(np.linalg.norm(v, axis=1))),
        "|a|": float(np.median(np.linalg.norm(a, axis=1))),
        "jerk": float(np.median(np.linalg.norm(j, axis=1))),
    }
    for k in (2, 5, 10):
        out[f"acf{k * dt:.1f}s"] = float((ac[:-k] * ac[k:]).sum(1).mean() / den)
    sp = np.linalg.norm(v, axis=1)
    u = v / np.maximum(sp[:, None], 1e-9)
    turn = np.degrees(np.arccos(np.clip((u[1:] * u[:-1]).sum(1), -1.0, 1.0))) / dt
    fast = turn[sp[1:] > 2.0]
    out["turn deg/s"] = float(np.median(fast)) if fast.size else 0.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument(
        "--model", type=existing_files, default="", help="comma-separated checkpoints to score beside the default"
    )
    ap.add_argument("--flights", default=str(DEV_FLIGHTS))
    ap.add_argument("--skip-sim", action="store_true", help="only the recorded flights")
    args = ap.parse_args()
    models = args.model
    real = dev_flights(args.flights)
    fcs = {"default": Predictor.load().forecaster, "cv": KinematicForecaster("cv")}
    for m in models:
        fcs[Path(m).stem] = Predictor.load(m).forecaster
    sets = [("recorded", real)]
    if not args.skip_sim:
        n = 12 * len(SIM_KINDS)
        sim = simulate_flights(n, duration=30.0, kinds=SIM_KINDS, vehicle="pointmass", seed=778)
        sets.insert(0, ("simulated, held out", [(str(sim.kinds[i]), sim.track(i)) for i in range(n)]))

    print("1. RMSE of the 1 s forecast (m), not told the noise")
    for sigma in (0.0, 0.05, 0.2):
        for label, fl in sets:
            ev = evaluate(fcs, fl, InputCorruption(noise_std=sigma), stride=5)
            print(f"({label})")
            print(ev.table(("rmse",)))
        print()

    print("2. statistics of the 0.1 s truth (medians; acf: autocorrelation of the acceleration)")
    rows = [(f"{fam} {i}", resample(tr)[1]) for i, (fam, tr) in enumerate(real) if fam in RACING]
    racing = simulate_flights(6, duration=30.0, kinds=("dash",), vehicle="pointmass", seed=5)
    rows += [(f"sim dash {i}", resample(racing.track(i))[1]) for i in range(6)]
    for name, p in rows:
        st = truth_stats(p)
        print(f"  {name:<14}" + "  ".join(f"{k} {v:6.2f}" for k, v in st.items()))
    print()

    print("3. least-squares fits over the last k samples at 0.05 m of noise (mean RMSE per family, m)")
    corr = InputCorruption(noise_std=0.05)
    fits = {}
    for i, (fam, tr) in enumerate(real):
        if fam not in SLOW:
            continue
        clean, win = flight_windows(tr, corr, seed=i)  # the inputs evaluate() gives flight i (seed 0 + i)
        for degree in (1, 2):
            for k in (5, 8, 11, 15, 21):
                # the project's least-squares polynomial, fitted to the last k samples only
                fc = PolynomialForecaster(degree).predict(win.hist_t[:, -k:], win.hist_p[:, -k:], win.fut_t).positions
                e = np.sqrt((np.linalg.norm(fc - clean.fut_p, axis=-1) ** 2).mean(axis=1))
                fits.setdefault((degree, k), {}).setdefault(fam, []).append(e)
    for (degree, k), per in fits.items():
        name = "line" if degree == 1 else "parabola"
        print(f"  {name:<8} k={k:<3}" + "  ".join(f"{f} {np.concatenate(v).mean():.3f}" for f, v in per.items()))

    print()
    print("4. time-stamp errors: offsets along the track (ms; percentiles 1/10/50/90/99) and the share over 20 ms")
    for i, (fam, tr) in enumerate(real):
        d = stamp_offsets(resample(tr)[1])
        if d.size:
            pc = ", ".join(f"{1000 * v:.0f}" for v in np.percentile(d, [1, 10, 50, 90, 99]))
            print(f"  {fam} {i:<3} {pc}  over 20 ms: {np.mean(np.abs(d) > 0.02):.2f}")
    # the gazebo flights one by one, each with the noise draws section 1 gave it (seed 0 + its index among the
    # recorded flights); "all" is the mean over their windows, section 1's gazebo figure
    gz = [(i, tr) for i, (fam, tr) in enumerate(real) if fam == "gazebo"]
    for sigma in (0.0, 0.05):
        print(f"  gazebo, RMSE at {sigma:g} m: " + "  ".join(f"{m:>10}" for m in fcs))
        per: dict[str, list[np.ndarray]] = {m: [] for m in fcs}
        for i, tr in gz:
            ev = evaluate(fcs, [(f"flight {i}", tr)], InputCorruption(noise_std=sigma), stride=5, seed=i)
            scores = ev.families[f"flight {i}"]
            print(f"  {f'flight {i}':<22}" + "  ".join(f"{scores[m].summary['rmse']:10.3f}" for m in fcs))
            for m in fcs:
                per[m].append(scores[m].rmse)
        print(f"  {'all':<22}" + "  ".join(f"{np.concatenate(per[m]).mean():10.3f}" for m in fcs))


def stamp_offsets(p: np.ndarray, dt: float = 0.1) -> np.ndarray:
    """Per sample, its offset in time along the track from a cubic through its six neighbours (s), where the
    cubic's speed is over 1 m/s."""
    tt = np.array([-3, -2, -1, 1, 2, 3]) * dt
    out = []
    for k in range(3, len(p) - 3):
        c = np.polyfit(tt, p[[k - 3, k - 2, k - 1, k + 1, k + 2, k + 3]], 3)
        v = c[-2]
        s2 = float(v @ v)
        if s2 > 1.0:
            out.append(float((p[k] - c[-1]) @ v) / s2)
    return np.asarray(out)


if __name__ == "__main__":
    main()
