"""The compiled-kernel settings (hybridtraj._jit): the on-disk cache is keyed on every kernel's source."""

from __future__ import annotations

from pathlib import Path

import hybridtraj
from hybridtraj import _jit

ROOT = Path(hybridtraj.__file__).resolve().parent


def test_the_package_kernels_are_cached_in_the_source_keyed_directory():
    """numba checks a cached function against its own file only: this package's kernels go to a directory
    keyed on the whole package's source instead (other numba code is left to numba)."""
    from hybridtraj.estimators import _ca_kernels

    assert _jit.CACHE_DIR is not None
    cache = _ca_kernels.ca_filter._cache
    assert Path(cache._cache_path).resolve().is_relative_to(_jit.CACHE_DIR.resolve())


def test_cache_directory_follows_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    a = _jit._cache_dir()
    assert a is not None and a.is_dir() and a.parent == tmp_path / "hybridtraj" / "numba"
    assert _jit._cache_dir() == a  # the same sources: the same directory
    original = Path.read_bytes

    def edited(self: Path) -> bytes:
        data = original(self)
        return data + b"\n# edited" if self.name == "robust.py" else data  # not a kernel module: constants

    monkeypatch.setattr(Path, "read_bytes", edited)
    b = _jit._cache_dir()
    assert b is not None and b != a  # one kernel edited: a fresh cache


def test_run_rows_covers_every_row_once_and_raises_the_first_error():
    import numpy as np
    import pytest

    seen = np.zeros(1000, dtype=int)

    def work(lo: int, hi: int) -> None:
        seen[lo:hi] += 1

    _jit.run_rows(work, 1000, min_rows=10)
    assert (seen == 1).all()
    _jit.run_rows(work, 5, min_rows=10)  # too few rows for a thread: in the caller
    assert (seen[:5] == 2).all()

    def bad(lo: int, hi: int) -> None:
        if lo > 0:
            raise RuntimeError(f"slice {lo}")

    if _jit._cores() > 1:
        with pytest.raises(RuntimeError, match="slice"):
            _jit.run_rows(bad, 1000, min_rows=10)


def test_run_rows_in_chunks_hands_out_aligned_slices(monkeypatch):
    import threading

    import numpy as np
    import pytest

    monkeypatch.setattr(_jit, "_cores", lambda: 3)
    seen = np.zeros(1000, dtype=int)
    slices, names = [], set()

    def work(lo: int, hi: int) -> None:
        seen[lo:hi] += 1
        slices.append((lo, hi))
        names.add(threading.current_thread().name)

    _jit.run_rows(work, 1000, min_rows=10, chunk=64)
    assert (seen == 1).all()
    assert sorted(slices) == [(lo, min(lo + 64, 1000)) for lo in range(0, 1000, 64)]
    assert len(names) >= 1
    with pytest.raises(ValueError, match="chunk must be a positive number of rows; got 0"):
        _jit.run_rows(work, 1000, chunk=0)


def test_batches_give_the_same_numbers_on_any_number_of_cores(monkeypatch):
    import numpy as np

    from hybridtraj import Predictor

    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.08, 0.12, (150, 21)), axis=1)  # irregular: groups of history lengths
    p = np.cumsum(rng.normal(0, 0.3, (150, 21, 3)), axis=1)
    t65 = np.tile(0.1 * np.arange(21), (65, 1)) + 10.0 * np.arange(65)[:, None]  # one length: a last slice of 1
    cases = {"irregular": (t, p), "65 rows": (t65, p[:65])}
    out = {}
    for cores in (1, 2, 3):
        monkeypatch.setattr(_jit, "_cores", lambda cores=cores: cores)
        for mirror in (False, True):
            pred = Predictor.load(mirror=mirror)
            for name, (tt, pp) in cases.items():
                out[cores, mirror, name] = pred.predict_batch(tt, pp)
    for mirror in (False, True):
        for name in cases:
            for cores in (2, 3):
                a, b = out[1, mirror, name], out[cores, mirror, name]
                np.testing.assert_array_equal(a.positions, b.positions)
                np.testing.assert_array_equal(a.position_cov, b.position_cov)


def test_stale_cache_directories_are_pruned(tmp_path, monkeypatch):
    import os
    import time

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base = tmp_path / "hybridtraj" / "numba"
    old, recent = base / "old", base / "recent"
    for d in (old, recent):
        d.mkdir(parents=True)
        (d / "f.nbc").write_bytes(b"x")
    long_ago = time.time() - 40 * 24 * 3600
    os.utime(old, (long_ago, long_ago))
    current = _jit._cache_dir()
    assert current is not None and current.is_dir()
    assert not old.exists() and recent.exists()


def test_without_a_usable_cache_directory_the_kernels_are_compiled_not_cached_beside_the_sources(tmp_path):
    """XDG_CACHE_HOME and HOME a regular file: no cache directory can be made. numba then cached beside the
    sources (stale code after an edit: its check reads a kernel's own file only), and where the sources are
    read-only too, `import hybridtraj` raised "cannot cache function"."""
    import os
    import subprocess
    import sys

    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    env = {**os.environ, "XDG_CACHE_HOME": str(blocker), "HOME": str(blocker)}
    code = "from hybridtraj import _jit, _checks\nprint(_jit.CACHE_DIR, type(_checks.forecast_ok._cache).__name__)\n"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", "NullCache"]
