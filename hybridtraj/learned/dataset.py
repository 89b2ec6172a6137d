"""Training windows from the project's own simulated flights, split by flight.

Each flight is sampled on the protocol's 0.1 s grid, given a few centimetres of smooth "truth jitter"
(recorded reference tracks carry high-frequency motion of their own), for a share of flights a quantised
height, rotated by a random yaw, cut into windows of 21 history and 10 future samples, and its histories
get Gaussian noise of a level drawn per window (none for a quarter, log-uniform from 5 mm to
``max_noise`` for the rest); optionally (``stamp_error_share``) a share of the flights' histories carry
time-stamp errors, samples logged ahead of or behind their stamps. The histories then go through the same
front end as at inference
(:func:`~hybridtraj.learned.features.window_features`). Windows of one flight never straddle the
train / validation / test split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._validation import FloatArray, check_int, check_positive, check_share, describe
from ..estimators import KalmanFrontEnd
from ..exceptions import ValidationError
from ..forecaster import Forecaster
from .features import (
    FRAMES,
    HISTORY_STEPS,
    STEP,
    feature_size,
    heading,
    rotate_features,
    to_heading,
    window_features,
)

if TYPE_CHECKING:  # the simulator (and scipy) stay off the inference path, which imports the baselines from here
    from ..synth import SimulatedFlights

__all__ = [
    "WindowSet",
    "concat_windows",
    "build_windows",
    "split_flights",
    "sample_noise_levels",
    "stamp_errors",
    "baseline_velocities",
    "baseline_forecaster",
    "grid_every",
    "check_sampling",
    "WINDOW_SAMPLES",
    "WINDOW_SECONDS",
    "MAX_NOISE",
]

HORIZON_STEPS = 10
#: Samples of one training window on the 0.1 s grid (21 of history and 10 of forecast) and the seconds it spans.
WINDOW_SAMPLES = HISTORY_STEPS + HORIZON_STEPS
WINDOW_SECONDS = round((WINDOW_SAMPLES - 1) * STEP, 9)
#: The highest input-noise level (m) of the training windows by default (:func:`build_windows`), and what a
#: model whose record does not say (``info["data"]["max_noise"]``) is taken to have been trained on.
MAX_NOISE = 0.3


def check_sampling(rate: float, duration: float) -> None:
    """Raise ValidationError unless flights sampled at ``rate`` (Hz) for ``duration`` (s), as
    :func:`~hybridtraj.synth.simulate_flights` samples them, can be cut into training windows: the sample
    step must divide the 0.1 s grid (a rate that is a multiple of 10 Hz) and a flight must hold one window
    (:data:`WINDOW_SECONDS`). Arithmetic only: nothing is simulated."""
    check_positive("rate", rate)
    check_positive("duration", duration)
    every = rate * STEP
    if not (math.isfinite(every) and round(every) >= 1 and abs(every - round(every)) <= 1e-9 * every):
        raise ValidationError(
            f"rate must be a multiple of {1 / STEP:g} Hz (its sample step must divide the {STEP:g} s grid the "
            f"training windows are cut on); got {rate:g} Hz"
        )
    grid = int(round(duration * rate)) // int(round(every)) + 1
    if grid < WINDOW_SAMPLES:
        raise ValidationError(
            f"duration must be at least {WINDOW_SECONDS:g} s (one training window: {(HISTORY_STEPS - 1) * STEP:g} s "
            f"of history and {HORIZON_STEPS * STEP:g} s of forecast); got {duration:g} s"
        )


def grid_every(times: FloatArray, what: str = "times") -> int:
    """Samples per 0.1 s grid step of the flights' ``times`` (S,); ValidationError naming ``what`` unless they
    are evenly spaced, their step divides the grid and they span one training window (:data:`WINDOW_SECONDS`)."""
    times = np.asarray(times)
    if times.ndim != 1 or times.shape[0] < 2:
        raise ValidationError(
            f"{what} must hold at least 2 samples (a training window spans {WINDOW_SECONDS:g} s); got shape "
            f"{times.shape}"
        )
    steps = np.diff(times)
    dt = float(steps[0])
    if not (dt > 0 and np.all(np.abs(steps - dt) <= 1e-6 * dt)):
        raise ValidationError(
            f"{what} must be evenly spaced and increasing; got steps from {float(steps.min()):g} to "
            f"{float(steps.max()):g} s"
        )
    every = int(round(STEP / dt))
    if every < 1 or abs(every * dt - STEP) > 1e-9:
        raise ValidationError(
            f"{what}: the sample step ({dt:g} s, {1 / dt:g} Hz) must divide the {STEP:g} s grid the training "
            f"windows are cut on (a rate that is a multiple of {1 / STEP:g} Hz)"
        )
    if (times.shape[0] - 1) // every + 1 < WINDOW_SAMPLES:
        raise ValidationError(
            f"{what} span {float(times[-1] - times[0]):g} s; a training window needs {WINDOW_SECONDS:g} s "
            f"({(HISTORY_STEPS - 1) * STEP:g} s of history and {HORIZON_STEPS * STEP:g} s of forecast)"
        )
    return every


@dataclass(frozen=True)
class WindowSet:
    """Windows ready for training: ``x`` (W, 21, F), ``origin`` (W, 3), ``velocity`` (W, 3),
    ``target`` (W, 10, 3) true future positions, ``noise`` (W,) input noise (m), ``flight`` (W,) ids,
    ``baseline`` (W, 10, 3) the baseline's velocities for a non-cv baseline (None for cv)."""

    x: FloatArray
    origin: FloatArray
    velocity: FloatArray
    target: FloatArray
    noise: FloatArray
    flight: np.ndarray
    baseline: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def subset(self, mask: np.ndarray) -> WindowSet:
        return WindowSet(
            self.x[mask],
            self.origin[mask],
            self.velocity[mask],
            self.target[mask],
            self.noise[mask],
            self.flight[mask],
            None if self.baseline is None else self.baseline[mask],
        )


