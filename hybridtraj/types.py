"""Plain data types of the pipeline: a :class:`Track` goes in, a :class:`StateEstimate` comes out of the
front end, a :class:`Forecast` comes out of a forecaster.

All are frozen dataclasses validated on construction. Units are SI (metres, seconds, m/s, m/s^2); the
last axis of every vector quantity is (x, y, z) in the track's frame, z up unless the frame says otherwise.
Arrays are stored as read-only float64 copies, so a value, once built, cannot change under a caller.
Values compare (``==``) and hash by identity, as arrays have no single truth value: compare the fields with
``numpy.array_equal`` (or ``numpy.allclose``) to compare two values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._checks import forecast_ok
from ._jit import kernel_array
from ._validation import (
    FloatArray,
    as_float_array,
    check_covariance,
    check_finite,
    check_shape,
    check_times,
    describe,
)
from .exceptions import ValidationError

__all__ = ["Track", "StateEstimate", "Forecast"]

_NO_COV = np.zeros((0, 3, 3))


def _frozen(arr: FloatArray) -> FloatArray:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


class _ReadOnlyArrays:
    """Keeps a value's arrays read-only through ``pickle`` and ``copy.deepcopy`` (which rebuild them
    writable): the state is restored with every array frozen again."""

    def __setstate__(self, state: dict[str, object]) -> None:
        for k, v in state.items():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
            object.__setattr__(self, k, v)


@dataclass(frozen=True, eq=False)
class Track(_ReadOnlyArrays):
    """Timestamped 3-D positions of one vehicle.

    Guarantees: ``times`` has shape (N,), N >= 1, finite and strictly increasing (s);
    ``positions`` has shape (N, 3), finite (m); ``velocities`` is None or (N, 3) finite (m/s).

    Parameters
    ----------
    times : array_like, shape (N,)
        Sample times in seconds.
    positions : array_like, shape (N, 3)
        Positions in metres, columns x, y, z.
    velocities : array_like, shape (N, 3), optional
        Velocities in m/s where the source records them.
    frame : str
        Name of the coordinate frame, "ENU" (x east, y north, z up) by default.
    name : str
        A label, for example the file the track came from.
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray | None = None
    frame: str = "ENU"
    name: str = ""

    def __post_init__(self) -> None:
        t = as_float_array("times", self.times)
        check_shape("times", t, (None,))
        check_times("times", t, min_len=1)
        p = as_float_array("positions", self.positions)
        check_shape("positions", p, (t.shape[0], 3), f"to match times (N={t.shape[0]})")
        check_finite("positions", p)
        object.__setattr__(self, "times", _frozen(t))
        object.__setattr__(self, "positions", _frozen(p))
        if self.velocities is not None:
            v = as_float_array("velocities", self.velocities)
            check_shape("velocities", v, (t.shape[0], 3), f"to match times (N={t.shape[0]})")
            check_finite("velocities", v)
            object.__setattr__(self, "velocities", _frozen(v))
        if not isinstance(self.frame, str) or not self.frame:
            raise TypeError(f"frame must be a non-empty string; got {self.frame!r}")
        if not isinstance(self.name, str):
            raise TypeError(f"name must be a string; got {self.name!r}")

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, in seconds."""
        return float(self.times[-1] - self.times[0])

    def slice_time(self, start: float, stop: float) -> Track:
        """The samples with ``start <= t < stop``, as a new track (with their velocities, frame and name).

        Parameters
        ----------
        start : float
            First time kept (s), inclusive.
        stop : float
            End of the span (s), exclusive.

        Raises
        ------
        TypeError
            ``start`` or ``stop`` is not a real number.
        ValidationError
            ``start`` or ``stop`` is NaN, or no sample lies in [start, stop).
        """
        for nm, v in (("start", start), ("stop", stop)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"slice_time: {nm} must be a real number (s); got {describe(v)}")
            if math.isnan(v):
                raise ValidationError(f"slice_time: {nm} must be a time (s), not NaN; got {v!r}")
        keep = (self.times >= start) & (self.times < stop)
        if not keep.any():
            raise ValidationError(
                f"slice_time: no samples in [{start}, {stop}); the track spans [{self.times[0]}, {self.times[-1]}]"
            )
        vel = None if self.velocities is None else self.velocities[keep]
        return Track(self.times[keep], self.positions[keep], vel, self.frame, self.name)


@dataclass(frozen=True, eq=False)
class StateEstimate(_ReadOnlyArrays):
    """Kinematic state estimates with covariance, as the front end returns them.

    Guarantees: ``times`` (N,) strictly increasing; ``position``, ``velocity``, ``acceleration`` (N, 3);
    ``covariance`` (N, 9, 9), symmetric positive semi-definite, state order
    (px, py, pz, vx, vy, vz, ax, ay, az). Units m, m/s, m/s^2.

    Parameters
    ----------
    times : array_like, shape (N,)
        Times of the estimates (s).
    position : array_like, shape (N, 3)
        Positions (m).
    velocity : array_like, shape (N, 3)
        Velocities (m/s).
    acceleration : array_like, shape (N, 3)
        Accelerations (m/s^2); zero from a constant-velocity front end.
    covariance : array_like, shape (N, 9, 9)
        Covariance of the full state, in the order above.
    """

    times: FloatArray
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    covariance: FloatArray

    def __post_init__(self) -> None:
        t = as_float_array("times", self.times)
        check_shape("times", t, (None,))
        check_times("times", t)
        n = t.shape[0]
        for nm in ("position", "velocity", "acceleration"):
            a = as_float_array(nm, getattr(self, nm))
            check_shape(nm, a, (n, 3), f"to match times (N={n})")
            check_finite(nm, a)
            object.__setattr__(self, nm, _frozen(a))
        c = as_float_array("covariance", self.covariance)
        check_shape("covariance", c, (n, 9, 9), f"to match times (N={n})")
        check_covariance("covariance", c)
        object.__setattr__(self, "times", _frozen(t))
        object.__setattr__(self, "covariance", _frozen(c))

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def position_cov(self) -> FloatArray:
        """Position covariance, shape (N, 3, 3), m^2."""
        return self.covariance[:, 0:3, 0:3]

    @property
    def velocity_cov(self) -> FloatArray:
        """Velocity covariance, shape (N, 3, 3), (m/s)^2."""
        return self.covariance[:, 3:6, 3:6]

    @property
    def acceleration_cov(self) -> FloatArray:
        """Acceleration covariance, shape (N, 3, 3), (m/s^2)^2."""
        return self.covariance[:, 6:9, 6:9]


@dataclass(frozen=True, eq=False)
class Forecast(_ReadOnlyArrays):
    """Predicted future positions and velocities, with a position covariance per forecast point.

    One forecast has ``times`` (H,), ``positions`` and ``velocities`` (H, 3), ``position_cov`` (H, 3, 3);
    a batch adds a leading axis B to each. ``position_cov`` may be None for a method without
    uncertainty. ``times`` are absolute (the same clock as the input), strictly increasing along H.

    Parameters
    ----------
    times : array_like, shape (H,) or (B, H)
        Forecast times (s).
    positions : array_like, shape (..., H, 3)
        Forecast positions (m), finite.
    velocities : array_like, shape (..., H, 3)
        Forecast velocities (m/s), finite.
    position_cov : array_like, shape (..., H, 3, 3), or None
        Position covariance of each point (m^2), symmetric positive semi-definite; None for a method
        without uncertainty.
    method : str
        Name of the method that made the forecast (non-empty).
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    position_cov: FloatArray | None
    method: str

    def __post_init__(self) -> None:
        t = as_float_array("times", self.times)
        if t.ndim not in (1, 2):
            raise ValidationError(f"times must have shape (H,) or (B, H); got {t.shape}")
        lead = t.shape
        arrays = {}
        for nm in ("positions", "velocities"):
            arrays[nm] = as_float_array(nm, getattr(self, nm))
            check_shape(nm, arrays[nm], (*lead, 3), f"to match times {lead}")
        c = None
        if self.position_cov is not None:
            c = as_float_array("position_cov", self.position_cov)
            check_shape("position_cov", c, (*lead, 3, 3), f"to match times {lead}")
        if not isinstance(self.method, str) or not self.method:
            raise TypeError(f"method must be a non-empty string; got {self.method!r}")
        pos, vel = arrays["positions"], arrays["velocities"]
        flat_cov = _NO_COV if c is None else c.reshape(-1, 3, 3)
        if t.size == 0 or not forecast_ok(  # one compilation (_jit.kernel_array)
            kernel_array(t.reshape(-1, t.shape[-1])),
            kernel_array(pos.reshape(-1, 3)),
            kernel_array(vel.reshape(-1, 3)),
            kernel_array(flat_cov),
            c is not None,
        ):
            # something is wrong: the checks below find it and say what (the compiled test is an all-clear)
            check_times("times", t, forecast=True)
            # a forecast's own values: what made them is at fault, not a sample (the inputs were checked)
            hint = f"a forecast of {self.method!r}: its model or its arithmetic overflowed, or it was built so"
            check_finite("positions", pos, hint)
            check_finite("velocities", vel, hint)
            if c is not None:
                check_covariance("position_cov", c, hint=hint)
        object.__setattr__(self, "positions", _frozen(pos))
        object.__setattr__(self, "velocities", _frozen(vel))
        if c is not None:
            object.__setattr__(self, "position_cov", _frozen(c))
        object.__setattr__(self, "times", _frozen(t))

    @classmethod
    def _derived(
        cls, times: FloatArray, positions: FloatArray, velocities: FloatArray, cov: FloatArray | None, method: str
    ) -> Forecast:
        """A forecast from parts of forecasts that were validated when they were built (a slice of a batch,
        a validated forecast moved by a finite offset, validated rows put together): the arrays are
        copied and frozen as by the constructor, and not checked again. For the library's own use."""
        f = object.__new__(cls)
        object.__setattr__(f, "times", _frozen(times))
        object.__setattr__(f, "positions", _frozen(positions))
        object.__setattr__(f, "velocities", _frozen(velocities))
        object.__setattr__(f, "position_cov", None if cov is None else _frozen(cov))
        object.__setattr__(f, "method", method)
        return f

    @property
    def is_batch(self) -> bool:
        """True when the forecast carries a leading batch axis."""
        return self.times.ndim == 2

    @property
    def horizon(self) -> int:
        """Number of forecast points H."""
        return int(self.times.shape[-1])

    def __len__(self) -> int:
        return int(self.times.shape[0]) if self.is_batch else 1

    def __getitem__(self, index: int) -> Forecast:
        """One forecast of a batch."""
        if not self.is_batch:
            raise TypeError("only a batch Forecast (times of shape (B, H)) can be indexed")
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"a batch Forecast is indexed by an integer (one history); got {type(index).__name__}")
        i = int(index)  # a row of a validated batch is a valid forecast: it is not checked again
        cov = None if self.position_cov is None else self.position_cov[i]
        return Forecast._derived(self.times[i], self.positions[i], self.velocities[i], cov, self.method)
