"""The learned models on tight level circles beyond their training flights: error and 95% coverage 1 s ahead.

Circles of 5 m radius at 0.5-3 g of centripetal acceleration (5-12 m/s), 2 s of history at 10 Hz with 5 cm
of noise, 200 histories each at random phases; prints, per load, the mean per-window RMSE of the 1 s
forecast and the share of histories whose truth 1 s ahead lies inside the forecast's 95% ellipsoid, for the
shipped default (with its training envelope's guard, ``hybridtraj.guard``, and without), the ensemble, ``cv``,
``ct`` and any checkpoints given. Among the simulated training flights
the agile circles and figure-eights peak at 3-15 m/s^2 (up to 1.5 g) and the racing lines at up to 40 m/s^2,
briefly, in single turns and brakes: a sustained turn of 2-3 g, more than a third of the circle in the
forecast's second, is beyond them, and there the network's variance head says too little: the guard widens
the ellipsoid there to cover the coordinated turn as well, keeping the mean.

``--envelope`` prints, first, the guard's statistics (the sustained acceleration and speed: the smallest sizes
of the front end's smoothed acceleration and velocity over the last second of a history) over the windows of
90 simulated flights of the shipped model's mix (seed 777, which trained nothing), of the recorded dev flights
(where they are present) and of the circles, at 0, 0.05 and 0.2 m of noise: where the guard's bounds come
from.

    python benchmarks/tight_turns.py [--model a.npz,b.npz] [--histories 200] [--envelope]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _args import description, existing_files, positive_int  # noqa: E402

from hybridtraj import Predictor  # noqa: E402
from hybridtraj.estimators import KalmanFrontEnd  # noqa: E402
from hybridtraj.guard import ACCELERATION_ENVELOPE, SPEED_ENVELOPE, sustained_acceleration, sustained_speed  # noqa: E402

LOADS = (0.5, 1.0, 1.5, 2.0, 3.0)
RADIUS = 5.0
NOISE = 0.05


def circle_figures(pred: Predictor, g_load: float, histories: int, seed: int = 0) -> tuple[float, float]:
    """Mean per-window RMSE (m) of the 1 s forecast and the 95% coverage 1 s ahead on circles of
    :data:`RADIUS` at ``g_load`` g, ``histories`` random phases (the same draws for every model)."""
    rng = np.random.default_rng(seed)
    w = np.sqrt(g_load * 9.81 / RADIUS)
    q = chi2.ppf(0.95, 3)
    t = 0.1 * np.arange(21)
    rmse, inside = [], []
    for _ in range(histories):
        phase = rng.uniform(0.0, 2.0 * np.pi)

        def truth(s: np.ndarray, phase: float = phase) -> np.ndarray:
            a = w * s + phase
            return np.stack([RADIUS * np.cos(a), RADIUS * np.sin(a), np.full_like(s, 10.0)], axis=-1)

        f = pred.predict(t, truth(t) + rng.normal(0.0, NOISE, (t.size, 3)))
        err = f.positions - truth(f.times)
        rmse.append(float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))))
        d = err[-1]
        inside.append(bool(d @ np.linalg.solve(f.position_cov[-1], d) <= q))
    return float(np.mean(rmse)), float(np.mean(inside))


def _circle_histories(g_load: float, histories: int, noise: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Times (B, 21) and noisy positions (B, 21, 3) of the circles at ``g_load`` g, at random phases."""
    rng = np.random.default_rng(seed)
    w = np.sqrt(g_load * 9.81 / RADIUS)
    t = 0.1 * np.arange(21)
    a = w * t[None] + rng.uniform(0.0, 2.0 * np.pi, (histories, 1))
    p = np.stack([RADIUS * np.cos(a), RADIUS * np.sin(a), np.full_like(a, 10.0)], axis=-1)
    return np.broadcast_to(t, a.shape).copy(), p + rng.normal(0.0, noise, p.shape)


