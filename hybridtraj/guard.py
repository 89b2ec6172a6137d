"""The training envelope's guard: where a history lies beyond the motion the network was trained on, the
forecast leans on the coordinated turn.

A network is only as good as its training flights allow, and its variance head cannot know what it never
saw. Two ways out of the shipped model's envelope are measured:

- **sustained hard turns**: its training flights never turn hard for long (README, "Known limitations"). On a
  5 m circle at 2 or 3 g its 95% ellipsoid 1 s ahead held the truth in 81% and 0.5% of histories
  (``benchmarks/tight_turns.py``), with an error near the physics' (1.20 m at 2 g against the coordinated
  turn's 1.44 m, 2.61 m at 3 g against 2.14 m);
- **speed**: its fastest steady flight is the cruise legs, at 3-20 m/s. At 40 and 60 m/s it falls behind on
  a straight line (0.49 and 1.62 m of error 1 s ahead, where ``cv`` gives 0.23 m) and on 1 g arcs (2.58 and
  3.33 m, ``ct`` 0.43 and 0.38 m; ``benchmarks/fast_flight.py``).

The guard measures a history's **sustained acceleration** and **sustained speed**, the smallest sizes of the
front end's smoothed acceleration and velocity over the last second (11 points of the 0.1 s grid): a
sustained turn or a steady fast flight keeps them high, a single jolt or a glitch of a logged track does not.
Each gives a weight rising linearly from 0 to 1 between the bounds of its envelope
(:data:`ACCELERATION_ENVELOPE`, :data:`SPEED_ENVELOPE`), and the forecast (p1, C1) is mixed with the
coordinated turn's (``KinematicForecaster("ct")``, which flies a turn as a turn and a line as a line),
(p_ct, C_ct), d = p_ct - p1: the turn's share of the covariance is the larger weight, g, and its share of the
mean the speed's, g_v,

    p = p1 + g_v d,      C = (1 - g) C1 + g C_ct + ((1 - g) g_v^2 + g (1 - g_v)^2) d d^T,

the second moment about p of the mixture with weights (1 - g, g). Beyond the acceleration envelope alone
(g_v = 0) the mean stays the network's and C = (1 - g) C1 + g (C_ct + d d^T), as
``BlendedForecaster(anchor=True)`` mixes: the network's mean is as good as the turn's there, only its
ellipsoid is not. Beyond the speed envelope the turn carries the forecast: the network extrapolates its
inputs past anything it was trained on.

The bounds come from the shipped recipe's training windows (the 184,000 windows of its first 2,000 flights,
seed 0, noise and stamp errors as in training; :func:`envelope_statistics`, which training now records): their
sustained acceleration has a 99.9th percentile of 11.5 m/s^2 (11.0 on the noise-free ones) and a 99.99th of
15.4, so beyond 12 m/s^2 lie a few windows in ten thousand, too few to teach the variance head (unguarded, 5 m
circles at 2 g get 81% coverage); their sustained speed stays below 19.4 m/s on the noise-free windows (the
cruise legs, at 3-20 m/s; 99.9th percentile 17.5), so 24 m/s is a quarter beyond the fastest. ``python
benchmarks/tight_turns.py --envelope`` prints both statistics over 90 simulated flights of the mix (seed 777,
which trained nothing), the recorded dev flights and the circles: on the recorded flights (4,028 windows at each
of 0, 0.05 and 0.2 m of noise) the acceleration's 99.9th percentile is 9.2-10.2 m/s^2 and it passes 12 m/s^2 in
one window at 0.05 m and one at 0.2 m (at most 14.1), and the speed stays below 11.3 m/s, so the guard leaves the
README's figures there unchanged; on 5 m circles at 2 g the acceleration is 16-19 m/s^2 behind 5 cm of noise,
at 3 g 24-28.

Those bounds are the shipped models' (trained before their windows' statistics were recorded). A model
trained since carries the statistics in its checkpoint, and ``Predictor.load(path)`` guards it by bounds drawn
from them by the same rules (:func:`envelope_bounds`): a model trained on harder turns or faster flight keeps
its own forecast where it was trained, one trained on gentler flight is guarded sooner.
"""

from __future__ import annotations

import numpy as np

from ._validation import FloatArray, check_name, check_positive, describe
from .baselines.kinematic import KinematicForecaster
from .blend import _member
from .estimators import KalmanFrontEnd
from .estimators.sharing import shared_passes
from .exceptions import ValidationError
from .forecaster import Forecaster, Wrapper, pass_frame, reset_forecasters
from .types import Forecast

