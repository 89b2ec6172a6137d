"""Argument types shared by the benchmarks: a bad value is refused by argparse, with a message, before any work
(the integer, number and method types are the command line's own)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridtraj.cli._args import _finite_non_negative, _integer_arg, _methods_arg  # noqa: E402

#: at least 1 (strides, repeats, counts of windows, samples, flights, epochs, threads)
positive_int = _integer_arg(1, "a positive integer")
#: at least 0 (seeds, counts that may be zero)
natural_int = _integer_arg(0, "a non-negative integer")
#: a finite number of at least 0 (a ``min_outlier``, a span in seconds)
non_negative = _finite_non_negative
#: a comma-separated list of ``Predictor`` methods (each once)
methods = _methods_arg


def method(text: str) -> str:
    """One ``Predictor`` method."""
    names = _methods_arg(text)
    if len(names) != 1:
        raise argparse.ArgumentTypeError(f"expected one method; got {text!r}")
    return names[0]


def non_negatives(text: str) -> list[float]:
    """A comma-separated list of finite non-negative numbers (input noise levels), at least one."""
    parts = [s.strip() for s in text.split(",") if s.strip()]
    try:
        if parts:
            return [_finite_non_negative(s) for s in parts]
    except argparse.ArgumentTypeError:
        pass
    raise argparse.ArgumentTypeError(f"expected a comma-separated list of finite non-negative numbers; got {text!r}")


def existing_file(text: str) -> str:
    """A path to a file that exists."""
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"expected an existing file; got {text!r}")
    return text


def existing_files(text: str) -> list[str]:
    """A comma-separated list of paths to files that exist ('' for none)."""
    files = [s for s in text.split(",") if s]
    missing = [s for s in files if not Path(s).is_file()]
    if missing:
        raise argparse.ArgumentTypeError(f"expected existing files; got {', '.join(map(repr, missing))}")
    return files


def description(doc: str | None) -> str:
    """The first paragraph of a script's docstring, on one line: its ``--help`` description (argparse's
    ``doc.splitlines()[0]`` cut a sentence that runs over two lines)."""
    return " ".join((doc or "").strip().split("\n\n", 1)[0].split())
