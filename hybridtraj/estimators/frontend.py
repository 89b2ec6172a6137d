"""The Kalman front end: noisy, irregularly timed positions in; smoothed position, velocity and
acceleration with covariance out.

:class:`KalmanFrontEnd` holds configuration only. Its two entry points share one engine
(:func:`~hybridtraj.estimators.kalman.kalman_filter`):

- :meth:`KalmanFrontEnd.filter_last` filters a batch of short histories and returns the state at
  each history's last sample (what a forecaster needs; vectorised over the batch);
- :meth:`KalmanFrontEnd.smooth` filters and RTS-smooths a whole :class:`~hybridtraj.types.Track`
  and returns a :class:`~hybridtraj.types.StateEstimate` at the samples or on any requested grid.

Nothing has to be told. When ``noise_std`` is None the measurement noise is estimated from the
positions (:func:`~hybridtraj.estimators.noise.estimate_noise_std`; with the gate, one wild sample that
would carry the estimate's median is left out of it, or a pair in a history of 8-15 samples, so that the gate
can reject them). When ``process_density`` is
"auto", a bank of filters with process densities one decade apart runs as one batch, the density
of maximum innovation likelihood is found per history (a parabola through the best three in log q),
and the state comes from a filter at that density times ``responsiveness``: maximum likelihood
optimises the one-step (one sample) prediction, while a forecast a second ahead gains from a
velocity estimate that reacts a little faster to manoeuvres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, as_float_array, check_finite, check_shape, check_times
from ..exceptions import ValidationError
from ..types import StateEstimate, Track
from ._frontend_inputs import (
    CHI2_3DOF,
    COINCIDE,
    SETTINGS,
    check_setting,
    checked_histories,
    gate_key,
    merge_grid,
    snap_to_samples,
)
from .density import bank_density
from .kalman import FilterResult, kalman_filter
from .motion import KinematicModel, transition_matrix
from .noise import MIN_SAMPLES_FOR_NOISE, noise_std_checked
from .robust import robust_initial_state
from .sharing import active, lookup, remember
from .smoother import rts_smooth

__all__ = ["KalmanFrontEnd", "LastState", "COINCIDE"]


@dataclass(frozen=True)
class LastState:
    """Filtered state at the last sample of each of B histories, with n states per axis (3 for "ca",
    2 for "cv").

    Attributes
    ----------
    time : (B,) ndarray
        The last sample time (s).
    mean : (B, 3, n) ndarray
        Filtered mean per axis (x, y, z): position (m), velocity (m/s)[, acceleration (m/s^2)].
    cov : (B, n, n) ndarray
        Filtered covariance, shared by the three axes.
    noise_std : (B,) ndarray
        The measurement noise standard deviation used (m).
    process_density : (B,) ndarray
        The process density used (m^2/s^5 for "ca", m^2/s^3 for "cv").
    """

    time: FloatArray
    mean: FloatArray
    cov: FloatArray
    noise_std: FloatArray
    process_density: FloatArray


class KalmanFrontEnd:
    """Kalman filter and RTS smoother with automatic noise estimation and outlier gating.

    Each setting is an attribute; one set after construction is checked as the constructor checks it
    (``gate_probability`` where it is used).

    Parameters
    ----------
    model : {"ca", "cv"}
        Constant acceleration (white-noise jerk) or constant velocity (white-noise acceleration).
    process_density : float or "auto"
        Spectral density of the driving white noise: m^2/s^5 (jerk) for "ca", m^2/s^3
        (acceleration) for "cv". "auto" estimates it per history by maximum likelihood.
    responsiveness : float
        With "auto", the factor applied to the maximum-likelihood density (>= 1 favours faster
        reaction to manoeuvres over smoothing).
    noise_std : float or None
        Measurement noise standard deviation (m), the same on each axis; None estimates it.
    noise_floor : float
        Smallest noise level the estimate may return (m).
    gate_probability : float or None
        Probability mass inside the chi-square innovation gate (0.99, 0.999, 0.9999 or 0.99999);
        None disables outlier rejection.
    min_outlier : float
        Innovations shorter than this (m) are never rejected as outliers. On a track with millimetres of
        noise, a glitch of a few decimetres is therefore followed, and can throw the velocity estimate
        (``benchmarks/front_end_glitches.py`` measures it; README, "Known limitations").
    max_gap : float
        A gap between samples longer than this (s) restarts the filter (inf: never).

    """

    model: str
    process_density: float | str
    responsiveness: float
    noise_std: float | None
    noise_floor: float
    gate_probability: float | None
    min_outlier: float
    max_gap: float

    def __init__(
        self,
        model: str = "ca",
        process_density: float | str = "auto",
        responsiveness: float = 10**0.5,
        noise_std: float | None = None,
        noise_floor: float = 1e-3,
        gate_probability: float | None = 0.9999,
        min_outlier: float = 1.0,
        max_gap: float = 1.0,
    ) -> None:
        # each assignment is checked (__setattr__), in this order: the first bad argument is the one named
        self.model = model
        self.process_density = process_density
        self.responsiveness = responsiveness
        self.noise_std = noise_std
        self.noise_floor = noise_floor
        self.min_outlier = min_outlier
        self.max_gap = max_gap
        self.gate_probability = gate_key(gate_probability)

    def __setattr__(self, name: str, value: Any) -> None:
        # a setting changed after construction (``frontend.max_gap = 0.5``) is checked as the constructor checks it
        if name in SETTINGS:
            value = check_setting(name, value)
        object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return (
            f"KalmanFrontEnd(model={self.model!r}, process_density={self.process_density!r}, "
            f"noise_std={self.noise_std!r}, gate_probability={self.gate_probability!r}, "
            f"min_outlier={self.min_outlier!r}, max_gap={self.max_gap!r})"
        )

    # ------------------------------------------------------------------ helpers
    @property
    def order(self) -> int:
        """States per axis: 3 for "ca", 2 for "cv"."""
        return 3 if self.model == "ca" else 2

    @property
    def gate(self) -> float | None:
        """Chi-square threshold of the innovation gate, or None."""
        key = gate_key(self.gate_probability)
        return None if key is None else CHI2_3DOF[key]

    def noise_variance(self, times: FloatArray, positions: FloatArray) -> FloatArray:
        """The measurement noise standard deviation (m) per history, not a variance despite the name.

        ``noise_std`` when the front end was given one (at least 1e-6 m), otherwise estimated from the
        positions (:func:`~hybridtraj.estimators.noise.estimate_noise_std`, no lower than ``noise_floor``; with
        the gate, its test and ``min_outlier`` decide whether one wild sample, or a pair, is left out).

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing times (s); N >= 5 when the noise is estimated.
        positions : (B, N, 3) ndarray
            Measured positions (m).

        Returns
        -------
        (B,) ndarray
            Standard deviations (m), the same on each axis.

        Raises
        ------
        ValidationError
            The noise is to be estimated from fewer than 5 samples per history, or the arguments are not of
            those kinds.
        """
        times, positions, _, _ = checked_histories(times, positions)
        return self._noise_std(times, positions)

    def _noise_std(self, times: FloatArray, positions: FloatArray) -> FloatArray:
        """:meth:`noise_variance` on arguments already checked."""
        B = times.shape[0]
        if self.noise_std is not None:
            return np.full(B, max(float(self.noise_std), 1e-6))
        if times.shape[1] < MIN_SAMPLES_FOR_NOISE:
            raise ValidationError(
                f"estimating the measurement noise needs at least {MIN_SAMPLES_FOR_NOISE} samples; got "
                f"{times.shape[1]} (pass noise_std to the front end, or give a longer history)"
            )
        std = lookup(self, "noise", (times, positions))
        if std is None:
            std = noise_std_checked(times, positions, self.noise_floor, gate=self.gate, min_outlier=self.min_outlier)
            if np.isinf(std).any():  # finite positions whose squared residuals overflow
                b = int(np.argmax(np.isinf(std)))
                raise ValidationError(
                    f"positions must stay within about 1e150 m of each other for the noise estimate; got a spread "
                    f"of {np.ptp(positions[b]):.3g} m in history {b} (are they in metres?)"
                )
            remember(self, "noise", (times, positions), std)
        return std

    def _filter(
        self,
        times: FloatArray,
        z: FloatArray,
        std: FloatArray,
        q: FloatArray,
        observed: np.ndarray | None = None,
        initial: tuple[FloatArray, FloatArray] | None = None,
    ) -> FilterResult:
        if initial is None and self.gate is not None:
            initial = robust_initial_state(times, z, std, self.order, observed, max_gap=self.max_gap)
        return kalman_filter(
            times,
            z,
            KinematicModel(self.order, 1.0),
            std * std,
            observed=observed,
            q_scale=q,
            gate=self.gate,
            min_outlier=self.min_outlier,
            max_gap=self.max_gap,
            initial=initial,
            robust_restarts=self.gate is not None,
        )

    def select_density(self, times: FloatArray, positions: FloatArray, std: FloatArray) -> FloatArray:
        """The process density per history: fixed, or by maximum likelihood times ``responsiveness``.

        Parameters
        ----------
        times : (B, N) ndarray
            Strictly increasing times (s).
        positions : (B, N, 3) ndarray
            Measured positions (m).
        std : (B,) ndarray
            Measurement noise standard deviation per history (m), as :meth:`noise_variance` returns it.

        Returns
        -------
        (B,) ndarray
            Spectral density of the driving white noise: m^2/s^5 for "ca", m^2/s^3 for "cv".
        """
        times, positions, _, _ = checked_histories(times, positions)
        B = times.shape[0]
        std = as_float_array("std", std)
        check_shape("std", std, (B,), f"(one per history; B={B})")
        if not (np.isfinite(std).all() and (std > 0).all()):
            raise ValidationError(f"std must hold positive finite numbers; got {std}")
        return self._select_density(times, positions, std)

    def _select_density(self, times: FloatArray, positions: FloatArray, std: FloatArray) -> FloatArray:
        """:meth:`select_density` on arguments already checked."""
        B = times.shape[0]
        if not isinstance(self.process_density, str):
            return np.full(B, float(self.process_density))
        q = lookup(self, "density", (times, positions, std))
        if q is None:
            q = self._bank_density(times, positions, std)
            remember(self, "density", (times, positions, std), q)
        return q

    def _bank_density(self, times: FloatArray, positions: FloatArray, std: FloatArray) -> FloatArray:
        return bank_density(
            times,
            positions,
            std,
            self.order,
            gate=self.gate,
            min_outlier=self.min_outlier,
            max_gap=self.max_gap,
            responsiveness=self.responsiveness,
        )

    # ------------------------------------------------------------------ public
    def filter_last(
        self,
        times: FloatArray,
        positions: FloatArray,
        noise_std: FloatArray | None = None,
        density: FloatArray | None = None,
    ) -> LastState:
        """Filter B histories and return the state at each one's last sample.

        Parameters
        ----------
        times : (B, N)
            Strictly increasing times (s).
        positions : (B, N, 3)
            Measured positions (m).
        noise_std, density : (B,), optional
            The noise level and process density to use, as :meth:`noise_variance` and
            :meth:`select_density` return them (computed here when not given).
        """
        times, positions, noise_std, density = checked_histories(times, positions, noise_std, density)
        std = self._noise_std(times, positions) if noise_std is None else noise_std
        q = self._select_density(times, positions, std) if density is None else density
        last = lookup(self, "last", (times, positions, std, q))
        if last is None:
            res = self._filter(times, positions, std, q)
            last = LastState(times[:, -1].copy(), res.x_filt[:, -1], res.P_filt[:, -1], std, q)
        return last

    def smooth_at(
        self,
        times: FloatArray,
        positions: FloatArray,
        grid: FloatArray,
        noise_std: FloatArray | None = None,
        density: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Smoothed states of B histories at requested times, vectorised over the batch.

        Parameters
        ----------
        times : (B, N)
            Strictly increasing sample times (s).
        positions : (B, N, 3)
            Measured positions (m).
        grid : (B, M)
            Non-decreasing times (s) at which to report the state, at most the last sample time of each
            row. Grid times before a row's first sample get that sample's smoothed state propagated
            backwards by the motion model (a mean only; the covariance is the first sample's).
        noise_std, density : (B,), optional
            The noise level and process density to use, as :meth:`noise_variance` and
            :meth:`select_density` return them (computed here when not given).

        Returns
        -------
        mean : (B, M, 3, n)
        cov : (B, M, n, n)
        """
        mean, cov, _ = self.smooth_at_forced(times, positions, grid, noise_std, density)
        return mean, cov

    def smooth_at_forced(
        self,
        times: FloatArray,
        positions: FloatArray,
        grid: FloatArray,
        noise_std: FloatArray | None = None,
        density: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`smooth_at`, and per history the time of its last sample accepted by force (a jump the gate
        had to accept, where the smoother starts over: ``FilterResult.forced``).

        Parameters
        ----------
        times, positions, grid, noise_std, density
            As for :meth:`smooth_at`.

        Returns
        -------
        mean : (B, M, 3, n)
        cov : (B, M, n, n)
        forced_at : (B,)
            The time (s) of each history's last sample accepted by force, -inf where there is none.
        """
        times, positions, noise_std, density = checked_histories(times, positions, noise_std, density)
        B, N = times.shape
        grid = as_float_array("grid", grid)
        check_shape("grid", grid, (B, None), "(one row of times per history)", axes="M")
        check_finite("grid", grid, "the times asked for must be finite")
        t_end = times[:, -1:]
        late = grid > t_end + 1e-6 + 1e-12 * np.abs(t_end)  # beyond rounding (a grid built as last - k h)
        if late.any():
            b, m = (int(i) for i in np.argwhere(late)[0])
            raise ValidationError(
                f"grid must not pass its history's last sample; got {grid[b, m]} s at index {(b, m)}, after the "
                f"last sample of history {b} at {times[b, -1]} s (the front end does not extrapolate)"
            )
        if (np.diff(grid, axis=1) < 0).any():
            raise ValidationError("grid must be non-decreasing along each row; got a decreasing step")
        M = grid.shape[1]
        std = self._noise_std(times, positions) if noise_std is None else noise_std
        q = self._select_density(times, positions, std) if density is None else density
        g = np.maximum(grid, times[:, :1])
        # a grid time within COINCIDE of a sample is that sample's time: its state after the sample's update
        # whichever way the grid's rounding fell (where the smoother breaks, at a forced acceptance, the two
        # sides differ by metres), as the fused kernel merges them (hybridtraj.learned.fused)
        g = snap_to_samples(times, g)
        merged, z, observed = merge_grid(times, positions, g)
        res = self._filter(merged, z, std, q, observed)
        if active():  # the state at the last sample, for a filter_last on the same histories
            j = (N - 1) + np.sum(g < times[:, -1:], axis=1)  # where the last sample sits in the merged rows
            rows = np.arange(B)
            last = LastState(times[:, -1].copy(), res.x_filt[rows, j], res.P_filt[rows, j], std, q)
            remember(self, "last", (times, positions, std, q), last)
        forced_at = np.max(np.where(res.forced & observed, merged, -np.inf), axis=1)
        xs, Ps = rts_smooth(res)
        pick = ~observed  # grid entries, in grid order within each row
        mean = xs[pick].reshape(B, M, 3, self.order)
        cov = Ps[pick].reshape(B, M, self.order, self.order)
        before = grid < times[:, :1]
        if before.any():
            back = transition_matrix(grid - times[:, :1], self.order)  # exact for negative steps too
            first = mean[:, :1]  # the state at the first sample (grid clipped to it)
            mean = np.where(
                before[..., None, None], np.einsum("bmij,bmaj->bmai", back, np.broadcast_to(first, mean.shape)), mean
            )
        return mean, cov, forced_at

    def smooth(self, track: Track, times: object = None) -> StateEstimate:
        """Filter and smooth a whole track.

        With ``process_density="auto"`` the density is the median of the per-window choices over
        up to 64 windows of 2 s spread along the track, and the noise (when not given) is estimated on the
        whole track.

        Parameters
        ----------
        track : Track
            The measurements, N >= 5 samples when the noise is estimated.
        times : array_like (M,), optional
            Strictly increasing times (s) at which to report the smoothed state, within
            [track.times[0], track.times[-1]]; by default the track's own sample times. States
            between samples are exact smoother estimates (the grid points enter the filter as
            prediction-only steps), not interpolations; a time within :data:`COINCIDE` of a sample is
            that sample's (its state after its update), as in :meth:`smooth_at`.

        Returns
        -------
        StateEstimate
            Position, velocity and acceleration (zero for the "cv" model) with a 9x9 covariance.
        """
        if not isinstance(track, Track):
            raise TypeError(f"track must be a hybridtraj.Track; got {type(track).__name__}")
        t, p = track.times, track.positions
        std = self._noise_std(t[None], p[None])
        q = self._track_density(t, p, std)
        if times is None:
            res = self._filter(t[None], p[None], std, q)
            xs, Ps = rts_smooth(res)
            return self._to_estimate(t, xs[0], Ps[0])
        grid = as_float_array("times", times)
        check_shape("times", grid, (None,))
        check_finite("times", grid, "the times asked for must be finite")
        check_times("times", grid)
        slack = 1e-6 + 1e-12 * max(abs(t[0]), abs(t[-1]))  # rounding, as smooth_at (a grid built as t0 + k h)
        if grid[0] < t[0] - slack or grid[-1] > t[-1] + slack:
            raise ValidationError(
                f"times must lie within the track, [{t[0]}, {t[-1]}] s; got [{grid[0]}, {grid[-1]}] "
                "(use a forecaster to go beyond the last sample)"
            )
        request, grid = grid, np.clip(grid, t[0], t[-1])
        # a time within COINCIDE of a sample is that sample's, as in smooth_at: where the smoother breaks (a
        # restart, a forced acceptance) the state just before the sample is metres from the one after it
        grid = snap_to_samples(t[None], grid[None])[0]
        merged, z, observed = merge_grid(t[None], p[None], grid[None])
        res = self._filter(merged, z, std, q, observed)
        xs, Ps = rts_smooth(res)
        return self._to_estimate(request, xs[0][~observed[0]], Ps[0][~observed[0]])

    def _track_density(self, t: FloatArray, p: FloatArray, std: FloatArray) -> FloatArray:
        if not isinstance(self.process_density, str):
            return np.array([float(self.process_density)])
        # 2 s windows: at least 5 samples each, at most 64 windows spread along the track, at the rate of
        # the median step (a pause in the log would lower the mean rate, and with it the windows' span)
        rate = 1.0 / max(float(np.median(np.diff(t))), 1e-9) if t.shape[0] > 1 else 1.0
        n_win = int(min(max(MIN_SAMPLES_FOR_NOISE, round(2.0 * rate) + 1), t.shape[0]))
        starts = np.unique(np.linspace(0, t.shape[0] - n_win, min(64, t.shape[0] - n_win + 1)).astype(int))
        idx = starts[:, None] + np.arange(n_win)
        q = self._select_density(t[idx], p[idx], np.repeat(std, starts.shape[0]))
        return np.array([float(np.median(q))])

    @staticmethod
    def _to_estimate(t: FloatArray, xs: FloatArray, Ps: FloatArray) -> StateEstimate:
        N, _, n = xs.shape
        mean = np.zeros((N, 3, 3))
        mean[..., :n] = xs
        P3 = np.zeros((N, 3, 3))
        P3[:, :n, :n] = Ps
        # state order (p_xyz, v_xyz, a_xyz): block (i, j) is P_ij times the 3x3 identity over the axes
        cov = (P3[:, :, None, :, None] * np.eye(3)[None, None, :, None, :]).reshape(N, 9, 9)
        return StateEstimate(t, mean[..., 0], mean[..., 1], mean[..., 2], cov)
