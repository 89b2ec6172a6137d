"""Argument types shared by the example scripts: a bad value is refused with a usage message (status 2)
before any model loads or any log is read."""

from __future__ import annotations

import argparse
import math


def number(minimum: float, *, integer: bool = False, above: bool = False):
    """An argparse type: a finite number (an integer with ``integer``) of at least ``minimum`` (above it with
    ``above``), so that a bad value is refused with a usage message before any model loads."""
    what = f"{'an integer' if integer else 'a finite number'} {'>' if above else '>='} {minimum:g}"

    def parse(text: str) -> float:
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
        if not (math.isfinite(v) and (v > minimum if above else v >= minimum)):
            raise argparse.ArgumentTypeError(f"expected {what}; got {text}")
        return v

    return parse


def noise_levels(text: str) -> list[float]:
    """An argparse type: comma-separated input noise levels (m), each finite and non-negative, one at least."""
    try:
        levels = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        levels = []
    if not levels or not all(math.isfinite(v) and v >= 0 for v in levels):
        raise argparse.ArgumentTypeError(f"expected comma-separated non-negative noise levels (m); got {text!r}")
    return levels
