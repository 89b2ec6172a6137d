"""TUM and EuRoC readers, the CSV reader's repairs, and how load_track dispatches on a file."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import hybridtraj
from hybridtraj import ValidationError, load_track
from hybridtraj.io import FORMATS, detect_format, read_csv, read_euroc, read_tum

EUROC_GT_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
    "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
    "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]"
)


def _walk(n: int = 25, seed: int = 0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(scale=0.05, size=(n, 3)), axis=0), rng.normal(size=(n, 4))


def _write_tum(path: Path, t, p, q) -> Path:
    lines = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    lines += [" ".join(f"{v:.9f}" for v in (ti, *pi, *qi)) for ti, pi, qi in zip(t, p, q, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_euroc(path: Path, ns, p, v=None) -> Path:
    if v is None:
        lines = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]"]
        lines += [f"{n},{a:.6f},{b:.6f},{c:.6f}" for n, (a, b, c) in zip(ns, p, strict=True)]
    else:
        lines = [EUROC_GT_HEADER]
        lines += [
            ",".join([str(n), *(f"{x:.6f}" for x in (*pi, 1, 0, 0, 0, *vi)), *["0.0"] * 6])
            for n, pi, vi in zip(ns, p, v, strict=True)
        ]
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------------------------------- TUM
def test_tum_round_trip(tmp_path):
    p, q = _walk()
    t = 1305031102.175304 + 0.033 * np.arange(p.shape[0])
    path = _write_tum(tmp_path / "traj.txt", t, p, q)
    tr = load_track(path)
    raw = np.loadtxt(path)
    np.testing.assert_array_equal(tr.times, raw[:, 0])
    np.testing.assert_array_equal(tr.positions, raw[:, 1:4])
    assert tr.frame == "world" and tr.name == "traj" and tr.velocities is None
    np.testing.assert_array_equal(read_tum(path.rename(tmp_path / "traj.tum")).positions, tr.positions)


def test_tum_out_of_order_and_duplicates(tmp_path):
    p, q = _walk(6)
    t = np.array([0.0, 0.1, 0.3, 0.2, 0.3, 0.4])
    path = _write_tum(tmp_path / "t.txt", t, p, q)
    with pytest.warns(UserWarning, match=r"t.txt: 1 of 6 samples was out of time order.*dropped 1 of 6 sample that"):
        tr = read_tum(path)
    np.testing.assert_array_equal(tr.times, [0.0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(tr.positions, np.round(p[[0, 1, 3, 2, 5]], 9))


def test_tum_errors(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2 3\n1 2 3 4\n")
    with pytest.raises(
        ValidationError, match=r"TUM rows must have 8 values \(t x y z qx qy qz qw\), separated by white space; got 4$"
    ):
        read_tum(bad)
    bad.write_text("# only a comment\n")
    with pytest.raises(
        ValidationError, match="bad.txt: a track needs at least 1 valid sample; the TUM trajectory file"
    ):
        read_tum(bad)
    bad.write_text("0 1 2 3 0 0 0 1\n1 2 3\n2 3 4 5 0 0 0 1\n")  # (a short last row is a cut: test_io_damaged)
    with pytest.raises(ValidationError, match="bad.txt: not a TUM trajectory file: every data row must have the same"):
        read_tum(bad)
    bad.write_text("0 a 2 3 0 0 0 1\n")
    with pytest.raises(ValidationError, match="bad.txt: the t, x, y, z columns must hold numbers"):
        read_tum(bad)
    with pytest.raises(FileNotFoundError, match="path must name an existing TUM trajectory file"):
        read_tum(tmp_path / "none.txt")


def test_tum_nan_rows_dropped(tmp_path):
    p, q = _walk(5)
    p[1, 2] = np.nan
    path = _write_tum(tmp_path / "t.txt", np.arange(5.0), p, q)
    with pytest.warns(UserWarning, match="dropped 1 of 5 samples"):
        tr = read_tum(path)
    np.testing.assert_array_equal(tr.times, [0.0, 2.0, 3.0, 4.0])


# ------------------------------------------------------------------------------------------------- EuRoC
def test_euroc_ground_truth_round_trip(tmp_path):
    p, _ = _walk()
    v = np.random.default_rng(1).normal(size=p.shape)
    ns = 1403636579758555392 + 5_000_000 * np.arange(p.shape[0], dtype=np.int64)
    path = _write_euroc(tmp_path / "data.csv", ns, p, v)
    assert detect_format(path) == "euroc"
    tr = load_track(path)
    # nanoseconds are split before the conversion, as ROS stamps are: no precision lost to int -> float
    np.testing.assert_array_equal(tr.times, (ns // 10**9).astype(float) + (ns % 10**9).astype(float) * 1e-9)
    np.testing.assert_allclose(np.diff(tr.times), 0.005, rtol=0, atol=1e-6)
    raw = np.loadtxt(path, delimiter=",")
    np.testing.assert_array_equal(tr.positions, raw[:, 1:4])
    np.testing.assert_array_equal(tr.velocities, raw[:, 8:11])
    assert tr.frame == "world"


def test_euroc_leica_positions_only(tmp_path):
    p, _ = _walk(5)
    ns = np.array([4, 1, 2, 3, 3], dtype=np.int64) * 10**8 + 1403636579 * 10**9
    with pytest.warns(UserWarning, match="out of time order"):
        tr = read_euroc(_write_euroc(tmp_path / "leica.csv", ns, p))
    assert tr.velocities is None and len(tr) == 4
    np.testing.assert_array_equal(tr.positions, np.round(p[[1, 2, 3, 0]], 6))


def test_euroc_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("#timestamp [ns],x,y,z\n1,2,3,4\n")
    with pytest.raises(
        ValidationError, match="the EuRoC header must name p_RS_R_x, p_RS_R_y, p_RS_R_z; missing p_RS_R_x"
    ):
        read_euroc(bad)
    bad.write_text("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]\n1.5,2,3,4\n")
    with pytest.raises(ValidationError, match="the timestamp column must hold integer nanoseconds"):
        read_euroc(bad)
    bad.write_text("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w []\n1,2,3,4\n")
    with pytest.raises(ValidationError, match="rows must have 5 values like the header; got 4"):
        read_euroc(bad)
    bad.write_text("t,x,y,z\n0,1,2,3\n")
    with pytest.raises(ValidationError, match="a EuRoC CSV must start with a header line '#timestamp'; got 't,x,y,z'"):
        read_euroc(bad)


# --------------------------------------------------------------------------------------------------- CSV
def test_csv_through_load_track_and_repairs(tmp_path):
    path = tmp_path / "flight.csv"
    path.write_text("t,x,y,z\n0.0,0,0,0\n0.2,2,0,0\n0.1,1,0,0\n0.2,9,9,9\nnan,1,1,1\n")
    assert detect_format(path) == "csv"
    with pytest.warns(UserWarning) as record:
        tr = load_track(path)
    messages = " ".join(str(w.message) for w in record)
    assert "dropped 1 of 5 samples whose time" in messages and "1 of 4 samples was out of time order" in messages
    np.testing.assert_array_equal(tr.times, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(tr.positions[:, 0], [0.0, 1.0, 2.0])
    assert tr.frame == "ENU"
    with pytest.warns(UserWarning):
        np.testing.assert_array_equal(read_csv(path).positions, tr.positions)


# --------------------------------------------------------------------------------------------- dispatch
def test_detect_format_by_magic_and_suffix(tmp_path):
    cases = {
        "a.ulg": b"ULog\x01\x12\x35\x01" + bytes(8),
        "a.bag": b"#ROSBAG V2.0\n" + bytes(8),
        "a.mcap": b"\x89MCAP0\r\n" + bytes(8),
        "a.db3": b"SQLite format 3\x00" + bytes(8),
        "log.bin": b"ULog\x01\x12\x35\x01" + bytes(8),  # the content decides
        "a.txt": b"0 1 2 3 0 0 0 1\n",
        "a.tum": b"0 1 2 3 0 0 0 1\n",
        "g.csv": b"#timestamp [ns],p_RS_R_x [m]\n",
        "f.csv": b"t,x,y,z\n",
    }
    expect = {"a.ulg": "ulog", "a.bag": "ros1", "a.mcap": "ros2", "a.db3": "ros2", "log.bin": "ulog"}
    expect |= {"a.txt": "tum", "a.tum": "tum", "g.csv": "euroc", "f.csv": "csv"}
    for name, head in cases.items():
        (tmp_path / name).write_bytes(head)
        assert detect_format(tmp_path / name) == expect[name], name
        assert expect[name] in FORMATS
    folder = tmp_path / "bag2"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert detect_format(folder) == "ros2"


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        (
            "x.bag",
            b"ULog\x01\x12\x35\x01",
            r"x.bag: a .bag file must start with b'#ROSBAG V2.0\\n'; it starts with b'ULog",
        ),
        ("x.mcap", b"nothing", r"x.mcap: a .mcap file must start with b'\\x89MCAP0"),
        ("x.dat", b"1 2 3", r"x.dat: cannot tell the format from the suffix '.dat' or the first bytes; a PX4 ULog"),
    ],
)
def test_detect_format_errors(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(ValidationError, match=match):
        load_track(tmp_path / name)


def test_load_track_argument_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="path must name an existing log file or ROS 2 bag directory"):
        load_track(tmp_path / "missing.ulg")
    with pytest.raises(TypeError, match="path must be a path \\(str or os.PathLike\\); got int 5"):
        load_track(5)  # type: ignore[arg-type]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValidationError, match="is a directory without metadata.yaml, .db3 or .mcap files"):
        load_track(empty)
    path = tmp_path / "f.csv"
    path.write_text("t,x,y,z\n0,0,0,0\n")
    with pytest.raises(ValidationError, match="topic applies to ULog files and bags; f.csv is a csv file"):
        load_track(path, "groundtruth")
    with pytest.raises(ValidationError, match="index applies to bags with a PoseArray topic; f.csv is a csv file"):
        load_track(path, index=0)


def test_package_level_export_and_light_import():
    assert hybridtraj.load_track is load_track and "load_track" in hybridtraj.__all__
    code = "import sys, hybridtraj; print(sorted(m for m in ('pyulog', 'rosbags') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        import hybridtraj.io as io_pkg

    assert set(io_pkg.__all__) >= {"load_track", "read_ulog", "read_rosbag", "read_tum", "read_euroc", "read_csv"}


def test_every_reader_documents_its_parameters():
    import inspect

    import hybridtraj.io as io_pkg

    for name in io_pkg.__all__:
        obj = getattr(io_pkg, name)
        if not callable(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        assert "Parameters\n----------" in doc and "Returns\n-------" in doc and "Raises\n------" in doc, name
        block = doc.split("Parameters\n----------")[1].split("Returns\n-------")[0]
        documented = {
            n.strip() for line in block.splitlines() if " : " in line for n in line.split(" : ")[0].split(",")
        }
        missing = set(inspect.signature(obj).parameters) - documented
        assert not missing, f"{name} does not document {missing}"
