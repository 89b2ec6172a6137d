"""Review 27 of the evaluation protocol, its metrics and the calibration: edge inputs that gave NaN, a silently
wrong figure or a message that did not name the argument; and the protocol re-done by hand on recorded flights."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from hybridtraj import Track, ValidationError
from hybridtraj import metrics as M
from hybridtraj.baselines import KinematicForecaster
from hybridtraj.calibration import fit_weights
from hybridtraj.evaluation import (
    InputCorruption,
    dirty_input_report,
    evaluate,
    flight_family,
    load_flight,
    make_windows,
)
from hybridtraj.types import Forecast


def _line(n: int, dt: float = 0.1, t0: float = 0.0, speed: float = 1.0) -> Track:
    t = t0 + dt * np.arange(n)
    return Track(t, np.column_stack([speed * t, 2 * speed * t, 0 * t]))


class _LastDifference:
    """Constant velocity from the last two samples, in NumPy alone (fast), at the asked times or ``shift`` later."""

    name = "lastdiff"
    min_samples = 2

    def __init__(self, shift: float = 0.0, drop_step: bool = False) -> None:
        self.shift, self.drop_step = shift, drop_step

    def predict(self, t, p, ft):  # noqa: ANN001, ANN201
        ft = ft + self.shift
        if self.drop_step:
            ft = ft[:, :-1]
        v = (p[:, -1] - p[:, -2]) / (t[:, -1] - t[:, -2])[:, None]
        pos = p[:, -1][:, None] + v[:, None] * (ft - t[:, -1:])[..., None]
        cov = np.broadcast_to(np.eye(3), pos.shape + (3,))
        return Forecast(ft, pos, np.broadcast_to(v[:, None], pos.shape), cov, self.name)


# ---------------------------------------------------------------- an evaluation without windows
def test_an_evaluation_without_windows_refuses_to_score():
    """Every flight too short: score() was NaN (with NumPy's 'Mean of empty slice'), for any method name."""
    ev = evaluate({"d": _LastDifference()}, [("a", _line(20))])
    assert ev.families == {} and ev.windows == {}
    for call in (lambda: ev.score("d"), lambda: ev.score("typo"), lambda: ev.rmse_by_step("d")):
        with pytest.raises(ValidationError, match=r"method 'd'|method 'typo'") as info:
            call()
        assert "holds no windows" in str(info.value)


# ---------------------------------------------------------------- evaluate's arguments
def test_evaluate_names_a_flight_that_is_not_a_family_track_pair():
    """A bare Track gave 'cannot unpack non-iterable Track object', an array an AttributeError ('times')."""
    fc = {"d": _LastDifference()}
    with pytest.raises(TypeError, match=r"flights\[0\] must be a \(family, Track\) pair"):
        evaluate(fc, [_line(40)])
    with pytest.raises(TypeError, match=r"flights\[1\] must be a \(family, Track\) pair.*got tuple of length 2"):
        evaluate(fc, [("a", _line(40)), ("b", np.zeros((40, 4)))])
    with pytest.raises(TypeError, match=r"flights must be a sequence of \(family, Track\) pairs; got Track"):
        evaluate(fc, _line(40))
    with pytest.raises(TypeError, match=r"forecasters must be a mapping of name to Forecaster"):
        evaluate([_LastDifference()], [("a", _line(40))])
    assert evaluate(fc, [["a", _line(40)]]).windows == {"a": 2}  # a list for a pair: as before


@pytest.mark.parametrize("seed, exc, match", [(-1, ValidationError, "seed must be an integer >= 0; got -1"),
                                              (0.5, TypeError, "seed must be an integer; got float")])  # fmt: skip
def test_evaluate_names_a_bad_seed(seed, exc, match):
    """numpy's 'expected non-negative integer' / 'SeedSequence expects int' did not say which argument."""
    with pytest.raises(exc, match=match):
        evaluate({"d": _LastDifference()}, [("a", _line(40))], InputCorruption(noise_std=0.05), seed=seed)


@pytest.mark.parametrize(
    "fc, match",
    [(_LastDifference(shift=0.1), r"must answer at the \(2, 10\) future times.*got times"),
     (_LastDifference(drop_step=True), r"must answer at the \(2, 10\) future times.*positions of shape \(2, 9, 3\)")],
)  # fmt: skip
def test_evaluate_refuses_a_forecast_at_other_times_than_asked(fc, match):
    """A forecaster that answered 0.1 s later than asked was scored against the truth at the asked times:
    a silently wrong figure (0.1 m here, for a perfect forecaster of the line); nine steps of ten raised a
    shape error about 'pred' from the metrics, naming no forecaster."""
    flights = [("a", _line(40, speed=1.0 / np.sqrt(5.0)))]  # 1 m/s
    assert evaluate({"d": _LastDifference()}, flights).score("d") < 1e-12  # the oracle: exact on a line
    with pytest.raises(ValidationError, match=r"forecaster 'late' " + match):
        evaluate({"late": fc}, flights)


# ---------------------------------------------------------------- windows
def test_make_windows_refuses_unsorted_times_and_positions_that_are_not_finite():
    """Unsorted times made windows whose future times decrease; NaN positions became NaN truths."""
    t = 0.1 * np.arange(40)
    with pytest.raises(ValidationError, match=r"times must be strictly increasing; got decreasing times at index 1"):
        make_windows(t[::-1], np.zeros((40, 3)))
    p = np.zeros((40, 3))
    p[33, 1] = np.nan
    with pytest.raises(ValidationError, match=r"positions must be finite; got nan at index \(33, 1\)"):
        make_windows(t, p)
    assert len(make_windows(np.zeros(0), np.zeros((0, 3)))) == 0  # no sample: no window, as before


# ---------------------------------------------------------------- the dirty-input report
def test_the_dirty_input_report_refuses_flights_other_than_its_clean_evaluations():
    """Other flights than clean's gave ratios of different windows, without a word."""
    fc = {"d": _LastDifference()}
    clean = evaluate(fc, [("a", _line(60))], InputCorruption(noise_std=0.05))
    with pytest.raises(
        ValidationError, match=r"flights must be those clean was evaluated on; .*\{'a': 7\}.*\{'a': 6\}"
    ):
        dirty_input_report(fc, [("a", _line(61)), ("a", _line(35))], clean)
    assert len(dirty_input_report(fc, [("a", _line(60))], clean)) == 2  # its own flights: as before


# ---------------------------------------------------------------- metrics
def test_r2_of_no_window_is_refused():
    """r2 of empty arrays was NaN with NumPy's 'Mean of empty slice' and 'invalid value' warnings."""
    with pytest.raises(ValidationError, match=r"pred must hold at least one window; got shape \(0, 10, 3\)"):
        M.r2(np.zeros((0, 10, 3)), np.zeros((0, 10, 3)))


def test_nees_names_the_singular_covariance():
    rng = np.random.default_rng(27)
    p = rng.normal(size=(4, 10, 3))
    cov = np.broadcast_to(np.eye(3), (4, 10, 3, 3)).copy()
    cov[2, 5] = 0.0
    with pytest.raises(ValidationError, match=r"cov must be positive definite \(invertible\); got a singular matrix at "
                       r"index \(2, 5\)"):  # fmt: skip
        M.coverage(p, p + 0.1, cov)


# ---------------------------------------------------------------- calibration
def test_fit_weights_names_a_bad_noise_level_or_seed():
    """A negative level was refused as 'noise_std', a negative seed by numpy's 'expected non-negative integer'."""
    flights = [("line", _line(40))]
    with pytest.raises(ValidationError, match=r"noise_levels\[1\] must be a non-negative finite number; got -0.1"):
        fit_weights("cv", flights, noise_levels=(0.0, -0.1))
    with pytest.raises(ValidationError, match=r"seed must be an integer >= 0; got -1"):
        fit_weights("cv", flights, seed=-1)


# ---------------------------------------------------------------- the protocol, by hand, on recorded flights
def _by_hand(path, fc, sigma: float, seed: int) -> np.ndarray:
    """PROTOCOL.md steps 1-6 and 8 for one flight, in NumPy alone: (W, 4) rmse, ade, fde, inside."""
    with open(path) as f:
        rows = list(csv.reader(f))
    col = {n: i for i, n in enumerate(rows[0])}
    a = np.array(rows[1:], dtype=float)
    t, p = a[:, col["t"]], a[:, [col["x"], col["y"], col["z"]]]
    if path.name.split("_")[0] == "ansfl":  # NED -> ENU
        p = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])
    g = []
    while t[0] + 0.1 * len(g) < t[-1]:
        g.append(t[0] + 0.1 * len(g))
    g = np.array(g)
    gp = np.column_stack([np.interp(g, t, p[:, k]) for k in range(3)])
    starts = range(0, len(g) - 31 + 1, 5)
    ht = np.stack([g[s : s + 21] for s in starts])
    hp = np.stack([gp[s : s + 21] for s in starts])
    ft, fp = np.stack([g[s + 21 : s + 31] for s in starts]), np.stack([gp[s + 21 : s + 31] for s in starts])
    hp = hp + np.random.default_rng(seed).normal(0.0, sigma, hp.shape)  # the 21 inputs only
    f = fc.predict(ht, hp, ft)
    e = np.linalg.norm(f.positions - fp, axis=-1)
    d = f.positions[:, -1] - fp[:, -1]
    inside = np.einsum("wi,wij,wj->w", d, np.linalg.inv(f.position_cov[:, -1]), d) <= 7.815
    return np.column_stack([np.sqrt(np.mean(e**2, axis=1)), e.mean(axis=1), e[:, -1], inside])


