"""What the text readers (CSV, TUM, EuRoC) share: decoding the file, and the last row of a log cut off while
it was written.

A logger writes a row and then its line end, so a last row without a line end may be cut. It is dropped
with a warning when it shows it: fewer fields than the header names, an empty field, or a field that is not
a number. A cut that falls inside the last field's digits (``-3`` of ``-3.75``) leaves a row that reads as
numbers: there is no telling it from a whole row of a file that merely lacks its final line end, so it is
kept, with a warning when its last field is shorter than the row before's (the only sign there is).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ValidationError

__all__ = ["read_text", "drop_cut_row"]


def read_text(p: Path, what: str) -> tuple[list[str], bool]:
    """The lines of a UTF-8 text file (a byte-order mark skipped) and whether the file ends with a line end."""
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        bom = {b"\xff\xfe": "UTF-16 (little-endian)", b"\xfe\xff": "UTF-16 (big-endian)"}.get(raw[:2])
        got = (
            f"it starts with the byte-order mark of {bom}"
            if bom
            else f"byte {exc.start} is {raw[exc.start : exc.start + 1]!r}"
        )
        raise ValidationError(
            f"{p.name}: a {what} must be UTF-8 (or ASCII) text; {got}, which is not UTF-8: save it as UTF-8"
        ) from None
    return text.splitlines(), text.endswith(("\n", "\r"))


def _number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def number_block(lines: list[str], delimiter: str | None, n: int) -> NDArray[np.float64] | None:
    """The data lines as an (rows, n) array when every row holds ``n`` numbers (a file as it should be, read
    in C: a large file in a fraction of the time and memory of a reader's row-by-row path), else None (that
    path then finds and names the fault, or reads the columns that are numbers)."""
    try:
        data = np.loadtxt(lines, delimiter=delimiter, ndmin=2, comments=None, dtype=np.float64)
    except ValueError:
        return None
    return data if data.shape[1] == n else None


def _tail(row: list[str]) -> str:
    """The last field of a row that is not empty (a row may end with a separator)."""
    return next((f.strip() for f in reversed(row) if f.strip()), "")


def drop_cut_row(
    p: Path,
    rows: list[list[str]],
    n: int,
    line_end: bool,
    stacklevel: int = 3,
    of: str = "the header's",
    used: Sequence[int] | None = None,
) -> list[list[str]]:
    """``rows`` (each a list of fields) without a last row that was cut off, with a warning.

    Parameters
    ----------
    p : Path
        The file (for messages).
    rows : list of list of str
        The data rows, split into fields (the last two are enough). The last can be
        a cut only after a whole row: a lone row, or one after a short row, is returned as it is.
    n : int
        The number of fields a row must hold (the header's names).
    line_end : bool
        Whether the file ends with a line end.
    stacklevel : int
        Of the warning.
    of : str
        Whose fields ``n`` counts, for the message.
    used : sequence of int or None
        The fields the reader reads, which must be numbers (None: the first ``n``); the others may hold
        text or nothing.
    """
    if len(rows) < 2 or len(rows[-2]) < n:  # rows that do not fit throughout: a fault of the format, not a cut
        return rows
    last = rows[-1]
    checked = last[:n] if used is None else [last[i] for i in used if i < len(last)]
    why = None
    if len(last) < n:
        why = f"holds {len(last)} of {of} {n} fields"
    elif not line_end and any(not f.strip() for f in checked):
        why = "has no line end and an empty field"
    elif not line_end and not all(_number(f) for f in checked):
        why = "has no line end and a field that is not a number"
    if why is not None:
        warnings.warn(
            f"{p.name}: the last row {why} (the file was cut off while written?); read the rows before it",
            stacklevel=stacklevel,
        )
        return rows[:-1]
    if not line_end:
        a, b = _tail(last), _tail(rows[-2])
        if len(a) < len(b):
            warnings.warn(
                f"{p.name}: the last row has no line end and its last field {a!r} is shorter than the row before's "
                f"{b!r}: if the file was cut off while written, that value is incomplete; it is kept as read",
                stacklevel=stacklevel,
            )
    return rows
