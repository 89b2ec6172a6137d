"""Trajectory text files of two public benchmark formats.

TUM RGB-D (``.txt`` / ``.tum``): one pose per line, ``t x y z qx qy qz qw``, separated by white space,
time in seconds, lines starting with ``#`` are comments.

EuRoC MAV ground truth (``state_groundtruth_estimate0/data.csv``, ``leica0/data.csv``, ``vicon0/data.csv``):
comma-separated with a header line ``#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], ...``; time
in integer nanoseconds, converted exactly as ROS stamps are: ``ns // 10**9 + (ns % 10**9) * 1e-9`` (s).
Velocities ``v_RS_R_x..z`` (m/s) are kept when the file has them.

Both are in the benchmark's world frame, which the track calls "world".
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._validation import check_positive
from ..exceptions import ValidationError
from ..types import Track
from ._samples import make_track
from ._text import drop_cut_row, number_block, read_text

__all__ = ["read_tum", "read_euroc", "EUROC_HEADER_START", "is_euroc_header"]

#: What a TUM file whose fields hold commas is told (after "its fields hold commas").
_CSV_HINT = ": a CSV file? name it .csv, or read it with hybridtraj.io.read_csv"
#: How the header line of a EuRoC ground-truth CSV starts.
EUROC_HEADER_START = "#timestamp"
_TUM_COLUMNS = 8


def _existing(path: str | os.PathLike[str], what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path must name an existing {what} file; got {str(p)!r}")
    return p


def _load_text(p: Path, delimiter: str | None, what: str, n: int) -> list[str]:
    """The file's data lines, comments dropped; a last row cut off while the file was written is dropped with a
    warning (:func:`~hybridtraj.io._text.drop_cut_row`)."""
    lines, line_end = read_text(p, what)
    data = [text for line in lines if (text := line.split("#")[0]).strip()]
    of = "the header's" if delimiter else "a row's"
    tail = [_split(line, delimiter) for line in data[-2:]]
    if len(drop_cut_row(p, tail, n, line_end, stacklevel=4, of=of)) < len(tail):  # n: the fields a row needs
        data = data[:-1]
    if not data:
        raise ValidationError(f"{p.name}: a track needs at least 1 valid sample; the {what} file has no data rows")
    return data


def _cells(p: Path, lines: list[str], delimiter: str | None, what: str) -> NDArray[np.str_]:
    """The data lines as a (rows, columns) array of strings; a ValidationError if their widths differ."""
    rows = [_split(line, delimiter) for line in lines]
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        at = next(i for i, r in enumerate(rows) if len(r) != len(rows[0]))
        raise ValidationError(
            f"{p.name}: not a {what} file: every data row must have the same columns (data row {at} has "
            f"{len(rows[at])}, the first {len(rows[0])}; rows counted from 0, comments left out)"
        )
    return np.array(rows, dtype=str)


def _split(line: str, delimiter: str | None) -> list[str]:
    return [f.strip() for f in (line.split(delimiter) if delimiter else line.split())]


def _as_float(p: Path, cells: NDArray[np.str_], what: str) -> NDArray[np.float64]:
    try:
        return cells.astype(np.float64)
    except ValueError as exc:
        comma = any("," in c for c in cells.reshape(-1)[:64].tolist())
        hint = f" (its fields hold commas{_CSV_HINT})" if comma else ""
        raise ValidationError(f"{p.name}: the {what} columns must hold numbers ({exc}){hint}") from None


def read_tum(path: str | os.PathLike[str], *, time_scale: float = 1.0) -> Track:
    """Read a TUM RGB-D trajectory file (``t x y z qx qy qz qw`` per line).

    Parameters
    ----------
    path : path-like
        The text file.
    time_scale : float
        Seconds per unit of the time column: 1 in the TUM format; 1e-9 for files that write it in
        nanoseconds (ORB-SLAM3's EuRoC trajectories, for one).

    Returns
    -------
    Track
        ``times`` (N,) in seconds, ``positions`` (N, 3) in metres, frame "world" (orientations are
        not used).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        A row does not have 8 numbers, ``time_scale`` is not a positive number, no valid sample is left,
        or the times are not in seconds (their median step is 1,000 s or more: pass ``time_scale``).
    """
    p = _existing(path, "TUM trajectory")
    scale = check_positive("time_scale", time_scale)
    lines = _load_text(p, None, "TUM trajectory", _TUM_COLUMNS)
    data = number_block(lines, None, _TUM_COLUMNS)
    if data is None:
        rows = _cells(p, lines, None, "TUM trajectory")
        if rows.shape[1] != _TUM_COLUMNS:
            comma = "," in rows[0, 0]
            raise ValidationError(
                f"{p.name}: TUM rows must have {_TUM_COLUMNS} values (t x y z qx qy qz qw), separated by white "
                f"space; got {rows.shape[1]}" + (f" (its rows hold commas{_CSV_HINT})" if comma else "")
            )
        data = _as_float(p, rows[:, :4], "t, x, y, z")  # (the orientation is not read: it may hold anything)
    return make_track(data[:, 0] * scale, data[:, 1:4], frame="world", name=p.stem, source=p.name)


def is_euroc_header(text: str) -> bool:
    """Whether ``text`` (a file's start, blank lines and a byte-order mark allowed before it) begins with a
    EuRoC header: ``#timestamp``, or ``# timestamp``."""
    t = text.removeprefix("\ufeff").lstrip()
    return t.startswith("#") and t[1:].lstrip().startswith(EUROC_HEADER_START[1:])


def _euroc_names(p: Path) -> list[str]:
    lines, _ = read_text(p, "EuRoC CSV")
    header = next((line.strip() for line in lines if line.strip()), "")  # blank lines before it are no rows
    if not is_euroc_header(header):
        raise ValidationError(
            f"{p.name}: a EuRoC CSV must start with a header line {EUROC_HEADER_START!r}; got {header[:60]!r}"
        )
    # "#timestamp [ns]", " p_RS_R_x [m]" -> "timestamp", "p_RS_R_x"
    names = [h.strip().lstrip("#").split("[")[0].strip() for h in header.split(",")]
    return names[:-1] if len(names) > 1 and not names[-1] else names  # a separator after the last name


def read_euroc(path: str | os.PathLike[str]) -> Track:
    """Read a EuRoC MAV ground-truth CSV (nanosecond timestamps, ``p_RS_R_x..z``).

    Parameters
    ----------
    path : path-like
        The CSV file.

    Returns
    -------
    Track
        ``times`` (N,) in seconds, ``positions`` (N, 3) in metres, ``velocities`` (N, 3) in m/s when the
        file has ``v_RS_R_x..z``, frame "world".

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValidationError
        The header lacks ``p_RS_R_x, p_RS_R_y, p_RS_R_z``, a row does not match it, or no valid sample
        is left.
    """
    p = _existing(path, "EuRoC CSV")
    names = _euroc_names(p)
    pos_names = ("p_RS_R_x", "p_RS_R_y", "p_RS_R_z")
    missing = [n for n in pos_names if n not in names]
    if missing:
        raise ValidationError(
            f"{p.name}: the EuRoC header must name {', '.join(pos_names)}; missing {', '.join(missing)}"
        )
    lines = _load_text(p, ",", "EuRoC CSV", len(names))
    col = {n: i for i, n in enumerate(names)}
    vel_names = ("v_RS_R_x", "v_RS_R_y", "v_RS_R_z")
    has_vel = all(n in col for n in vel_names)
    numbers, ns = number_block(lines, ",", len(names)), None
    if numbers is not None:  # the stamps again, as integers: nanoseconds since 1970 need more digits than a float's
        try:
            ns = np.loadtxt(lines, delimiter=",", ndmin=1, comments=None, dtype=np.int64, usecols=0)
        except ValueError:
            ns = None
    if numbers is not None and ns is not None:
        pos = numbers[:, [col[n] for n in pos_names]]
        vel = numbers[:, [col[n] for n in vel_names]] if has_vel else None
    else:
        rows = _cells(p, lines, ",", "EuRoC CSV")
        if rows.shape[1] == len(names) + 1 and not any(rows[:, -1]):  # a separator after every row's last value
            rows = rows[:, :-1]
        if rows.shape[1] != len(names):
            raise ValidationError(f"{p.name}: rows must have {len(names)} values like the header; got {rows.shape[1]}")
        try:
            ns = rows[:, 0].astype(np.int64)
        except ValueError as exc:
            raise ValidationError(f"{p.name}: the timestamp column must hold integer nanoseconds ({exc})") from None
        pos = _as_float(p, rows[:, [col[n] for n in pos_names]], "position")
        vel = _as_float(p, rows[:, [col[n] for n in vel_names]], "velocity") if has_vel else None
    times = (ns // 10**9).astype(np.float64) + (ns % 10**9).astype(np.float64) * 1e-9
    hint = "EuRoC timestamps are integer nanoseconds, which the reader converts: this file's are in another unit"
    return make_track(times, pos, vel, frame="world", name=p.stem, source=p.name, unit_hint=hint)