__all__ = [
    "ACCELERATION_ENVELOPE",
    "ENVELOPE_STEPS",
    "SPEED_ENVELOPE",
    "EnvelopeGuard",
    "envelope_bounds",
    "envelope_statistics",
    "guard_weight",
    "sustained_acceleration",
    "sustained_speed",
]

#: Sustained accelerations (m/s^2) between which the coordinated turn's share of the covariance rises from 0
#: to 1: from just above the 99.9th percentile of the shipped recipe's training windows (11.5 m/s^2; see the
#: module docstring) to 1.5 times that bound (a level turn at 1.8 g).
ACCELERATION_ENVELOPE = (12.0, 18.0)
#: Sustained speeds (m/s) between which the forecast falls back on the coordinated turn, mean and covariance:
#: from a quarter above the fastest noise-free training window of the shipped recipe (19.3 m/s, its cruise
#: legs) to 1.5 times that bound.
SPEED_ENVELOPE = (24.0, 36.0)
#: Points of the 0.1 s grid, the last second of the history, over which the sustained acceleration and speed
#: are the smallest sizes of the smoothed acceleration and velocity.
ENVELOPE_STEPS = 11
#: The grid's spacing (s): the learned features' (``hybridtraj.learned.features.STEP``).
_STEP = 0.1


def _last_second(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray) -> FloatArray:
    """``frontend``'s smoothed states (B, 11, 3, n) on the 0.1 s grid of each history's last second."""
    grid = times[:, -1:] - _STEP * np.arange(ENVELOPE_STEPS - 1, -1, -1)[None, :]
    return frontend.smooth_at(times, positions, grid)[0]


def _smallest(mean: FloatArray, i: int) -> FloatArray:
    """The smallest size over the grid points of state ``i`` (1: velocity, 2: acceleration) of smoothed states
    mean (B, M, 3, n), (B,)."""
    return np.linalg.norm(mean[..., i], axis=-1).min(axis=1)


def sustained_acceleration(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray) -> FloatArray:
    """The sustained acceleration (m/s^2) of B histories, times (B, N) and positions (B, N, 3): the smallest
    size of ``frontend``'s smoothed acceleration on the 0.1 s grid of the last second, (B,) (see the module
    docstring). A front end without an acceleration state (``model="cv"``) gives 0."""
    mean = _last_second(frontend, times, positions)
    if mean.shape[-1] < 3:
        return np.zeros(times.shape[0])
    return _smallest(mean, 2)


def sustained_speed(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray) -> FloatArray:
    """The sustained speed (m/s) of B histories: the smallest size of ``frontend``'s smoothed velocity on the
    0.1 s grid of the last second, (B,)."""
    return _smallest(_last_second(frontend, times, positions), 1)


def guard_weight(s: FloatArray, envelope: tuple[float, float] = ACCELERATION_ENVELOPE) -> FloatArray:
    """The coordinated turn's weight for sustained values ``s``: 0 up to ``envelope[0]``, rising linearly to 1 at
    ``envelope[1]``, 1 beyond."""
    low, high = envelope
    return np.clip((np.asarray(s, dtype=np.float64) - low) / (high - low), 0.0, 1.0)


def envelope_bounds(info: object) -> tuple[tuple[float, float], tuple[float, float]]:
    """The guard's (acceleration, speed) bounds for a model whose ``info`` (its checkpoint's, its record's)
    holds the statistics of its own training windows (``info["data"]["envelope"]``,
    :func:`envelope_statistics`; every model trained from 2026-12-25 on), by the rules that gave the package's
    bounds from the shipped recipe's windows: the acceleration's from the first whole m/s^2 above the 99.9th
    percentile of the windows' sustained acceleration (11.5 -> 12) to 1.5 times that, the speed's from 1.25
    times the fastest noise-free window's sustained speed, to the whole m/s (19.3 -> 24; the fastest window
    of all where none is noise-free), to 1.5 times that. So a model trained on faster flight or harder turns
    keeps its own mean and ellipsoid where it was trained, and one trained on gentler flight is guarded
    sooner. A bound whose statistic the info lacks (a model trained before that day, the shipped ones among
    them; a velocity-only model's acceleration) is the package's (:data:`ACCELERATION_ENVELOPE`,
    :data:`SPEED_ENVELOPE`).

    Raises
    ------
    ValidationError
        A statistic is there but not a positive finite number (named by its path in ``info``).
    """
    data = info.get("data") if isinstance(info, dict) else None
    env = data.get("envelope") if isinstance(data, dict) else None
    env = env if isinstance(env, dict) else {}
    acc, speed = ACCELERATION_ENVELOPE, SPEED_ENVELOPE
    stat = _statistic(env, "acceleration", "p99.9")
    if stat is not None:
        low = float(np.floor(stat) + 1.0)
        acc = (low, 1.5 * low)
    fastest = _statistic(env, "speed_noise_free", "max")
    if fastest is None:
        fastest = _statistic(env, "speed", "max")
    if fastest is not None:
        low = max(1.0, float(np.round(1.25 * fastest)))
        speed = (low, 1.5 * low)
    return acc, speed


