"""Shared fixtures of the test suite.

Everything random is seeded here or in the test itself; nothing reads the clock.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

#: ../shared relative to the repository: data every developer and CI has, but the repository may not copy.
SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ../shared folder; skips the test cleanly when it (or its flights) is absent."""
    if not (SHARED / "data" / "flights").is_dir():
        pytest.skip(f"../shared is absent (looked for {SHARED / 'data' / 'flights'})")
    return SHARED


@pytest.fixture(scope="session")
def flights_dir(shared_dir: Path) -> Path:
    """The recorded flights of ../shared/data/flights."""
    return shared_dir / "data" / "flights"


def _assert_sym_psd(cov: np.ndarray, rtol: float = 1e-9) -> None:
    """Every matrix of a stack (..., n, n) is symmetric and positive semi-definite."""
    cov = np.asarray(cov, dtype=np.float64)
    assert np.all(np.isfinite(cov))
    scale = max(1.0, float(np.max(np.abs(cov))))
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), rtol=0, atol=rtol * scale)
    eig = np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    assert eig.min() >= -rtol * scale, f"smallest eigenvalue {eig.min()}"


def _line_track(n: int = 21, dt: float = 0.1, p0=(10.0, -20.0, 5.0), v=(2.0, -1.0, 0.5), t0: float = 0.0):
    """Times (n,) and noise-free constant-velocity positions (n, 3)."""
    t = t0 + dt * np.arange(n)
    p = np.asarray(p0) + (t - t0)[:, None] * np.asarray(v)
    return t, p


@pytest.fixture(scope="session")
def assert_sym_psd():
    """``assert_sym_psd(cov, rtol=1e-9)``: every matrix of a stack is symmetric positive semi-definite."""
    return _assert_sym_psd


@pytest.fixture(scope="session")
def line_track():
    """``line_track(n, dt, p0, v, t0)``: a noise-free constant-velocity track (times, positions)."""
    return _line_track


@pytest.fixture
def torch_one_thread():
    """Run torch on one thread in the test (small networks; much faster on a shared machine)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture
def restore_torch_threads():
    """Give torch back the thread count it had before the test (training sets its own)."""
    import torch

    old = torch.get_num_threads()
    yield
    torch.set_num_threads(old)


@pytest.fixture
def cli_training_one_thread(monkeypatch):
    """The command line's training on one thread: train() sets torch's process-wide thread count to its
    configuration's ``threads`` (2 unless ``--threads`` is given), and tiny RNNs on two threads of a busy
    2-core machine run ~100x slower than on one. The thread count torch had is given back after the test."""
    import sys
    from dataclasses import dataclass

    import torch

    from hybridtraj.learned import TrainConfig

    @dataclass(frozen=True)
    class _OneThread(TrainConfig):
        threads: int = 1

    old = torch.get_num_threads()
    # the module: the attribute hybridtraj.learned.train is the function train()
    monkeypatch.setattr(sys.modules["hybridtraj.learned.train"], "TrainConfig", _OneThread)
    yield
    torch.set_num_threads(old)