def concat_windows(sets: list[WindowSet], offsets: list[int] | None = None) -> WindowSet:
    """One window set from several (all with or all without baseline velocities). Flight ids are
    renumbered so that each set's flights stay distinct: set k's ids are offset by ``offsets[k]``, by
    default the number of ids (largest id + 1) of the sets before it. Give the offsets where several
    concatenations must number the same flights alike (the train / validation / test splits of one fleet
    of several simulations: each simulation's offset, the flights of those before it)."""
    if not sets:
        raise ValueError("sets must hold at least one window set; got none")
    if len({s.baseline is None for s in sets}) != 1:
        raise ValueError("sets must all carry baseline velocities or all not; got a mix")
    if offsets is None:
        offsets, off = [], 0
        for s in sets:
            offsets.append(off)
            off += int(s.flight.max()) + 1 if len(s) else 0
    elif len(offsets) != len(sets):
        raise ValueError(f"offsets must hold one offset per set ({len(sets)}); got {len(offsets)}")
    return WindowSet(
        np.concatenate([s.x for s in sets]),
        np.concatenate([s.origin for s in sets]),
        np.concatenate([s.velocity for s in sets]),
        np.concatenate([s.target for s in sets]),
        np.concatenate([s.noise for s in sets]),
        np.concatenate([s.flight + o for s, o in zip(sets, offsets, strict=True)]),
        None if sets[0].baseline is None else np.concatenate([s.baseline for s in sets]),  # type: ignore[misc]
    )


def baseline_forecaster(baseline: str, frontend: KalmanFrontEnd) -> Forecaster | None:
    """The forecaster behind a non-cv baseline (None for "cv", whose baseline is the filtered velocity).
    Building one sets up its optimisation problem: build it once and reuse it."""
    if baseline == "cv":
        return None
    if baseline == "ct":
        from ..baselines.kinematic import KinematicForecaster

        return KinematicForecaster("ct", frontend)
    if baseline != "quadrotor":
        raise ValueError(f"baseline must be 'cv', 'ct' or 'quadrotor'; got {baseline!r}")
    from ..physics.forecaster import QuadrotorForecaster  # casadi: only for this baseline

    return QuadrotorForecaster(frontend=frontend)