@pytest.mark.parametrize("sigma", [0.0, 0.2])
def test_evaluate_equals_the_protocol_done_by_hand_on_recorded_flights(flights_dir, sigma):
    files = [flights_dir / n for n in ("ansfl_straight_3.csv", "uzhfpv_indoor_forward_5.csv", "ansfl_vertical_1.csv")]
    fc = KinematicForecaster("cv")
    ev = evaluate({"cv": fc}, [(flight_family(f), load_flight(f)) for f in files], InputCorruption(noise_std=sigma))
    per: dict[str, list[np.ndarray]] = {}
    for i, f in enumerate(files):
        per.setdefault(f.name.split("_")[0], []).append(_by_hand(f, fc, sigma, seed=i))
    fam = {k: np.concatenate(v).mean(axis=0) for k, v in per.items()}
    for j, metric in enumerate(("rmse", "ade", "fde", "coverage")):
        got = ev.family_metric("cv", metric)
        assert got.keys() == fam.keys()
        np.testing.assert_allclose([got[k] for k in fam], [v[j] for v in fam.values()], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ev.score("cv", metric), np.mean([v[j] for v in fam.values()]), rtol=1e-12)


def test_a_table_of_one_metric_named_as_a_string():
    """``table("rmse")`` iterated the string's letters and failed on the metric 'r'."""
    ev = evaluate({"d": _LastDifference()}, [("a", _line(60)), ("b", _line(70, speed=2.0))])
    one = ev.table("rmse")
    assert one == ev.table(["rmse"])
    assert one.splitlines()[0].startswith("[rmse, sigma=") and "[coverage" not in one
    assert len(one.splitlines()) == 3  # the block's title, its header and the one method
