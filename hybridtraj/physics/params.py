"""Physical parameters of a quadrotor, for one vehicle or a batch of vehicles.

Units are SI. The thrust is the collective of the four rotors along the body z axis; the model works
with the mass-normalised collective ``c = T / m`` (m/s^2), so the mass matters only where a thrust in
newtons is asked for. Drag is linear rotor drag in the body frame (the dominant aerodynamic effect of a
multirotor below ~15 m/s, proportional to the airspeed): ``-R diag(d_xy, d_xy, d_z) R^T v``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .._validation import FloatArray, as_float_array, check_finite, check_int, check_rng
from ..exceptions import ValidationError

__all__ = ["G", "QuadrotorParams", "random_params"]

#: Standard gravity (m/s^2).
G = 9.81

#: Unit of each parameter, for the messages.
_UNITS: dict[str, str] = {
    "mass": " kg",
    "drag_xy": " 1/s",
    "drag_z": " 1/s",
    "thrust_to_weight": "",
    "max_tilt": " rad",
    "max_rate": " rad/s",
    "rate_time_constant": " s",
}

#: Allowed range of each parameter: (low, high), inclusive.
_RANGES: dict[str, tuple[float, float]] = {
    "mass": (1e-3, 1e3),
    "drag_xy": (0.0, 5.0),
    "drag_z": (0.0, 5.0),
    "thrust_to_weight": (1.05, 10.0),
    "max_tilt": (np.deg2rad(5.0), np.deg2rad(85.0)),
    "max_rate": (0.1, 50.0),
    "rate_time_constant": (1e-3, 1.0),
}


@dataclass(frozen=True)
class QuadrotorParams:
    """Parameters of one quadrotor (floats) or of a batch of F quadrotors (arrays of shape (F,)).

    Each parameter is a float or an array of shape (F,) (all arrays of one shape), finite and within its
    allowed range (checked on construction).

    Attributes
    ----------
    mass : float or (F,) ndarray
        Mass (kg), in [1e-3, 1e3].
    drag_xy, drag_z : float or (F,) ndarray
        Linear rotor-drag coefficients along the body x/y and z axes (1/s), in [0, 5].
    thrust_to_weight : float or (F,) ndarray
        Maximum collective thrust over weight, in [1.05, 10].
    max_tilt : float or (F,) ndarray
        Largest angle between the body z axis and the vertical that the controller commands (rad), in
        [5, 85] degrees.
    max_rate : float or (F,) ndarray
        Limit of each commanded body rate (rad/s), in [0.1, 50].
    rate_time_constant : float or (F,) ndarray
        First-order time constant of the body-rate loop (motors and rate controller) (s), in [1e-3, 1].
    """

    mass: float | FloatArray = 1.0
    drag_xy: float | FloatArray = 0.2
    drag_z: float | FloatArray = 0.1
    thrust_to_weight: float | FloatArray = 2.5
    max_tilt: float | FloatArray = float(np.deg2rad(40.0))
    max_rate: float | FloatArray = 6.0
    rate_time_constant: float | FloatArray = 0.04

    def __post_init__(self) -> None:
        shape: tuple[int, ...] | None = None
        for f in fields(self):
            value = getattr(self, f.name)
            arr = as_float_array(f.name, value)
            check_finite(f.name, arr)
            if arr.ndim > 1:
                raise ValidationError(f"{f.name} must be a float or an array of shape (F,); got shape {arr.shape}")
            lo, hi = _RANGES[f.name]
            if np.any(arr < lo) or np.any(arr > hi):
                bad = arr[(arr < lo) | (arr > hi)].ravel()[0]
                hint = ""
                if f.name == "max_tilt" and np.rad2deg(lo) <= bad <= np.rad2deg(hi):  # degrees, not radians
                    hint = f" (an angle in degrees? give np.deg2rad({bad:g}) = {np.deg2rad(bad):g} rad)"
                unit = _UNITS[f.name]
                raise ValidationError(f"{f.name} must lie in [{lo:g}, {hi:g}]{unit}; got {bad:g}{unit}{hint}")
            if arr.ndim == 1:
                if arr.size == 0:  # no vehicle: broadcast and select read a batch of 0 as a single vehicle
                    raise ValidationError(f"{f.name} must hold at least one vehicle; got an empty array")
                if shape is not None and arr.shape != shape:
                    raise ValidationError(
                        f"{f.name} must have the batch shape {shape} of the other parameters; got {arr.shape}"
                    )
                shape = arr.shape
            object.__setattr__(self, f.name, arr if arr.ndim == 1 else float(arr))

    @property
    def batch(self) -> int | None:
        """The number F of vehicles, or None for a single vehicle."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                return int(value.shape[0])
        return None

    @property
    def max_collective(self) -> float | FloatArray:
        """Largest mass-normalised collective thrust (m/s^2)."""
        return self.thrust_to_weight * G

    def broadcast(self, F: int) -> QuadrotorParams:
        """Every parameter as an array of shape (F,).

        Parameters
        ----------
        F : int
            Number of vehicles; a batch must already hold F.
        """
        F = check_int("F", F, 1)
        if self.batch not in (None, F):
            raise ValidationError(f"params hold {self.batch} vehicles; {F} were asked for")
        return QuadrotorParams(
            **{f.name: np.broadcast_to(getattr(self, f.name), (F,)).astype(float) for f in fields(self)}
        )

    def select(self, index: int | slice | np.ndarray) -> QuadrotorParams:
        """The vehicle(s) at ``index`` of a batch (a single vehicle for an int).

        Parameters
        ----------
        index : int, slice or ndarray
            NumPy index into the batch axis (F,); a single vehicle counts as a batch of one.
        """
        b = self.broadcast(1 if self.batch is None else self.batch)
        return QuadrotorParams(**{f.name: getattr(b, f.name)[index] for f in fields(self)})

    def as_dict(self) -> dict[str, float | FloatArray]:
        """The parameters as a dict, field name to value (float or (F,) array)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def random_params(rng: np.random.Generator, F: int) -> QuadrotorParams:
    """F vehicles drawn from ranges spanning small indoor quadrotors, camera drones and racers.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the draws.
    F : int
        Number of vehicles.

    Returns
    -------
    QuadrotorParams
        A batch of F: mass log-uniform in [0.03, 3] kg; uniform drag_xy in [0.05, 0.4] and drag_z in
        [0.02, 0.2] 1/s, thrust_to_weight in [1.6, 4], max_tilt in [25, 55] degrees, max_rate in [3, 12]
        rad/s, rate_time_constant in [0.02, 0.08] s.
    """
    check_rng(rng)
    check_int("F", F, 1)
    return QuadrotorParams(
        mass=np.exp(rng.uniform(np.log(0.03), np.log(3.0), F)),
        drag_xy=rng.uniform(0.05, 0.4, F),
        drag_z=rng.uniform(0.02, 0.2, F),
        thrust_to_weight=rng.uniform(1.6, 4.0, F),
        max_tilt=np.deg2rad(rng.uniform(25.0, 55.0, F)),
        max_rate=rng.uniform(3.0, 12.0, F),
        rate_time_constant=rng.uniform(0.02, 0.08, F),
    )
