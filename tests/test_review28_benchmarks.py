"""The benchmarks' options: bad values refused by argparse before any work, ``--min-outlier`` only where it
is documented to go, and ``--help`` descriptions that are whole sentences."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
#: Module names of the benchmarks' files: ``_args`` is also the examples' helper module, so a benchmark module
#: left in sys.modules would be what an example's ``from _args import ...`` finds (and the other way round).
_NAMES = frozenset(p.stem for p in BENCHMARKS.glob("*.py"))


@pytest.fixture(autouse=True)
def _benchmarks_importable():
    """The benchmarks importable for one test, and forgotten after it (with whatever held their names before
    put back)."""
    path = list(sys.path)
    held = {name: sys.modules.pop(name) for name in _NAMES if name in sys.modules}
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield
    finally:
        for name in _NAMES:
            sys.modules.pop(name, None)
        sys.modules.update(held)
        sys.path[:] = path


def _bench_args():
    """benchmarks/_args.py (imported within a test, see _benchmarks_importable)."""
    mod = importlib.import_module("_args")
    assert Path(mod.__file__).parent == BENCHMARKS
    return mod


def _tripwire(*args: object, **kwargs: object) -> None:
    raise AssertionError("the benchmark started work before refusing its options")


def _refused(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], script: str, argv: list[str]) -> str:
    """Run ``script``'s main() with ``argv``, every work function replaced by a tripwire; return argparse's
    message (the benchmark must end with status 2 before any work)."""
    mod = importlib.import_module(script)
    for name in ("Predictor", "dev_flights", "run", "after_glitch", "KalmanFrontEnd"):
        if hasattr(mod, name):
            monkeypatch.setattr(mod, name, _tripwire)
    monkeypatch.setattr(sys, "argv", [f"{script}.py", *argv])
    with pytest.raises(SystemExit) as e:
        mod.main()
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize(
    ("script", "argv", "option"),
    [
        ("front_end_jumps", ["--methods", "cv,cvv"], "--methods"),
        ("stream_start_outlier", ["--methods", "cv,cvv"], "--methods"),
        ("stream_glitch", ["--methods", "cvv"], "--methods"),
        ("stream_glitch", ["--min-outlier", "-1"], "--min-outlier"),
        ("stream_glitch", ["--min-outlier", "nan"], "--min-outlier"),
        ("coverage_by_step", ["--methods", "default,cvv"], "--methods"),
        ("coverage_by_step", ["--noise", "0,abc"], "--noise"),
        ("coverage_by_step", ["--noise", "0,-0.05"], "--noise"),
        ("beyond_training_noise", ["--methods", "cv,cvv"], "--methods"),
        ("stream_memory", ["--method", "cvv"], "--method"),
        ("stream_memory", ["--method", "cv,ca"], "--method"),
        ("restart_fallback", ["--min-span", "nan"], "--min-span"),
        ("restart_fallback", ["--min-span", "-0.6"], "--min-span"),
        ("straight_flight", ["--model", "no_such_model.npz"], "--model"),
        ("noise_cost", ["--model", "no_such_model.npz"], "--model"),
        ("accuracy_learned", ["--ensemble", "no_such_model.npz"], "--ensemble"),
    ],
)
def test_a_bad_option_is_refused_before_any_work(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], script: str, argv: list[str], option: str
) -> None:
    err = _refused(monkeypatch, capsys, script, argv)
    assert f"argument {option}" in err
    assert repr(argv[1]) in err or argv[1] in err  # what arrived


def test_option_types_parse_what_they_accept() -> None:
    assert _bench_args().methods("cv, default+mirror") == ["cv", "default+mirror"]
    assert _bench_args().method("ensemble") == "ensemble"
    assert _bench_args().non_negatives("0,0.05, 0.2") == [0.0, 0.05, 0.2]
    assert _bench_args().non_negative("0") == 0.0
    assert _bench_args().existing_files("") == []
    here = str(Path(__file__))
    assert _bench_args().existing_files(f"{here},{here}") == [here, here]


def test_min_outlier_goes_only_to_the_kinematic_front_ends() -> None:
    from hybridtraj.baselines import KinematicForecaster

    stream_glitch = importlib.import_module("stream_glitch")
    for m in ("cv", "ca"):
        fc = stream_glitch.predictor(m, 0.2).forecaster
        assert isinstance(fc, KinematicForecaster) and fc.frontend.min_outlier == 0.2
    assert stream_glitch.predictor("ca", None).forecaster.frontend.min_outlier == 0.0  # ca's own default
    # the learned methods keep the front end they were trained behind (the docstring's promise), and the
    # methods without a kinematic front end run instead of failing on a missing attribute
    for m in ("default", "default+mirror"):
        assert stream_glitch.predictor(m, 0.0).forecaster.frontend.min_outlier == 1.0
    for m in ("poly", "ensemble"):
        assert stream_glitch.predictor(m, 0.0).method == m


@pytest.mark.parametrize("script", ["coverage_by_step", "training_flights"])  # first paragraphs of two lines
def test_help_describes_the_script_in_whole_sentences(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], script: str
) -> None:
    mod = importlib.import_module(script)
    monkeypatch.setattr(sys, "argv", [f"{script}.py", "--help"])
    with pytest.raises(SystemExit) as e:
        mod.main()
    assert e.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    first = " ".join(mod.__doc__.strip().split("\n\n", 1)[0].split())
    assert first.endswith((".", "?")) and first in out


def test_every_benchmark_describes_itself_by_its_docstring() -> None:
    for f in sorted(BENCHMARKS.glob("[a-z]*.py")):
        doc = ast.get_docstring(ast.parse(f.read_text()))
        assert doc and _bench_args().description(doc).endswith((".", "?", ")")), f.name
        assert "ArgumentParser(description=description(__doc__))" in f.read_text(), f.name
