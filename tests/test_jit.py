"""The compiled-kernel settings (hybridtraj._jit): the on-disk cache is keyed on every kernel's source."""

from __future__ import annotations

import re
from pathlib import Path

import hybridtraj
from hybridtraj import _jit

ROOT = Path(hybridtraj.__file__).resolve().parent


def test_every_module_with_kernels_keys_the_cache():
    """A module that compiles kernels but is missing from KERNEL_MODULES could leave stale machine code of
    its callers in the cache when edited (numba checks a function against its own file only)."""
    users = set()
    for path in ROOT.rglob("*.py"):
        if re.search(r"^from \.+_jit import .*njit", path.read_text(), flags=re.M):
            users.add(path.relative_to(ROOT).as_posix())
    assert users, "no kernel modules found"
    assert users | {"_jit.py"} == set(_jit.KERNEL_MODULES)


def test_cache_directory_follows_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    a = _jit._cache_dir()
    assert a is not None and a.is_dir() and a.parent == tmp_path / "hybridtraj" / "numba"
    assert _jit._cache_dir() == a  # the same sources: the same directory
    original = Path.read_bytes

    def edited(self: Path) -> bytes:
        data = original(self)
        return data + b"\n# edited" if self.name == "_ca_kernels.py" else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    b = _jit._cache_dir()
    assert b is not None and b != a  # one kernel edited: a fresh cache