def _statistic(env: dict, name: str, key: str) -> float | None:
    """``env[name][key]`` as a positive finite float, None where absent, or an error naming its path."""
    part = env.get(name)
    if part is None:
        return None
    value = part.get(key) if isinstance(part, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ValidationError(
            f'info["data"]["envelope"]["{name}"]["{key}"] must be a positive finite number (the training '
            f"windows' sustained {name.split('_')[0]}); got {describe(value)}"
        )
    return float(value)


def check_envelope(name: str, envelope: object) -> tuple[float, float]:
    """``envelope`` as a (low, high) pair of positive finite floats with high > low, or an error naming it."""
    if not isinstance(envelope, (tuple, list)) or len(envelope) != 2:
        raise ValidationError(f"{name} must be a (low, high) pair of positive numbers; got {describe(envelope)}")
    lo = check_positive(f"{name}[0]", envelope[0])
    hi = check_positive(f"{name}[1]", envelope[1])
    if not hi > lo:
        raise ValidationError(f"{name} must be a (low, high) pair with high > low; got {tuple(envelope)!r}")
    return lo, hi


def mix_coefficient(g: FloatArray, g_mean: FloatArray) -> FloatArray:
    """The coefficient c of d d^T in the second moment, about p1 + g_mean d, of the mixture of (p1, C1) and
    (p2, C2) = (p1 + d, C2) with weights 1 - g and g: C = (1 - g) C1 + g C2 + c d d^T, c = (1 - g) g_mean^2 +
    g (1 - g_mean)^2 (g (1 - g) where the mean is the mixture's, g_mean = g; g where it is p1, g_mean = 0)."""
    return (1.0 - g) * g_mean**2 + g * (1.0 - g_mean) ** 2


class EnvelopeGuard(Wrapper):
    """A forecaster that leans on the coordinated turn where a history passes the training envelope (see the
    module docstring): beyond its sustained acceleration the covariance widens to cover the turn's forecast,
    the mean kept; beyond its sustained speed the turn carries the forecast, mean and covariance.

    Parameters
    ----------
    forecaster : Forecaster
        The guarded forecaster (a learned model, alone or blended); it must return a covariance.
    frontend : KalmanFrontEnd or None
        The front end the sustained acceleration and speed and the coordinated turn are computed behind (the
        forecaster's, so that inside one forecast its passes are shared); by default ``KalmanFrontEnd()``. It
        must have an acceleration state (``model="ca"``).
    acceleration : (float, float)
        The sustained accelerations (m/s^2) where the turn's share of the covariance starts to rise and where
        it reaches 1.
    speed : (float, float)
        The sustained speeds (m/s) where the turn's share of the mean and the covariance starts to rise and
        where it reaches 1.
    name : str or None
        Method name in tables; None keeps the forecaster's.

    The predictor's compiled default (:class:`~hybridtraj.learned.fused.FusedForecaster` with ``guard=True``)
    computes the same in its pass.
    """

    def __init__(
        self,
        forecaster: Forecaster,
        frontend: KalmanFrontEnd | None = None,
        acceleration: tuple[float, float] = ACCELERATION_ENVELOPE,
        speed: tuple[float, float] = SPEED_ENVELOPE,
        name: str | None = None,
    ) -> None:
        if not isinstance(forecaster, Forecaster):
            raise TypeError(f"forecaster must follow the Forecaster protocol; got {type(forecaster).__name__}")
        fe = frontend if frontend is not None else KalmanFrontEnd()
        if not isinstance(fe, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {describe(frontend)}")
        self.forecaster = forecaster
        self.frontend = fe
        self.acceleration = check_envelope("acceleration", acceleration)
        self.speed = check_envelope("speed", speed)
        self.turn = KinematicForecaster("ct", fe)  # refuses a front end without an acceleration state
        self.name = check_name(forecaster.name if name is None else name)

    def reset(self) -> None:
        """Forget any warm start of the guarded forecaster (a new stream)."""
        reset_forecasters(self.forecaster)

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Pass the frame of the next call's histories on (see ``QuadrotorForecaster.set_frame``)."""
        pass_frame(t_ref, p_ref, self.forecaster)

    @property
    def min_samples(self) -> int:
        """The larger of the forecaster's and the coordinated turn's minimum history lengths."""
        return max(int(self.forecaster.min_samples), int(self.turn.min_samples))

    def __repr__(self) -> str:
        return (
            f"EnvelopeGuard(forecaster={self.forecaster!r}, acceleration={self.acceleration!r}, speed={self.speed!r})"
        )

    def weights(self, times: FloatArray, positions: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The turn's share of the covariance and of the mean, (B,) each, for histories times (B, N) and
        positions (B, N, 3)."""
        mean = _last_second(self.frontend, times, positions)
        g_speed = guard_weight(_smallest(mean, 1), self.speed)
        g_acc = guard_weight(_smallest(mean, 2), self.acceleration)
        return np.maximum(g_acc, g_speed), g_speed

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        with shared_passes():  # the noise estimate and the density, once for the forecaster and the guard
            f = _member(self.forecaster.predict(times, positions, future_times), future_times, "forecaster")
            g, g_mean = self.weights(times, positions)
            rows = np.flatnonzero(g > 0.0)
            if rows.size:  # the turn only where the guard acts (rare within the envelope)
                b = self.turn.predict(times[rows], positions[rows], future_times[rows])
        pos = np.array(f.positions, dtype=np.float64)
        vel = np.array(f.velocities, dtype=np.float64)
        cov = np.array(f.position_cov, dtype=np.float64)
        if rows.size:
            assert b.position_cov is not None  # a KinematicForecaster's forecast has one
            d = b.positions - pos[rows]
            gr, gm = g[rows][:, None, None], g_mean[rows][:, None, None]
            c = mix_coefficient(gr, gm)[..., None]
            cov[rows] = (1.0 - gr[..., None]) * cov[rows] + gr[..., None] * b.position_cov
            cov[rows] += c * d[..., :, None] * d[..., None, :]
            pos[rows] += gm * d
            vel[rows] += gm * (b.velocities - vel[rows])
        return Forecast(future_times, pos, vel, cov, self.name)


def envelope_statistics(x: FloatArray, noise: FloatArray, features: str) -> dict[str, object]:
    """What a model's training windows say of its envelope, for its record (``info["data"]["envelope"]``, from
    2026-12-25): the 99.9th and 99.99th percentiles and the highest of each window's sustained speed (m/s) and
    acceleration (m/s^2) over its last second, over all windows and over the noise-free ones, from features x
    (W, 21, F) of kind ``features`` (velocity first, then acceleration, for the kinds that have them; any
    frame) and the windows' input noise (W,). A kind without velocities (``"pos"``) gives an empty dict, one
    without accelerations (``"vel"``) the speed only. :func:`envelope_bounds` draws a model's guard bounds from
    them (``Predictor.load(path)`` does, for a checkpoint that holds them)."""
    if features == "pos" or x.ndim != 3 or x.shape[0] == 0 or x.shape[1] < ENVELOPE_STEPS:
        return {}
    last = x[:, -ENVELOPE_STEPS:]
    parts = {"speed": slice(0, 3)} if features == "vel" else {"speed": slice(0, 3), "acceleration": slice(3, 6)}
    clean = np.asarray(noise) == 0
    out: dict[str, object] = {"windows": int(x.shape[0]), "noise_free_windows": int(clean.sum())}
    for name, cols in parts.items():
        s = np.linalg.norm(last[..., cols], axis=-1).min(axis=1)
        for label, sel in (("", slice(None)), ("_noise_free", clean)):
            if s[sel].size:
                q = np.quantile(s[sel], [0.999, 0.9999, 1.0])
                out[f"{name}{label}"] = {
                    "p99.9": round(float(q[0]), 3),
                    "p99.99": round(float(q[1]), 3),
                    "max": round(float(q[2]), 3),
                }
    return out
