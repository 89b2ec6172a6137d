"""Fit the ``quadrotor`` forecaster's manoeuvre process and covariance scale on simulated flights.

    python -m hybridtraj.physics.tune [--flights 20] [--seed 7]

Simulated quadrotor flights (the project's own, never the recorded dev flights; their "true" tracks
given a few cm of smooth jitter and a tenth of them a quantised height, as recorded reference tracks
have) are cut into windows with the evaluation protocol (2 s of history at 0.1 s, 1 s ahead) and
corrupted with noise 0, 0.05 and 0.2 m. For every (standard deviation, time constant) of the manoeuvre
process and model mismatch on a small grid, the mean RMSE over the three noise levels is printed (a
deviation of 0 stands for the adaptive one, from each history's jerk density); the best is the default
(:data:`hybridtraj.physics.forecaster.DEFAULT_MANOEUVRE_TIME`). Then the covariance scale that puts 95%
of the simulated truths inside the 95% ellipsoid 1 s ahead at 0.05 m noise is printed
(:data:`~hybridtraj.physics.forecaster.DEFAULT_COVARIANCE_SCALE`).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from scipy.stats import chi2

from ..baselines import KinematicForecaster
from ..evaluation import InputCorruption, evaluate, flight_windows
from ..metrics import nees
from ..synth import simulate_flights
from ..types import Track
from .forecaster import QuadrotorForecaster

QUANTISED_SHARE = 0.1  #: flights whose height is quantised, as in the learned model's training windows


def _flights(n: int, seed: int, jitter: float = 0.04) -> list[tuple[str, Track]]:
    """Simulated quadrotor flights whose "true" tracks carry up to ``jitter`` m of smooth high-frequency
    motion, as recorded reference tracks do (GNSS, motion capture, autopilot estimates), and for a tenth
    of them a quantised height (2-10 cm steps): the learned model's training windows get the same."""
    sim = simulate_flights(n, duration=30.0, rate=100.0, seed=seed, vehicle="quadrotor")
    rng = np.random.default_rng(seed + 1)
    out = []
    for i in range(len(sim)):
        e = rng.normal(size=sim.positions[i].shape)
        ar = np.empty_like(e)
        ar[0] = e[0]
        rho = 0.95  # per 0.01 s: a correlation time of about 0.2 s
        for k in range(1, len(e)):
            ar[k] = rho * ar[k - 1] + np.sqrt(1 - rho * rho) * e[k]
        p = sim.positions[i] + rng.uniform(0.0, jitter) * ar
        if rng.random() < QUANTISED_SHARE:  # barometers and RTK-GNSS logs quantise height
            step = rng.uniform(0.02, 0.1)
            p[:, 2] = np.round(p[:, 2] / step) * step
        out.append((str(sim.kinds[i]), Track(sim.times, p, frame="ENU", name=f"sim-{i}")))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--stride", type=int, default=15)
    ap.add_argument("--stds", type=float, nargs="+", default=[0.0], help="fixed deviations (m/s^2); 0: adaptive")
    ap.add_argument("--times", type=float, nargs="+", default=[0.3, 0.45, 0.6])
    ap.add_argument("--mismatches", type=float, nargs="+", default=[0.02, 0.04])
    args = ap.parse_args(argv)
    flights = _flights(args.flights, args.seed)
    cv = KinematicForecaster("cv")
    ref = [
        evaluate({"cv": cv}, flights, InputCorruption(noise_std=x), stride=args.stride).score("cv")
        for x in (0.0, 0.05, 0.2)
    ]
    print("cv (reference)          : RMSE " + " / ".join(f"{x:.3f}" for x in ref) + f"  mean {np.mean(ref):.3f}")
    best: tuple[float, float, float, float] | None = None
    for s, T, mm in itertools.product(args.stds, args.times, args.mismatches):
        fc = QuadrotorForecaster(manoeuvre_std=s or None, manoeuvre_time=T, model_mismatch=mm)
        scores = [
            evaluate({"q": fc}, flights, InputCorruption(noise_std=sigma), stride=args.stride).score("q")
            for sigma in (0.0, 0.05, 0.2)
        ]
        mean = float(np.mean(scores))
        print(
            f"std {s:4.2f} m/s^2  time {T:4.2f} s  mismatch {mm:.2f} m: RMSE "
            + " / ".join(f"{x:.3f}" for x in scores)
            + f"  mean {mean:.3f}",
            flush=True,
        )
        if best is None or mean < best[0]:
            best = (mean, s, T, mm)
    if best is None:
        raise SystemExit("nothing to tune: give at least one value of each grid")
    _, s, T, mm = best
    print(f"best: std {s:g} m/s^2, time {T:g} s, mismatch {mm:g} m")
    fc = QuadrotorForecaster(manoeuvre_std=s or None, manoeuvre_time=T, model_mismatch=mm, covariance_scale=1.0)
    m: list[np.ndarray] = []
    for i, (_, track) in enumerate(flights):
        clean, noisy = flight_windows(track, InputCorruption(noise_std=0.05), seed=i, stride=args.stride)
        if len(noisy) == 0:
            continue
        f = fc.predict(noisy.hist_t, noisy.hist_p, noisy.fut_t)
        assert f.position_cov is not None  # the quadrotor forecaster always gives one
        m.append(nees(f.positions[:, -1], clean.fut_p[:, -1], f.position_cov[:, -1]))
    scale = float(np.quantile(np.concatenate(m), 0.95) / chi2.ppf(0.95, 3))
    print(f"covariance scale for 95% coverage at 0.05 m: {scale:.3f}")


if __name__ == "__main__":
    main()
