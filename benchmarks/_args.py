"""Argument types shared by the benchmarks: a bad value is refused by argparse, with a message, before any work
(the integer types are the command line's own)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridtraj.cli import _integer_arg  # noqa: E402

#: at least 1 (strides, repeats, counts of windows, samples, flights, epochs, threads)
positive_int = _integer_arg(1, "a positive integer")
#: at least 0 (seeds, counts that may be zero)
natural_int = _integer_arg(0, "a non-negative integer")


def existing_file(text: str) -> str:
    """A path to a file that exists."""
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"expected an existing file; got {text!r}")
    return text
