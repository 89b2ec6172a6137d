"""Simulated flights: references flown by the multirotor model, vectorised over flights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray, check_int, check_positive
from ..exceptions import ValidationError
from ..types import Track
from . import references
from .measurement import add_noise, add_outliers, drop_samples, jitter_times
from .vehicle import VehicleParams, fly, random_params

__all__ = ["KINDS", "SimulatedFlights", "simulate_flights"]

KINDS = ("circle", "infinity", "line", "tour", "hover")
_GENERATORS = {
    "circle": references.circles,
    "infinity": references.infinities,
    "line": references.lines,
    "tour": references.tours,
    "hover": references.hovers,
}


@dataclass(frozen=True)
class SimulatedFlights:
    """True states of F flights on a common time axis.

    ``times`` (S,) s; ``positions``, ``velocities``, ``accelerations`` (F, S, 3) in an ENU-like
    z-up frame; ``kinds`` (F,) the reference shape of each flight; ``params`` the vehicle parameters.
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    kinds: np.ndarray
    params: VehicleParams

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def track(
        self,
        index: int,
        *,
        noise_std: float = 0.0,
        outlier_fraction: float = 0.0,
        outlier_distance: float = 5.0,
        drop_fraction: float = 0.0,
        jitter: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> Track:
        """Flight ``index`` as a sensor would record it (seeded by ``rng``)."""
        rng = np.random.default_rng(index) if rng is None else rng
        t = self.times
        idx = drop_samples(t.shape[0], drop_fraction, rng) if drop_fraction > 0 else np.arange(t.shape[0])
        tt = t[idx]
        p = self.positions[index]
        if jitter > 0:
            tt = jitter_times(tt, jitter, rng)
            pos = np.column_stack([np.interp(tt, t, p[:, a]) for a in range(3)])
        else:
            pos = p[idx]
        if noise_std > 0:
            pos = add_noise(pos, noise_std, rng)
        if outlier_fraction > 0:
            pos = add_outliers(pos, outlier_fraction, outlier_distance, rng)
        return Track(tt, pos, frame="ENU", name=f"sim-{self.kinds[index]}-{index}")


def simulate_flights(
    n: int,
    *,
    duration: float = 60.0,
    rate: float = 100.0,
    kinds: tuple[str, ...] = KINDS,
    max_speed: float = 10.0,
    flown: bool = True,
    seed: int = 0,
) -> SimulatedFlights:
    """Simulate ``n`` flights, the kinds in equal shares (round-robin), reproducibly from ``seed``.

    Parameters
    ----------
    n : int
        Number of flights.
    duration : float
        Length of each flight (s).
    rate : float
        Sample rate of the truth (Hz); also the integration rate.
    kinds : tuple of str
        Reference shapes, from ``KINDS``.
    max_speed : float
        Cruise-speed bound of lines and tours (m/s).
    flown : bool
        True: the multirotor model flies the references (lag, overshoot, saturation). False: the ideal
        curves themselves, as the VECTOR paper's synthetic shapes (the vehicle parameters are still
        drawn, so both variants of one seed share the same references).
    seed : int
        Seed of every random draw.
    """
    check_int("n", n, 1)
    check_positive("duration", duration)
    check_positive("rate", rate)
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise ValidationError(f"kinds must be a non-empty tuple from {KINDS}; got {kinds!r}")
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration * rate)) + 1) / rate
    which = np.array([kinds[i % len(kinds)] for i in range(n)])
    P = np.empty((n, t.shape[0], 3))
    V = np.empty_like(P)
    A = np.empty_like(P)
    prm = random_params(rng, n)
    for kind in kinds:
        sel = np.flatnonzero(which == kind)
        if sel.size == 0:
            continue
        gen = _GENERATORS[kind]
        ref = gen(t, rng, sel.size, max_speed) if kind in ("line", "tour") else gen(t, rng, sel.size)
        sub = VehicleParams(*(getattr(prm, f)[sel] for f in VehicleParams.__dataclass_fields__))
        if flown:
            P[sel], V[sel], A[sel] = fly(t, ref, sub)
        else:
            P[sel], V[sel], A[sel] = ref
    return SimulatedFlights(t, P, V, A, which, prm)
