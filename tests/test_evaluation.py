"""The evaluation protocol: resampling, windows, corruption, per-family scores; and the recorded flights."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Predictor, Track, ValidationError
from hybridtraj import metrics as M
from hybridtraj.evaluation import (
    InputCorruption,
    Windows,
    corrupt_windows,
    dirty_input_report,
    evaluate,
    flight_family,
    load_flight,
    make_windows,
    resample,
)
from hybridtraj.synth import simulate_flights


def _raw_track(seed: int = 0, duration: float = 12.0, t0: float = 3.37):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(np.r_[0.0, rng.uniform(0.005, 0.02, int(duration / 0.0125))])
    p = np.column_stack([np.sin(t), 0.5 * t, np.cos(2 * t)])
    return Track(t, p)


# ---------------------------------------------------------------- families and resampling
@pytest.mark.parametrize(
    "path, family",
    [("ansfl_straight_3.csv", "ansfl"), ("/x/y/euroc_MH_01_easy.csv", "euroc"), ("gazebo.csv", "gazebo")],
)
def test_flight_family(path, family):
    assert flight_family(path) == family


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.37])
def test_resample_grid_rule(dt):
    tr = _raw_track()
    t0, t_last = tr.times[0], tr.times[-1]
    expected, k = [], 0
    while t0 + dt * k < t_last:  # t0 + dt k for every k with t0 + dt k < t_last
        expected.append(t0 + dt * k)
        k += 1
    grid, pos = resample(tr, dt)
    np.testing.assert_array_equal(grid, expected)
    for a in range(3):
        np.testing.assert_array_equal(pos[:, a], np.interp(grid, tr.times, tr.positions[:, a]))


def test_resample_excludes_t_last_exactly_on_grid():
    tr = Track(np.array([0.0, 0.5, 1.0]), np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]))
    grid, pos = resample(tr, 0.25)
    np.testing.assert_array_equal(grid, [0.0, 0.25, 0.5, 0.75])  # 1.0 is not < t_last
    np.testing.assert_allclose(pos[:, 0], [0.0, 0.5, 1.0, 1.5])


def test_resample_bad_dt():
    with pytest.raises(ValidationError, match="dt must be a positive finite number; got 0"):
        resample(_raw_track(), 0)


# ---------------------------------------------------------------- windows
@pytest.mark.parametrize("stride", [1, 5, 7])
def test_make_windows_shapes_and_stride(stride):
    M_ = 100
    t = 0.1 * np.arange(M_)
    p = np.column_stack([t, 2 * t, 3 * t])
    w = make_windows(t, p, history=21, horizon=10, stride=stride)
    W = (M_ - 31) // stride + 1
    assert isinstance(w, Windows) and len(w) == W
    assert w.hist_t.shape == (W, 21) and w.hist_p.shape == (W, 21, 3)
    assert w.fut_t.shape == (W, 10) and w.fut_p.shape == (W, 10, 3)
    for i in range(W):
        s = i * stride
        np.testing.assert_array_equal(w.hist_t[i], t[s : s + 21])
        np.testing.assert_array_equal(w.fut_t[i], t[s + 21 : s + 31])
        np.testing.assert_array_equal(w.fut_p[i], p[s + 21 : s + 31])
    assert w.hist_t[-1, 0] + 0.1 * 30 <= t[-1] + 1e-12  # the last window fits


def test_make_windows_too_short_and_exact():
    t = 0.1 * np.arange(30)
    w = make_windows(t, np.zeros((30, 3)))
    assert len(w) == 0 and w.hist_t.shape == (0, 21) and w.fut_p.shape == (0, 10, 3)
    t = 0.1 * np.arange(31)
    assert len(make_windows(t, np.zeros((31, 3)))) == 1


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(history=1), ValidationError, "history must be an integer >= 2; got 1"),
        (dict(horizon=0), ValidationError, "horizon must be an integer >= 1; got 0"),
        (dict(stride=0), ValidationError, "stride must be an integer >= 1; got 0"),
        (dict(stride=2.0), TypeError, "stride must be an integer; got float"),
    ],
)
def test_make_windows_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        make_windows(0.1 * np.arange(50), np.zeros((50, 3)), **kwargs)


# ---------------------------------------------------------------- corruption
def _windows():
    tr = _raw_track(1, duration=20.0)
    gt, gp = resample(tr)
    return tr, make_windows(gt, gp, stride=3)


def test_corruption_noise_only_on_histories():
    tr, w = _windows()
    cw = corrupt_windows(w, InputCorruption(noise_std=0.2), np.random.default_rng(0))
    np.testing.assert_array_equal(cw.fut_t, w.fut_t)
    np.testing.assert_array_equal(cw.fut_p, w.fut_p)
    np.testing.assert_array_equal(cw.hist_t, w.hist_t)
    d = cw.hist_p - w.hist_p
    assert np.all(d != 0)
    assert np.std(d) == pytest.approx(0.2, rel=0.05) and abs(np.mean(d)) < 0.01
    # the input windows are not modified
    _, w2 = _windows()
    np.testing.assert_array_equal(w.hist_p, w2.hist_p)


def test_corruption_is_seeded():
    _, w = _windows()
    c = InputCorruption(noise_std=0.1, drop_fraction=0.2, outlier_fraction=0.05)
    a = corrupt_windows(w, c, np.random.default_rng(7))
    b = corrupt_windows(w, c, np.random.default_rng(7))
    np.testing.assert_array_equal(a.hist_p, b.hist_p)
    np.testing.assert_array_equal(a.hist_t, b.hist_t)
    assert not np.array_equal(a.hist_p, corrupt_windows(w, c, np.random.default_rng(8)).hist_p)


@pytest.mark.parametrize("fraction, kept", [(0.2, 17), (0.1, 19), (0.5, 10)])  # 10.5 rounds up: 11 dropped
def test_corruption_drops_the_requested_count(fraction, kept):
    _, w = _windows()
    cw = corrupt_windows(w, InputCorruption(drop_fraction=fraction), np.random.default_rng(1))
    assert cw.hist_t.shape == (len(w), kept) and cw.hist_p.shape == (len(w), kept, 3)
    assert np.all(np.diff(cw.hist_t, axis=1) > 0)  # order kept
    for i in range(len(w)):  # the kept samples are original ones, unchanged
        idx = np.searchsorted(w.hist_t[i], cw.hist_t[i])
        np.testing.assert_array_equal(w.hist_t[i, idx], cw.hist_t[i])
        np.testing.assert_array_equal(w.hist_p[i, idx], cw.hist_p[i])
    assert len({tuple(np.round(r, 6)) for r in cw.hist_t - w.hist_t[:, :1]}) > 1  # different places per window
    np.testing.assert_array_equal(cw.fut_p, w.fut_p)


def test_corruption_outliers():
    _, w = _windows()
    cw = corrupt_windows(w, InputCorruption(outlier_fraction=0.1, outlier_distance=5.0), np.random.default_rng(2))
    d = np.linalg.norm(cw.hist_p - w.hist_p, axis=-1)
    hit = d > 0
    np.testing.assert_allclose(d[hit], 5.0, rtol=1e-9)
    assert 0.05 < hit.mean() < 0.15
    np.testing.assert_array_equal(cw.fut_p, w.fut_p)


@pytest.mark.parametrize("jitter", [0.01, 0.03, 0.049])
def test_corruption_jitter_keeps_times_increasing(jitter):
    tr, w = _windows()
    cw = corrupt_windows(w, InputCorruption(jitter=jitter), np.random.default_rng(3), raw=tr)
    assert np.all(np.diff(cw.hist_t, axis=1) > 0)
    assert np.all(cw.hist_t[:, -1] < cw.fut_t[:, 0])
    moved = cw.hist_t - w.hist_t
    assert np.abs(moved).max() <= jitter and np.abs(moved).max() > 0.5 * jitter
    # positions are the raw flight's at the jittered times (correct, only irregular)
    for a in range(3):
        np.testing.assert_allclose(
            cw.hist_p[..., a], np.interp(cw.hist_t, tr.times, tr.positions[:, a]), rtol=0, atol=1e-12
        )
    np.testing.assert_array_equal(cw.fut_p, w.fut_p)


def test_every_scenario_at_one_noise_level_adds_the_same_noise():
    """The dirty-input ratios divide by the noise-only evaluation of the same seed: the jittered and the
    outlier scenarios add the same noise to each sample as it does (before: jitter drew the noise afresh,
    so the ratio carried 0.5% of draw-to-draw spread)."""
    tr, w = _windows()
    base = corrupt_windows(w, InputCorruption(noise_std=0.05), np.random.default_rng(4)).hist_p - w.hist_p
    jit = corrupt_windows(w, InputCorruption(noise_std=0.05, jitter=0.03), np.random.default_rng(4), raw=tr)
    on_track = np.stack([np.interp(jit.hist_t, tr.times, tr.positions[:, a]) for a in range(3)], axis=-1)
    np.testing.assert_allclose(jit.hist_p - on_track, base, rtol=0, atol=1e-12)
    out = corrupt_windows(w, InputCorruption(noise_std=0.05, outlier_fraction=0.03), np.random.default_rng(4))
    hit = np.linalg.norm(out.hist_p - w.hist_p - base, axis=-1) > 1e-9
    assert 0 < hit.mean() < 0.1  # only the outliers differ from the noise-only inputs


def test_corruption_jitter_of_half_the_spacing_is_refused():
    tr, w = _windows()
    with pytest.raises(ValidationError, match="jitter must be less than half the sample spacing"):
        corrupt_windows(w, InputCorruption(jitter=0.08), np.random.default_rng(3), raw=tr)


def test_corruption_parameters_are_validated():
    with pytest.raises(ValidationError, match="noise_std must be a non-negative"):
        InputCorruption(noise_std=-1.0)
    with pytest.raises(ValidationError, match=r"drop_fraction must be a share in \[0, 1\)"):
        InputCorruption(drop_fraction=1.0)


def test_corruption_jitter_needs_raw():
    _, w = _windows()
    with pytest.raises(ValidationError, match="raw must be the original track when jitter > 0"):
        corrupt_windows(w, InputCorruption(jitter=0.01), np.random.default_rng(0))


# ---------------------------------------------------------------- evaluate
@pytest.fixture(scope="module")
def sim_flights():
    sim = simulate_flights(4, duration=12.0, rate=50.0, kinds=("circle", "line"), seed=3)
    return [(str(sim.kinds[i]), sim.track(i)) for i in range(len(sim))]


def test_evaluate_structure_and_score(sim_flights):
    fcs = {m: Predictor(m).forecaster for m in ("cv", "poly")}
    ev = evaluate(fcs, sim_flights, InputCorruption(noise_std=0.05), stride=5, seed=11)
    assert set(ev.families) == {"circle", "line"} and ev.methods == ["cv", "poly"]
    per_flight = (int(np.ceil(12.0 / 0.1)) - 31) // 5 + 1  # windows of one 12 s flight
    assert ev.windows == {"circle": 2 * per_flight, "line": 2 * per_flight}
    for fam in ev.families:
        for m in fcs:
            s = ev.families[fam][m]
            assert s.rmse.shape == (ev.windows[fam],) and s.step_sq.shape == (ev.windows[fam], 10)
            assert np.all(np.isfinite(s.rmse)) and np.all(s.fde >= 0)
            assert np.all(s.ade <= s.rmse + 1e-12)  # mean <= quadratic mean
            assert set(np.unique(s.inside)) <= {0.0, 1.0}
            summ = s.summary
            assert len(summ["rmse_by_step"]) == 10 and summ["rmse"] == pytest.approx(np.mean(s.rmse))
    for m in fcs:
        fm = ev.family_metric(m)
        assert ev.score(m) == pytest.approx(np.mean([fm["circle"], fm["line"]]))
        assert ev.score(m, "fde") == pytest.approx(np.mean(list(ev.family_metric(m, "fde").values())))
    table = ev.table()
    assert "cv" in table and "poly" in table and "circle" in table and "[rmse, sigma=0.05 m]" in table


def test_evaluate_matches_the_protocol_by_hand(sim_flights):
    """Recompute one family's figures from the windows: resample, cut, corrupt with seed + i, forecast."""
    fc = Predictor("cv").forecaster
    ev = evaluate({"cv": fc}, sim_flights, InputCorruption(noise_std=0.05), stride=5, seed=11)
    rmse, inside = [], []
    for i, (fam, tr) in enumerate(sim_flights):
        if fam != "line":
            continue
        gt, gp = resample(tr)
        w = corrupt_windows(
            make_windows(gt, gp, stride=5), InputCorruption(noise_std=0.05), np.random.default_rng(11 + i), raw=tr
        )
        f = fc.predict(w.hist_t, w.hist_p, w.fut_t)
        rmse.append(M.rmse(f.positions, w.fut_p))
        inside.append(M.nees(f.positions[:, -1:], w.fut_p[:, -1:], f.position_cov[:, -1:])[:, 0] <= M.CHI2_3DOF_95)
    np.testing.assert_allclose(ev.families["line"]["cv"].rmse, np.concatenate(rmse), rtol=1e-12)
    assert ev.family_metric("cv", "coverage")["line"] == pytest.approx(np.mean(np.concatenate(inside)))


