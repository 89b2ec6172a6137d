"""The training envelope's guard: where a history lies beyond the motion the network was trained on, its
forecast's covariance widens to cover the coordinated turn's forecast as well.

A network is only as sure as its training flights allow, and its variance head cannot know what it never
saw. The shipped model's training flights never turn hard for long (README, "Known limitations"): on a 5 m
circle at 2 or 3 g its 95% ellipsoid 1 s ahead held the truth in 81% and 0.5% of histories
(``benchmarks/tight_turns.py``), with an error near the physics' (1.20 m at 2 g against the coordinated
turn's 1.44 m, 2.61 m at 3 g against 2.14 m). The guard measures how
far outside the envelope a history is, by its **sustained acceleration**

    S = min over the last second (11 points of the 0.1 s grid) of |a_smoothed|,

the smallest size of the front end's smoothed acceleration over the last second: a sustained turn or brake
keeps it high, a single jolt or a glitch of a logged track (one grid point) does not. Above ``low`` it mixes the
forecast with the coordinated turn (``KinematicForecaster("ct")``, which flies a turn as a turn), with a
weight g rising linearly from 0 at ``low`` to 1 at ``high``, keeping the forecast's mean and reporting the
mixture's second moment about it (as ``BlendedForecaster(anchor=True)`` does):

    p = p1,      C = (1 - g) C1 + g (C_ct + (p_ct - p1)(p_ct - p1)^T).

The mean never moves: where the network is outside what it knows, its covariance becomes the mixture's, whose
ellipsoid covers both forecasts however far they part. The bounds come from the training flights (``python
benchmarks/tight_turns.py --envelope`` prints S over them): on 90 simulated flights of the shipped model's mix
(seed 777, which trained nothing; 4,860 windows at each of 0, 0.05 and 0.2 m of noise) S never reaches 11.1
m/s^2 (99.9th percentile 9.3-9.8); on the recorded dev flights (4,028 windows) its 99.9th percentile is
9.2-10.2 m/s^2 and it passes :data:`ENVELOPE_LOW` = 12 m/s^2 in one window at 0.05 m and one at 0.2 m (at most
14.1), so the guard leaves the README's figures there unchanged; on 5 m circles at 2 g it is 16-19 m/s^2
behind 5 cm of noise, at 3 g 24-28.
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

__all__ = ["ENVELOPE_HIGH", "ENVELOPE_LOW", "ENVELOPE_STEPS", "EnvelopeGuard", "guard_weight", "sustained_acceleration"]

#: Sustained acceleration (m/s^2) above which the guard starts to widen the covariance: above every window of
#: the shipped model's simulated mix measured (at most 11.0 m/s^2; see the module docstring).
ENVELOPE_LOW = 12.0
#: Sustained acceleration (m/s^2) from which the coordinated turn has the full weight: 1.5 times
#: :data:`ENVELOPE_LOW` (a level turn at 1.8 g).
ENVELOPE_HIGH = 18.0
#: Points of the 0.1 s grid, the last second of the history, over which the sustained acceleration is the
#: smallest size of the smoothed acceleration.
ENVELOPE_STEPS = 11
#: The grid's spacing (s): the learned features' (``hybridtraj.learned.features.STEP``).
_STEP = 0.1


def sustained_acceleration(frontend: KalmanFrontEnd, times: FloatArray, positions: FloatArray) -> FloatArray:
    """The sustained acceleration S (m/s^2) of B histories, times (B, N) and positions (B, N, 3): the smallest
    size of ``frontend``'s smoothed acceleration on the 0.1 s grid of the last second, (B,) (see the module
    docstring). A front end without an acceleration state (``model="cv"``) gives 0."""
    grid = times[:, -1:] - _STEP * np.arange(ENVELOPE_STEPS - 1, -1, -1)[None, :]
    mean, _ = frontend.smooth_at(times, positions, grid)
    if mean.shape[-1] < 3:
        return np.zeros(times.shape[0])
    return np.linalg.norm(mean[..., 2], axis=-1).min(axis=1)


def guard_weight(s: FloatArray, low: float = ENVELOPE_LOW, high: float = ENVELOPE_HIGH) -> FloatArray:
    """The coordinated turn's weight g for sustained accelerations ``s``: 0 up to ``low``, rising linearly
    to 1 at ``high``, 1 beyond."""
    return np.clip((np.asarray(s, dtype=np.float64) - low) / (high - low), 0.0, 1.0)


def check_envelope(low: object, high: object) -> tuple[float, float]:
    """``low`` and ``high`` as floats, finite, positive and in order, or a ValidationError naming them."""
    lo = check_positive("low", low)
    hi = check_positive("high", high)
    if not hi > lo:
        raise ValidationError(
            f"high must be above low (sustained accelerations, m/s^2); got low={low!r}, high={high!r}"
        )
    return lo, hi


class EnvelopeGuard(Wrapper):
    """A forecaster whose covariance widens to cover the coordinated turn where a history's sustained
    acceleration passes the training envelope (see the module docstring); its means are the forecaster's.

    Parameters
    ----------
    forecaster : Forecaster
        The guarded forecaster (a learned model, alone or blended); it must return a covariance.
    frontend : KalmanFrontEnd or None
        The front end the sustained acceleration and the coordinated turn are computed behind (the
        forecaster's, so that inside one forecast its passes are shared); by default ``KalmanFrontEnd()``. It
        must have an acceleration state (``model="ca"``).
    low, high : float
        The sustained accelerations (m/s^2) where the turn's weight starts to rise and where it reaches 1.
    name : str or None
        Method name in tables; None keeps the forecaster's.

    The predictor's compiled default (:class:`~hybridtraj.learned.fused.FusedForecaster` with ``guard=True``)
    computes the same in its pass.
    """

    def __init__(
        self,
        forecaster: Forecaster,
        frontend: KalmanFrontEnd | None = None,
        low: float = ENVELOPE_LOW,
        high: float = ENVELOPE_HIGH,
        name: str | None = None,
    ) -> None:
        if not isinstance(forecaster, Forecaster):
            raise TypeError(f"forecaster must follow the Forecaster protocol; got {type(forecaster).__name__}")
        fe = frontend if frontend is not None else KalmanFrontEnd()
        if not isinstance(fe, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {describe(frontend)}")
        self.forecaster = forecaster
        self.frontend = fe
        self.low, self.high = check_envelope(low, high)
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
        return f"EnvelopeGuard(forecaster={self.forecaster!r}, low={self.low!r}, high={self.high!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        with shared_passes():  # the noise estimate and the density, once for the forecaster and the guard
            f = _member(self.forecaster.predict(times, positions, future_times), future_times, "forecaster")
            g = guard_weight(sustained_acceleration(self.frontend, times, positions), self.low, self.high)
            rows = np.flatnonzero(g > 0.0)
            cov = np.array(f.position_cov, dtype=np.float64)
            if rows.size:  # the turn only where the guard acts (rare within the envelope)
                b = self.turn.predict(times[rows], positions[rows], future_times[rows])
        if rows.size:
            assert b.position_cov is not None  # a KinematicForecaster's forecast has one
            d = b.positions - f.positions[rows]
            gr = g[rows][:, None, None, None]
            cov[rows] = (1.0 - gr) * cov[rows] + gr * (b.position_cov + d[..., :, None] * d[..., None, :])
        return Forecast(future_times, f.positions, f.velocities, cov, self.name)
