"""Argument types shared by the benchmarks: a bad value is refused by argparse, with a message, before any work."""

from __future__ import annotations

import argparse
from pathlib import Path


def _integer(minimum: int, what: str):  # noqa: ANN202
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}; got {value}")
        return value

    return parse


#: at least 1 (strides, repeats, counts of windows, samples, flights, epochs, threads)
positive_int = _integer(1, "a positive integer")
#: at least 0 (seeds, counts that may be zero)
natural_int = _integer(0, "a non-negative integer")


def existing_file(text: str) -> str:
    """A path to a file that exists."""
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"expected an existing file; got {text!r}")
    return text


def optional_file(text: str) -> str | None:
    """A path to a file that exists, or '' for none."""
    return existing_file(text) if text else None
