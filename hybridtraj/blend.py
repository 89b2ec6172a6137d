"""Blending two forecasters by their own uncertainty: a learned model that is unsure leans on physics.

At every forecast point the two forecasts (p1, C1) and (p2, C2) are mixed with the inverse-variance
weight of the first,

    w = tr C2 / (tr C1 + tr C2),      p = w p1 + (1 - w) p2,

and the covariance is that of the two-component Gaussian mixture with weights (w, 1 - w),

    C = w C1 + (1 - w) C2 + w (1 - w) (p1 - p2)(p1 - p2)^T,

which is honest about the disagreement: when the two forecasts part, the ellipsoid covers both.

With ``anchor=True`` the forecast keeps the first forecaster's mean and reports the second moment of the
same mixture about it,

    p = p1,      C = w C1 + (1 - w) (C2 + (p2 - p1)(p2 - p1)^T),

so the physics forecast widens the ellipsoid where the two part but no longer moves the mean.

Averaging forecasts with equal weights is the same mixture with weights 1/K (:func:`mixture`): over mirror
images of the input (:class:`MirrorAveragedForecaster`) or over networks trained apart
(:class:`EnsembleForecaster`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from contextlib import nullcontext

import numpy as np

from ._checks import forecast_ok
from ._jit import kernel_array, njit
from ._validation import FloatArray, as_float_array, check_name, describe
from .estimators.sharing import shared_passes
from .exceptions import ValidationError
from .forecaster import Forecaster, Wrapper, needed_history, pass_frame, reset_forecasters, warm_starts
from .types import Forecast

__all__ = ["BlendedForecaster", "MirrorAveragedForecaster", "EnsembleForecaster", "mixture"]


def _member(f: Forecast, future_times: FloatArray, who: str, need_cov: bool = True) -> Forecast:
    """A member's forecast, held to the times it was asked for: a batch at ``future_times`` (a forecast at other
    times, or of one history only, cannot be mixed point by point with the others'), with a covariance where
    ``need_cov``."""
    fut = np.asarray(future_times, dtype=np.float64)
    t = f.times
    if t.shape != fut.shape or not np.all(np.abs(t - fut) <= 1e-9 + 1e-14 * np.abs(fut)):
        got = f"shape {t.shape}" if t.shape != fut.shape else "other times"
        raise ValidationError(
            f"{who} must forecast at the future_times it is given (shape {fut.shape}); got a forecast at {got} "
            f"from {f.method!r}"
        )
    if need_cov and f.position_cov is None:
        raise ValidationError(f"{who} must return a position covariance; {f.method!r} returned none")
    return f


class BlendedForecaster:
    """Uncertainty-weighted blend of a ``primary`` and a ``fallback`` forecaster (see module docstring).

    Parameters
    ----------
    primary, fallback : Forecaster
        Both must return a position covariance.
    name : str
        Method name in tables.
    shared_frontend : bool
        Run both forecasts inside one :func:`~hybridtraj.estimators.sharing.shared_passes` block, so that
        a front end both forecasters use filters each history once (the same forecasts, to rounding).
    anchor : bool
        Keep the primary's mean (positions and velocities) and report the mixture's second moment about
        it (see module docstring).
    """

    def __init__(
        self,
        primary: Forecaster,
        fallback: Forecaster,
        name: str = "blend",
        shared_frontend: bool = True,
        anchor: bool = False,
    ) -> None:
        for arg, f in (("primary", primary), ("fallback", fallback)):
            if not isinstance(f, Forecaster):
                raise TypeError(f"{arg} must follow the Forecaster protocol; got {type(f).__name__}")
        self.primary = primary
        self.fallback = fallback
        self.name = check_name(name)
        if not isinstance(shared_frontend, bool):
            raise ValidationError(f"shared_frontend must be True or False; got {describe(shared_frontend)}")
        self.shared_frontend = shared_frontend
        if not isinstance(anchor, bool):
            raise ValidationError(f"anchor must be True or False; got {anchor!r}")
        self.anchor = anchor

    def reset(self) -> None:
        """Forget any warm start of the two forecasters (a new stream)."""
        reset_forecasters(self.primary, self.fallback)

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Pass the frame of the next call's histories on (see ``QuadrotorForecaster.set_frame``)."""
        pass_frame(t_ref, p_ref, self.primary, self.fallback)

    @property
    def min_samples(self) -> int:
        """The larger of the two forecasters' minimum history lengths."""
        return max(int(self.primary.min_samples), int(self.fallback.min_samples))

    @property
    def min_history(self) -> float | None:
        """Seconds of history the two forecasters' fits need (None: neither fits a window)."""
        return needed_history(self.primary, self.fallback)

    @property
    def warm_starts(self) -> bool:
        """Whether either forecaster starts from its previous solution (see ``forecaster.warm_starts``)."""
        return warm_starts(self.primary, self.fallback)

    def __repr__(self) -> str:
        anchor = ", anchor=True" if self.anchor else ""
        return f"BlendedForecaster(primary={self.primary!r}, fallback={self.fallback!r}{anchor})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        with shared_passes() if self.shared_frontend else nullcontext():
            a = self.primary.predict(times, positions, future_times)
            b = self.fallback.predict(times, positions, future_times)
        _member(a, future_times, "primary")  # names the forecaster that answered at other times or without one
        _member(b, future_times, "fallback")
        if a.position_cov is None or b.position_cov is None:  # (refused by _member: for the type checker)
            raise ValidationError("both forecasters of a blend must return a position covariance")
        ta = np.trace(a.position_cov, axis1=-2, axis2=-1)
        tb = np.trace(b.position_cov, axis1=-2, axis2=-1)
        total = ta + tb
        # two certain forecasts (zero traces, custom forecasters only) count equally, not all on the fallback
        w = np.where(total > 0, tb / np.where(total > 0, total, 1.0), 0.5)[..., None]
        if self.anchor:
            d = b.positions - a.positions
            w2 = w[..., None]
            cov = w2 * a.position_cov + (1 - w2) * (b.position_cov + d[..., :, None] * d[..., None, :])
            return Forecast(future_times, a.positions, a.velocities, cov, self.name)
        pos = w * a.positions + (1 - w) * b.positions
        vel = w * a.velocities + (1 - w) * b.velocities
        d = a.positions - b.positions
        w2 = w[..., None]
        cov = w2 * a.position_cov + (1 - w2) * b.position_cov + w2 * (1 - w2) * d[..., :, None] * d[..., None, :]
        return Forecast(future_times, pos, vel, cov, self.name)


