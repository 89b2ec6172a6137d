"""Argument types of the command line: each turns one option's text into its value or refuses it with an
:class:`argparse.ArgumentTypeError` (argparse then ends the command with status 2, naming the option), and
the refusal of options that do not fit together."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import NoReturn

from ..predictor import METHODS


def _integer_arg(minimum: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer of at least ``minimum`` (``what`` words it in the message)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}; got {v}")
        return v

    return parse


def _number_arg(what: str, *, positive: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number that is non-negative (or ``positive``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number; got {text!r}") from None
        if not ((v > 0 if positive else v >= 0) and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"expected {what}; got {text}")
        return v

    return parse


_positive_int = _integer_arg(1, "a positive integer")
_seed = _integer_arg(0, "a non-negative integer")
_finite_non_negative = _number_arg("a finite non-negative number")
_positive_number = _number_arg("a positive finite number", positive=True)


def _bounded(text: str, what: str, *, zero_ok: bool, one_ok: bool) -> float:
    """A number in the unit interval: (0, 1), [0, 1) or [0, 1] as ``zero_ok`` and ``one_ok`` say."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
    if not ((v >= 0.0 if zero_ok else v > 0.0) and (v <= 1.0 if one_ok else v < 1.0)):
        raise argparse.ArgumentTypeError(f"expected {what}; got {v:g}")
    return v


def _below_one(text: str, zero_ok: bool) -> float:
    return _bounded(text, "a number in [0, 1)" if zero_ok else "a fraction in (0, 1)", zero_ok=zero_ok, one_ok=False)


def _fraction(text: str) -> float:
    """A fraction in (0, 1): ``--anneal-at``, ``--ema``."""
    return _below_one(text, zero_ok=False)


def _unit_interval(text: str) -> float:
    """A number in [0, 1): ``--distill``, ``--dropout``."""
    return _below_one(text, zero_ok=True)


def _share(text: str) -> float:
    """A share in [0, 1] (1: all of them): ``--stamp-errors``."""
    return _bounded(text, "a share in [0, 1]", zero_ok=True, one_ok=True)


def _kinds(text: str) -> tuple[str, ...]:
    from ..synth.flights import ALL_KINDS

    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in ALL_KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list from {','.join(ALL_KINDS)}; got {text!r}"
            + (f" ({', '.join(bad)} unknown)" if bad else "")
        )
    return kinds


def _methods_arg(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in METHODS]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise argparse.ArgumentTypeError(f"--methods names each method once; got {', '.join(twice)} twice")
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"--methods takes a comma-separated list from {', '.join(METHODS)}; got {text!r}"
        )
    return names


def _bad_options(message: str) -> NoReturn:
    """End the command with status 2, as for any option that does not fit (status 1 is for a log or an
    output that cannot be used)."""
    print(f"hybridtraj: {message}", file=sys.stderr)
    raise SystemExit(2)
