"""CSV tracks: a header row naming at least ``t, x, y, z`` (optionally ``vx, vy, vz``), comma-separated
(a file whose header has no comma is read as separated by white space: tabs or spaces). Names match
exactly, else regardless of case, and may be quoted (``"t","x"``, as R's ``write.csv`` writes); a UTF-8
byte-order mark (Excel's "CSV UTF-8") is skipped. Only the columns named are read: the others may hold
text, gaps or repeated names.

Lines that start with ``#`` are comments, and blank lines are skipped, before the header and after it (a
line that starts with ``#`` but is a row, text in a column not read and numbers in those read, is a row). A
comment that names the columns is the header: ``# t,x,y,z`` is what ``numpy.savetxt(..., header="t,x,y,z")``
writes.

An empty cell of a column read (what pandas writes for NaN) is a missing value. Rows that are not finite,
out of order or repeat a time are repaired with a warning (see :func:`hybridtraj.io._samples.make_track`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._validation import check_positive
from ..exceptions import ValidationError
from ..types import Track
from ._samples import make_track
from ._text import _number, drop_cut_row, number_block, read_text

__all__ = ["read_csv"]


def read_csv(
    path: str | os.PathLike[str],
    *,
    time_column: str = "t",
    position_columns: tuple[str, str, str] = ("x", "y", "z"),
    velocity_columns: tuple[str, str, str] | None = ("vx", "vy", "vz"),
    frame: str = "ENU",
    time_scale: float = 1.0,
) -> Track:
    """Read a track from a CSV file with a header row.

    Parameters
    ----------
    path : path-like
        The file.
    time_column : str
        Header name of the time column (in units of ``time_scale``).
    position_columns : tuple of 3 str
        Header names of the x, y and z position columns (m).
    velocity_columns : tuple of 3 str or None
        Header names of the x, y and z velocity columns (m/s), used when all three are present; None
        reads no velocities.
    frame : str
        Frame name stored on the track.
    time_scale : float
        Seconds per unit of the time column (1e-9 for nanoseconds, 1e-6 for microseconds, 1e-3 for ms).

    Returns
    -------
    Track
        ``times`` (N,) in seconds, ``positions`` (N, 3) in metres, ``velocities`` (N, 3) in m/s or None.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    TypeError
        ``time_column`` is not a string, or a column tuple holds something else.
    ValidationError
        The file is not UTF-8 text, ``position_columns`` or ``velocity_columns`` do not name three columns,
        the header lacks a needed column or names one twice, a row does not match the header, the file
        has no data rows, ``time_scale`` is not a positive number, or no valid sample is left.

    Warns
    -----
    UserWarning
        The last row was cut off while the file was written (it is dropped; see
        :mod:`hybridtraj.io._text`); samples were dropped, sorted or de-duplicated.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path must name an existing CSV file; got {str(p)!r}")
    scale = check_positive("time_scale", time_scale)
    _check_names(time_column, position_columns, velocity_columns)
    text, line_end = read_text(p, "CSV file")
    needed = (time_column, *position_columns)
    wanted = (*needed, *(velocity_columns or ()))
    at_header = _header_line(text, needed)
    if at_header is None:
        raise ValidationError(
            f"{p.name}: a CSV track needs a header row naming {', '.join(needed)}; the file is empty"
            + (" but for comments and blank lines" if any(line.strip() for line in text) else "")
        )
    header = text[at_header].strip()
    header = header.lstrip("#").strip() if header.startswith("#") else header  # "# t,x,y,z" of numpy.savetxt
    delimiter, names = _names(header)
    matches = {c: _matches(names, c) for c in wanted}
    twice = sorted({names[m[0]] for m in matches.values() if len(m) > 1})
    if twice:  # a name the reader uses: which column is meant? (repeats among the others do no harm)
        raise ValidationError(f"{p.name}: every header name must be distinct; {', '.join(map(repr, twice))} repeat")
    missing = [c for c in needed if not matches[c]]
    if missing:
        sep = "" if delimiter else "; it has no comma, so it was split at white space"
        if names and all(_number(n) for n in names):  # a file without a header: TUM, or numbers alone
            tum = " (a TUM trajectory, t x y z qx qy qz qw? name it .txt)" if not delimiter and len(names) == 8 else ""
            sep += f"; it holds numbers, not column names: the file has no header row{tum}"
        raise ValidationError(
            f"{p.name}: the header must name the columns {', '.join(needed)}; missing {', '.join(missing)} "
            f"(header is {header!r}{sep}; pass time_column= / position_columns= to choose others)"
        )
    at = {c: m[0] for c, m in matches.items() if m}
    used = sorted(set(at.values()))  # only these are read: the other columns may hold anything
    lines = [
        line
        for line in text[at_header + 1 :]
        if (start := line.lstrip()) and (start[0] != "#" or not _comment(line, delimiter, len(names), used))
    ]
    tail = [_split(line, delimiter) for line in lines[-2:]]  # a log cut off while it was written: its last row
    if len(drop_cut_row(p, tail, len(names), line_end, used=used)) < len(tail):
        lines = lines[:-1]
    if not lines:
        raise ValidationError(f"{p.name}: a track needs at least 1 valid sample; the file has no data rows")
    data = number_block(lines, delimiter, len(names))
    if data is None:  # not a block of the header's count of numbers: every row is looked at
        data = _careful(p, lines, delimiter, names, header, used)
    t = data[:, at[time_column]] * scale
    pos = data[:, [at[c] for c in position_columns]]
    vel = None
    if velocity_columns is not None and all(c in at for c in velocity_columns):
        vel = data[:, [at[c] for c in velocity_columns]]
    return make_track(t, pos, vel, frame=frame, name=p.stem, source=p.name)


