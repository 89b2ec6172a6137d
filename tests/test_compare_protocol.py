"""`hybridtraj compare`'s JSON figures against an independent implementation of the evaluation protocol.

The reference below is written from the protocol text (../shared/PROTOCOL.md), not from
hybridtraj.evaluation: its own CSV reading and NED -> ENU turn, its own resampling onto t0 + 0.1 k
(t0 + 0.1 k < t_last), its own windows of 21 + 10 samples, its own noise (the seed convention of
``evaluate``: flight i of the command line draws from ``default_rng(seed + i)``, one
``normal(0, sigma, (W, 21, 3))`` over its windows' inputs), forecasts from the same forecaster objects,
and its own metrics. The issue's target is agreement within 1%; the two do the same arithmetic, so they
agree to rounding, and the test holds them to 1e-9.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from hybridtraj import Predictor
from hybridtraj.cli import main
from hybridtraj.learned import default_model_path

DT, HISTORY, HORIZON = 0.1, 21, 10
TIGHT = 1e-9  # the issue asks for 1%


# ----------------------------------------------------------------------------------------- the reference
def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, ENU positions) of a t,x,y,z flight CSV; the ``ansfl`` family is NED."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 1, 2, 3), ndmin=2)
    t, p = data[:, 0], data[:, 1:4]
    if path.name.split("_", 1)[0] == "ansfl":  # x_enu = y, y_enu = x, z_enu = -z
        p = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])
    return t, p


def _windows(t: np.ndarray, p: np.ndarray, stride: int):
    """Every ``stride``-th window of 21 inputs and 10 futures on the 0.1 s grid."""
    n = int((t[-1] - t[0]) / DT) + 2
    grid = t[0] + DT * np.arange(n)
    grid = grid[grid < t[-1]]
    gp = np.stack([np.interp(grid, t, p[:, a]) for a in range(3)], axis=1)
    rows = []
    for s in range(0, len(grid) - HISTORY - HORIZON + 1, stride):
        rows.append(np.arange(s, s + HISTORY + HORIZON))
    idx = np.array(rows, dtype=int).reshape(-1, HISTORY + HORIZON)
    return grid[idx[:, :HISTORY]], gp[idx[:, :HISTORY]], grid[idx[:, HISTORY:]], gp[idx[:, HISTORY:]]


def _reference(paths: list[Path], methods: list[str], sigma: float, seed: int, stride: int) -> dict:
    forecasters = {m: Predictor(m).forecaster for m in methods}
    per_family: dict[str, dict[str, list]] = {}
    threshold = chi2.ppf(0.95, 3)
    for i, path in enumerate(paths):
        ht, hp, ft, fp = _windows(*_read(path), stride)
        if len(ht) == 0:
            continue
        if sigma > 0:
            hp = hp + np.random.default_rng(seed + i).normal(0.0, sigma, size=hp.shape)
        fam = per_family.setdefault(path.name.split("_", 1)[0], {m: [] for m in methods})
        for m, fc in forecasters.items():
            f = fc.predict(ht, hp, ft)
            err = np.sqrt(np.sum((f.positions - fp) ** 2, axis=2))  # (W, 10)
            d = f.positions[:, -1] - fp[:, -1]
            if f.position_cov is None:
                inside = np.full(len(d), np.nan)
            else:
                inside = np.einsum("wi,wi->w", d, np.linalg.solve(f.position_cov[:, -1], d[..., None])[..., 0])
                inside = (inside <= threshold).astype(float)
            fam[m].append((err, inside))
    out: dict = {"methods": {}, "windows_by_family": {}}
    for family, by_method in per_family.items():
        out["windows_by_family"][family] = sum(len(e) for e, _ in by_method[methods[0]])
    for m in methods:
        figures: dict[str, list] = {"rmse": [], "ade": [], "fde": [], "rmse_by_step": [], "coverage": []}
        for by_method in per_family.values():
            err = np.concatenate([e for e, _ in by_method[m]])
            inside = np.concatenate([c for _, c in by_method[m]])
            figures["rmse"].append(np.mean(np.sqrt(np.mean(err**2, axis=1))))
            figures["ade"].append(np.mean(err))
            figures["fde"].append(np.mean(err[:, -1]))
            figures["rmse_by_step"].append(np.sqrt(np.mean(err**2, axis=0)))
            figures["coverage"].append(np.mean(inside))
        out["methods"][m] = {k: np.mean(v, axis=0) for k, v in figures.items()}  # each family counts once
    out["windows"] = sum(out["windows_by_family"].values())
    return out


# ----------------------------------------------------------------------------------------- flights
def _write(path: Path, t: np.ndarray, p: np.ndarray) -> Path:
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.9f")
    return path


def _sim_flights(folder: Path) -> list[Path]:
    """Three small flights of two families, irregular sample times, one of them NED (family ansfl)."""
    rng = np.random.default_rng(11)
    out = []
    for name, dur, shape in (("simA_helix.csv", 14.0, 0), ("simA_eight.csv", 11.0, 1), ("ansfl_sim_1.csv", 9.0, 2)):
        t = np.cumsum(rng.uniform(0.015, 0.035, int(dur / 0.025)))
        t = t - t[0] + 0.37  # a first time stamp that is not on any 0.1 s grid of zero
        w = 0.5 + 0.02 * t  # speeding up: the methods do not agree exactly
        if shape == 0:
            p = np.column_stack([4 * np.cos(w * t), 4 * np.sin(w * t), 2.0 + 0.3 * t])
        elif shape == 1:
            p = np.column_stack([5 * np.sin(w * t), 2.5 * np.sin(2 * w * t), 10 + np.sin(0.5 * t)])
        else:  # NED: z down, x north
            p = np.column_stack([2.0 * t + 0.2 * t**2, 3 * np.sin(0.8 * t), -20.0 - 0.5 * t])
        out.append(_write(folder / name, t, p))
    return out


# ----------------------------------------------------------------------------------------- the tests
BASELINES = ["cv", "ca", "ct", "poly"]
#: with the shipped learned model when this installation has one
ALL = BASELINES + (["default"] if default_model_path().is_file() else [])


def _check(paths: list[Path], tmp_path: Path, sigma: float, seed: int, stride: int | None, methods: list[str]) -> dict:
    argv = ["compare", *map(str, paths), "--methods", ",".join(methods), "--noise", str(sigma), "--seed", str(seed)]
    argv += [] if stride is None else ["--stride", str(stride)]
    assert main([*argv, "--json", str(tmp_path / "c.json")]) == 0
    got = json.loads((tmp_path / "c.json").read_text())
    ref = _reference(paths, methods, sigma, seed, 1 if stride is None else stride)
    assert got["windows"] == ref["windows"] > 0
    assert got["windows_by_family"] == ref["windows_by_family"]
    assert got["noise_std"] == sigma
    assert list(got["methods"]) == methods
    for m in methods:
        for key in ("rmse", "ade", "fde", "rmse_by_step", "coverage"):
            mine, theirs = np.asarray(got["methods"][m][key], dtype=float), ref["methods"][m][key]
            np.testing.assert_allclose(mine, theirs, rtol=0.01, err_msg=f"{m} {key}: the issue's 1% target")
            np.testing.assert_allclose(mine, theirs, rtol=TIGHT, atol=1e-12, err_msg=f"{m} {key}")
    return got


@pytest.mark.parametrize(
    ("sigma", "seed", "stride", "methods"), [(0.05, 3, None, ALL), (0.0, 0, 3, BASELINES), (0.2, 7, 2, BASELINES)]
)
def test_compare_equals_the_protocol_on_simulated_logs(tmp_path, monkeypatch, sigma, seed, stride, methods):
    monkeypatch.chdir(tmp_path)
    got = _check(_sim_flights(tmp_path), tmp_path, sigma, seed, stride, methods)
    assert set(got["windows_by_family"]) == {"simA", "ansfl"}
    assert 0.0 < got["methods"]["cv"]["rmse"] < 5.0


def test_the_reference_is_not_trivially_equal(tmp_path, monkeypatch):
    """The check has teeth: another seed, or forgetting the NED turn, changes the figures."""
    monkeypatch.chdir(tmp_path)
    paths = _sim_flights(tmp_path)
    got = _check(paths, tmp_path, 0.05, 3, 4, ["ca"])["methods"]["ca"]
    other_seed = _reference(paths, ["ca"], 0.05, 4, 4)["methods"]["ca"]
    assert abs(other_seed["rmse"] - got["rmse"]) > 1e-6
    ned = tmp_path / "kept_as_ned.csv"  # the same NED flight, but not of family ansfl
    ned.write_bytes(paths[2].read_bytes())
    as_is = _reference([paths[0], paths[1], ned], ["ca"], 0.05, 3, 4)["methods"]["ca"]
    assert abs(as_is["rmse"] - got["rmse"]) > 1e-6


@pytest.mark.shared
def test_compare_equals_the_protocol_on_recorded_flights(flights_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    paths = [flights_dir / "ansfl_straight_3.csv", flights_dir / "uzhfpv_indoor_forward_5.csv"]
    got = _check(paths, tmp_path, 0.05, 0, None, ALL)
    assert set(got["windows_by_family"]) == {"ansfl", "uzhfpv"}
