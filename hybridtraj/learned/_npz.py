"""Reading ``.npz`` archives without trusting them: no pickle is executed, and nothing is allocated that
the file does not back.

``numpy.load`` of an archive decompresses a member before its caller can look at it, and allocates what a
member's header declares: a header that declares 10**12 floats raises MemoryError, and an unexpected member
of a gigabyte of zeros (a few megabytes compressed) is decompressed before it can be refused. Here the
members' names come from the archive's directory, and each member's dtype and shape from its ``.npy``
header (the first bytes of its data), so that a caller can refuse them before anything else is read; a
member is read only if its header's size matches the size the archive declares for it, and that size is
one its compressed data can hold (deflate expands at most ~1032:1).
"""

from __future__ import annotations

import math
import zipfile
import zlib
from pathlib import Path
from types import TracebackType
from typing import cast

import numpy as np

from ..exceptions import ValidationError

__all__ = ["NpzArchive", "read_npz"]

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK"
#: The most a deflated member may expand (deflate's own bound is about 1032:1), plus a little for headers.
_DEFLATE_RATIO = 1100
_MAX_HEADER = 10000  #: bytes of an .npy header (numpy's own default limit)
_KINDS = "biufcUS"  #: dtype kinds read: numbers, booleans and strings (never objects, never records)


class NpzArchive:
    """An ``.npz`` archive opened for reading (a context manager): ``names`` maps each array's name to its
    archive member; :meth:`header` gives a member's dtype and shape, :meth:`read` its array.

    Every failure raises ``error`` (a ValidationError subclass) naming the file as not a readable
    ``what``; the file is closed again on leaving the block."""

    def __init__(self, path: Path, what: str, error: type[ValidationError]) -> None:
        self.path, self.what, self.error = path, what, error
        self._zip: zipfile.ZipFile | None = None
        self.names: dict[str, zipfile.ZipInfo] = {}

    def fail(self, why: str) -> ValidationError:
        """The error for this file: ``<name> is not a readable hybridtraj <what> (<why>)``."""
        return self.error(f"{self.path.name} is not a readable hybridtraj {self.what} ({why})")

    def __enter__(self) -> NpzArchive:
        p = self.path
        try:
            with p.open("rb") as fh:
                start = fh.read(len(_NPY_MAGIC))
        except OSError as exc:
            raise self.fail(f"cannot be read: {exc.strerror}") from None
        if start == _NPY_MAGIC:
            raise self.error(
                f"{p.name} is not a hybridtraj {self.what}: it holds a single ndarray (an .npy file), "
                "not an .npz archive"
            )
        if not start.startswith(_ZIP_MAGIC):
            raise self.fail(
                "truncated or not an .npz archive: it does not start as a zip archive does; nothing in it was read "
                "or executed"
            )
        try:
            self._zip = zipfile.ZipFile(p)
            infos = self._zip.infolist()
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
            self.close()
            raise self.fail(f"truncated or not an .npz archive: {exc}") from None
        for info in infos:
            name = info.filename
            if info.is_dir() or not name.endswith(".npy"):
                self.close()
                raise self.error(f"{p.name} is not a hybridtraj {self.what}: its entry {name!r} is not a NumPy array")
            if name[:-4] in self.names:
                self.close()
                raise self.fail(f"the entry {name!r} appears twice")
            self.names[name[:-4]] = info
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()
            self._zip = None

    def _open(self, name: str) -> tuple[zipfile.ZipExtFile, np.dtype, tuple[int, ...], bool, int]:
        """The member ``name`` opened after its header: (file, dtype, shape, fortran order, data bytes)."""
        if self._zip is None:
            raise RuntimeError("NpzArchive.header and .read work inside its with-block only")
        info = self.names[name]
        if info.flag_bits & 0x1:
            raise self.fail(f"its entry {name!r} is encrypted")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise self.fail(f"its entry {name!r} is compressed by a method numpy does not write")
        if info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size:
            raise self.fail(f"its entry {name!r} is stored uncompressed but declares {info.file_size} bytes in "
                            f"{info.compress_size}")  # fmt: skip
        if info.file_size > _DEFLATE_RATIO * info.compress_size + 1024:
            raise self.fail(
                f"its entry {name!r} declares {info.file_size} bytes, more than its {info.compress_size} compressed "
                "bytes can hold"
            )
        fh = cast(zipfile.ZipExtFile, self._zip.open(info))
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh, max_header_size=_MAX_HEADER)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh, max_header_size=_MAX_HEADER)
            else:
                raise ValueError(f"an .npy format version {version} numpy does not write for plain arrays")
            head = fh.tell()
        except BaseException:
            fh.close()
            raise
        if dtype.hasobject or dtype.fields is not None or dtype.kind not in _KINDS:
            fh.close()
            raise self.fail(
                f"its entry {name!r} holds {'Python objects' if dtype.hasobject else f'dtype {dtype}'}, which is "
                "refused unread: no pickle is executed"
            )
        if any(not isinstance(d, int) or d < 0 for d in shape):
            fh.close()
            raise self.fail(f"its entry {name!r} declares the shape {shape}, not one of non-negative sizes")
        nbytes = math.prod(shape) * dtype.itemsize
        if head + nbytes != info.file_size:
            fh.close()
            raise self.fail(
                f"its entry {name!r} declares an array of shape {shape} ({nbytes} bytes of {dtype}) but holds "
                f"{info.file_size - head} bytes"
            )
        return fh, dtype, tuple(shape), bool(fortran), nbytes

    def header(self, name: str) -> tuple[np.dtype, tuple[int, ...]]:
        """The dtype and shape that member ``name`` declares (checked to fit its size); its data is not read."""
        fh, dtype, shape, _, _ = self._guard(name)
        fh.close()
        return dtype, shape

    def read(self, name: str) -> np.ndarray:
        """The array of member ``name``, a writable array of the dtype and shape its header declares."""
        fh, dtype, shape, fortran, nbytes = self._guard(name)
        try:
            buf = bytearray(nbytes)
            view, got = memoryview(buf), 0
            while got < nbytes:
                n = fh.readinto(view[got:])
                if not n:
                    raise EOFError(f"the entry {name!r} ends after {got} of its {nbytes} bytes")
                got += n
            if fh.read(1):  # (also makes the zip module check the member's CRC)
                raise ValueError(f"the entry {name!r} holds more than its header declares")
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
            raise self.fail(f"truncated or corrupt: {exc}") from None
        finally:
            fh.close()
        return np.frombuffer(buf, dtype=dtype).reshape(shape, order="F" if fortran else "C")

    def _guard(self, name: str) -> tuple[zipfile.ZipExtFile, np.dtype, tuple[int, ...], bool, int]:
        try:
            return self._open(name)
        except ValidationError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, TypeError, SyntaxError) as exc:
            raise self.fail(f"truncated or corrupt: the entry {name!r} is no readable .npy array ({exc})") from None


def read_npz(p: Path, what: str, error: type[ValidationError]) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``p`` (no pickle; see :class:`NpzArchive`), or ``error``
    naming the file as not a readable ``what``."""
    with NpzArchive(p, what, error) as z:
        return {k: z.read(k) for k in z.names}