def test_evaluate_score_weights_families_equally():
    sim = simulate_flights(3, duration=12.0, rate=50.0, kinds=("circle", "line"), seed=4)  # circle, line, circle
    flights = [(str(sim.kinds[i]), sim.track(i)) for i in range(3)]
    ev = evaluate({"poly": Predictor("poly").forecaster}, flights)
    assert ev.windows["circle"] == 2 * ev.windows["line"]
    circle, line = ev.family_metric("poly").values()
    assert ev.score("poly") == pytest.approx((circle + line) / 2)
    pooled = np.mean(np.concatenate([ev.families[f]["poly"].rmse for f in ev.families]))
    assert ev.score("poly") != pytest.approx(pooled)  # not the mean over all windows


def test_evaluate_noise_free_line_cv_is_small():
    t = 0.05 * np.arange(400)
    tr = Track(t, np.column_stack([2 * t, -t, 0.5 * t + 3]))
    ev = evaluate({"cv": Predictor("cv").forecaster}, [("line", tr)])
    assert ev.score("cv") < 1e-6
    assert ev.score("cv", "coverage") == 1.0


def test_evaluate_skips_short_flights():
    t = 0.1 * np.arange(20)
    ev = evaluate({"cv": Predictor("cv").forecaster}, [("short", Track(t, np.zeros((20, 3))))])
    assert ev.families == {} and ev.methods == []


