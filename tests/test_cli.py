"""The command line: `hybridtraj demo` and `hybridtraj compare`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybridtraj.cli import main
from hybridtraj.synth import KINDS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    rc = main(["demo", "--flights", "1", "--plot", str(out / "d.png"), "--json", str(out / "d.json")])
    return rc, out


def test_demo_writes_plot_and_json(demo_run, capsys):
    rc, out = demo_run
    assert rc == 0
    for png in (out / "d.png", out / "d_time.png"):  # (a)+(b), and (c) beside it with _time before the suffix
        assert png.is_file() and png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000
    data = json.loads((out / "d.json").read_text())
    assert set(data["methods"]) == {"cv", "ca", "ct", "poly", "quadrotor", "default"}  # the shipped model is available
    for name, m in data["methods"].items():
        assert np.isfinite(m["rmse"]) and m["rmse"] > 0, name
        assert len(m["rmse_by_step"]) == 10 and all(np.isfinite(m["rmse_by_step"]))
        assert np.all(np.diff(m["rmse_by_step"]) > -1e-9)  # errors grow with the horizon
        assert 0.0 <= m["coverage"] <= 1.0
        assert set(m["families"]) == set(KINDS)
        # the headline figure is the mean over families
        assert m["rmse"] == pytest.approx(np.mean([f["rmse"] for f in m["families"].values()]))
    assert data["noise_std"] == 0.05
    assert data["windows"] == sum(data["windows_by_family"].values()) > 0


def test_demo_prints_a_table(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(
        [
            "demo",
            "--flights",
            "1",
            "--methods",
            "cv",
            "--plot",
            str(tmp_path / "p.png"),
            "--json",
            str(tmp_path / "j.json"),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert f"{len(KINDS)} simulated flights" in text and "[rmse, sigma=0.05 m]" in text and "cv" in text
    data = json.loads((tmp_path / "j.json").read_text())
    assert list(data["methods"]) == ["cv"]
    assert (tmp_path / "p.png").is_file()


def test_demo_is_reproducible_and_seeded(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runs = []
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        assert (
            main(
                [
                    "demo",
                    "--flights",
                    "1",
                    "--methods",
                    "poly",
                    "--seed",
                    seed,
                    "--noise",
                    "0.1",
                    "--plot",
                    str(tmp_path / f"{name}.png"),
                    "--json",
                    str(tmp_path / f"{name}.json"),
                ]
            )
            == 0
        )
        runs.append(json.loads((tmp_path / f"{name}.json").read_text())["methods"]["poly"]["rmse"])
    assert runs[0] == runs[1] and runs[0] != runs[2]


@pytest.mark.parametrize("methods", ["kalman", "cv,xx", ",", ""])
def test_invalid_methods_exit_2(methods, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--methods", methods])
    assert exc.value.code == 2
    assert "--methods takes a comma-separated list from cv, ca, ct, poly" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("argv", [[], ["fly"], ["demo", "--flights", "two"], ["compare"]])
def test_bad_command_lines_exit_2(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_help_exits_0(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "demo" in capsys.readouterr().out


def test_demo_zero_flights_is_a_usage_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--flights", "0", "--plot", str(tmp_path / "x.png")])
    assert exc.value.code == 2


@pytest.mark.shared
def test_compare_on_recorded_flights(flights_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    logs = [str(flights_dir / "ansfl_straight_3.csv"), str(flights_dir / "uzhfpv_indoor_forward_5.csv")]
    rc = main(["compare", *logs, "--methods", "cv,poly", "--stride", "5", "--json", str(tmp_path / "c.json")])
    assert rc == 0
    data = json.loads((tmp_path / "c.json").read_text())
    assert set(data["methods"]) == {"cv", "poly"}
    assert set(data["windows_by_family"]) == {"ansfl", "uzhfpv"}
    for m in data["methods"].values():
        assert np.isfinite(m["rmse"]) and len(m["rmse_by_step"]) == 10
    assert not (tmp_path / "hybridtraj_demo.png").exists()  # compare draws only when asked


def test_compare_families_tell_files_of_one_name_apart(tmp_path):
    from hybridtraj.cli import _families

    euroc = [tmp_path / s / "mav0" / "state_groundtruth_estimate0" / "data.csv" for s in ("MH_01_easy", "V1_02_medium")]
    assert _families([str(p) for p in euroc]) == ["MH", "V1"]
    # distinct names keep the rule of the evaluation protocol: the prefix before the first underscore
    assert _families(["a/euroc_MH_01.csv", "b/gazebo_px4_C1.csv"]) == ["euroc", "gazebo"]
    assert _families([str(euroc[0]), "other/flight.csv"]) == ["data", "flight"]


def test_compare_turns_the_family_it_reports_into_enu(tmp_path):
    """Files of one name take their family from a directory: the NED-to-ENU turn follows that family."""
    from hybridtraj.cli import _families, _load_logs
    from hybridtraj.evaluation import load_flight

    paths = []
    for d in ("ansfl_horizontal_2", "euroc_MH_01"):
        (tmp_path / d).mkdir()
        rows = "".join(f"{0.1 * k:.1f},{k},{2 * k},{-0.5 - 0.01 * k}\n" for k in range(40))
        (tmp_path / d / "data.csv").write_text("t,x,y,z\n" + rows)
        paths.append(str(tmp_path / d / "data.csv"))
    families = _families(paths)
    assert families == ["ansfl", "euroc"]
    ned, enu = _load_logs(paths, [], families=families)
    np.testing.assert_allclose(ned.positions[:5], [[2 * k, k, 0.5 + 0.01 * k] for k in range(5)])  # (y, x, -z)
    np.testing.assert_allclose(enu.positions[:5], [[k, 2 * k, -0.5 - 0.01 * k] for k in range(5)])
    same, _ = _load_logs(paths, [])  # without the families: each file's own name (data), as before
    np.testing.assert_allclose(same.positions, enu.positions)
    # files of one name in two directories: reported as run1 / run2, still NED by the file's own name
    twins = []
    for d in ("run1", "run2"):
        (tmp_path / d).mkdir()
        twins.append(str(tmp_path / d / "ansfl_vertical_1.csv"))
        (tmp_path / d / "ansfl_vertical_1.csv").write_text((tmp_path / "ansfl_horizontal_2" / "data.csv").read_text())
    assert _families(twins) == ["run1", "run2"]
    for tr in _load_logs(twins, [], families=_families(twins)):
        np.testing.assert_allclose(tr.positions, ned.positions)
    with pytest.raises(TypeError, match=r"family must be a family name \(str\) or None; got int 3"):
        load_flight(paths[0], family=3)  # type: ignore[arg-type]