def envelope(histories: int) -> None:
    """The guard's statistic over the shipped mix's simulated flights, the recorded flights and the circles."""
    from _dev import DEV_FLIGHTS

    from hybridtraj._paths import default_model_path
    from hybridtraj.evaluation import InputCorruption, flight_family, flight_windows, load_flight
    from hybridtraj.learned import load_checkpoint
    from hybridtraj.synth import simulate_flights

    fe = KalmanFrontEnd()
    kinds = tuple(load_checkpoint(str(default_model_path())).info["data"]["kinds"])  # the shipped model's mix
    sim = simulate_flights(90, duration=30.0, kinds=kinds, vehicle="pointmass", seed=777)
    sets = {"simulated mix": [sim.track(i) for i in range(len(sim))]}
    recorded = sorted(DEV_FLIGHTS.glob("*.csv")) if DEV_FLIGHTS.is_dir() else []
    if recorded:
        sets["recorded dev flights"] = [load_flight(f, family=flight_family(f)) for f in recorded]
    lo_a, hi_a = ACCELERATION_ENVELOPE
    lo_v, hi_v = SPEED_ENVELOPE
    print(f"sustained acceleration (m/s^2; the guard widens the covariance from {lo_a:g}, fully from {hi_a:g}) and")
    print(f"sustained speed (m/s; the guard falls back on ct from {lo_v:g}, fully from {hi_v:g})")
    head = "".join(f"{h:>7}" for h in ("p50", "p99", "p99.9", "max"))
    print(f"{'windows':<28}{'noise':>6}{'count':>7}   acceleration:{head}  above   speed:{head}  above")
    for noise in (0.0, 0.05, 0.2):
        rows: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        for name, tracks in sets.items():
            rows[name] = ([], [])
            for i, tr in enumerate(tracks):
                win, cw = flight_windows(tr, InputCorruption(noise_std=noise), seed=i, stride=5)
                if len(win):
                    rows[name][0].append(sustained_acceleration(fe, cw.hist_t, cw.hist_p))
                    rows[name][1].append(sustained_speed(fe, cw.hist_t, cw.hist_p))
        for g in LOADS[-3:]:
            ht, hp = _circle_histories(g, histories, noise)
            rows[f"circles at {g:g} g"] = ([sustained_acceleration(fe, ht, hp)], [sustained_speed(fe, ht, hp)])
        for name, (acc, speed) in rows.items():
            a, v = np.concatenate(acc), np.concatenate(speed)
            cells = ""
            for x, lo in ((a, lo_a), (v, lo_v)):
                cells += "".join(f"{q:>7.1f}" for q in (*np.percentile(x, [50, 99, 99.9]), x.max()))
                cells += f" {100 * np.mean(x > lo):6.2f}%" + " " * 9
            print(f"{name:<28}{noise:>6g}{a.size:>7}" + " " * 16 + cells.rstrip())
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=description(__doc__))
    ap.add_argument("--model", type=existing_files, default="", help="comma-separated checkpoints to compare as well")
    ap.add_argument("--histories", type=positive_int, default=200, help="histories per load (default 200)")
    ap.add_argument("--envelope", action="store_true", help="print the guard's statistic over flights first")
    args = ap.parse_args()
    if args.envelope:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            envelope(args.histories)
    models = {m: Predictor.load(m) for m in args.model}
    models.update(
        {
            "default": Predictor.load(),
            "default unguarded": Predictor.load(guard=False),
            "ensemble": Predictor.load(ensemble=True),
            "cv": Predictor("cv"),
            "ct": Predictor("ct"),
        }
    )
    w = max(len(m) for m in models) + 16
    print(
        f"circles of {RADIUS:g} m, 10 Hz, {NOISE * 100:g} cm noise: mean RMSE of the 1 s forecast / 95% coverage at 1 s"
    )
    print(f"{'load':<16}" + "".join(f"{m:>{w}}" for m in models))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for g in LOADS:
            speed = np.sqrt(g * 9.81 * RADIUS)
            cells = []
            for p in models.values():
                rmse, cover = circle_figures(p, g, args.histories)
                cells.append(f"{rmse:.3f} m / {100 * cover:5.1f}%")
            print(f"{g:g} g, {speed:4.1f} m/s".ljust(16) + "".join(f"{c:>{w}}" for c in cells))


if __name__ == "__main__":
    main()
