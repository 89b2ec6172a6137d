"""CSV tracks: a header row naming at least ``t, x, y, z`` (optionally ``vx, vy, vz``), comma-separated.

Rows that are not finite, out of order or repeat a time are repaired with a warning (see
:func:`hybridtraj.io._samples.make_track`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..exceptions import ValidationError
from ..types import Track
from ._samples import make_track

__all__ = ["read_csv"]


def read_csv(
    path: str | os.PathLike[str],
    *,
    time_column: str = "t",
    position_columns: tuple[str, str, str] = ("x", "y", "z"),
    velocity_columns: tuple[str, str, str] | None = ("vx", "vy", "vz"),
    frame: str = "ENU",
) -> Track:
    """Read a track from a CSV file with a header row.

    Parameters
    ----------
    path : path-like
        The file.
    time_column, position_columns : str
        Header names of the time (s) and position (m) columns.
    velocity_columns : tuple of str or None
        Header names of velocity columns (m/s), used when all three are present.
    frame : str
        Frame name stored on the track.

    Returns
    -------
    Track
        ``times`` (N,) in seconds, ``positions`` (N, 3) in metres, ``velocities`` (N, 3) in m/s or None.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        The header lacks a needed column, a row does not match the header, or no valid sample is left.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path must name an existing CSV file; got {str(p)!r}")
    with p.open("r", encoding="utf-8") as fh:
        header = fh.readline().strip()
    names = [h.strip() for h in header.split(",")]
    needed = (time_column, *position_columns)
    missing = [c for c in needed if c not in names]
    if missing:
        raise ValidationError(
            f"{p.name}: the header must name the columns {', '.join(needed)}; missing {', '.join(missing)} "
            f"(header is {header!r}; pass time_column= / position_columns= to choose others)"
        )
    data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] != len(names):
        raise ValidationError(f"{p.name}: rows must have {len(names)} values like the header; got {data.shape[1]}")
    col = {n: i for i, n in enumerate(names)}
    t = data[:, col[time_column]]
    pos = data[:, [col[c] for c in position_columns]]
    vel = None
    if velocity_columns is not None and all(c in col for c in velocity_columns):
        vel = data[:, [col[c] for c in velocity_columns]]
    return make_track(t, pos, vel, frame=frame, name=p.stem, source=p.name)
