"""Forecast metrics against hand-computed examples."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from hybridtraj import ValidationError
from hybridtraj import metrics as M

# two windows, H = 2 steps; errors are 3-4-5 triangles and axis-aligned steps
PRED = np.array(
    [
        [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]],
        [[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    ]
)
TRUTH = np.array(
    [
        [[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]],  # errors 5, 0
        [[2.0, 0.0, 1.0], [0.0, 0.0, -2.0]],  # errors 1, 2
    ]
)


def test_step_errors():
    np.testing.assert_allclose(M.step_errors(PRED, TRUTH), [[5.0, 0.0], [1.0, 2.0]])


def test_rmse_ade_fde():
    np.testing.assert_allclose(M.rmse(PRED, TRUTH), [np.sqrt(25 / 2), np.sqrt(5 / 2)])
    np.testing.assert_allclose(M.ade(PRED, TRUTH), [2.5, 1.5])
    np.testing.assert_allclose(M.fde(PRED, TRUTH), [0.0, 2.0])


def test_rmse_by_step():
    np.testing.assert_allclose(M.rmse_by_step(PRED, TRUTH), [np.sqrt((25 + 1) / 2), np.sqrt((0 + 4) / 2)])
    # one window: the per-step error itself
    np.testing.assert_allclose(M.rmse_by_step(PRED[1], TRUTH[1]), [1.0, 2.0])
    # extra leading axes are windows too
    np.testing.assert_allclose(M.rmse_by_step(PRED[None], TRUTH[None]), M.rmse_by_step(PRED, TRUTH))


def test_mae():
    # window 0: |3| + |4| over 6 coordinates; window 1: |1| + |2| over 6
    np.testing.assert_allclose(M.mae(PRED, TRUTH), [7 / 6, 3 / 6])


def test_r2():
    flat = TRUTH.reshape(-1, 3)
    ss_res = np.sum((PRED - TRUTH) ** 2)  # 25 + 1 + 4 = 30
    ss_tot = np.sum((flat - flat.mean(axis=0)) ** 2)
    assert ss_res == 30.0
    assert M.r2(PRED, TRUTH) == pytest.approx(1 - 30.0 / ss_tot)
    assert M.r2(TRUTH, TRUTH) == 1.0
    const = np.ones((2, 2, 3))
    assert np.isnan(M.r2(const + 1, const))  # no variance in the truth
    # predicting the mean gives 0
    assert M.r2(np.broadcast_to(flat.mean(axis=0), TRUTH.shape), TRUTH) == pytest.approx(0.0, abs=1e-12)


def test_nees_hand_example():
    pred = np.zeros((1, 2, 3))
    truth = np.array([[[1.0, 2.0, 0.0], [0.0, 0.0, 3.0]]])
    cov = np.array([[np.diag([1.0, 4.0, 1.0]), np.diag([1.0, 1.0, 9.0])]])
    np.testing.assert_allclose(M.nees(pred, truth, cov), [[1.0 + 1.0, 1.0]])
    # a correlated covariance: e^T C^-1 e with C = [[2, 1], [1, 2]] in x-y, e = (1, 1, 0): 2/3
    c = np.eye(3)
    c[:2, :2] = [[2.0, 1.0], [1.0, 2.0]]
    assert M.nees(np.zeros((1, 3)), np.array([[1.0, 1.0, 0.0]]), c[None])[0] == pytest.approx(2.0 / 3.0)


def test_coverage_hand_example():
    pred = np.zeros((4, 1, 3))
    truth = np.array([[[1.0, 0, 0]], [[2.0, 0, 0]], [[3.0, 0, 0]], [[0, 0, 2.7]]])
    cov = np.broadcast_to(np.eye(3), (4, 1, 3, 3))
    # NEES 1, 4, 9, 7.29 against 7.815
    assert M.coverage(pred, truth, cov) == 0.75
    assert M.coverage(pred, truth, cov, threshold=4.0) == 0.5
    assert M.CHI2_3DOF_95 == pytest.approx(chi2.ppf(0.95, 3), rel=1e-12)


def test_coverage_of_own_samples_is_95_percent():
    rng = np.random.default_rng(0)
    W, H = 4000, 5
    A = rng.normal(0, 1, (W, H, 3, 3))
    cov = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(3)  # random SPD covariances
    pred = rng.normal(0, 10, (W, H, 3))
    L = np.linalg.cholesky(cov)
    truth = pred + np.einsum("whij,whj->whi", L, rng.normal(0, 1, (W, H, 3)))
    cov_rate = M.coverage(pred, truth, cov)
    # binomial std over 20,000 points is 0.0015
    assert abs(cov_rate - 0.95) < 0.006
    n = M.nees(pred, truth, cov)
    assert abs(n.mean() - 3.0) < 0.05  # a consistent estimator has mean NEES 3
    # per step too
    for k in range(H):
        assert abs(M.coverage(pred[:, k : k + 1], truth[:, k : k + 1], cov[:, k : k + 1]) - 0.95) < 0.015
    # a covariance four times too small covers much less
    assert M.coverage(pred, truth, cov / 4.0) < 0.6


def test_accepts_lists():
    assert M.rmse([[[0, 0, 0]]], [[[3, 4, 0]]]).tolist() == [5.0]


@pytest.mark.parametrize(
    "pred, truth, match",
    [
        (np.zeros((2, 3)), np.zeros((3, 3)), r"pred and truth must have the same shape; got \(2, 3\) and \(3, 3\)"),
        (np.zeros((2, 2)), np.zeros((2, 2)), r"pred must have shape \(..., H, 3\); got \(2, 2\)"),
        (np.zeros(3), np.zeros(3), r"pred must have shape \(..., H, 3\); got \(3,\)"),
        (np.full((1, 3), np.nan), np.zeros((1, 3)), "pred must be finite"),
        (np.zeros((1, 3)), np.full((1, 3), np.inf), "truth must be finite"),
    ],
)
def test_errors(pred, truth, match):
    for fn in (M.step_errors, M.rmse, M.ade, M.fde, M.mae, M.r2):
        with pytest.raises(ValidationError, match=match):
            fn(pred, truth)


def test_type_errors():
    with pytest.raises(TypeError, match="pred must be an array of real numbers; got None"):
        M.rmse(None, np.zeros((1, 3)))
    with pytest.raises(TypeError, match="truth must be an array of real numbers; got str"):
        M.ade(np.zeros((1, 3)), "truth")


def test_nees_cov_shape():
    with pytest.raises(ValidationError, match=r"cov must have shape \(2, 3, 3\) to match pred; got \(2, 3\)"):
        M.nees(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(TypeError, match="cov must be an array of real numbers; got None"):
        M.coverage(np.zeros((2, 3)), np.zeros((2, 3)), None)


def test_coverage_refuses_covariances_that_are_not_one():
    """A negated or asymmetric covariance was scored (-C counted every miss inside: coverage 1.0)."""
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(50, 1, 3))
    pred = truth + rng.normal(scale=5.0, size=truth.shape)
    C = np.broadcast_to(0.01 * np.eye(3), (50, 1, 3, 3)).copy()
    assert M.coverage(pred, truth, C) == 0.0
    with pytest.raises(ValidationError, match="cov must be positive semi-definite"):
        M.coverage(pred, truth, -C)
    A = C.copy()
    A[..., 0, 1] = 0.005
    with pytest.raises(ValidationError, match="cov must be symmetric"):
        M.coverage(pred, truth, A)
    for bad in ("x", -1.0):
        with pytest.raises((ValidationError, TypeError), match="threshold must be"):
            M.coverage(pred, truth, C, threshold=bad)


def test_coverage_refuses_a_covariance_negative_within_rounding_along_the_error():
    """A variance of -1e-9 m^2 passes the semi-definiteness tolerance; its NEES came out -1e9, so a 1 m miss
    along it was counted inside the 95% ellipsoid (coverage 1.0)."""
    pred, truth = np.zeros((1, 1, 3)), np.array([[[0.0, 0.0, 1.0]]])
    C = np.diag([1.0, 1.0, -1e-9])[None, None]
    for fn in (M.nees, M.coverage):
        with pytest.raises(ValidationError, match=r"cov must be positive definite; got a matrix at index \(0, 0\)"):
            fn(pred, truth, C)
    assert M.nees(pred, np.array([[[1.0, 0.0, 0.0]]]), C)[0, 0] == pytest.approx(1.0)  # no error along it: fine
