"""The Kalman front end: motion models, the batched filter and smoother, noise estimation."""

from .frontend import KalmanFrontEnd, LastState
from .kalman import FilterResult, kalman_filter
from .motion import ConstantAcceleration, ConstantVelocity, KinematicModel, process_noise, transition_matrix
from .noise import estimate_noise_std
from .smoother import rts_smooth

__all__ = [
    "KalmanFrontEnd",
    "LastState",
    "FilterResult",
    "kalman_filter",
    "rts_smooth",
    "KinematicModel",
    "ConstantVelocity",
    "ConstantAcceleration",
    "transition_matrix",
    "process_noise",
    "estimate_noise_std",
]
