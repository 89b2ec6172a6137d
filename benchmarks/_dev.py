"""The recorded dev flights shared by the accuracy benchmarks (../shared/data/flights beside the clone)."""

from __future__ import annotations

import sys
from pathlib import Path

from hybridtraj.evaluation import flight_family, load_flight
from hybridtraj.types import Track

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DEV_FLIGHTS = SHARED / "flights"


def dev_flights(folder: str | Path) -> list[tuple[str, Track]]:
    """(family, track) of every CSV flight in ``folder``; exits with a message when there is none."""
    files = sorted(Path(folder).glob("*.csv"))
    if not files:
        sys.exit(f"no flights in {folder}")
    return [(flight_family(f), load_flight(f)) for f in files]
