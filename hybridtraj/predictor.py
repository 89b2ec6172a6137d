"""The facade most users touch: one estimator wired to one forecaster, for one history, a batch of
histories, or a stream of samples."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ._dispatch import assemble, run_forecaster
from ._methods import METHODS, build_method, load_learned
from ._predictor_inputs import check_history_input, forecast_times
from ._stream import TIME_TOL, SampleStream
from ._validation import FloatArray, check_int, check_positive, describe
from .exceptions import ValidationError
from .forecaster import Forecaster, pass_frame, reset_forecasters
from .types import Forecast

__all__ = ["Predictor", "METHODS"]


class Predictor:
    """Forecast where a drone will be, with a covariance for every forecast point.

    Parameters
    ----------
    method : {"cv", "ca", "ct", "poly", "quadrotor", "default", "default+mirror", "ensemble"}
        The forecaster: constant velocity, constant acceleration or the coordinated turn (constant speed
        and turn rate) behind the Kalman front end, a quadratic least-squares fit, the quadrotor model
        fitted to the history and flown forward (:class:`~hybridtraj.physics.QuadrotorForecaster`; needs
        casadi), or the shipped learned model (the same as :meth:`load`; "default+mirror" as
        ``load(mirror=True)``, "ensemble" as ``load(ensemble=True)``). Ignored when ``forecaster`` is given.
    dt : float
        Spacing of the forecast points (s).
    steps : int
        Number of forecast points: the forecast is at ``times[-1] + k * dt`` for k = 1..steps.
    history : float
        How much of the most recent history the method uses (s).
    noise_std : float or None
        Position noise of the sensor (m), if known; None lets the method estimate it. Not with
        ``forecaster`` (configure its front end instead).
    max_gap : float or None
        A gap between samples longer than this (s) restarts the filter; None: 1 s (inf: never). Not with
        ``forecaster`` (configure its front end instead).
    forecaster : Forecaster, optional
        A configured forecaster object instead of a built-in ``method``. ``noise_std`` and ``max_gap``
        then report its front end's settings (None where it has none). It is handed each history
        relative to the history's last sample, in time and in position (see :mod:`hybridtraj.forecaster`).

    Examples
    --------
    >>> import numpy as np
    >>> from hybridtraj import Predictor
    >>> t = np.arange(21) * 0.1
    >>> p = np.column_stack([2.0 * t, np.zeros_like(t), np.full_like(t, 5.0)])
    >>> f = Predictor("cv").predict(t, p)
    >>> f.positions.shape, f.position_cov.shape
    ((10, 3), (10, 3, 3))
    """

    def __init__(
        self,
        method: str = "cv",
        *,
        dt: float = 0.1,
        steps: int = 10,
        history: float = 2.0,
        noise_std: float | None = None,
        max_gap: float | None = None,
        forecaster: Forecaster | None = None,
    ) -> None:
        self.dt = dt  # (checked by the properties)
        self.steps = steps
        self._history = check_positive("history", history)
        self._noise_std = None if noise_std is None else check_positive("noise_std", noise_std, allow_zero=True)
        gap = 1.0 if max_gap is None else check_positive("max_gap", max_gap, allow_inf=True)
        self._max_gap: float | None = gap
        if forecaster is not None:
            if not isinstance(forecaster, Forecaster):
                raise TypeError(
                    "forecaster must follow the Forecaster protocol (name, min_samples, predict); "
                    f"got {type(forecaster).__name__}"
                )
            given = [f"{k}={v!r}" for k, v in (("noise_std", noise_std), ("max_gap", max_gap)) if v is not None]
            if given:
                raise ValidationError(
                    f"{' and '.join(given)} configure the front end of a built-in method; the forecaster given "
                    f"({type(forecaster).__name__}) has its own: configure it there"
                )
            self._forecaster = forecaster
            self._max_gap = self._noise_std = None  # where the forecaster has no front end
            settings: object | None = None
        else:
            self._forecaster, settings = build_method(method, self._noise_std, gap)
        # what the settings are read from, so that they follow a front end changed later
        self._settings: object | None = settings if settings is not None else getattr(self.forecaster, "frontend", None)
        if self._settings is None and hasattr(self.forecaster, "max_gap"):  # poly: its own
            self._settings = self.forecaster
        self._check_history_need(self._history)
        self._method: str = self.forecaster.name
        self._stream = SampleStream()
        self._warned_steps = False

    @property
    def forecaster(self) -> Forecaster:
        """The forecaster the predictor wraps (read-only: the front-end settings, :attr:`method` and the stream
        were made for it; build a new ``Predictor(forecaster=...)`` for another)."""
        return self._forecaster

    @forecaster.setter
    def forecaster(self, value: object) -> None:
        raise AttributeError(
            "forecaster is fixed when a Predictor is built (its front-end settings, method name and stream go with "
            f"it); build a new one: Predictor(forecaster=...) or Predictor('method'); got {describe(value)}"
        )

    @property
    def method(self) -> str:
        """Name of the forecaster (its ``name``, every forecast's :attr:`Forecast.method`); read-only: setting it
        would relabel the forecasts, not change the method."""
        return self._method

    @method.setter
    def method(self, value: object) -> None:
        raise AttributeError(
            f"method is fixed when a Predictor is built (setting it would relabel the forecasts, not change how they "
            f"are made); build a new one: Predictor({value!r})"
        )

    @property
    def max_gap(self) -> float | None:
        """A gap between samples longer than this (s) restarts the front end (None: the forecaster has no
        front end the predictor knows of). Read from the front end, so a change made there is seen; it is
        set when the predictor is built (``max_gap=``), or on the front end itself."""
        src = self._settings
        return self._max_gap if src is None else getattr(src, "max_gap", self._max_gap)

    @max_gap.setter
    def max_gap(self, value: object) -> None:
        raise AttributeError(
            f"max_gap configures the front end, so it is set when a Predictor is built: Predictor(..., "
            f"max_gap={value!r}), or on the front end itself (predictor.forecaster.frontend.max_gap, where it has one)"
        )

    @property
    def noise_std(self) -> float | None:
        """The sensor's position noise (m) the front end is told, None where it estimates it (or the
        forecaster has no front end the predictor knows of); like :attr:`max_gap`, read from the front end."""
        src = self._settings
        return self._noise_std if src is None else getattr(src, "noise_std", self._noise_std)

    @noise_std.setter
    def noise_std(self, value: object) -> None:
        raise AttributeError(
            f"noise_std configures the front end, so it is set when a Predictor is built: Predictor(..., "
            f"noise_std={value!r}), or on the front end itself (predictor.forecaster.frontend.noise_std, where it "
            "has one)"
        )

    @property
    def dt(self) -> float:
        """Spacing of the default forecast points (s); setting it checks the value."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = check_positive("dt", value)

    @property
    def steps(self) -> int:
        """Number of default forecast points; setting it checks the value."""
        return self._steps

    @steps.setter
    def steps(self, value: int) -> None:
        self._steps = check_int("steps", value, 1)

    def _check_history_need(self, history: float) -> None:
        need = getattr(self.forecaster, "min_history", None)  # seconds of history a forecaster's fit needs
        # (any real number: a user's forecaster may say 2, not 2.0)
        if (
            isinstance(need, (int, float, np.integer, np.floating))
            and not isinstance(need, bool)
            and (need > history * (1 + TIME_TOL))
        ):
            raise ValidationError(
                f"history must cover the {need:g} s that {getattr(self.forecaster, 'name', 'the forecaster')} "
                "needs (a quadrotor fit's window, a network's MIN_SPAN), or every forecast would fall back (on "
                f"the front end's state, or on cv); got history={history:g} s"
            )

    @property
    def history(self) -> float:
        """Seconds of samples a forecast uses (older ones are dropped). Setting it checks the value and trims
        the stream at once, so that :meth:`forecast` still equals :meth:`predict` on the samples kept."""
        return self._history

    @history.setter
    def history(self, value: float) -> None:
        h = check_positive("history", value)
        self._check_history_need(h)
        self._history = h
        self._stream.trim(h, self.min_samples)

    def __repr__(self) -> str:
        return f"Predictor(method={self.method!r}, dt={self.dt!r}, steps={self.steps!r}, history={self.history!r})"

    @classmethod
    def load(
        cls,
        path: Any = None,
        *,
        fallback: str | None = "cv",
        dt: float = 0.1,
        steps: int = 10,
        history: float = 2.0,
        max_gap: float | None = None,
        mirror: bool = False,
        ensemble: bool = False,
        anchor: bool | None = None,
        guard: bool | None = None,
    ) -> Predictor:
        """A predictor around a learned model: the shipped default, or the checkpoint at ``path``.

        With ``fallback="cv"`` (the default) the network's forecast is blended, point by point, with the
        constant-velocity forecast by their own uncertainties (:class:`~hybridtraj.blend.BlendedForecaster`),
        anchored (``anchor=None`` or True, the default with a fallback): the forecast is the network's, and
        its covariance the second moment of the two forecasts' mixture about it, so the ellipsoid covers
        both when they disagree. ``anchor=False`` blends the means as well: where the network is unsure the
        physics carries the forecast (on the recorded flights 0.6% / 3.3% less accurate at 0.05 / 0.2 m
        of noise, the same coverage; README, "The learned forecaster on recorded flights"). ``fallback=None``
        returns the network alone (no blend to anchor). A GRU model with a variance head
        (the shipped one) runs that blend as one compiled pass
        (:class:`~hybridtraj.learned.fused.FusedForecaster`, the same forecasts to float32 rounding).

        ``mirror=True`` averages that forecast with the forecast of the histories mirrored in a vertical
        plane, mirrored back (:class:`~hybridtraj.blend.MirrorAveragedForecaster`): on the recorded flights
        about 1% lower error for the shipped model noise-free and at 0.05 m, 0.1% at 0.2 m (README, "The
        learned forecaster on recorded flights"), for twice the network's work per forecast (the shipped
        model runs the mirror image in its fused pass: 15-50% more per streaming forecast, depending on
        the machine, 20-45% less batch throughput), so it is not the default.

        ``guard`` (on by default with a fallback) leans on the coordinated turn's forecast beyond the envelope of
        the training flights (:class:`~hybridtraj.guard.EnvelopeGuard`): where the history's sustained
        acceleration (the smallest size of the smoothed acceleration over its last second) passes 12-18 m/s^2,
        the covariance widens to cover the turn's forecast, the mean kept (on sustained 2-3 g turns, which the
        training flights never fly, the network's own ellipsoid is far too small); where its sustained speed
        passes 24-36 m/s, the turn carries the mean too (the network extrapolates badly there). Within the
        envelope, where every recorded dev flight stays, it changes nothing. Those are the shipped models'
        bounds; a checkpoint whose metadata holds the statistics of its own training windows (every model
        ``hybridtraj train`` has made since 2026-12-25) is guarded by bounds drawn from them by the same rules
        (:func:`~hybridtraj.guard.envelope_bounds`; the forecaster's ``acceleration`` and ``speed``).

        ``ensemble=True`` (with no ``path``) loads the shipped ensemble: the default model and the networks
        shipped beside it, trained apart (other seeds, other mixes of simulated flight), their forecasts
        averaged as an equal-weight mixture (:class:`~hybridtraj.blend.EnsembleForecaster`; each member
        blended with cv as above, and mirrored with ``mirror=True``). It costs one forecast per member, so
        it is not the default (README, "The learned forecaster on recorded flights", for what it buys). A
        list or tuple of paths loads the ensemble of those checkpoints.

        Loading executes no pickle (see :mod:`hybridtraj.learned.checkpoint`); a missing, truncated,
        foreign or corrupt file raises a clear error. Loading and forecasting need no torch: a GRU network
        (the shipped model's) runs in NumPy; only an LSTM, bidirectional or start-offset one imports torch to run.

        Parameters
        ----------
        path : str, os.PathLike, list or tuple of them, or None
            A checkpoint saved by :func:`~hybridtraj.learned.save_checkpoint`; a list or tuple of at least
            two loads the ensemble of those checkpoints; None (the default) the shipped model.
        fallback : {"cv", None}
            "cv" blends the network's forecast with the constant-velocity one (see above); None returns
            the network alone.
        dt : float
            Spacing of the forecast points (s).
        steps : int
            Number of forecast points.
        history : float
            How much of the most recent history the forecaster uses (s).
        max_gap : float or None
            A gap between samples longer than this (s) restarts the front end; None: 1 s (inf: never).
        mirror : bool
            Average each forecast with that of the histories mirrored in a vertical plane (see above).
        ensemble : bool
            Load the shipped ensemble (with no ``path``).
        anchor : bool or None
            With ``fallback="cv"``: None or True keeps the network's mean and widens the covariance to
            cover both forecasts; False blends the means too. True needs ``fallback="cv"``.
        guard : bool or None
            Lean on the coordinated turn where a history's sustained acceleration or speed is beyond the
            training flights' (:class:`~hybridtraj.guard.EnvelopeGuard`; see above). None: on with a fallback,
            off for the network alone.

        Returns
        -------
        Predictor
            Its ``forecaster`` is the learned one, behind ``KalmanFrontEnd(max_gap=max_gap)``.

        Raises
        ------
        ModelNotAvailableError
            No checkpoint at ``path`` (or no shipped model in this installation).
        hybridtraj.learned.CheckpointError
            The file is not a valid hybridtraj checkpoint.
        """
        fc, frontend = load_learned(
            path, fallback=fallback, max_gap=max_gap, mirror=mirror, ensemble=ensemble, anchor=anchor, guard=guard
        )
        pred = cls(dt=dt, steps=steps, history=history, forecaster=fc)
        pred._settings = frontend  # every member's (an ensemble or a blend has no front end attribute)
        return pred

    # ------------------------------------------------------------------ histories
    @property
    def min_samples(self) -> int:
        """Fewest history samples a forecast needs."""
        return int(self.forecaster.min_samples)

    def _trim(self, t: FloatArray) -> FloatArray:
        """Per history, how many of the last samples lie within ``history`` seconds of the last one."""
        keep = t >= (t[:, -1:] - self.history * (1 + TIME_TOL) - TIME_TOL)
        return np.maximum(keep.sum(axis=1), min(self.min_samples, t.shape[1]))

    # ------------------------------------------------------------------ forecasts
    def predict(self, times: Any, positions: Any, at: Any = None) -> Forecast:
        """Forecast from one history.

        Parameters
        ----------
        times : array_like (N,)
            Strictly increasing sample times (s), any spacing, N >= ``min_samples``; float64 for Unix times
            (float32 resolves 1.7e9 s only to 128 s).
        positions : array_like (N, 3)
            Positions (m).
        at : float or array_like (H,), optional
            Forecast times (s) after ``times[-1]``; default ``times[-1] + dt * (1..steps)``.

        Returns
        -------
        Forecast
            ``times`` (H,), ``positions`` and ``velocities`` (H, 3), ``position_cov`` (H, 3, 3).
        """
        t, p = check_history_input(times, positions, False, self.min_samples)
        return self._predict(t[None], p[None], at, single=True)

    def predict_batch(self, times: Any, positions: Any, at: Any = None) -> Forecast:
        """Forecast from B histories at once (vectorised).

        Parameters
        ----------
        times : array_like (B, N)
            Strictly increasing sample times of each history (s), N >= ``min_samples``. Every history has N
            real samples (a ragged or NaN-padded batch is refused: give histories of other lengths to
            :meth:`predict`, or batch those of one length together); each uses its last ``history`` seconds.
        positions : array_like (B, N, 3)
            Positions (m).
        at : array_like (H,) or (B, H), optional
            Forecast times (s) after each history's last sample, the same for every history or one row
            each; default ``times[:, -1:] + dt * (1..steps)``.

        Returns
        -------
        Forecast
            A batch forecast: ``times`` (B, H), ``positions`` (B, H, 3), ``position_cov`` (B, H, 3, 3).
        """
        t, p = check_history_input(times, positions, True, self.min_samples)
        return self._predict(t, p, at)

    def _predict(self, t: FloatArray, p: FloatArray, at: Any, single: bool = False, trimmed: bool = False) -> Forecast:
        """Forecasts of the histories t (B, N), p (B, N, 3); ``single``: the one forecast of B = 1 (not a
        batch of one); ``trimmed``: the histories hold no sample older than ``history`` needs (a stream)."""
        fut = forecast_times(t[:, -1], at, self.dt, self.steps, single)
        n_keep = np.full(1, t.shape[1]) if trimmed else self._trim(t)
        if not self._warned_steps and t.shape[1] > 2:
            self._check_steps(t, n_keep)
        # Forecasters work relative to each history's last sample time and position, so positions far
        # from the origin (1e5-1e6 m) and Unix timestamps (~1.7e9 s) cost no precision: float64 then
        # resolves micrometres and nanoseconds within a history.
        t_ref = t[:, -1:]
        p_ref = p[:, -1:]
        tr, pr, fr = t - t_ref, p - p_ref, fut - t_ref
        pass_frame(t_ref[:, 0], p_ref[:, 0], self.forecaster)  # for a forecaster that warm-starts across calls
        pos, vel, cov = run_forecaster(self.forecaster, tr, pr, fr, n_keep)
        return assemble(self.forecaster, self.method, fut, pos, vel, cov, p_ref, single)

    def _check_steps(self, t: FloatArray, n_keep: FloatArray) -> None:
        """Warn, once per predictor, when every step of a history is longer than ``max_gap``: the filter
        then restarts at every sample and estimates no velocity (times in milliseconds, or a slow log)."""
        gap = self.max_gap
        if gap is None or not math.isfinite(gap):
            return
        if t.shape[0] == 1 and not float(t[0, -1]) - float(t[0, -2]) > gap:  # (a scalar test on a stream)
            return
        n = int(n_keep.min())
        if n < 3:
            return
        every = (np.diff(t[:, -n:], axis=1) > gap).all(axis=1)
        if every.any():
            self._warned_steps = True
            which = "the history" if t.shape[0] == 1 else f"history {int(np.argmax(every))} of the batch"
            warnings.warn(
                f"every step of {which} is longer than max_gap "
                f"({gap:g} s), so the filter restarts at every sample and estimates no velocity (its forecasts stand "
                "still): are the times in seconds? A log sampled that slowly needs a larger max_gap",
                stacklevel=4,
            )

    # ------------------------------------------------------------------ streaming
    def update(self, t: Any, position: Any) -> None:
        """Add one sample to the stream.

        A sample that is not finite, lies beyond 1e9 m (a receiver's "no fix" value), has the wrong shape, or
        is not later than the previous one raises ``ValueError`` / ``TypeError`` and leaves the stream
        exactly as it was. Samples older than ``history`` seconds before the newest are dropped (but for the
        newest :attr:`min_samples`, so that a forecast is possible right after a pause), so memory stays
        bounded. A sample that comes longer than ``max_gap`` (or ``history``) after the one before it
        is taken with a copy of the stream before it: if the next sample's time falls between the two, the
        jumped sample is taken for a wrong time stamp, dropped with a warning and the copy restored, so one
        stamp far ahead does not refuse every later sample (a real pause followed by one late, out-of-order
        sample loses the sample after the pause instead; two wrong stamps in a row still need :meth:`reset`).

        Parameters
        ----------
        t : float
            The sample's time (s), a real number (not a bool), finite and later than the previous sample's.
        position : array_like (3,)
            The sample's position (m), finite.
        """
        self._stream.add(t, position, self._history, self.max_gap, self.min_samples)

    def forecast(self, at: Any = None) -> Forecast:
        """Forecast from the samples given to :meth:`update`: equal to :meth:`predict` on them.

        Parameters
        ----------
        at : array_like (H,), optional
            Forecast times (s) after the newest sample; default ``t_newest + dt * (1..steps)``.

        Returns
        -------
        Forecast
            ``times`` (H,), ``positions`` and ``velocities`` (H, 3), ``position_cov`` (H, 3, 3).

        Raises
        ------
        ValidationError
            The stream holds fewer than :attr:`min_samples` samples.
        """
        if len(self._stream) < self.min_samples:
            raise ValidationError(
                f"forecast needs at least {self.min_samples} samples in the stream; got {len(self._stream)} "
                "(call update() with more samples first)"
            )
        # the samples were validated one by one in update(): finite, 3-D, strictly increasing times
        t, p = self._stream.arrays()
        return self._predict(t[None], p[None], at, single=True, trimmed=True)

    def reset(self) -> None:
        """Forget the stream (and any warm start the forecaster keeps); the next stream is warned afresh
        (the once-per-predictor warning that every step is longer than ``max_gap``)."""
        self._stream.clear()
        self._warned_steps = False
        reset_forecasters(self.forecaster)

    @property
    def stream_length(self) -> int:
        """Samples currently held by the stream."""
        return len(self._stream)
