"""Reading the complete messages of a ROS 2 sqlite3 bag (``.db3``) whose end was cut off.

SQLite refuses a database whose file is shorter than its header says ("database disk image is
malformed"), even for the pages that are all there. A cut copy is therefore trimmed to whole pages and
its header's page count (bytes 28-31, big-endian) set to what remains; SQLite then reads every table
row it can reach, and a scan of the ``messages`` table stops with an error at the first page that was
lost. rosbag2 appends messages in order, so what is read is a prefix of the recording. The original
file is never modified (the work is done on a temporary copy) and only the standard library's
``sqlite3`` is used.
"""

from __future__ import annotations

import sqlite3
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["SQLITE_MAGIC", "SalvagedSqlite", "salvage_sqlite"]

SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass
class SalvagedSqlite:
    """Topics ``{id: (name, type)}``, messages ``[(topic id, receive time ns, CDR bytes)]`` in write order,
    and whether the file was cut off (``truncated``)."""

    topics: dict[int, tuple[str, str]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    truncated: bool = False


def salvage_sqlite(path: Path) -> SalvagedSqlite:
    """What is readable of the rosbag2 sqlite3 database at ``path`` (empty if it is not one)."""
    out = SalvagedSqlite()
    data = path.read_bytes()
    if len(data) < 100 or not data.startswith(SQLITE_MAGIC):
        return out
    (page,) = struct.unpack(">H", data[16:18])
    page = 65536 if page == 1 else page
    if page < 512 or page & (page - 1):
        return out
    pages = len(data) // page
    (declared,) = struct.unpack(">I", data[28:32])
    out.truncated = pages < declared or len(data) % page != 0
    buf = bytearray(data[: pages * page])
    if pages == 0:
        return out
    buf[28:32] = struct.pack(">I", pages)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "salvaged.db3"
        copy.write_bytes(bytes(buf))
        con = sqlite3.connect(f"file:{copy}?mode=ro", uri=True)
        try:
            try:
                for tid, name, typ in con.execute("SELECT id, name, type FROM topics"):
                    out.topics[int(tid)] = (str(name), str(typ))
            except sqlite3.DatabaseError:
                return out
            try:
                for _, tid, stamp, blob in con.execute(
                    "SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"
                ):
                    out.messages.append((int(tid), int(stamp), bytes(blob)))
            except sqlite3.DatabaseError:
                out.truncated = True  # a page of the table is gone: what came before it is kept
        finally:
            con.close()
    return out
