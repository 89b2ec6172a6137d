"""Quadrotor physics: the model (CasADi, RK4), a PX4-like cascaded controller (gains from
python-control), a vectorised simulator, and the ``quadrotor`` forecaster (moving-horizon fit with
IPOPT, then a rollout). The only subpackage that imports casadi; the simulator itself is NumPy, and
importing :mod:`hybridtraj.physics` does not load casadi until a CasADi name is used."""

from __future__ import annotations

from typing import Any

from .params import G, QuadrotorParams, random_params

__all__ = [
    "G",
    "QuadrotorParams",
    "random_params",
    "QuadrotorModel",
    "ControllerGains",
    "design_gains",
    "random_gains",
    "fly",
    "QuadrotorFlights",
    "QuadrotorForecaster",
    "MovingHorizonEstimator",
]

_LAZY = {
    "QuadrotorModel": ".model",
    "ControllerGains": ".control",
    "design_gains": ".control",
    "random_gains": ".control",
    "fly": ".simulator",
    "QuadrotorFlights": ".simulator",
    "QuadrotorForecaster": ".forecaster",
    "MovingHorizonEstimator": ".mhe",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
