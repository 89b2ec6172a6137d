"""Reading the complete messages of a ROS 2 sqlite3 bag (``.db3``) whose end was cut off, or whose pages
SQLite refuses.

SQLite reaches a table's rows through its B-tree, and once the ``messages`` table is three levels deep its
interior pages are written after the leaves they point to: cutting the file then orphans every leaf, and a
query finds nothing. This module therefore reads the file format itself (https://sqlite.org/fileformat.html):
the 100-byte header gives the page size; the schema table (page 1) gives the root pages of ``topics`` and
``messages`` and their columns; the ``topics`` table is read through its tree, and every page of the file
that is a table leaf (type 0x0D) whose cells all have the shape of a ``messages`` row (rowid, integer
``topic_id``, integer ``timestamp``, blob ``data``) is read directly, following overflow pages for payloads
that do not fit in the leaf. A row whose payload reaches past the end of the file is incomplete and left
out, and so is a damaged cell (counted: its topic is unknown). Rows are returned in id order (rosbag2 writes
them in time order), each id once (a page SQLite moved may leave a copy of a row); the pages on the freelist
are skipped (they may hold the rows of deleted messages). The file is read through ``mmap`` and never
modified; only the payloads of the topics asked for are kept.
"""

from __future__ import annotations

import mmap
import re
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["SQLITE_MAGIC", "SalvagedSqlite", "salvage_sqlite"]

SQLITE_MAGIC = b"SQLite format 3\x00"

_LEAF, _INTERIOR = 0x0D, 0x05  # table b-tree page types
_INT_TYPES = frozenset({1, 2, 3, 4, 5, 6, 8, 9})  # serial types of integers (8 and 9: the constants 0 and 1)
_INT_SIZES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}


