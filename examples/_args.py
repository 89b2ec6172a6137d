"""Argument types and log reading shared by the example scripts: a bad value (a figure or checkpoint path
that cannot be written among them) is refused with a usage message (status 2) before any model loads or
any log is read, and logs too short for one window are said before any work."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path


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


def output_file(text: str) -> str:
    """An argparse type: a file to write (a checkpoint, a figure), refused before the work when it is empty or
    names a directory (before: a traceback after the training or the evaluation)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a file to write; got an empty path")
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"expected a file to write; got a directory, {text!r}")
    return text


def figure(text: str) -> str:
    """An argparse type: a figure to write, as :func:`output_file`, whose suffix names a format matplotlib
    writes (none: PNG)."""
    output_file(text)
    suffix = Path(text).suffix
    if suffix:
        from matplotlib.backend_bases import FigureCanvasBase

        kinds = FigureCanvasBase.get_supported_filetypes()
        if suffix[1:].lower() not in kinds:
            raise argparse.ArgumentTypeError(
                f"expected a suffix matplotlib writes ({', '.join(sorted(kinds))}); got {suffix!r} in {text!r}"
            )
    return text


def read_log(path: str | Path, topic: str | None = None):
    """A log as a z-up track: flight CSVs through load_flight (it turns the NED ansfl family into ENU).

    ``topic`` is the pose topic of the bags among the logs (a ULog file reads it only where it is a ULog topic,
    ``vehicle_local_position`` or ``vehicle_odometry``; other formats have none)."""
    from hybridtraj import load_track
    from hybridtraj.evaluation import load_flight
    from hybridtraj.io import detect_format
    from hybridtraj.io.ulog import ULOG_TOPICS

    fmt = detect_format(path)
    if fmt == "csv":
        return load_flight(path)
    if fmt == "ulog":  # a bag's pose topic (given for the bags among the logs) is no ULog topic
        return load_track(path, topic if topic in ULOG_TOPICS else None)
    return load_track(path, topic if fmt in ("ros1", "ros2") else None)


def check_windows(parser: argparse.ArgumentParser, paths: Sequence[Path], tracks: Sequence, what: str = "") -> None:
    """End with a usage message (status 2) when no log is long enough for one window of the protocol (2 s of
    history and 1 s of forecast at 0.1 s); name those that are too short when others are not (they are left
    out of the tables). Before: a traceback or a table of nan, after the models loaded."""
    from hybridtraj.evaluation import make_windows, resample

    short = [
        f"{p} ({tr.times[-1] - tr.times[0]:.3g} s)"
        for p, tr in zip(paths, tracks, strict=True)
        if len(make_windows(*resample(tr), stride=1)) == 0
    ]
    if len(short) == len(tracks):
        parser.error(
            f"no {what}log is long enough for one window (2 s of history and 1 s of forecast at 0.1 s): "
            + ", ".join(short)
        )
    if short:
        print(f"left out, too short for one window: {', '.join(short)}")