# ---------------------------------------------------------------- recorded flights (../shared)
@pytest.mark.shared
def test_load_ansfl_flight_is_converted_to_enu(flights_dir):
    path = flights_dir / "ansfl_straight_3.csv"
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    tr = load_flight(path)
    assert tr.frame == "ENU" and tr.name == "ansfl_straight_3" and len(tr) == raw.shape[0]
    np.testing.assert_array_equal(tr.times, raw[:, 0])
    np.testing.assert_array_equal(tr.positions[:, 0], raw[:, 2])  # x_enu = y_ned
    np.testing.assert_array_equal(tr.positions[:, 1], raw[:, 1])  # y_enu = x_ned
    np.testing.assert_array_equal(tr.positions[:, 2], -raw[:, 3])  # z_enu = -z_ned


@pytest.mark.shared
def test_load_enu_flight_is_unchanged(flights_dir):
    path = flights_dir / "uzhfpv_indoor_forward_5.csv"
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    tr = load_flight(path)
    np.testing.assert_array_equal(tr.times, raw[:, 0])
    np.testing.assert_array_equal(tr.positions, raw[:, 1:4])


@pytest.mark.shared
def test_evaluate_cv_on_two_recorded_flights(flights_dir):
    paths = [flights_dir / "ansfl_straight_3.csv", flights_dir / "uzhfpv_indoor_forward_5.csv"]
    flights = [(flight_family(p), load_flight(p)) for p in paths]
    ev = evaluate({"cv": Predictor("cv").forecaster}, flights, InputCorruption(noise_std=0.05), stride=5)
    assert set(ev.families) == {"ansfl", "uzhfpv"}
    for fam in ev.families:
        s = ev.families[fam]["cv"].summary
        assert ev.windows[fam] > 0
        assert np.isfinite(s["rmse"]) and 0 < s["rmse"] < 10.0
        assert all(np.isfinite(s["rmse_by_step"])) and 0.0 <= s["coverage"] <= 1.0
    assert np.isfinite(ev.score("cv"))