@dataclass
class SalvagedSqlite:
    """Topics ``{id: (name, type)}``, complete messages per topic id (``counts``), the messages of the kept
    topics ``[(topic id, receive time ns, CDR bytes)]`` in id order, whether the file was cut off or
    damaged (``truncated``), and how many rows of the messages table's pages were damaged (``damaged``)."""

    topics: dict[int, tuple[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    truncated: bool = False
    #: rows of the messages table's pages that are damaged (their topic unknown), left out
    damaged: int = 0


class _Damaged(Exception):
    """A page or cell that is not what the format says it must be."""


def _varint(buf: Any, pos: int, end: int) -> tuple[int, int]:
    """A SQLite varint (1-9 bytes, big-endian, 7 bits a byte but all 8 of the ninth) at ``pos``."""
    value = 0
    for i in range(9):
        if pos + i >= end:
            raise _Damaged
        b = buf[pos + i]
        if i == 8:
            return (value << 8) | b, pos + 9
        value = (value << 7) | (b & 0x7F)
        if b < 0x80:
            return value, pos + i + 1
    raise _Damaged  # pragma: no cover (the loop returns)


def _size(serial: int) -> int:
    """The number of bytes of a value of this serial type."""
    if serial >= 12:
        return (serial - 12) // 2 if serial % 2 == 0 else (serial - 13) // 2
    if serial == 7:
        return 8
    if serial in (10, 11):
        raise _Damaged
    return _INT_SIZES.get(serial, 0)


class _File:
    """A sqlite3 database file, page by page."""

    def __init__(self, mm: mmap.mmap) -> None:
        self.mm = mm
        (page,) = struct.unpack_from(">H", mm, 16)
        self.page = 65536 if page == 1 else page
        if self.page < 512 or self.page & (self.page - 1):
            raise _Damaged
        self.usable = self.page - mm[20]
        self.pages = len(mm) // self.page  # the whole pages that are in the file
        (declared,) = struct.unpack_from(">I", mm, 28)
        self.cut = self.pages < declared or len(mm) % self.page != 0
        self.text = {1: "utf-8", 2: "utf-16-le", 3: "utf-16-be"}.get(struct.unpack_from(">I", mm, 56)[0], "utf-8")

    def start(self, n: int) -> int:
        """The offset of page ``n`` (1-based) and of its b-tree header."""
        if not 1 <= n <= self.pages:
            raise _Damaged
        return (n - 1) * self.page

    def kind(self, n: int) -> int:
        return self.mm[self.start(n) + (100 if n == 1 else 0)]

    def cells(self, n: int) -> Iterator[int]:
        """Offsets (in the file) of the cells of b-tree page ``n``."""
        base = self.start(n)
        head = base + (100 if n == 1 else 0)
        (count,) = struct.unpack_from(">H", self.mm, head + 3)
        ptrs = head + (12 if self.mm[head] == _INTERIOR else 8)
        if ptrs + 2 * count > base + self.usable:
            raise _Damaged
        for i in range(count):
            (off,) = struct.unpack_from(">H", self.mm, ptrs + 2 * i)
            if not ptrs + 2 * count - base <= off < self.usable:
                raise _Damaged
            yield base + off

    def leaf_cell(self, at: int, n: int) -> tuple[int, int, int, int]:
        """A table leaf cell: (rowid, payload size, offset of its local part, its local size)."""
        end = self.start(n) + self.usable
        size, pos = _varint(self.mm, at, end)
        rowid, pos = _varint(self.mm, pos, end)
        x = self.usable - 35
        if size <= x:
            local = size
        else:  # the part of the payload kept on the page; the rest is on overflow pages
            m = (self.usable - 12) * 32 // 255 - 23
            k = m + (size - m) % (self.usable - 4)
            local = k if k <= x else m
        if pos + local + (4 if local < size else 0) > end:
            raise _Damaged
        return rowid, size, pos, local

    def payload(self, pos: int, size: int, local: int) -> bytes:
        """The whole payload of a cell, following its overflow pages (:class:`_Damaged` if one is missing)."""
        parts = [self.mm[pos : pos + local]]
        have = local
        (nxt,) = struct.unpack_from(">I", self.mm, pos + local) if local < size else (0,)
        seen = set()
        while have < size:
            if nxt in seen or nxt == 0:
                raise _Damaged
            seen.add(nxt)
            base = self.start(nxt)  # _Damaged past the end of the file: the row is incomplete
            take = min(size - have, self.usable - 4)
            parts.append(self.mm[base + 4 : base + 4 + take])
            have += take
            (nxt,) = struct.unpack_from(">I", self.mm, base)
        return b"".join(parts)

    def header(self, pos: int, end: int) -> tuple[list[int], int]:
        """The serial types of a record and the offset of its first value."""
        hsize, p = _varint(self.mm, pos, end)
        stop = pos + hsize
        if stop > end or hsize < 1:
            raise _Damaged
        types = []
        while p < stop:
            t, p = _varint(self.mm, p, stop)
            types.append(t)
        return types, stop

    def values(self, record: bytes) -> list[Any]:
        """The values of a whole record (integers, floats, str, bytes, None)."""
        types, p = _File.header_of(record)
        out: list[Any] = []
        for t in types:
            n = _size(t)
            raw = record[p : p + n]
            if len(raw) < n:
                raise _Damaged
            p += n
            if t in _INT_SIZES:
                out.append(int.from_bytes(raw, "big", signed=True))
            elif t in (8, 9):
                out.append(t - 8)
            elif t == 7:
                out.append(struct.unpack(">d", raw)[0])
            elif t >= 12 and t % 2 == 0:
                out.append(bytes(raw))
            elif t >= 13:
                out.append(raw.decode(self.text, "replace"))
            else:
                out.append(None)
        return out

    @staticmethod
    def header_of(record: bytes) -> tuple[list[int], int]:
        hsize, p = _varint(record, 0, len(record))
        if hsize > len(record) or hsize < 1:
            raise _Damaged
        types = []
        while p < hsize:
            t, p = _varint(record, p, hsize)
            types.append(t)
        return types, hsize

    def rows(self, root: int) -> Iterator[tuple[int, list[Any]]]:
        """(rowid, values) of the table whose b-tree starts at page ``root``, as far as its pages remain."""
        todo, seen = [root], set()
        while todo:
            n = todo.pop()
            if n in seen:
                raise _Damaged
            seen.add(n)
            kind = self.kind(n)
            if kind == _INTERIOR:
                head = self.start(n) + (100 if n == 1 else 0)
                children = [struct.unpack_from(">I", self.mm, at)[0] for at in self.cells(n)]
                children.append(struct.unpack_from(">I", self.mm, head + 8)[0])
                todo.extend(reversed(children))
            elif kind == _LEAF:
                for at in self.cells(n):
                    rowid, size, pos, local = self.leaf_cell(at, n)
                    yield rowid, self.values(self.payload(pos, size, local))
            else:
                raise _Damaged


def _columns(sql: str) -> list[str]:
    """The column names of a ``CREATE TABLE name(col type ..., ...)`` statement."""
    body = sql[sql.find("(") + 1 : sql.rfind(")")]
    return [part.split()[0].strip('"`[]') for part in re.split(r",(?![^()]*\))", body) if part.strip()]


def salvage_sqlite(path: Path, keep: Callable[[str, str], bool] = lambda topic, msgtype: True) -> SalvagedSqlite:
    """What is readable of the rosbag2 sqlite3 database at ``path`` (empty if it is not one).

    Parameters
    ----------
    path : Path
        The ``.db3`` file.
    keep : callable
        ``keep(topic, type)``: whether to keep the payloads of a topic's messages (all are counted).
    """
    out = SalvagedSqlite()
    with path.open("rb") as fh:
        if fh.read(len(SQLITE_MAGIC)) != SQLITE_MAGIC or path.stat().st_size < 100:
            return out
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            try:
                db = _File(mm)
            except _Damaged:
                return out
            out.truncated = db.cut
            try:
                _read(db, out, keep)
            except _Damaged:
                out.truncated = True
    return out


def _read(db: _File, out: SalvagedSqlite, keep: Callable[[str, str], bool]) -> None:
    tables = {}
    for _, row in db.rows(1):  # the schema table: type, name, tbl_name, rootpage, sql
        if len(row) >= 5 and row[0] == "table" and isinstance(row[3], int) and isinstance(row[4], str):
            tables[row[1]] = (row[3], _columns(row[4]))
    if "topics" not in tables or "messages" not in tables:
        return
    root, cols = tables["topics"]
    if not {"name", "type"} <= set(cols):
        return
    i_name, i_type = cols.index("name"), cols.index("type")
    for rowid, row in db.rows(root):
        if len(row) > max(i_name, i_type) and isinstance(row[i_name], str) and isinstance(row[i_type], str):
            out.topics[rowid] = (row[i_name], row[i_type])
    wanted = {tid for tid, (name, typ) in out.topics.items() if keep(name, typ)}
    _, cols = tables["messages"]
    if not {"topic_id", "timestamp", "data"} <= set(cols):
        return
    rows: dict[int, tuple[int, int, bytes | None]] = {}
    free = _free_pages(db)
    for n in range(1, db.pages + 1):
        if n not in free and db.kind(n) == _LEAF:
            try:
                found, complete, damaged = _message_leaf(db, n, cols, wanted)
            except _Damaged:
                continue  # not a page of the messages table (or one damaged beyond reading)
            out.truncated |= not complete
            out.damaged += damaged
            rows.update(found)
    for rowid in sorted(rows):
        tid, stamp, data = rows[rowid]
        out.counts[tid] = out.counts.get(tid, 0) + 1
        if data is not None:
            out.messages.append((tid, stamp, data))


def _free_pages(db: _File) -> set[int]:
    """The pages on the database's freelist (header offsets 32 and 36): a freed page may still hold the
    rows of a deleted message, which are not the bag's. As far as the freelist's trunk pages remain."""
    (trunk,) = struct.unpack_from(">I", db.mm, 32)
    free: set[int] = set()
    while trunk and trunk not in free and 1 <= trunk <= db.pages:
        free.add(trunk)
        base = db.start(trunk)
        nxt, count = struct.unpack_from(">II", db.mm, base)
        count = min(count, (db.usable - 8) // 4)
        free.update(struct.unpack_from(f">{count}I", db.mm, base + 8))
        trunk = nxt
    return free


def _message_leaf(
    db: _File, n: int, cols: list[str], wanted: set[int]
) -> tuple[dict[int, tuple[int, int, bytes | None]], bool, int]:
    """The complete messages rows of leaf page ``n`` (payloads of topics not ``wanted`` left out), whether
    every row was complete (False: a payload reaches past the end of the file), and how many of its cells
    are damaged; :class:`_Damaged` if no cell is a messages row (a page of another table)."""
    i_id, i_topic, i_stamp, i_data = (
        cols.index(c) if c in cols else -1 for c in ("id", "topic_id", "timestamp", "data")
    )
    where = (i_id, i_topic, i_stamp, i_data)
    found: dict[int, tuple[int, int, bytes | None]] = {}
    complete, damaged = True, 0
    for at in db.cells(n):
        try:
            row = _message_row(db, n, at, len(cols), where, wanted)
        except _Damaged:
            damaged += 1  # a cell of another table, or a damaged one: told apart by the page's other cells
            continue
        if row is None:
            complete = False
            continue
        found[row[0]] = row[1]
    if not found and complete:
        raise _Damaged
    return found, complete, damaged


def _message_row(
    db: _File, n: int, at: int, ncols: int, where: tuple[int, int, int, int], wanted: set[int]
) -> tuple[int, tuple[int, int, bytes | None]] | None:
    """The messages row of the cell at ``at`` of leaf page ``n`` as (rowid, (topic id, stamp, data or None)),
    None if its payload reaches past the end of the file; :class:`_Damaged` if it is no messages row. The
    table has ``ncols`` columns, ``where`` the indices of id, topic_id, timestamp and data (-1: absent)."""
    i_id, i_topic, i_stamp, i_data = where
    end = db.start(n) + db.usable
    rowid, size, pos, local = db.leaf_cell(at, n)
    types, first = db.header(pos, pos + local)
    if len(types) != ncols or (i_id >= 0 and types[i_id] != 0):
        raise _Damaged  # a row of another table
    if types[i_topic] not in _INT_TYPES or types[i_stamp] not in _INT_TYPES:
        raise _Damaged
    if types[i_data] < 12 or types[i_data] % 2:
        raise _Damaged
    offsets, p = [], first
    for t in types:
        offsets.append(p)
        p += _size(t)
    if p - pos != size:
        raise _Damaged  # the header does not add up to the payload's size
    head_end = offsets[max(i_topic, i_stamp)] + _size(types[max(i_topic, i_stamp)])
    if head_end > min(pos + local, end):
        raise _Damaged
    tid, stamp = (_integer(db.mm, offsets[i], types[i]) for i in (i_topic, i_stamp))
    data = None
    if tid in wanted:
        try:
            record = db.payload(pos, size, local)
        except _Damaged:
            return None
        start = offsets[i_data] - pos
        data = record[start : start + _size(types[i_data])]
    elif local < size:
        try:  # check that the payload is all there, as for the kept topics
            _overflow_complete(db, pos + local, size - local)
        except _Damaged:
            return None
    return rowid, (tid, stamp, data)


def _overflow_complete(db: _File, ptr: int, rest: int) -> None:
    (nxt,) = struct.unpack_from(">I", db.mm, ptr)
    seen = set()
    while rest > 0:
        if nxt in seen or nxt == 0:
            raise _Damaged
        seen.add(nxt)
        base = db.start(nxt)
        rest -= db.usable - 4
        (nxt,) = struct.unpack_from(">I", db.mm, base)


def _integer(buf: Any, pos: int, serial: int) -> int:
    if serial in (8, 9):
        return serial - 8
    return int.from_bytes(buf[pos : pos + _INT_SIZES[serial]], "big", signed=True)
