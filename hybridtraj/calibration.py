"""Calibration of the classical forecasters' uncertainty on simulated flights.

The variance of a cv / ca / ct forecast is a weighted sum of physically motivated parts
(:class:`~hybridtraj.baselines.kinematic.VarianceParts`), and so is a polynomial fit's
(:mod:`~hybridtraj.baselines.polynomial`). :func:`fit_weights` chooses the weights in two steps, on
simulated flights only:

1. maximum Gaussian likelihood of the forecast errors over all horizon steps and several noise levels
   (the relative size of the parts);
2. one common factor, so that the 95% ellipsoid 1 s ahead holds 95% of the truths at 0.05 m input
   noise (mean over the simulated kinds, as the protocol averages families).

``python -m hybridtraj.calibration`` refits the weights on the flights the shipped defaults were fitted on,
behind today's front end, and prints them: the cv and ca ones differ from the shipped ones, which were fitted
behind an earlier front end and are kept (see :data:`~hybridtraj.baselines.kinematic.DEFAULT_WEIGHTS`); the
ct and polynomial ones are the shipped ones.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence

import numpy as np
from scipy.optimize import minimize

from ._validation import check_choice, check_int, check_positive, describe
from .baselines.kinematic import KinematicForecaster, VarianceParts
from .baselines.polynomial import PolynomialForecaster
from .evaluation import InputCorruption, corrupt_windows, make_windows, resample
from .exceptions import ValidationError
from .metrics import CHI2_3DOF_95
from .types import Track

__all__ = ["fit_weights", "main", "calibration_flights", "MIX_KINDS", "TRUTH_JITTER"]

#: The simulated kinds the ct and polynomial weights are fitted on: the shipped learned model's training mix
#: (``sweep`` twice). The cv and ca weights were fitted on the first release's five kinds
#: (``circle, infinity, line, tour, hover``), without truth jitter.
MIX_KINDS = ("circle", "infinity", "line", "tour", "hover", "sweep", "agile", "dash", "sweep", "cruise")

#: The largest truth jitter (m) of the calibration flights: the training windows' (``max_truth_jitter`` of
#: :func:`hybridtraj.learned.dataset.make_dataset`), as the recorded "noise-free" tracks carry a few centimetres
#: of motion of their own, which the forecast errors against them hold.
TRUTH_JITTER = 0.04

_JITTER_STREAM = 0xCA1  #: the truth jitter's own generator: np.random.default_rng([seed, _JITTER_STREAM])


def calibration_flights(
    n: int = 60, seed: int = 123, kinds: Sequence[str] = MIX_KINDS, truth_jitter: float = TRUTH_JITTER
) -> list[tuple[str, Track]]:
    """``n`` simulated flights (the point mass, ``seed``) of ``kinds`` as (kind, Track) pairs on the protocol's
    0.1 s grid, each with the training windows' smooth truth jitter (an AR(1) along the grid, its standard
    deviation drawn per flight uniformly from 0 to ``truth_jitter`` m): what the ct and polynomial weights are
    fitted on."""
    from .learned.dataset import _smooth_jitter  # the training windows' own model (no torch)
    from .synth import simulate_flights

    check_int("n", n, 1)
    check_positive("truth_jitter", truth_jitter, allow_zero=True)
    if isinstance(kinds, (str, bytes)) or not isinstance(kinds, Iterable):
        raise TypeError(f"kinds must be a sequence of simulated kinds, e.g. ('circle', 'line'); got {describe(kinds)}")
    sim = simulate_flights(n, seed=seed, vehicle="pointmass", kinds=tuple(kinds))
    rng = np.random.default_rng([check_int("seed", seed, 0), _JITTER_STREAM])
    out = []
    for i in range(len(sim)):
        gt, gp = resample(sim.track(i))
        jitter = _smooth_jitter((1,) + gp.shape, rng.uniform(0.0, truth_jitter, 1), rng)[0]
        out.append((str(sim.kinds[i]), Track(gt, gp + jitter)))
    return out


def _collect(
    fc: KinematicForecaster | PolynomialForecaster, flights: Sequence[tuple[str, Track]], noise_std: float, seed: int
) -> list[tuple[str, np.ndarray, VarianceParts]]:
    out = []
    for i, (kind, tr) in enumerate(flights):
        gt, gp = resample(tr)
        w = corrupt_windows(make_windows(gt, gp), InputCorruption(noise_std=noise_std), np.random.default_rng(seed + i))
        pos, _, parts = fc.forecast_parts(w.hist_t, w.hist_p, w.fut_t)
        out.append((kind, pos - w.fut_p, parts))
    return out


def _coverage(data: list[tuple[str, np.ndarray, VarianceParts]], weights: tuple[float, float, float, float]) -> float:
    per: dict[str, list[np.ndarray]] = {}
    for kind, e, parts in data:
        if not len(e):  # a flight too short for a window: no vote (a kind of only such flights made the mean NaN)
            continue
        m, _ = parts.mahalanobis(e, weights)
        per.setdefault(kind, []).append(m[:, -1] <= CHI2_3DOF_95)
    return float(np.mean([np.mean(np.concatenate(v)) for v in per.values()]))


def fit_weights(
    kind: str,
    flights: Sequence[tuple[str, Track]],
    noise_levels: Sequence[float] = (0.0, 0.05, 0.1, 0.2),
    target: float = 0.95,
    seed: int = 0,
    degree: int = 2,
) -> tuple[float, float, float, float]:
    """Fit the variance weights of a ``kind`` ("cv", "ca", "ct", or "poly": a polynomial of ``degree``, which only
    "poly" reads) forecaster on (kind, Track) flights, scaled so that the 95% ellipsoid 1 s ahead holds the truth
    in at least a share ``target`` (in (0, 1)) of windows at 0.05 m of noise (the mean over the flights' kinds of
    each kind's share, as the protocol averages families); a warning says when no scale within e^-3 to e^3 of the
    likelihood fit reaches it."""
    kind = check_choice("kind", kind, ("cv", "ca", "ct", "poly"))
    if isinstance(target, bool) or not isinstance(target, (int, float, np.integer, np.floating)):
        raise TypeError(f"target must be a coverage share, a real number in (0, 1); got {type(target).__name__}")
    if not 0.0 < float(target) < 1.0:
        raise ValidationError(f"target must be a coverage share in (0, 1); got {target!r}")
    for arg, value in (("flights", flights), ("noise_levels", noise_levels)):
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            what = "(kind, Track) pairs" if arg == "flights" else "noise levels (m), e.g. (0.0, 0.05)"
            raise TypeError(f"{arg} must be a sequence of {what}; got {describe(value)}")
    flights = list(flights)  # read more than once below: a generator would be spent after the first noise level
    noise_levels = [check_positive(f"noise_levels[{i}]", s, allow_zero=True) for i, s in enumerate(noise_levels)]
    check_int("seed", seed, 0)  # numpy's own refusal of -1 or 0.5 did not say which argument
    for i, item in enumerate(flights):
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], Track)):
            raise TypeError(f"flights[{i}] must be a (kind, Track) pair; got {type(item).__name__}")
    if not flights or not noise_levels:
        raise ValidationError(
            f"fit_weights needs flights and noise levels; got {len(flights)} flights and {len(noise_levels)} levels"
        )
    ones = (1.0, 1.0, 1.0, 1.0)
    fc = PolynomialForecaster(degree, weights=ones) if kind == "poly" else KinematicForecaster(kind, weights=ones)
    data = [d for s in noise_levels for d in _collect(fc, flights, s, seed) if len(d[1])]
    if not data:
        raise ValidationError(
            "fit_weights needs flights long enough for one window (31 samples on the 0.1 s grid); none of the "
            f"{len(flights)} is"
        )
    E = np.concatenate([d[1] for d in data])
    allparts = VarianceParts(
        *(np.concatenate([getattr(d[2], f) for d in data]) for f in VarianceParts.__dataclass_fields__)
    )
    active = [0, 1] if kind == "ca" else [0, 1, 2, 3]

    def weights_of(z: np.ndarray) -> np.ndarray:
        w = np.zeros(4)
        w[active] = np.exp(z)
        return w

    def nll(z: np.ndarray) -> float:
        m, logdet = allparts.mahalanobis(E, tuple(weights_of(z)))  # type: ignore[arg-type]
        return float(np.mean(0.5 * (m + logdet)))

    res = minimize(
        nll, np.zeros(len(active)), method="Nelder-Mead", options={"maxiter": 4000, "xatol": 1e-4, "fatol": 1e-9}
    )
    w = weights_of(res.x)
    at05 = _collect(fc, flights, 0.05, seed)
    lo, hi = -3.0, 3.0  # bisection on log of the common factor: coverage rises with it
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _coverage(at05, tuple(w * np.exp(mid))) < target:  # type: ignore[arg-type]
            lo = mid
        else:
            hi = mid
    if min(0.5 * (lo + hi) + 3.0, 3.0 - 0.5 * (lo + hi)) < 1e-6:
        warnings.warn(
            f"fit_weights: no scale within e^-3 to e^3 of the likelihood fit gives {target:.0%} coverage; "
            f"the scale stops at e^{0.5 * (lo + hi):+.0f}",
            stacklevel=2,
        )
    w = w * np.exp(hi)  # the bisection's upper end: the coverage there is at least target (its middle need not be)
    return tuple(float(x) for x in w)  # type: ignore[return-value]


def main(argv: Sequence[str] | None = None) -> None:
    """Refit the weights and print them: cv and ca on the 60 simulated flights (seed 123) of the first release's
    five kinds they were fitted on, behind today's front end (not the shipped ones: see the module's docstring);
    ct and the polynomials of degrees 1-4 on :func:`calibration_flights` (the shipped ones). It takes no options
    (``--help`` says so; anything else is refused before the refit)."""
    import argparse

    argparse.ArgumentParser(
        prog="python -m hybridtraj.calibration",
        description="Refit the cv and ca variance weights on the 60 simulated flights (seed 123) they were fitted on, "
        "behind today's front end, and the ct and polynomial ones (degrees 1-4) on 60 flights of the shipped learned "
        "model's training mix with its truth jitter (seed 123), and print them.",
    ).parse_args(argv)
    from .synth import simulate_flights

    sim = simulate_flights(60, seed=123, vehicle="pointmass")  # the flights the cv and ca weights were fitted on
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(len(sim))]
    for kind in ("cv", "ca"):
        w = fit_weights(kind, flights)
        print(f'"{kind}": ({w[0]:.3f}, {w[1]:.3f}, {w[2]:.3f}, {w[3]:.3f}),')
    flights = calibration_flights()
    w = fit_weights("ct", flights)
    print(f'"ct": ({w[0]:.3f}, {w[1]:.3f}, {w[2]:.3f}, {w[3]:.3f}),')
    for degree in (1, 2, 3, 4):
        w = fit_weights("poly", flights, degree=degree)
        print(f"{degree}: ({w[0]:.4g}, {w[1]:.4g}, {w[2]:.4g}, {w[3]:.4g}),")


if __name__ == "__main__":  # pragma: no cover
    main()
