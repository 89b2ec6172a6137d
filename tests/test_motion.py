"""Motion models: exact discretisation F(dt), Q(dt) against filterpy and a Van Loan integral."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from hybridtraj import ValidationError
from hybridtraj.estimators.motion import (
    ConstantAcceleration,
    ConstantVelocity,
    KinematicModel,
    process_noise,
    transition_matrix,
)

ORDERS = (2, 3)
# regular and irregular steps, tiny to long
DTS = (1e-4, 0.01, 0.0371, 0.1, 0.2739, 1.0, 2.5)


def _van_loan(order: int, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q = int_0^dt e^{As} L q L^T e^{A^T s} ds by Van Loan's matrix exponential."""
    n = order
    A = np.eye(n, k=1)  # integrator chain
    L = np.zeros((n, 1))
    L[-1, 0] = 1.0  # white noise drives the highest derivative
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = L @ L.T * q
    M[n:, n:] = A.T
    E = expm(M * dt)
    F = E[n:, n:].T
    Q = F @ E[:n, n:]
    return F, Q


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("dt", DTS)
def test_against_filterpy_and_van_loan(order, dt):
    q = 3.7
    m = KinematicModel(order, q)
    F_vl, Q_vl = _van_loan(order, dt, q)
    np.testing.assert_allclose(m.F(dt), F_vl, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.Q(dt), Q_vl, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(
        m.Q(dt), Q_continuous_white_noise(dim=order, dt=dt, spectral_density=q), rtol=1e-13, atol=0
    )
    np.testing.assert_allclose(m.F(dt), expm(np.eye(order, k=1) * dt), rtol=1e-13, atol=1e-15)


def test_closed_forms():
    dt, q = 0.3, 2.0
    np.testing.assert_allclose(transition_matrix(dt, 3), [[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]])
    np.testing.assert_allclose(transition_matrix(dt, 2), [[1, dt], [0, 1]])
    np.testing.assert_allclose(process_noise(dt, 2, q), q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))


@pytest.mark.parametrize("order", ORDERS)
def test_zero_step(order):
    m = KinematicModel(order, 1.0)
    np.testing.assert_array_equal(m.F(0.0), np.eye(order))
    np.testing.assert_array_equal(m.Q(0.0), np.zeros((order, order)))


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("dt1, dt2", [(0.1, 0.1), (0.013, 0.29), (1.3, 0.07)])
def test_semigroup(order, dt1, dt2):
    m = KinematicModel(order, 0.8)
    np.testing.assert_allclose(m.F(dt1 + dt2), m.F(dt1) @ m.F(dt2), rtol=1e-13, atol=1e-15)
    # the noise over two steps: Q(dt1 + dt2) = F(dt2) Q(dt1) F(dt2)^T + Q(dt2)
    F2 = m.F(dt2)
    np.testing.assert_allclose(m.Q(dt1 + dt2), F2 @ m.Q(dt1) @ F2.T + m.Q(dt2), rtol=1e-12, atol=1e-18)


@settings(derandomize=True, database=None, max_examples=60, deadline=None)
@given(
    order=st.sampled_from(ORDERS),
    dt1=st.floats(1e-3, 5.0),
    dt2=st.floats(1e-3, 5.0),
    q=st.floats(1e-3, 1e3),
)
def test_semigroup_property(order, dt1, dt2, q):
    m = KinematicModel(order, q)
    np.testing.assert_allclose(m.F(dt1 + dt2), m.F(dt1) @ m.F(dt2), rtol=1e-12, atol=1e-12)
    F2 = m.F(dt2)
    np.testing.assert_allclose(m.Q(dt1 + dt2), F2 @ m.Q(dt1) @ F2.T + m.Q(dt2), rtol=1e-10, atol=1e-12 * q)


@pytest.mark.parametrize("order", ORDERS)
def test_Q_symmetric_psd(order, assert_sym_psd):
    m = KinematicModel(order, 5.0)
    Q = m.Q(np.array(DTS))
    np.testing.assert_array_equal(Q, np.swapaxes(Q, -1, -2))
    # relative to each matrix's own scale (dt^5 spans many decades)
    for Qk in Q:
        eig = np.linalg.eigvalsh(Qk)
        assert eig.min() >= -1e-12 * eig.max()
        assert eig.max() > 0
    assert_sym_psd(Q)


@pytest.mark.parametrize("order", ORDERS)
def test_vectorised_over_dt(order):
    m = KinematicModel(order, 1.5)
    dts = np.array([[0.01, 0.1, 0.5], [1.0, 0.0, 2.0]])
    F, Q = m.F(dts), m.Q(dts)
    assert F.shape == (2, 3, order, order) and Q.shape == (2, 3, order, order)
    for idx in np.ndindex(dts.shape):
        np.testing.assert_array_equal(F[idx], m.F(float(dts[idx])))
        np.testing.assert_array_equal(Q[idx], m.Q(float(dts[idx])))
    assert m.F([0.1, 0.2]).shape == (2, order, order)  # lists are fine
    assert m.F(0.1).shape == (order, order)


def test_factories():
    cv, ca = ConstantVelocity(2.0), ConstantAcceleration(3.0)
    assert (cv.order, cv.q) == (2, 2.0)
    assert (ca.order, ca.q) == (3, 3.0)
    assert isinstance(ca.q, float)


@pytest.mark.parametrize("order", ORDERS)
def test_negative_dt_raises(order):
    m = KinematicModel(order, 1.0)
    with pytest.raises(ValueError, match=r"dt must be non-negative \(seconds\); got minimum -0.1"):
        m.F(-0.1)
    with pytest.raises(ValueError, match="dt must be non-negative"):
        m.Q(np.array([0.1, -0.5, 0.2]))


def test_bad_dt_values():
    m = KinematicModel(2, 1.0)
    with pytest.raises(ValidationError, match="dt must be finite; got nan"):
        m.F(np.nan)
    with pytest.raises(ValidationError, match="dt must be finite; got inf"):
        m.Q([0.1, np.inf])
    with pytest.raises(TypeError, match="dt must be an array of real numbers; got None"):
        m.F(None)
    with pytest.raises(TypeError, match="dt must be an array of real numbers; got str"):
        m.Q("0.1")


@pytest.mark.parametrize("order", [1, 4, 0, "2"])
def test_bad_order(order):
    with pytest.raises(ValueError, match=r"order must be 2 \(constant velocity\) or 3 \(constant acceleration\)"):
        KinematicModel(order, 1.0)


@pytest.mark.parametrize(
    "q, exc, match",
    [
        (0.0, ValidationError, "q must be a positive finite number; got 0.0"),
        (-1.0, ValidationError, "q must be a positive finite number; got -1.0"),
        (np.nan, ValidationError, "q must be a positive finite number"),
        (None, TypeError, "q must be a real number; got None"),
        (True, TypeError, "q must be a real number; got bool"),
    ],
)
def test_bad_q(q, exc, match):
    with pytest.raises(exc, match=match):
        KinematicModel(3, q)
