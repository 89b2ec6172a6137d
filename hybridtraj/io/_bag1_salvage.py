"""Recover the complete messages of a ROS 1 bag whose end is missing.

A ROS 1 bag (format 2.0) keeps its index (connection list and chunk table) at the end of the file, so a
recording that was cut off, or a copy that was truncated, has none, and rosbags refuses it ("Bag index
looks damaged" / "Bag is not indexed"). The records themselves come first and in order, so this module
walks them the way ``rosbag reindex`` does: every record is ``<u32 header length><header><u32 data
length><data>``, a header is a list of ``<u32 length>name=value`` fields with the record type in
``op``. Chunks (``op`` 5, compression none, bz2 or lz4) hold connection records (``op`` 7: topic, type and
message definition) and message records (``op`` 2: connection id, receive time and the serialised
message). The last chunk, if cut, is decompressed as far as it goes and its complete records are kept.
"""

from __future__ import annotations

import bz2
import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

__all__ = ["ROS1_MAGIC", "SalvagedBag", "salvage_ros1"]

#: The first line of a ROS 1 bag.
ROS1_MAGIC = b"#ROSBAG V2.0\n"

_OP_MSGDATA, _OP_CHUNK, _OP_CONNECTION = 2, 5, 7


@dataclass
class SalvagedBag:
    """What could be read: connections by id as (topic, ROS 2 style type, message definition), the
    messages of the wanted topic as (connection id, receive time in ns, raw bytes), message counts per
    connection, and whether the file ended inside a record."""

    connections: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    truncated: bool = False


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        name, _, value = header[pos + 4 : pos + 4 + n].partition(b"=")
        out[name.decode("latin-1")] = value
        pos += 4 + n
    return out


def _records(src: BinaryIO) -> Iterator[tuple[dict[str, bytes], bytes, bool]]:
    """(header fields, data, complete) for each record; the last may be incomplete, then iteration stops."""
    while True:
        raw = src.read(4)
        if not raw:
            return
        if len(raw) < 4:
            yield {}, b"", False
            return
        (n,) = struct.unpack("<I", raw)
        header = src.read(n)
        raw = src.read(4)
        if len(header) < n or len(raw) < 4:
            yield {}, b"", False
            return
        (m,) = struct.unpack("<I", raw)
        data = src.read(m)
        fields = _fields(header)
        yield fields, data, len(data) == m
        if len(data) < m:
            return


def _decompress(compression: bytes, data: bytes, complete: bool) -> bytes:
    """Chunk contents; a cut chunk is decompressed as far as its data goes."""
    if compression == b"none":
        return data
    if compression == b"bz2":
        return bz2.decompress(data) if complete else bz2.BZ2Decompressor().decompress(data)
    if compression == b"lz4":
        import lz4.frame  # a dependency of rosbags

        return lz4.frame.decompress(data) if complete else lz4.frame.LZ4FrameDecompressor().decompress(data)
    return b""  # unknown compression: nothing to recover from this chunk


def _normalize(msgtype: str) -> str:
    """ROS 1 type names (``pkg/Type``) in the ROS 2 style rosbags uses (``pkg/msg/Type``)."""
    pkg, _, name = msgtype.rpartition("/")
    return msgtype if pkg.endswith("/msg") or not pkg else f"{pkg}/msg/{name}"


def _take(out: SalvagedBag, fields: dict[str, bytes], data: bytes, topic: str | None) -> None:
    try:
        _take_record(out, fields, data, topic)
    except (KeyError, struct.error, UnicodeDecodeError):
        pass  # a damaged record: skip it


def _take_record(out: SalvagedBag, fields: dict[str, bytes], data: bytes, topic: str | None) -> None:
    op = fields.get("op", b"\xff")[:1]
    if op == bytes([_OP_CONNECTION]):
        cid = struct.unpack("<I", fields["conn"])[0]
        info = _fields(data)
        out.connections.setdefault(
            cid,
            (
                fields["topic"].decode(),
                _normalize(info.get("type", b"").decode()),
                info.get("message_definition", b"").decode(),
            ),
        )
    elif op == bytes([_OP_MSGDATA]):
        cid = struct.unpack("<I", fields["conn"])[0]
        out.counts[cid] = out.counts.get(cid, 0) + 1
        if topic is not None and cid in out.connections and out.connections[cid][0] == topic:
            sec, nsec = struct.unpack("<II", fields["time"])
            out.messages.append((cid, sec * 10**9 + nsec, data))


def salvage_ros1(
    path: Path, topic: str | None, connections: dict[int, tuple[str, str, str]] | None = None
) -> SalvagedBag:
    """Walk the records of a ROS 1 bag and keep the complete ones (see the module docstring).

    Parameters
    ----------
    path : Path
        The bag.
    topic : str or None
        Keep the messages of this topic (None: only list connections and count messages).
    connections : dict, optional
        Connections already known (from a first pass): a bag whose connection record in a chunk is damaged
        still has its copy at the end of the file, after the messages.
    """
    out = SalvagedBag(connections=dict(connections or {}))
    with path.open("rb") as fh:
        if fh.readline() != ROS1_MAGIC:
            return out
        for fields, data, complete in _records(fh):
            if not complete:
                out.truncated = True
            op = fields.get("op", b"\xff")[:1]
            if op == bytes([_OP_CHUNK]):
                try:
                    contents = _decompress(fields.get("compression", b"none"), data, complete)
                except (OSError, EOFError, RuntimeError, ValueError):
                    contents = b""
                for inner, inner_data, inner_complete in _records(io.BytesIO(contents)):
                    if inner_complete:
                        _take(out, inner, inner_data, topic)
            elif complete:
                _take(out, fields, data, topic)
    return out
