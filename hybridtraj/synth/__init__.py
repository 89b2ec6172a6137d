"""Simulated flights for training and tests: reference shapes, a multirotor that flies them, and
measurement models (noise, outliers, dropped samples, timestamp jitter). Everything is seeded."""

from .flights import ALL_KINDS, KINDS, SimulatedFlights, simulate_flights
from .measurement import add_noise, add_outliers, drop_samples, jitter_times
from .references import agiles, circles, cruises, dashes, hovers, infinities, lines, races, sticks, sweeps, tours
from .vehicle import VehicleParams, fly, random_params

__all__ = [
    "KINDS",
    "ALL_KINDS",
    "SimulatedFlights",
    "simulate_flights",
    "add_noise",
    "add_outliers",
    "drop_samples",
    "jitter_times",
    "circles",
    "infinities",
    "lines",
    "tours",
    "hovers",
    "sweeps",
    "races",
    "sticks",
    "agiles",
    "dashes",
    "cruises",
    "VehicleParams",
    "fly",
    "random_params",
]