#: The reflections :class:`MirrorAveragedForecaster` knows: the axes whose sign each one flips.
MIRRORS = {"y": (1.0, -1.0, 1.0), "z": (1.0, 1.0, -1.0), "yz": (1.0, -1.0, -1.0)}


class MirrorAveragedForecaster(Wrapper):
    """A forecaster averaged over reflections of its input: the mean of its forecast of the histories and
    of its forecasts of the mirrored histories, each mirrored back.

    Flight has no handedness: a turn to the left mirrored in a vertical plane is a turn to the right, so a
    forecaster of free flight should commute with that reflection. A trained network does only
    approximately; averaging over the reflection makes it exact and, like an ensemble of two, averages
    away part of its error (the networks' errors on a history and on its mirror image are not the same).
    A linear forecaster (cv, ca, polynomial fits) already commutes with reflections: the average changes
    nothing there but the cost.

    Parameters
    ----------
    forecaster : Forecaster
        The forecaster to average; it runs once per history and once more per mirror.
    mirrors : sequence of str
        Reflections of the input, from :data:`MIRRORS`: "y" (a vertical plane: every vertical plane gives
        the same forecast for a forecaster that is invariant to yaw, as the heading-frame network is), "z"
        (the horizontal plane: not a symmetry of flight under gravity, offered for measurement) and "yz"
        (both).
    name : str
        Method name in tables.

    The covariance is that of the equal-weight mixture of the forecasts (each mirrored back):
    ``mean(C_i) + mean((p_i - p)(p_i - p)^T)``, or None when the forecaster gives none.
    """

    def __init__(self, forecaster: Forecaster, mirrors: tuple[str, ...] = ("y",), name: str = "mirrored") -> None:
        if not isinstance(forecaster, Forecaster):
            raise TypeError(f"forecaster must follow the Forecaster protocol; got {type(forecaster).__name__}")
        bad_arg = ValidationError(
            f"mirrors must be distinct names from {sorted(MIRRORS)}, at least one; got {describe(mirrors)}"
        )
        if isinstance(mirrors, str):
            mirrors = (mirrors,)  # "yz" is one mirror, not two
        elif isinstance(mirrors, (list, tuple)):
            mirrors = tuple(mirrors)
        else:
            raise bad_arg
        bad = [m for m in mirrors if not isinstance(m, str) or m not in MIRRORS]
        if not mirrors or bad or len(set(mirrors)) != len(mirrors):
            raise ValidationError(
                f"mirrors must be distinct names from {sorted(MIRRORS)}, at least one; got {mirrors!r}"
            )
        self.forecaster = forecaster
        self.mirrors = mirrors
        self.name = check_name(name)
        self._signs = [np.asarray(MIRRORS[m]) for m in mirrors]
        # a forecaster that warm-starts across calls gets one copy per mirror image, so that each copy's warm
        # start follows one image of the stream, not the other images' solutions
        warm = warm_starts(forecaster)
        self._images = [copy.deepcopy(forecaster) for _ in mirrors] if warm else [forecaster] * len(mirrors)
        self._frame: tuple[FloatArray, FloatArray] | None = None

    def reset(self) -> None:
        """Forget any warm start of the forecaster and its mirror images' copies (a new stream)."""
        reset_forecasters(self.forecaster, *(f for f in self._images if f is not self.forecaster))
        self._frame = None

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Pass the frame of the next call's histories on (see ``QuadrotorForecaster.set_frame``): as it is to
        the forecaster, mirrored to each mirror image's copy."""
        self._frame = (np.asarray(t_ref, dtype=np.float64), np.asarray(p_ref, dtype=np.float64))

    @property
    def min_samples(self) -> int:
        """The forecaster's minimum history length."""
        return int(self.forecaster.min_samples)

    def __repr__(self) -> str:
        return f"MirrorAveragedForecaster({self.forecaster!r}, mirrors={self.mirrors!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        p = np.asarray(positions, dtype=np.float64)
        frame, self._frame = self._frame, None
        if frame is not None:
            pass_frame(frame[0], frame[1], self.forecaster)
        first = _member(self.forecaster.predict(times, p, future_times), future_times, "forecaster", need_cov=False)
        pos, vel, cov = [first.positions], [first.velocities], [first.position_cov]
        for s, image in zip(self._signs, self._images, strict=True):
            if frame is not None and image is not self.forecaster:
                pass_frame(frame[0], frame[1] * s, image)
            f = _member(image.predict(times, p * s, future_times), future_times, "forecaster", need_cov=False)
            pos.append(f.positions * s)
            vel.append(f.velocities * s)
            cov.append(None if f.position_cov is None else f.position_cov * (s[:, None] * s[None, :]))
        mean, mean_vel, out_cov = mixture(pos, vel, cov)
        return Forecast(first.times, mean, mean_vel, out_cov, self.name)


