"""Property-based round trips through the readers (hypothesis): any track written in a supported format
reads back as the same times and positions, in time order, whatever order and repeats the file holds."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
from _logs import Msgs, write_ros2_bag
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridtraj import load_track

SETTINGS = settings(
    max_examples=25, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)


@st.composite
def tracks(draw):  # noqa: ANN001, ANN201
    """Integer-nanosecond times (any order, some repeated) and positions from 1e-3 m to 1e6 m."""
    n = draw(st.integers(1, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    t0 = draw(st.sampled_from([0, 1_700_000_000 * 10**9]))
    ns = t0 + np.cumsum(rng.integers(1, 10**9, n))
    if draw(st.booleans()):
        rng.shuffle(ns)
    if n > 2 and draw(st.booleans()):
        ns[1] = ns[0]  # a repeated stamp
    scale = draw(st.sampled_from([1e-3, 1.0, 1e6]))
    pos = np.round(rng.normal(0, scale, (n, 3)), 6)
    return ns.astype(np.int64), pos


def _expected(ns: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _, first = np.unique(ns, return_index=True)  # sorted, the first of each repeated time
    return ns[first], pos[first]


def _read(path: Path):  # noqa: ANN202
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # reordering / duplicate warnings are tested elsewhere
        return load_track(path)


@SETTINGS
@given(tracks())
def test_euroc_round_trip(track):
    ns, pos = track
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "gt.csv"
        rows = "\n".join(
            f"{t},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r},1,0,0,0" for t, p in zip(ns, pos, strict=True)
        )
        path.write_text("#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_w, q_x, q_y, q_z\n" + rows + "\n")
        tr = _read(path)
    t_exp, p_exp = _expected(ns, pos)
    np.testing.assert_array_equal(tr.positions, p_exp)
    np.testing.assert_allclose(tr.times, (t_exp // 10**9) + (t_exp % 10**9) * 1e-9, rtol=0, atol=1e-6)
    assert np.all(np.diff(tr.times) > 0)


@SETTINGS
@given(tracks())
def test_tum_and_csv_round_trip(track):
    ns, pos = track
    t = ns * 1e-9
    with tempfile.TemporaryDirectory() as d:
        tum = Path(d) / "traj.txt"
        tum.write_text(
            "# t x y z qx qy qz qw\n"
            + "".join(
                f"{float(ti)!r} {float(p[0])!r} {float(p[1])!r} {float(p[2])!r} 0 0 0 1\n"
                for ti, p in zip(t, pos, strict=True)
            )
        )
        csv = Path(d) / "traj.csv"
        csv.write_text(
            "t,x,y,z\n"
            + "".join(
                f"{float(ti)!r},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r}\n" for ti, p in zip(t, pos, strict=True)
            )
        )
        a, b = _read(tum), _read(csv)
    _, first = np.unique(t, return_index=True)
    for tr in (a, b):
        np.testing.assert_array_equal(tr.times, t[first])
        np.testing.assert_array_equal(tr.positions, pos[first])


@settings(max_examples=10, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks(), st.sampled_from(["sqlite3", "mcap"]))
def test_ros2_bag_round_trip(track, storage):
    ns, pos = track
    msgs = Msgs()
    messages = [(int(t), msgs.pose_stamped(int(t), p)) for t, p in zip(ns, pos, strict=True)]
    with tempfile.TemporaryDirectory() as d:
        bag = write_ros2_bag(Path(d) / "bag", storage, [("/pose", "geometry_msgs/msg/PoseStamped", messages)])
        tr = _read(bag)
    t_exp, p_exp = _expected(ns, pos)
    np.testing.assert_array_equal(tr.positions, p_exp)
    np.testing.assert_allclose(tr.times, (t_exp // 10**9) + (t_exp % 10**9) * 1e-9, rtol=0, atol=1e-6)
