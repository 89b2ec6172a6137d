"""Review 28 of the evaluation protocol and its metrics: the evaluation module split into a package by concept,
and the metrics checked against independent re-implementations of PROTOCOL.md (per-window RMSE of the 3-D
error, ADE, FDE, NEES, the 95% ellipsoid of chi-square(3)), with the edge inputs that gave inf or 0 instead
of the number (errors of 1e160 m or 1e-170 m) or a warning and inf instead of a clear error."""

from __future__ import annotations

import importlib
import inspect
import warnings
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

import hybridtraj.evaluation as E
from hybridtraj import ValidationError
from hybridtraj import metrics as M


# ---------------------------------------------------------------- the package
def test_evaluation_is_a_package_of_one_concept_per_module():
    """evaluation.py was one 709-line module (STYLE.md: one concept per module, ~400 lines a warning): now the
    package re-exports the same public names from its private modules, each under 400 lines."""
    assert E.__all__ == [
        "flight_family",
        "load_flight",
        "resample",
        "Windows",
        "make_windows",
        "InputCorruption",
        "corrupt_windows",
        "flight_windows",
        "MethodScore",
        "Evaluation",
        "evaluate",
        "dirty_input_report",
    ]
    assert hasattr(E, "__path__"), "hybridtraj.evaluation must be a package"
    homes = {}
    for name in E.__all__:
        module = inspect.getmodule(getattr(E, name))
        assert module is not None and module.__name__.startswith("hybridtraj.evaluation._"), name
        homes.setdefault(module.__name__, set()).add(name)
    assert homes == {
        "hybridtraj.evaluation._data": {
            "flight_family", "load_flight", "resample", "Windows", "make_windows", "flight_windows",
        },
        "hybridtraj.evaluation._corruption": {"InputCorruption", "corrupt_windows", "dirty_input_report"},
        "hybridtraj.evaluation._scoring": {"MethodScore", "Evaluation", "evaluate"},
    }  # fmt: skip
    for name in homes:
        lines = Path(inspect.getfile(importlib.import_module(name))).read_text().count("\n")
        assert lines < 400, (name, lines)
    assert E.NED_FAMILIES == ("ansfl",)  # hybridtraj.cli imports it


def test_corrupted_windows_keep_the_futures_and_their_type():
    t = np.arange(40) * 0.1
    p = np.column_stack([t, 2 * t, 0 * t])
    w = E.make_windows(t, p)
    c = E.corrupt_windows(w, E.InputCorruption(noise_std=0.1, drop_fraction=0.2), np.random.default_rng(3))
    assert type(c) is E.Windows and c.fut_t is w.fut_t and c.fut_p is w.fut_p
    assert c.hist_t.shape == (2, 17) and not np.array_equal(c.hist_p, w.hist_p[:, :17])


# ---------------------------------------------------------------- independent re-implementations
def _dec_errors(pred: np.ndarray, truth: np.ndarray) -> list[list[Decimal]]:
    """e_k of every window, in 50-digit decimals (no overflow, no underflow)."""
    out = []
    for pw, tw in zip(pred.reshape(-1, *pred.shape[-2:]), truth.reshape(-1, *truth.shape[-2:]), strict=True):
        out.append(
            [
                sum((Decimal(a) - Decimal(b)) ** 2 for a, b in zip(pk, tk, strict=True)).sqrt()
                for pk, tk in zip(pw, tw, strict=True)
            ]
        )
    return out