def mixture(
    positions: list[FloatArray], velocities: list[FloatArray], covs: list[FloatArray | None]
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The equal-weight Gaussian mixture of K forecasts' positions, velocities (each (..., 3)) and position
    covariances (each (..., 3, 3), or None): the mean position and velocity, and the mean covariance plus
    the spread of the positions about their mean, ``mean(C_i) + mean((p_i - p)(p_i - p)^T)`` (None when any
    forecast has none). Each list is a list or tuple (or an array along its first axis); every position and
    velocity has the first position's shape, every covariance that shape plus (3,), all finite."""
    for arg, value in (("positions", positions), ("velocities", velocities), ("covs", covs)):
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise TypeError(f"{arg} must be a list or tuple of per-forecast arrays; got {describe(value)}")
    if not len(positions) or len(velocities) != len(positions) or len(covs) != len(positions):
        raise ValidationError(
            "mixture needs one velocity and one covariance (or None) per position, at least one forecast; got "
            f"{len(positions)} positions, {len(velocities)} velocities and {len(covs)} covariances"
        )
    pos = [as_float_array(f"positions[{i}]", q) for i, q in enumerate(positions)]
    shape = pos[0].shape
    if not shape or shape[-1] != 3:
        raise ValidationError(f"positions[0] must have shape (..., 3); got {shape}")
    vel = [as_float_array(f"velocities[{i}]", q) for i, q in enumerate(velocities)]
    cs = [None if c is None else as_float_array(f"covs[{i}]", c) for i, c in enumerate(covs)]
    for arg, arrays, want in (("positions", pos, shape), ("velocities", vel, shape), ("covs", cs, shape + (3,))):
        for i, q in enumerate(arrays):
            if q is None:
                continue
            if q.shape != want:
                raise ValidationError(
                    f"{arg}[{i}] must have shape {want} to match positions[0]; got {q.shape} (every forecast of a "
                    "mixture is at the same points)"
                )
            if not np.isfinite(q).all():
                raise ValidationError(f"{arg}[{i}] must be finite; got {int(np.sum(~np.isfinite(q)))} NaN or inf")
    positions, velocities, covs = pos, vel, cs
    mean = np.mean(positions, axis=0)
    out_cov = None
    if all(c is not None for c in covs):
        spread = np.mean([(q - mean)[..., :, None] * (q - mean)[..., None, :] for q in positions], axis=0)
        out_cov = np.mean([c for c in covs if c is not None], axis=0) + spread
    return mean, np.mean(velocities, axis=0), out_cov


@njit(error_model="numpy")
def _mix(pos, vel, cov, out_pos, out_vel, out_cov):  # noqa: ANN001, ANN202
    """:func:`mixture` compiled, for K forecasts of R points: pos, vel (K, R, 3), cov (K, R, 3, 3) into
    out_pos, out_vel (R, 3) and out_cov (R, 3, 3), equal to it to rounding."""
    K, R = pos.shape[0], pos.shape[1]
    d = np.empty((K, 3))
    for r in range(R):
        for a in range(3):
            sp = 0.0
            sv = 0.0
            for k in range(K):
                sp += pos[k, r, a]
                sv += vel[k, r, a]
            out_pos[r, a] = sp / K
            out_vel[r, a] = sv / K
            for k in range(K):
                d[k, a] = pos[k, r, a] - out_pos[r, a]
        for a in range(3):
            for b in range(3):
                sc = 0.0
                ss = 0.0
                for k in range(K):
                    sc += cov[k, r, a, b]
                    ss += d[k, a] * d[k, b]
                out_cov[r, a, b] = sc / K + ss / K


class EnsembleForecaster:
    """The equal-weight mixture of several forecasters: a deep ensemble when they are networks trained
    apart (other seeds, other mixes of simulated flight).

    Networks trained apart err apart on flight unlike what trained them; their mean errs less than each,
    and their disagreement is uncertainty no single network reports. The forecast is the mean of the
    members' forecasts and the covariance that of their equal-weight Gaussian mixture (:func:`mixture`),
    so the 95% ellipsoid widens where the members part.

    Parameters
    ----------
    forecasters : sequence of Forecaster
        The members (at least two); each returns a position covariance. Each runs once per call, so a
        forecast costs the sum of theirs.
    name : str
        Method name in tables.
    """

    def __init__(self, forecasters: Sequence[Forecaster], name: str = "ensemble") -> None:
        members = tuple(forecasters) if isinstance(forecasters, (list, tuple)) else None
        if members is None or len(members) < 2:
            raise ValidationError(
                "forecasters must be a list or tuple of at least two forecasters; got "
                + (f"{len(members)}" if members is not None else type(forecasters).__name__)
            )
        for i, f in enumerate(members):
            if not isinstance(f, Forecaster):
                raise TypeError(f"forecasters[{i}] must follow the Forecaster protocol; got {type(f).__name__}")
        self.members = members
        self.name = check_name(name)

    def reset(self) -> None:
        """Forget any warm start of the members (a new stream)."""
        reset_forecasters(*self.members)

    def set_frame(self, t_ref: FloatArray, p_ref: FloatArray) -> None:
        """Pass the frame of the next call's histories on (see ``QuadrotorForecaster.set_frame``)."""
        pass_frame(t_ref, p_ref, *self.members)

    @property
    def min_samples(self) -> int:
        """The largest of the members' minimum history lengths."""
        return max(int(f.min_samples) for f in self.members)

    @property
    def min_history(self) -> float | None:
        """Seconds of history the members' fits need (None: none fits a window)."""
        return needed_history(*self.members)

    @property
    def warm_starts(self) -> bool:
        """Whether any member starts from its previous solution (see ``forecaster.warm_starts``)."""
        return warm_starts(*self.members)

    def __repr__(self) -> str:
        return f"EnsembleForecaster({list(self.members)!r})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        out = self._predict_arrays(times, positions, future_times)
        if out is not None:
            return Forecast._derived(future_times, *out, self.name)
        fs = [f.predict(times, positions, future_times) for f in self.members]
        if any(f.position_cov is None for f in fs):
            raise ValidationError("every member of an ensemble must return a position covariance")
        fs = [_member(f, future_times, f"forecasters[{i}]") for i, f in enumerate(fs)]
        pos, vel, cov = mixture([f.positions for f in fs], [f.velocities for f in fs], [f.position_cov for f in fs])
        return Forecast(future_times, pos, vel, cov, self.name)

    def _predict_arrays(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The arrays of :meth:`predict` when every member computes its forecast as checked arrays (the fused
        forecaster does), else None (then :meth:`predict` builds and checks each member's Forecast)."""
        raws = [getattr(f, "_predict_arrays", None) for f in self.members]
        fast = [r for r in raws if r is not None]
        if len(fast) < len(raws):  # a member without the fast path: decided before any member runs
            return None
        parts = []
        for raw in fast:
            out = raw(times, positions, future_times)
            if out is None:  # a member's forecast fails a check: predict() runs the checked path to name it
                return None
            parts.append(out)
        shape = parts[0][0].shape
        if any(q[0].shape != shape for q in parts):
            return None
        pos, vel, cov = np.empty(shape), np.empty(shape), np.empty(shape + (3,))
        _mix(
            np.stack([q[0].reshape(-1, 3) for q in parts]),
            np.stack([q[1].reshape(-1, 3) for q in parts]),
            np.stack([q[2].reshape(-1, 3, 3) for q in parts]),
            pos.reshape(-1, 3),
            vel.reshape(-1, 3),
            cov.reshape(-1, 3, 3),
        )
        fut = kernel_array(future_times, np.float64)  # (pos, vel and cov are fresh: already kernel arrays)
        if not forecast_ok(
            fut.reshape(-1, fut.shape[-1]), pos.reshape(-1, 3), vel.reshape(-1, 3), cov.reshape(-1, 3, 3), True
        ):
            return None
        return pos, vel, cov