def _comment(line: str, delimiter: str | None, n: int, used: list[int]) -> bool:
    """Whether a line that starts with ``#`` is a comment: it is not a row (the header's fields, numbers where
    the reader reads them) whose first, unused, column holds text that starts with ``#``."""
    row = _split(line, delimiter)
    return len(row) < n or not all(_number(row[i]) for i in used)


def _names(header: str) -> tuple[str | None, list[str]]:
    """The separator of a header line ("," or None: runs of white space) and its column names, unquoted."""
    delimiter = "," if "," in header else None
    fields = [_unquote(h.strip()) for h in (header.split(",") if delimiter else header.split())]
    return delimiter, fields[:-1] if delimiter and len(fields) > 1 and fields[-1] == "" else fields  # "t,x,y,z,"


def _unquote(name: str) -> str:
    return name[1:-1].strip() if len(name) >= 2 and name[0] == name[-1] == '"' else name


def _header_line(text: list[str], needed: tuple[str, ...]) -> int | None:
    """The index of the header line: the first line that is neither blank nor a comment (``#``); if that does
    not name every ``needed`` column, the last comment before it that does (``# t,x,y,z``). None: the file
    holds no such line."""
    first, named = None, None
    for i, line in enumerate(text):
        s = line.strip()
        if not s:
            continue
        if not s.startswith("#"):
            first = i
            break
        if all(_matches(_names(s.lstrip("#").strip())[1], c) for c in needed):
            named = i
    if first is not None and (named is None or all(_matches(_names(text[first].strip())[1], c) for c in needed)):
        return first
    return named


def _careful(
    p: Path, lines: list[str], delimiter: str | None, names: list[str], header: str, used: list[int]
) -> np.ndarray:
    """The ``used`` columns of the rows (the others NaN), row by row: a row must hold the header's fields (empty
    ones after them allowed), and an empty cell of a used column is a missing value (NaN)."""
    rows = [_split(line, delimiter) for line in lines]
    for r, row in enumerate(rows):  # every row has the header's fields (a stray separator would shift columns)
        if len(row) < len(names) or any(f.strip() for f in row[len(names) :]):
            raise ValidationError(
                f"{p.name}: every data row must hold the header's {len(names)} fields ({header!r}); row {r} "
                f"(counted from 0 after the header) holds {len(row)}: {lines[r].strip()!r}"
            )
    data = np.full((len(rows), len(names)), np.nan)
    try:
        data[:, used] = np.loadtxt(lines, delimiter=delimiter, ndmin=2, usecols=used, comments=None)
    except ValueError:  # an empty cell (what pandas writes for NaN) is a missing value; anything else a fault
        data[:, used] = _parse(p, rows, used, names)
    return data


def _check_names(time_column: object, position_columns: object, velocity_columns: object) -> None:
    """The column arguments: a name, three names, and three names or None."""
    if not isinstance(time_column, str):
        raise TypeError(f"time_column must be a column name (str); got {type(time_column).__name__} {time_column!r}")
    for arg, value in (("position_columns", position_columns), ("velocity_columns", velocity_columns)):
        if value is None and arg == "velocity_columns":
            continue
        if isinstance(value, str) or not isinstance(value, (tuple, list)) or len(value) != 3:
            got = f"{len(value)} names" if isinstance(value, (tuple, list)) else type(value).__name__
            raise ValidationError(
                f"{arg} must name 3 columns (x, y, z order), like ('x', 'y', 'z'); got {got}: {value!r}"
            )
        if not all(isinstance(v, str) for v in value):
            raise TypeError(f"{arg} must hold column names (str); got {value!r}")


def _parse(p: Path, rows: list[list[str]], used: list[int], names: list[str]) -> np.ndarray:
    """The ``used`` columns of ``rows`` as numbers, an empty cell as NaN; a cell that is no number is named."""
    out = np.empty((len(rows), len(used)))
    for r, row in enumerate(rows):
        for j, c in enumerate(used):
            cell = _unquote(row[c].strip())
            try:
                out[r, j] = float(cell) if cell else np.nan
            except ValueError:
                raise ValidationError(
                    f"{p.name}: column {names[c]!r} must hold numbers (an empty cell counts as missing); row {r} "
                    f"(counted from 0 after the header) holds {cell!r}"
                ) from None
    return out


def _split(line: str, delimiter: str | None) -> list[str]:
    return line.split(delimiter) if delimiter else line.split()


def _matches(names: list[str], name: str) -> list[int]:
    """The columns named ``name``: those of the exact name, else those equal to it regardless of case (one
    column is what a reader wants; more are ambiguous)."""
    exact = [i for i, n in enumerate(names) if n == name]
    return exact or [i for i, n in enumerate(names) if n.casefold() == name.casefold()]
