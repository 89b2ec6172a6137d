"""Simulated flights: references flown by a vehicle model, vectorised over flights.

Two vehicles fly the references: the quadrotor of :mod:`hybridtraj.physics` (rigid body with attitude,
rate loop, rotor drag, flown by a PX4-like cascaded controller; the default) and the earlier point mass
of :mod:`hybridtraj.synth.vehicle` (a thrust vector with a first-order lag), kept because the shipped
model was trained on it and so that its training can be reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validation import FloatArray, check_choice, check_int, check_positive, check_rng, check_share, describe
from ..exceptions import ValidationError
from ..types import Track
from . import references
from .measurement import add_noise, add_outliers, drop_samples, jitter_times
from .vehicle import VehicleParams, fly, racer_params, random_params

if TYPE_CHECKING:
    from ..physics.params import QuadrotorParams

__all__ = ["KINDS", "ALL_KINDS", "VEHICLES", "SimulatedFlights", "simulate_flights"]

KINDS = ("circle", "infinity", "line", "tour", "hover")  #: the default mix (the VECTOR paper's shapes and more)
#: every reference shape there is
ALL_KINDS = (*KINDS, "sweep", "race", "stick", "agile", "dash", "cruise", "tight", "turn")
VEHICLES = ("quadrotor", "pointmass")
_CHUNK = 512  #: quadrotor flights integrated together
_GENERATORS = {
    "circle": references.circles,
    "infinity": references.infinities,
    "line": references.lines,
    "tour": references.tours,
    "hover": references.hovers,
    "sweep": references.sweeps,
    "race": references.races,
    "stick": references.sticks,
    "agile": references.agiles,
    "dash": references.dashes,
    "cruise": references.cruises,
    "tight": references.tights,
    "turn": references.turns,
}
#: Kinds the point mass flies with a racer's envelope (:func:`~hybridtraj.synth.vehicle.racer_params`, drawn
#: for their flights right after their references; the kinds before them in the mix draw as they did).
_RACER_KINDS = frozenset({"tight", "turn"})


@dataclass(frozen=True)
class SimulatedFlights:
    """True states of F flights on a common time axis.

    ``times`` (S,) s; ``positions``, ``velocities``, ``accelerations`` (F, S, 3) in an ENU-like
    z-up frame; ``kinds`` (F,) the reference shape of each flight; ``params`` the vehicle parameters
    (:class:`~hybridtraj.synth.vehicle.VehicleParams` for the point mass,
    :class:`~hybridtraj.physics.QuadrotorParams` for the quadrotor); ``vehicle`` which one flew.
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    kinds: np.ndarray
    params: VehicleParams | QuadrotorParams
    vehicle: str = "pointmass"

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
        """Flight ``index`` as a sensor would record it (seeded by ``rng``; by default by ``index``)."""
        index = check_int("index", index, 0)
        if index >= len(self):
            raise ValidationError(f"index must name one of the {len(self)} flights (0 to {len(self) - 1}); got {index}")
        for name, v in (("noise_std", noise_std), ("outlier_distance", outlier_distance), ("jitter", jitter)):
            check_positive(name, v, allow_zero=True)
        check_share("outlier_fraction", outlier_fraction)
        check_share("drop_fraction", drop_fraction)
        rng = np.random.default_rng(index) if rng is None else check_rng(rng)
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


#: The least ``max_speed`` (m/s): lines and tours draw their speeds from 0.3 m/s up to it.
MIN_MAX_SPEED = 0.3