def baseline_velocities(
    baseline: str,
    frontend: KalmanFrontEnd,
    times: FloatArray,
    positions: FloatArray,
    progress: bool = False,
    forecaster: Forecaster | None = None,
) -> FloatArray | None:
    """The velocities (B, 10, 3) of a non-cv baseline at the 10 steps after each history's last sample
    (None for "cv", whose baseline is the filtered velocity itself). ``forecaster``: the baseline's
    forecaster from :func:`baseline_forecaster`, if one is kept (else one is built for this call)."""
    fc = forecaster if forecaster is not None else baseline_forecaster(baseline, frontend)
    if fc is None:
        return None
    fut = times[:, -1:] + STEP * np.arange(1, HORIZON_STEPS + 1)
    out = np.empty((times.shape[0], HORIZON_STEPS, 3))
    step = 256
    from tqdm import tqdm

    for a in tqdm(range(0, times.shape[0], step), desc=f"{baseline} baseline", disable=not progress):
        out[a : a + step] = fc.predict(times[a : a + step], positions[a : a + step], fut[a : a + step]).velocities
    return out


def split_flights(
    n: int, fractions: tuple[float, float] = (0.8, 0.1), seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random train / validation / test flight indices, reproducible from ``seed``: ``fractions`` are the
    train and validation shares (the test set gets the rest), each split at least one flight."""
    check_int("n", n, 0)
    if n < 3:
        raise ValidationError(f"training needs at least 3 flights (one per split: train, validation, test); got {n}")
    if not isinstance(fractions, (tuple, list, np.ndarray)) or np.ndim(fractions) != 1 or len(fractions) != 2:
        raise ValidationError(
            f"fractions must be the (train, validation) shares, two numbers; got {describe(fractions)}"
        )
    f_train = check_share("fractions[0]", fractions[0], include_one=True)
    f_val = check_share("fractions[1]", fractions[1], include_one=True)
    if f_train + f_val > 1.0:
        raise ValidationError(
            f"fractions must leave the test set a share: train + validation at most 1; got {tuple(fractions)!r}"
        )
    check_int("seed", seed, 0)  # None would draw another split each time
    perm = np.random.default_rng(seed).permutation(n)
    n_val = max(1, int(np.floor(fractions[1] * n + 0.5)))
    n_test = max(1, n - int(np.floor(fractions[0] * n + 0.5)) - n_val)
    a = n - n_val - n_test
    b = a + n_val
    return np.sort(perm[:a]), np.sort(perm[a:b]), np.sort(perm[b:])


def _smooth_jitter(shape: tuple[int, ...], std: FloatArray, rng: np.random.Generator, rho: float = 0.6) -> FloatArray:
    """AR(1) noise along axis 1 with marginal standard deviation ``std`` (per flight)."""
    e = rng.normal(size=shape)
    out = np.empty(shape)
    out[:, 0] = e[:, 0]
    c = np.sqrt(1 - rho * rho)
    for k in range(1, shape[1]):
        out[:, k] = rho * out[:, k - 1] + c * e[:, k]
    return out * std[:, None, None]


_STAMP_STREAM = 0x57A3  #: the time-stamp errors' own generator: np.random.default_rng([seed, _STAMP_STREAM])


def stamp_errors(
    velocities: FloatArray,
    accelerations: FloatArray,
    share: float,
    rng: np.random.Generator,
    max_error: tuple[float, float] = (0.03, 0.08),
    rate: tuple[float, float] = (0.1, 0.4),
) -> FloatArray:
    """Displacements (F, S, 3) of samples logged at other times than their stamps: ``v d + a d^2 / 2``.

    Logs that stamp a sample when it arrives, not when it was measured (as a simulator's or an estimator's
    output relayed through a message bus), put it ahead of or behind the true position along the track. A
    share ``share`` of the flights get such errors: on each, a share of the samples drawn uniformly from
    ``rate`` is off by a time uniform in +-``max``, ``max`` drawn uniformly from ``max_error`` (s); the other
    flights and samples are on time. ``velocities`` and ``accelerations`` (F, S, 3) are the true states at
    the stamps.
    """
    F, S, _ = (int(n) for n in velocities.shape)
    hit_flight = rng.random(F) < share
    p = np.where(hit_flight, rng.uniform(rate[0], rate[1], size=F), 0.0)
    dmax = rng.uniform(max_error[0], max_error[1], size=F)
    d = np.where(rng.random((F, S)) < p[:, None], rng.uniform(-1.0, 1.0, (F, S)) * dmax[:, None], 0.0)
    return velocities * d[..., None] + 0.5 * accelerations * (d * d)[..., None]


def sample_noise_levels(rng: np.random.Generator, n: int, max_noise: float, zero_noise_share: float) -> FloatArray:
    """Input-noise levels (m) for ``n`` windows: none for a share ``zero_noise_share``, log-uniform from 5 mm
    to ``max_noise`` for the rest."""
    if max_noise > 0.005:
        levels = np.exp(rng.uniform(np.log(0.005), np.log(max_noise), n))
    else:
        levels = np.full(n, float(max_noise))
    return np.where(rng.random(n) < zero_noise_share, 0.0, levels)


def _check_flights(flights: object, n: int) -> np.ndarray:
    """``flights`` as an array of distinct flight indices in [0, n), or ValidationError saying what arrived."""
    arr = np.asarray(flights)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise ValidationError(
            "flights must be a 1-D array of flight indices (integers, as split_flights gives; not a mask); got "
            f"{describe(arr)}"
        )
    if arr.size == 0:
        raise ValidationError("flights must name at least one flight; got none")
    bad = arr[(arr < 0) | (arr >= n)]
    if bad.size:
        raise ValidationError(f"flights must be indices of the {n} flights (0 to {n - 1}); got {int(bad[0])}")
    if np.unique(arr).size != arr.size:
        raise ValidationError("flights must name each flight once (its windows would be counted twice); got repeats")
    return arr.astype(np.int64)


def build_windows(
    sim: SimulatedFlights,
    flights: np.ndarray,
    frontend: KalmanFrontEnd,
    kind: str,
    *,
    stride: int = 5,
    max_noise: float = MAX_NOISE,
    zero_noise_share: float = 0.25,
    max_truth_jitter: float = 0.04,
    quantised_share: float = 0.1,
    stamp_error_share: float = 0.0,
    yaw: bool = True,
    seed: int = 0,
    chunk: int = 20000,
    baseline: str = "cv",
    progress: bool = False,
    frame: str = "world",
) -> WindowSet:
    """Windows of the given flights (see module docstring), reproducible from ``seed``.

    ``frame="heading"``: each window's features, velocity, baseline velocities and true future positions
    (about its origin) rotated into its heading frame (:func:`~hybridtraj.learned.features.heading`).

    ``stamp_error_share``: the share of flights whose logged samples carry time-stamp errors (see
    :func:`stamp_errors`; the inputs only, the future truth stays on time). They are drawn from their own
    generator, so every other draw is the same with or without them (0: none; the shipped default: 0.125)."""
    check_int("stride", stride, 1)
    check_int("seed", seed, 0)
    check_int("chunk", chunk, 1)
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}; got {frame!r}")
    feature_size(kind)  # an unknown kind, before any work
    if baseline not in ("cv", "ct", "quadrotor"):
        raise ValueError(f"baseline must be 'cv', 'ct' or 'quadrotor'; got {baseline!r}")
    check_share("stamp_error_share", stamp_error_share, include_one=True)
    check_share("zero_noise_share", zero_noise_share, include_one=True)
    check_share("quantised_share", quantised_share, include_one=True)
    check_positive("max_noise", max_noise, allow_zero=True)
    check_positive("max_truth_jitter", max_truth_jitter, allow_zero=True)
    if not isinstance(yaw, (bool, np.bool_)):
        raise ValidationError(f"yaw must be True or False; got {describe(yaw)}")
    flights = _check_flights(flights, len(sim))
    every = grid_every(sim.times, "the flights' times")
    rng = np.random.default_rng(seed)
    t = sim.times[::every]
    P = sim.positions[flights][:, ::every]  # (F, S, 3)
    Fn = P.shape[0]
    P = P + _smooth_jitter(P.shape, rng.uniform(0.0, max_truth_jitter, Fn), rng)
    # where the samples were logged at other times than their stamps say: the displacement, added to the inputs
    G = (
        stamp_errors(
            sim.velocities[flights][:, ::every],
            sim.accelerations[flights][:, ::every],
            stamp_error_share,
            np.random.default_rng([seed, _STAMP_STREAM]),
        )
        if stamp_error_share > 0
        else None
    )
    # some sensors quantise height (barometers, RTK-GNSS logs at 0.1 m): so do a share of the flights
    quant = rng.random(Fn) < quantised_share
    if quant.any():
        qz = rng.uniform(0.02, 0.1, int(quant.sum()))[:, None]
        P[quant, :, 2] = np.round(P[quant, :, 2] / qz) * qz
    if yaw:
        ang = rng.uniform(0, 2 * np.pi, Fn)
        c, s = np.cos(ang), np.sin(ang)
        for arr in (P,) if G is None else (P, G):  # the stamp errors' displacements turn with their flight
            x, y = arr[..., 0].copy(), arr[..., 1].copy()
            arr[..., 0] = c[:, None] * x - s[:, None] * y
            arr[..., 1] = s[:, None] * x + c[:, None] * y
    L = HISTORY_STEPS + HORIZON_STEPS
    starts = np.arange(0, t.shape[0] - L + 1, stride)
    idx = starts[:, None] + np.arange(L)
    win_p = P[:, idx].reshape(-1, L, 3)
    del P
    fid = np.repeat(flights, starts.shape[0])
    W = win_p.shape[0]
    # noise levels: a share noise-free, the rest log-uniform from 5 mm to max_noise
    sigma = sample_noise_levels(rng, W, max_noise, zero_noise_share)
    rel_t = t[idx[:, :HISTORY_STEPS]] - t[idx[:, HISTORY_STEPS - 1 : HISTORY_STEPS]]  # times relative to the last
    hist_t = np.broadcast_to(rel_t, (Fn,) + rel_t.shape).reshape(-1, HISTORY_STEPS)
    hist_p = rng.normal(size=(W, HISTORY_STEPS, 3))
    hist_p *= sigma[:, None, None]
    hist_p += win_p[:, :HISTORY_STEPS]
    if G is not None:
        hist_p += G[:, idx[:, :HISTORY_STEPS]].reshape(W, HISTORY_STEPS, 3)
        del G
    target = np.ascontiguousarray(win_p[:, HISTORY_STEPS:])
    del win_p
    base = baseline_velocities(baseline, frontend, hist_t, hist_p, progress)
    # features chunk by chunk into the outputs: the working set of the front end is one chunk's
    x = np.empty((W, HISTORY_STEPS, feature_size(kind)), dtype=np.float32)
    origin, velocity = np.empty((W, 3)), np.empty((W, 3))
    base32: FloatArray | None = None if base is None else np.empty(base.shape, dtype=np.float32)
    for a in range(0, W, chunk):
        b = min(a + chunk, W)
        f = window_features(frontend, hist_t[a:b], hist_p[a:b], kind)
        xc, vc, bc = f.x, f.velocity, None if base is None else base[a:b]
        origin[a:b] = f.origin
        if frame == "heading":
            c, s = heading(vc)
            xc = rotate_features(xc, kind, c, s)
            target[a:b] = f.origin[:, None] + to_heading(target[a:b] - f.origin[:, None], c, s)
            vc = to_heading(vc, c, s)
            bc = None if bc is None else to_heading(bc, c, s)
        x[a:b] = xc
        velocity[a:b] = vc
        if base32 is not None:
            base32[a:b] = bc
    return WindowSet(x, origin, velocity, target, sigma, fid, base32)
