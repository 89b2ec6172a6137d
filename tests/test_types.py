"""Track, StateEstimate, Forecast: validation on construction, read-only copies, batch indexing."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import Forecast, StateEstimate, Track, ValidationError


def _track_data(n: int = 6):
    t = 0.1 * np.arange(n)
    p = np.column_stack([t, 2 * t, np.full(n, 3.0)])
    return t, p


def _estimate_data(n: int = 4):
    t = 0.5 * np.arange(n)
    pos = np.arange(3 * n, dtype=float).reshape(n, 3)
    vel = np.ones((n, 3))
    acc = np.zeros((n, 3))
    cov = np.broadcast_to(np.diag(np.arange(1.0, 10.0)), (n, 9, 9)).copy()
    return t, pos, vel, acc, cov


def _forecast_data(B: int | None = 2, H: int = 5):
    lead = (H,) if B is None else (B, H)
    t = 1.0 + 0.1 * np.arange(1, H + 1)
    if B is not None:
        t = t[None] + np.arange(B)[:, None]
    pos = np.arange(np.prod(lead) * 3, dtype=float).reshape(*lead, 3)
    vel = -pos
    cov = np.broadcast_to(np.diag([1.0, 2.0, 3.0]), (*lead, 3, 3)).copy()
    return t, pos, vel, cov


# ---------------------------------------------------------------- Track
class TestTrack:
    def test_valid_track(self):
        t, p = _track_data()
        tr = Track(t, p, name="x")
        assert len(tr) == 6
        assert tr.frame == "ENU"
        assert tr.velocities is None
        assert tr.times.dtype == np.float64 and tr.positions.dtype == np.float64
        assert tr.duration == pytest.approx(0.5)
        np.testing.assert_array_equal(tr.positions, p)

    def test_accepts_lists_and_ints(self):
        tr = Track([0, 1, 2], [[0, 0, 0], [1, 1, 1], [2, 2, 2]], velocities=[[1, 1, 1]] * 3)
        assert tr.times.dtype == np.float64
        assert tr.velocities.shape == (3, 3)

    def test_single_sample(self):
        tr = Track([5.0], [[1.0, 2.0, 3.0]])
        assert len(tr) == 1 and tr.duration == 0.0

    def test_arrays_are_read_only_copies(self):
        t, p = _track_data()
        v = np.ones_like(p)
        tr = Track(t, p, v)
        t[0], p[0, 0], v[0, 0] = 99.0, 99.0, 99.0  # the caller's arrays change
        assert tr.times[0] == 0.0 and tr.positions[0, 0] == 0.0 and tr.velocities[0, 0] == 1.0
        for arr in (tr.times, tr.positions, tr.velocities):
            assert not arr.flags.writeable
            with pytest.raises(ValueError, match="read-only"):
                arr[0] = 1.0

    def test_frozen(self):
        t, p = _track_data()
        tr = Track(t, p)
        with pytest.raises(AttributeError):
            tr.times = t  # type: ignore[misc]

    @pytest.mark.parametrize(
        "times, positions, exc, match",
        [
            (np.zeros((2, 3)), np.zeros((2, 3)), ValidationError, r"times must have shape \(N,\); got \(2, 3\)"),
            (np.zeros(0), np.zeros((0, 3)), ValidationError, "times must hold at least 1 sample; got 0"),
            ([0.0, np.nan, 2.0], np.zeros((3, 3)), ValidationError, r"times must be finite; got nan at index \(1,\)"),
            (
                [0.0, 2.0, 1.0],
                np.zeros((3, 3)),
                ValidationError,
                "times must be strictly increasing; got decreasing times at index 2",
            ),
            (
                [0.0, 1.0, 1.0],
                np.zeros((3, 3)),
                ValidationError,
                "times must be strictly increasing; got repeated times at index 2",
            ),
            (
                [0.0, 1.0, 2.0],
                np.zeros((3, 2)),
                ValidationError,
                r"positions must have shape \(3, 3\) to match times \(N=3\); got \(3, 2\)",
            ),
            (
                [0.0, 1.0, 2.0],
                np.zeros((2, 3)),
                ValidationError,
                r"positions must have shape \(3, 3\) to match times \(N=3\); got \(2, 3\)",
            ),
            (
                [0.0, 1.0],
                [[0, 0, 0], [0, np.inf, 0]],
                ValidationError,
                r"positions must be finite; got inf at index \(1, 1\)",
            ),
            (None, np.zeros((2, 3)), TypeError, "times must be an array of real numbers; got None"),
            ([0.0, 1.0], None, TypeError, "positions must be an array of real numbers; got None"),
            ("0 1", np.zeros((2, 3)), TypeError, "times must be an array of real numbers; got str"),
            ([True, False], np.zeros((2, 3)), TypeError, "times must hold real numbers, not booleans"),
            ([0.0, 1.0], np.zeros((2, 3), dtype=complex), TypeError, "positions must hold real numbers"),
            ([0.0, [1.0, 2.0]], np.zeros((2, 3)), ValidationError, "times must be a rectangular array"),
        ],
    )
    def test_invalid(self, times, positions, exc, match):
        with pytest.raises(exc, match=match):
            Track(times, positions)

    def test_invalid_velocities(self):
        t, p = _track_data()
        with pytest.raises(
            ValidationError, match=r"velocities must have shape \(6, 3\) to match times \(N=6\); got \(5, 3\)"
        ):
            Track(t, p, np.zeros((5, 3)))
        v = np.zeros((6, 3))
        v[2, 1] = np.nan
        with pytest.raises(ValidationError, match=r"velocities must be finite; got nan at index \(2, 1\)"):
            Track(t, p, v)

    @pytest.mark.parametrize("frame", ["", None, 3])
    def test_invalid_frame(self, frame):
        t, p = _track_data()
        with pytest.raises(TypeError, match="frame must be a non-empty string"):
            Track(t, p, frame=frame)

    def test_invalid_name(self):
        t, p = _track_data()
        with pytest.raises(TypeError, match="name must be a string"):
            Track(t, p, name=7)  # type: ignore[arg-type]

    def test_slice_time(self):
        t, p = _track_data(10)
        tr = Track(t, p, np.ones((10, 3)), frame="NED", name="n")
        s = tr.slice_time(0.2, 0.5)  # 0.2 <= t < 0.5
        np.testing.assert_allclose(s.times, [0.2, 0.3, 0.4])
        np.testing.assert_array_equal(s.positions, p[2:5])
        assert s.velocities.shape == (3, 3) and s.frame == "NED" and s.name == "n"
        with pytest.raises(ValidationError, match=r"slice_time: no samples in \[5.0, 6.0\)"):
            tr.slice_time(5.0, 6.0)


# ---------------------------------------------------------------- StateEstimate
class TestStateEstimate:
    def test_valid(self):
        t, pos, vel, acc, cov = _estimate_data()
        e = StateEstimate(t, pos, vel, acc, cov)
        assert len(e) == 4
        np.testing.assert_array_equal(e.position_cov[0], np.diag([1.0, 2.0, 3.0]))
        np.testing.assert_array_equal(e.velocity_cov[0], np.diag([4.0, 5.0, 6.0]))
        np.testing.assert_array_equal(e.acceleration_cov[0], np.diag([7.0, 8.0, 9.0]))
        for arr in (e.times, e.position, e.velocity, e.acceleration, e.covariance):
            assert not arr.flags.writeable
        cov[0, 0, 0] = -5.0
        assert e.covariance[0, 0, 0] == 1.0  # a copy

    @pytest.mark.parametrize("name", ["position", "velocity", "acceleration"])
    def test_vector_shapes_and_finiteness(self, name):
        t, pos, vel, acc, cov = _estimate_data()
        kw = dict(times=t, position=pos, velocity=vel, acceleration=acc, covariance=cov)
        kw[name] = np.zeros((3, 3))
        with pytest.raises(
            ValidationError, match=rf"{name} must have shape \(4, 3\) to match times \(N=4\); got \(3, 3\)"
        ):
            StateEstimate(**kw)
        bad = np.zeros((4, 3))
        bad[1, 2] = np.nan
        kw[name] = bad
        with pytest.raises(ValidationError, match=rf"{name} must be finite"):
            StateEstimate(**kw)

    def test_times(self):
        t, pos, vel, acc, cov = _estimate_data()
        with pytest.raises(ValidationError, match="times must be strictly increasing; got decreasing"):
            StateEstimate(t[::-1], pos, vel, acc, cov)
        with pytest.raises(ValidationError, match=r"times must have shape \(N,\)"):
            StateEstimate(t[None], pos, vel, acc, cov)

    def test_covariance_checks(self):
        t, pos, vel, acc, cov = _estimate_data()
        with pytest.raises(
            ValidationError, match=r"covariance must have shape \(4, 9, 9\) to match times \(N=4\); got \(4, 3, 3\)"
        ):
            StateEstimate(t, pos, vel, acc, cov[:, :3, :3])
        asym = cov.copy()
        asym[2, 0, 1] = 0.5
        with pytest.raises(ValidationError, match="covariance must be symmetric; got an asymmetry of 0.5"):
            StateEstimate(t, pos, vel, acc, asym)
        neg = cov.copy()
        neg[1, 4, 4] = -1.0
        with pytest.raises(ValidationError, match="covariance must be positive semi-definite; got an eigenvalue of -1"):
            StateEstimate(t, pos, vel, acc, neg)
        nan = cov.copy()
        nan[3, 8, 8] = np.nan
        with pytest.raises(ValidationError, match="covariance must be finite"):
            StateEstimate(t, pos, vel, acc, nan)

    def test_symmetric_but_indefinite(self):
        t, pos, vel, acc, cov = _estimate_data(1)
        c = np.eye(9)[None].copy()
        c[0, 0, 1] = c[0, 1, 0] = 2.0  # eigenvalues 3 and -1
        with pytest.raises(ValidationError, match="positive semi-definite"):
            StateEstimate(t, pos, vel, acc, c)

    def test_rounding_level_asymmetry_accepted(self):
        t, pos, vel, acc, cov = _estimate_data()
        c = cov.copy()
        c[:, 0, 1] += 1e-12
        StateEstimate(t, pos, vel, acc, c)


# ---------------------------------------------------------------- Forecast
class TestForecast:
    def test_single(self):
        t, pos, vel, cov = _forecast_data(None)
        f = Forecast(t, pos, vel, cov, "cv")
        assert not f.is_batch and f.horizon == 5 and len(f) == 1
        with pytest.raises(TypeError, match=r"only a batch Forecast \(times of shape \(B, H\)\) can be indexed"):
            f[0]

    def test_batch_and_indexing(self):
        t, pos, vel, cov = _forecast_data(3)
        f = Forecast(t, pos, vel, cov, "poly")
        assert f.is_batch and f.horizon == 5 and len(f) == 3
        for i in (0, 2, -1):
            g = f[i]
            assert isinstance(g, Forecast) and not g.is_batch and g.method == "poly"
            np.testing.assert_array_equal(g.times, t[i])
            np.testing.assert_array_equal(g.positions, pos[i])
            np.testing.assert_array_equal(g.velocities, vel[i])
            np.testing.assert_array_equal(g.position_cov, cov[i])
        with pytest.raises(IndexError):
            f[3]

    def test_without_covariance(self):
        t, pos, vel, _ = _forecast_data(2)
        f = Forecast(t, pos, vel, None, "m")
        assert f.position_cov is None and f[1].position_cov is None

    def test_read_only_copies(self):
        t, pos, vel, cov = _forecast_data(2)
        f = Forecast(t, pos, vel, cov, "m")
        pos[0, 0, 0] = 1e9
        assert f.positions[0, 0, 0] == 0.0
        for arr in (f.times, f.positions, f.velocities, f.position_cov):
            assert not arr.flags.writeable

    @pytest.mark.parametrize(
        "field, value, exc, match",
        [
            (
                "times",
                np.zeros((1, 2, 3)),
                ValidationError,
                r"times must have shape \(H,\) or \(B, H\); got \(1, 2, 3\)",
            ),
            ("times", np.float64(1.0), ValidationError, r"times must have shape \(H,\) or \(B, H\); got \(\)"),
            (
                "times",
                np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [1.0, 2.0, 2.0, 4.0, 5.0]]),
                ValidationError,
                r"times must be strictly increasing; got repeated times at index \(1, 2\)",
            ),
            (
                "positions",
                np.zeros((2, 5, 2)),
                ValidationError,
                r"positions must have shape \(2, 5, 3\) to match times \(2, 5\)",
            ),
            ("velocities", np.full((2, 5, 3), np.nan), ValidationError, "velocities must be finite"),
            ("position_cov", np.zeros((2, 5, 3)), ValidationError, r"position_cov must have shape \(2, 5, 3, 3\)"),
            (
                "position_cov",
                -np.ones((2, 5, 1, 1)) * np.eye(3),
                ValidationError,
                "position_cov must be positive semi-definite",
            ),
            (
                "position_cov",
                np.ones((2, 5, 1, 1)) * np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
                ValidationError,
                "position_cov must be symmetric",
            ),
            ("method", "", TypeError, "method must be a non-empty string"),
            ("method", None, TypeError, "method must be a non-empty string"),
        ],
    )
    def test_invalid(self, field, value, exc, match):
        t, pos, vel, cov = _forecast_data(2)
        kw = dict(times=t, positions=pos, velocities=vel, position_cov=cov, method="m")
        kw[field] = value
        with pytest.raises(exc, match=match):
            Forecast(**kw)


def test_fast_psd_test_agrees_with_eigenvalues():
    from hybridtraj._validation import _psd3

    rng = np.random.default_rng(12)
    A = rng.normal(size=(4000, 3, 3))
    psd = A @ np.swapaxes(A, -1, -2)
    psd[:1000, :, 2] = psd[:1000, 2, :] = 0.0  # singular ones
    indefinite = psd - 0.5 * np.linalg.eigvalsh(psd)[:, 1, None, None] * np.eye(3)
    assert _psd3(psd, 1e-9)
    for k in range(0, 4000, 97):
        one = indefinite[k : k + 1]
        assert _psd3(one, 1e-9) == bool(np.linalg.eigvalsh(one).min() >= -1e-9)