def simulate_flights(
    n: int,
    *,
    duration: float = 60.0,
    rate: float = 100.0,
    kinds: tuple[str, ...] = KINDS,
    max_speed: float = 10.0,
    flown: bool = True,
    vehicle: str = "quadrotor",
    seed: int = 0,
    every: int = 1,
) -> SimulatedFlights:
    """Simulate ``n`` flights, the kinds in equal shares (round-robin), reproducibly from ``seed``.

    A kind listed k times gets k shares: ``("circle", "agile", "agile")`` flies twice as many agile
    shapes as circles (each kind's references are still drawn once, for all of its flights).

    Parameters
    ----------
    n : int
        Number of flights.
    duration : float
        Length of each flight (s).
    rate : float
        Sample rate of the truth (Hz); also the integration rate.
    kinds : tuple of str
        Reference shapes, from ``ALL_KINDS``, repeats weighting the mix.
    max_speed : float
        Cruise-speed bound of lines and tours (m/s); the other kinds have their own (``cruise``: 3-20 m/s).
    flown : bool
        True: the vehicle flies the references (lag, overshoot, saturation). False: the ideal curves
        themselves, as the VECTOR paper's synthetic shapes (the vehicle parameters are still drawn, so
        both variants of one seed share the same references).
    vehicle : {"quadrotor", "pointmass"}
        Which model flies (see module docstring). The point mass's parameters are drawn first, by both
        vehicles, the quadrotor's after the references, so one seed gives the same references to both. The
        ``tight`` and ``turn`` kinds' flights get a racer's point-mass parameters instead, drawn right after their
        references (the quadrotor's own parameters span what it flies).
    seed : int
        Seed of every random draw.
    every : int
        Keep every ``every``-th sample of the truth (``every=10`` at 100 Hz: a 0.1 s grid). The vehicle
        still integrates at ``rate`` and the draws do not change: the result equals slicing the full one,
        ``[:, ::every]``. The flown point mass needs a fraction of the memory (it flies each kind as soon
        as its references are drawn, so only one kind's full-rate states are held at a time); the quadrotor
        and the ideal curves are simulated at the full rate and sliced at the end (a smaller result, the
        same peak).
    """
    check_int("n", n, 1)
    check_int("every", every, 1)
    check_positive("duration", duration)
    check_positive("rate", rate)
    if not check_positive("max_speed", max_speed) >= MIN_MAX_SPEED:
        raise ValidationError(
            f"max_speed must be at least {MIN_MAX_SPEED} m/s (the slowest line speed drawn); got {max_speed!r}"
        )
    bad = [k for k in kinds if k not in ALL_KINDS]
    if bad or not kinds:
        raise ValidationError(f"kinds must be a non-empty tuple from {ALL_KINDS}; got {kinds!r}")
    check_choice("vehicle", vehicle, VEHICLES)
    check_int("seed", seed, 0)  # None would not be reproducible
    if not isinstance(flown, (bool, np.bool_)):
        raise ValidationError(f"flown must be True or False; got {describe(flown)}")
    if duration * rate < 1.0:
        raise ValidationError(
            f"duration must span at least one sample step (1 / rate = {1.0 / rate:g} s); got {duration!r} s"
        )
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration * rate)) + 1) / rate
    which = np.array([kinds[i % len(kinds)] for i in range(n)])
    lean = flown and vehicle == "pointmass"  # the states are stored at the output rate as each kind flies
    out_t = t[::every]
    P = np.empty((n, (out_t if lean else t).shape[0], 3))
    V = np.empty_like(P)
    A = np.empty_like(P)
    prm = random_params(rng, n)
    refs = {}
    for kind in dict.fromkeys(kinds):  # each kind once, in order of first appearance
        sel = np.flatnonzero(which == kind)
        if sel.size == 0:
            continue
        gen: Any = _GENERATORS[kind]  # line and tour also take the speed limit
        ref = gen(t, rng, sel.size, max_speed) if kind in ("line", "tour") else gen(t, rng, sel.size)
        if kind in _RACER_KINDS:  # the point mass's envelope for these flights (drawn by both vehicles alike)
            racer = racer_params(rng, sel.size)
            for f in VehicleParams.__dataclass_fields__:
                getattr(prm, f)[sel] = getattr(racer, f)
        if lean:  # the point mass draws nothing: flying now leaves the later kinds' draws as they were
            sub = VehicleParams(*(getattr(prm, f)[sel] for f in VehicleParams.__dataclass_fields__))
            P[sel], V[sel], A[sel] = (x[:, ::every] for x in fly(t, ref, sub))
        else:
            refs[kind] = (sel, ref)
    if vehicle == "quadrotor":
        from ..physics.control import random_gains
        from ..physics.params import random_params as quad_params
        from ..physics.simulator import fly as fly_quadrotor

        qprm = quad_params(rng, n)
        gains = random_gains(rng, qprm)
    for sel, ref in refs.values():  # the ideal curves, or the references the quadrotor flies below
        P[sel], V[sel], A[sel] = ref
    del refs
    if flown and vehicle == "quadrotor":
        for lo in range(0, n, _CHUNK):  # chunks keep the working set in cache
            part = slice(lo, lo + _CHUNK)
            sub_g = type(gains)(*(getattr(gains, f)[part] for f in gains.__dataclass_fields__))
            res = fly_quadrotor(t, (P[part], V[part], A[part]), qprm.select(part), sub_g)
            P[part], V[part], A[part] = res.positions, res.velocities, res.accelerations
    if every > 1 and not lean:
        P, V, A = (np.ascontiguousarray(x[:, ::every]) for x in (P, V, A))
    if vehicle == "quadrotor":
        return SimulatedFlights(out_t, P, V, A, which, qprm, "quadrotor")
    return SimulatedFlights(out_t, P, V, A, which, prm, "pointmass")