def _oracle(pred: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray | float]:
    with localcontext() as ctx:
        ctx.prec = 50
        e = _dec_errors(pred, truth)
        H = len(e[0])
        shape = pred.shape[:-2]
        rmse = [(sum(x * x for x in w) / H).sqrt() for w in e]
        ade = [sum(w) / H for w in e]
        by_step = [(sum(w[k] ** 2 for w in e) / len(e)).sqrt() for k in range(H)]
        flat_p = [Decimal(x) for x in pred.ravel()]
        flat_t = [Decimal(x) for x in truth.ravel()]
        mae = []
        n = H * 3
        for i in range(len(e)):
            mae.append(
                sum(abs(a - b) for a, b in zip(flat_p[i * n : (i + 1) * n], flat_t[i * n : (i + 1) * n], strict=True))
                / n
            )
        mean = [sum(flat_t[a::3]) / (len(flat_t) // 3) for a in range(3)]
        ss_res = sum((a - b) ** 2 for a, b in zip(flat_p, flat_t, strict=True))
        ss_tot = sum((b - mean[i % 3]) ** 2 for i, b in enumerate(flat_t))
        return {
            "rmse": np.array([float(x) for x in rmse]).reshape(shape),
            "ade": np.array([float(x) for x in ade]).reshape(shape),
            "fde": np.array([float(w[-1]) for w in e]).reshape(shape),
            "rmse_by_step": np.array([float(x) for x in by_step]),
            "mae": np.array([float(x) for x in mae]).reshape(shape),
            "r2": float(1 - ss_res / ss_tot),
        }


@pytest.mark.parametrize("scale", [1.0, 1e-3, 1e160, 1e-170, 1e300])
@pytest.mark.parametrize("shape", [(6, 4), (1, 1), (2, 3, 5)])
def test_the_figures_match_an_exact_reimplementation_at_every_magnitude(scale, shape):
    """Errors of 1e160 m gave inf (e^2 overflows) and of 1e-170 m gave 0 (e^2 underflows), with NumPy's
    warnings; the figures are now the exact ones at any magnitude a float holds (and unchanged between)."""
    rng = np.random.default_rng(int(np.log10(scale)) + 400 + len(shape))
    truth = rng.normal(size=shape + (3,)) * scale
    pred = truth + rng.normal(size=shape + (3,)) * scale
    want = _oracle(pred, truth)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or underflow on the way
        got = {
            "rmse": M.rmse(pred, truth),
            "ade": M.ade(pred, truth),
            "fde": M.fde(pred, truth),
            "rmse_by_step": M.rmse_by_step(pred, truth),
            "mae": M.mae(pred, truth),
        }
        r2 = M.r2(pred, truth) if np.prod(shape) > 1 else None
    for k, v in got.items():
        np.testing.assert_allclose(v, want[k], rtol=1e-13, atol=0, err_msg=k)
        assert np.shape(v) == np.shape(want[k]), k
    if r2 is not None:
        np.testing.assert_allclose(r2, want["r2"], rtol=1e-12)


def test_ordinary_figures_are_the_plain_formula_bit_for_bit():
    """The rescaling only acts beyond 2**500: between, the figures are sqrt(mean e^2) etc. exactly (the
    accuracy tables do not move)."""
    rng = np.random.default_rng(28)
    truth = rng.normal(size=(50, 10, 3)) * 30
    pred = truth + rng.normal(size=truth.shape)
    e = np.linalg.norm(pred - truth, axis=-1)
    assert np.array_equal(M.step_errors(pred, truth), e)
    assert np.array_equal(M.rmse(pred, truth), np.sqrt(np.mean(e * e, axis=-1)))
    assert np.array_equal(M.ade(pred, truth), np.mean(e, axis=-1))
    assert np.array_equal(M.rmse_by_step(pred, truth), np.sqrt(np.mean(e * e, axis=0)))
    assert np.array_equal(M.mae(pred, truth), np.mean(np.abs(pred - truth), axis=(-2, -1)))


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, 3, 3))
    return a @ np.swapaxes(a, -1, -2) + 0.05 * np.eye(3)


def test_nees_and_coverage_match_an_independent_reimplementation():
    """NEES e^T C^-1 e by each matrix's own inverse, coverage against scipy's chi-square(3) 0.95 quantile."""
    rng = np.random.default_rng(7)
    W, H = 400, 3
    cov = _random_spd(rng, W * H).reshape(W, H, 3, 3)
    truth = rng.normal(size=(W, H, 3))
    # draws of the forecasts' own Gaussians: about 95% inside
    pred = truth + np.einsum("whij,whj->whi", np.linalg.cholesky(cov), rng.normal(size=(W, H, 3)))
    want = np.empty((W, H))
    for w in range(W):
        for h in range(H):
            d = pred[w, h] - truth[w, h]
            want[w, h] = d @ np.linalg.inv(cov[w, h]) @ d
    np.testing.assert_allclose(M.nees(pred, truth, cov), want, rtol=1e-9)
    q = chi2.ppf(0.95, 3)
    assert M.CHI2_3DOF_95 == pytest.approx(q, rel=1e-15)
    last = (slice(None), slice(H - 1, H))
    assert M.coverage(pred[last], truth[last], cov[last]) == np.mean(want[:, -1] <= q)
    assert 0.9 < M.coverage(pred, truth, cov) < 0.99


