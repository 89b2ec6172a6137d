"""Reading the complete messages of an MCAP file whose end was cut off (no summary, no footer).

MCAP is a sequence of records ``opcode (u8) | length (u64 LE) | content``. Schemas (0x03), channels (0x04)
and messages (0x05) may stand at the top level or inside chunks (0x06); the records are walked in order and
reading stops at the first record that does not fit in the file. Complete chunks compressed with zstd (the
default of MCAP's writers, rosbag2's among them) or lz4 are decompressed (with ``compression.zstd``,
``backports.zstd`` or ``zstandard``, and ``lz4``, which rosbags installs); a compressed chunk cut off cannot
be read in part and ends the walk, as does a compression no module here can undo. The file is read through
``mmap``, and only the payloads of the channels asked for are kept (the others are counted).
"""

from __future__ import annotations

import importlib
import mmap
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["MCAP_MAGIC", "SalvagedMcap", "salvage_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class SalvagedMcap:
    """Channels ``{id: (topic, schema name)}``, complete messages per channel id (``counts``), the messages of
    the kept channels ``[(channel id, log time ns, CDR bytes)]``, and whether the file was cut off."""

    channels: dict[int, tuple[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    truncated: bool = False
    keep: Callable[[str, str], bool] = lambda topic, schema: True
    kept: set[int] = field(default_factory=set)


def _string(buf: Any, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    if pos + 4 + n > len(buf):
        raise struct.error(f"a string of {n} bytes at {pos} passes the end of its record")
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8", "replace"), pos + 4 + n


def _walk(buf: Any, out: SalvagedMcap, schemas: dict[int, str]) -> bool:
    """Walk the records of ``buf``; returns False when a record was cut off."""
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            return False
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        start, end = pos + 9, pos + 9 + length
        try:
            if end > len(buf):
                if op == 0x06:  # a chunk cut off: its complete records still count
                    _chunk(buf[start:], out, schemas)
                return False
            done = _record(op, buf[start:end], out, schemas)
        except struct.error:  # a record shorter than its fields: damaged, and the framing after it unknown
            return False
        if done is not None:
            return done
        pos = end
    return True


def _record(op: int, rec: Any, out: SalvagedMcap, schemas: dict[int, str]) -> bool | None:
    """Read one record; True / False ends the walk (the data's end / a damaged chunk), None goes on."""
    if op == 0x03:  # schema
        (sid,) = struct.unpack_from("<H", rec, 0)
        schemas[sid], _ = _string(rec, 2)
    elif op == 0x04:  # channel
        cid, sid = struct.unpack_from("<HH", rec, 0)
        topic, _ = _string(rec, 4)
        out.channels[cid] = (topic, schemas.get(sid, ""))
        if out.keep(*out.channels[cid]):
            out.kept.add(cid)
    elif op == 0x05:  # message
        cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", rec, 0)
        out.counts[cid] = out.counts.get(cid, 0) + 1
        if cid in out.kept:
            out.messages.append((cid, log_time, bytes(rec[22:])))
    elif op == 0x06 and not _chunk(rec, out, schemas):
        return False
    elif op == 0x0F:  # data end: the records after it are the summary, which holds no message
        return True
    return None


def _decompress(compression: str, data: Any, size: int) -> bytes | None:
    """The records of a compressed chunk, or None when no module here undoes ``compression`` (or the
    bytes are damaged)."""
    try:
        if compression == "zstd":
            return _zstd(data, size)
        if compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            return bytes(lz4.frame.decompress(data))
    except ImportError:
        return None
    except Exception:  # noqa: BLE001  # the decompressors raise their own errors on damaged bytes
        return None
    return None


def _zstd(data: Any, size: int) -> bytes:
    """zstd with the first module present: the standard library's (Python 3.14), its backport, zstandard."""
    for name in ("compression.zstd", "backports.zstd"):
        try:
            return bytes(importlib.import_module(name).decompress(data))
        except ImportError:
            continue
    import zstandard  # type: ignore[import-not-found]

    return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))


#: The first bytes of a zstd frame (a CDR message starts with its encapsulation, 00 00 / 00 01 ...).
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def zstd_decompress(data: bytes) -> bytes:
    """One zstd frame (a message of a bag recorded with compression mode MESSAGE), decompressed."""
    return _zstd(data, 0)


def _chunk(rec: Any, out: SalvagedMcap, schemas: dict[int, str]) -> bool:
    if len(rec) < 32:
        return False
    (size,) = struct.unpack_from("<Q", rec, 16)  # uncompressed size of the records
    compression, pos = _string(rec, 28)
    if pos + 8 > len(rec):
        return False
    (n,) = struct.unpack_from("<Q", rec, pos)
    body = rec[pos + 8 : pos + 8 + n]
    if compression:
        if len(body) != n:  # cut off: a compressed stream cannot be read in part
            return False
        records = _decompress(compression, body, size)
        return records is not None and len(records) == size and _walk(records, out, schemas)
    return _walk(body, out, schemas) and len(body) == n


def salvage_mcap(path: Path, keep: Callable[[str, str], bool] = lambda topic, schema: True) -> SalvagedMcap:
    """The channels and complete messages of an MCAP file, as far as it can be read.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file.
    keep : callable
        ``keep(topic, schema name)``: whether to keep the payloads of a channel's messages (all are counted).
    """
    out = SalvagedMcap(keep=keep)
    with Path(path).open("rb") as fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            out.truncated = True
            return out
        if fh.seek(0, 2) == len(MCAP_MAGIC):  # nothing after the magic bytes
            out.truncated = True
            return out
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm, memoryview(mm) as view:
            whole = mm[-len(MCAP_MAGIC) :] == MCAP_MAGIC  # a file ends with the magic bytes again
            out.truncated = not _walk(view[len(MCAP_MAGIC) :], out, {}) or not whole
    return out
