"""Each compiled kernel is compiled once, whatever the arrays it is called with (session 29).

numba compiles a kernel once per combination of its arguments' types, and an array's writeability and
layout are part of its type. Before the inputs were handed over by ``_jit.kernel_array``, a read-only
history (a Track's arrays, a user's frozen array) and a writable one compiled the front end's kernels,
the network and the fused forecast twice each (81 signatures over the test suite, 50 after), and the
fused pass compiled ``filter_track`` twice more for its literal arguments: seconds of compilation each,
on a user's first forecasts.
"""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Predictor
from hybridtraj._checks import forecast_ok
from hybridtraj._jit import kernel_array
from hybridtraj.estimators import KalmanFrontEnd
from hybridtraj.estimators._ca_kernels import ca_filter, filter_track
from hybridtraj.estimators._start_kernels import noise_level, robust_start
from hybridtraj.learned import fused
from hybridtraj.learned._fused_kernels import _batch
from hybridtraj.learned.numpy_rnn import _forward, _forward_tiled


def _history(n: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 0.1 * np.arange(n)
    p = np.stack([3.0 * t, np.sin(t), 0.2 * t], axis=-1) + rng.normal(0.0, 0.05, (n, 3))
    return t, p


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def test_kernel_array_hands_over_c_contiguous_writable_arrays():
    a = np.arange(12.0).reshape(3, 4)
    assert kernel_array(a) is a  # already one: no copy
    ro = _read_only(a)
    out = kernel_array(ro)
    assert out.flags.writeable and out.flags.c_contiguous and out is not ro
    np.testing.assert_array_equal(out, a)
    strided = a[:, ::2]
    out = kernel_array(strided)
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, strided)
    out = kernel_array([1, 2, 3], np.float32)
    assert out.dtype == np.float32 and out.flags.writeable


@pytest.mark.parametrize("read_only_first", [True, False])
def test_read_only_and_writable_histories_share_one_compilation(read_only_first):
    """The shipped model's fused pass, its front end and the forecast check, fed the same history as
    read-only and as writable arrays (single and batch, streaming too), compile one signature each; and the
    two give the same forecast."""
    pred = Predictor.load()
    assert isinstance(pred.forecaster, fused.FusedForecaster)
    t, p = _history()
    tb, pb = np.tile(t, (3, 1)), np.tile(p, (3, 1, 1))
    kinds = [(_read_only(t), _read_only(p), _read_only(tb), _read_only(pb)), (t, p, tb, pb)]
    if not read_only_first:
        kinds.reverse()
    out = []
    for t1, p1, t3, p3 in kinds:
        out.append(pred.predict(t1, p1).positions)
        pred.predict_batch(t3, p3)
        fe = KalmanFrontEnd()
        fe.smooth_at(t3, p3, t3[:, -1:])  # the modular front end: noise, robust start, bank, filter
    np.testing.assert_array_equal(out[0], out[1])
    # entered from Python: compiled here or loaded from the disk cache, one signature each
    for kernel in (_batch, ca_filter, robust_start, noise_level, forecast_ok):
        sigs = kernel.signatures
        assert len(sigs) == 1, f"{kernel.py_func.__name__} compiled {len(sigs)} times: {sigs}"
    # entered from other kernels too (the fused pass, ca_filter): none listed where every caller came from
    # the disk cache, one where a caller was compiled in this process
    for kernel in (filter_track, _forward, _forward_tiled):
        assert len(kernel.signatures) <= 1, f"{kernel.py_func.__name__}: {kernel.signatures}"