def test_one_window_of_one_step():
    pred, truth = np.array([[3.0, 4.0, 12.0]]), np.zeros((1, 3))
    assert M.rmse(pred, truth) == M.ade(pred, truth) == M.fde(pred, truth) == 13.0
    assert np.shape(M.rmse(pred, truth)) == ()
    assert M.rmse_by_step(pred, truth).tolist() == [13.0]
    cov = np.diag([9.0, 16.0, 144.0])[None]
    assert M.nees(pred, truth, cov).tolist() == [3.0]
    assert M.coverage(pred, truth, cov) == 1.0
    assert M.coverage(pred, truth, cov / 4) == 0.0  # NEES 12 > 7.81


# ---------------------------------------------------------------- edge cases
def test_an_error_past_what_a_float_holds_is_a_clear_error():
    """1e308 against -1e308 gave inf for every figure, with an overflow warning."""
    big = np.full((1, 2, 3), 1e308)
    for f in (M.step_errors, M.rmse, M.ade, M.mae):
        with pytest.raises(ValidationError, match=r"pred and truth must differ by less than a float holds.*index"):
            f(big, -big)
    with pytest.raises(ValidationError, match=r"pred must lie within 1.8e308 m of truth.*index \(0, 0\)"):
        M.rmse(1.5 * big, np.zeros_like(big))  # 1.5e308 off in each coordinate: 2.6e308 in 3-D


def test_nees_past_what_a_float_holds_is_inf_quietly():
    """An error of 1e200 m against C = I: e^T C^-1 e = 3e400 is past every float, so inf (outside every
    ellipsoid) is the number; it came with an overflow warning."""
    pred = np.full((1, 1, 3), 1e200)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert M.nees(pred, np.zeros_like(pred), np.eye(3)[None, None]).tolist() == [[np.inf]]
        assert M.coverage(pred, np.zeros_like(pred), np.eye(3)[None, None]) == 0.0


def test_near_singular_covariances_give_the_number_or_a_clear_error():
    one = np.ones((1, 1, 3))
    zero = np.zeros((1, 1, 3))
    thin = np.diag([1.0, 1.0, 1e-20])[None, None]  # ill-conditioned, but exactly invertible
    assert M.nees(one, zero, thin)[0, 0] == pytest.approx(2.0 + 1e20, rel=1e-15)
    with pytest.raises(ValidationError, match=r"cov must be positive definite \(invertible\); got a singular"):
        M.nees(one, zero, np.diag([1.0, 1.0, 0.0])[None, None])
    v = np.random.default_rng(1).normal(size=3)  # rank 1, singular up to rounding: solve's answer is noise
    with pytest.raises(ValidationError, match=r"cov must be positive definite"):
        M.nees(one, zero, np.outer(v, v)[None, None])


@pytest.mark.parametrize("where", ["pred", "truth", "cov"])
def test_nan_anywhere_is_named(where):
    pred, truth, cov = np.ones((2, 1, 3)), np.zeros((2, 1, 3)), np.tile(np.eye(3), (2, 1, 1, 1))
    arrays = {"pred": pred, "truth": truth, "cov": cov}
    arrays[where].flat[-1] = np.nan
    with pytest.raises(ValidationError, match=rf"^{where} must be finite; got nan at index"):
        M.coverage(**arrays)
    if where != "cov":
        with pytest.raises(ValidationError, match=rf"^{where} must be finite"):
            M.rmse(arrays["pred"], arrays["truth"])