def test_the_dirty_scenarios_use_the_clean_evaluations_windows(sim_flights, monkeypatch):
    """clean evaluated with other windows (history 11, horizon 5, dt 0.2) was divided by scenarios run with the
    default windows: ratios of different windows, and nothing said so."""
    import hybridtraj.evaluation as E

    fcs = {"cv": Predictor("cv").forecaster}
    clean = evaluate(
        fcs, sim_flights, InputCorruption(noise_std=0.05), stride=5, seed=11, dt=0.2, history=11, horizon=5
    )
    assert (clean.dt, clean.history, clean.horizon) == (0.2, 11, 5)
    seen = []
    real = E.evaluate

    def spy(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        seen.append((kw["dt"], kw["history"], kw["horizon"], kw["stride"], kw["seed"]))
        return real(*args, **kw)

    monkeypatch.setattr(E, "evaluate", spy)
    lines = dirty_input_report(fcs, sim_flights, clean)
    assert len(lines) == 2 and seen == [(0.2, 11, 5, 5, 11)] * 2


def test_step_table_lists_the_rmse_at_every_step(sim_flights):
    fcs = {m: Predictor(m).forecaster for m in ("cv", "ca")}
    ev = evaluate(fcs, sim_flights, InputCorruption(noise_std=0.05), stride=5, seed=11)
    text = ev.step_table()
    for m in fcs:
        row = next(line for line in text.splitlines() if line.startswith(m + " "))
        np.testing.assert_allclose([float(v) for v in row.split()[1:]], ev.rmse_by_step(m), atol=5e-4)
        direct = np.mean([np.sqrt(np.mean(ev.families[f][m].step_sq, axis=0)) for f in ev.families], axis=0)
        np.testing.assert_allclose(ev.rmse_by_step(m), direct, rtol=1e-12)
    assert "1.0 s" in text.splitlines()[1]


def test_make_windows_checks_its_arrays():
    t = np.arange(40) * 0.1
    with pytest.raises(ValidationError, match=r"positions must have shape \(40, 3\).*got \(40,\)"):
        make_windows(t, t)  # 1-D positions gave windows of shape (W, 21)
    with pytest.raises(ValidationError, match=r"positions must have shape \(40, 3\)"):
        make_windows(t, np.zeros((30, 3)))  # an IndexError
    w = make_windows(list(t), np.zeros((40, 3)).tolist())  # lists: an AttributeError
    assert w.hist_p.shape == (2, 21, 3)


def test_step_table_heads_its_columns_with_the_evaluations_own_spacing():
    """The headings were k * 0.1 s whatever the evaluation's dt: 20 steps of 0.05 s read 0.1 ... 2.0 s."""
    t = 0.01 * np.arange(1200)
    tr = Track(t, np.column_stack([t, np.sin(t), 0 * t]))
    ev = evaluate({"cv": Predictor("cv").forecaster}, [("line", tr)], dt=0.05, horizon=20)
    head = ev.step_table().splitlines()[1].split()
    assert head[1:3] == ["0.05", "s"] and head[-2:] == ["1.00", "s"]
    assert ev.step_table(dt=0.1).splitlines()[1].split()[-2:] == ["2.0", "s"]  # an explicit dt still wins
    with pytest.raises(ValidationError, match="dt must be a positive finite number; got 0"):
        ev.step_table(dt=0)


def test_score_names_an_unknown_method_or_metric():
    """An unknown method or metric raised a bare KeyError ('RMSE')."""
    t = 0.05 * np.arange(400)
    ev = evaluate({"cv": Predictor("cv").forecaster}, [("line", Track(t, np.column_stack([t, t, t])))])
    with pytest.raises(ValidationError, match=r"metric must be one of 'rmse', 'ade', 'fde', 'coverage'; got 'RMSE'"):
        ev.score("cv", "RMSE")
    with pytest.raises(ValidationError, match=r"method must be one of the methods evaluated \('cv'\); got 'ca'"):
        ev.score("ca")
    with pytest.raises(ValidationError, match=r"method must be one of the methods evaluated \('cv'\); got 'ca'"):
        ev.rmse_by_step("ca")
