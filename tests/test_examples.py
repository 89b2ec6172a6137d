"""Every script in examples/ runs end to end on tiny inputs, so that a broken example fails CI.

The logs are small simulated CSVs written here; the published VECTOR checkpoints and the shipped
model are used when present (the scripts skip them otherwise). The fine-tuning example gets a tiny
random checkpoint made here, so it never needs the shipped model.
"""

from __future__ import annotations

import runpy
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    old = torch.get_num_threads()
    yield
    torch.set_num_threads(old)  # the examples set their own


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name=f"example_{name}")["main"]


def _log(folder: Path, name: str, duration: float = 9.0, phase: float = 0.0) -> Path:
    """A gently turning, climbing flight at 20 Hz with slightly irregular sample times (t,x,y,z)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # seeded by the name, the same in every run
    t = np.cumsum(rng.uniform(0.045, 0.055, int(duration / 0.05)))
    w = 0.4
    p = np.column_stack([3 * np.cos(w * t + phase), 3 * np.sin(w * t + phase), 1.5 + 0.1 * t])
    path = folder / name
    np.savetxt(path, np.column_stack([t, p]), delimiter=",", header="t,x,y,z", comments="", fmt="%.6f")
    return path


def _png(path: Path) -> None:
    assert path.is_file() and path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 10_000, path


def test_compare_on_log(tmp_path, capsys):
    logs = [_log(tmp_path, "simA_1.csv"), _log(tmp_path, "simB_1.csv", phase=1.0)]
    out = tmp_path / "cmp.png"
    argv = [*map(str, logs), "--stride", "5", "--vector-models", "vel_white_64x2", "--plot", str(out)]
    assert _main("compare_on_log")(argv) == 0
    text = capsys.readouterr().out
    assert "[rmse, sigma=0.05 m]" in text and "mean over families (m):" in text
    for m in ("cv", "ca", "ct", "poly", "learned", "ensemble"):
        assert f"  {m} " in text
    _png(out)
    _png(tmp_path / "cmp_time.png")


def test_noise_sweep(tmp_path, capsys):
    log = _log(tmp_path, "simA_1.csv")
    out = tmp_path / "noise.png"
    assert _main("noise_sweep")([str(log), "--noise", "0,0.1", "--stride", "5", "--plot", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {ln.split()[0]: ln.split()[-2:] for ln in lines if ln.startswith(("raw-cv ", "cv "))}
    raw, cv = (np.array(rows[m], dtype=float) for m in ("raw-cv", "cv"))
    assert raw[1] > cv[1]  # 0.1 m of noise hurts the unfiltered forecast more: why the front end exists
    _png(out)


def test_out_of_distribution(tmp_path, capsys):
    out = tmp_path / "ood.png"
    assert _main("out_of_distribution")(["--duration", "8", "--plot", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lemniscate around [-100.0, 0.0, 10.0] m" in text and "noise 0.05 m" in text
    _png(out)
    _png(tmp_path / "ood_time.png")


def test_the_lemniscate_is_the_papers():
    lem = runpy.run_path(str(EXAMPLES / "out_of_distribution.py"), run_name="example_ood")["lemniscate"]
    tr = lem(duration=60.0)
    assert len(tr) == 6000 and tr.times[1] - tr.times[0] == pytest.approx(0.01)
    rel = tr.positions - np.array([-100.0, 0.0, 10.0])
    np.testing.assert_allclose(rel @ np.ones(3) / np.sqrt(3), 0.0, atol=1e-9)  # in the plane of normal (1,1,1)
    np.testing.assert_allclose(rel[0], 3.0 * (rel[0] / np.linalg.norm(rel[0])))  # r = 3 m at t = 0
    period = 2 * np.pi / 0.8
    k = int(round(period * 100))
    np.testing.assert_allclose(tr.positions[k], tr.positions[0], atol=0.02)  # w = 0.8 rad/s


def _tiny_checkpoint(path: Path) -> Path:
    from hybridtraj.learned import LearnedModel, ModelConfig, Normalizer, save_checkpoint

    cfg = ModelConfig(features="vel+acc+levels", hidden_size=8, num_layers=1)
    torch.manual_seed(0)
    x = np.random.default_rng(0).normal(size=(64, 21, 11))
    model = LearnedModel(cfg, Normalizer.fit(x, "white"), 0.5, cfg.build(), 1.0, {})
    return save_checkpoint(model, path)


def test_finetune_on_logs(tmp_path, capsys):
    ckpt = _tiny_checkpoint(tmp_path / "tiny.npz")
    train = [_log(tmp_path, f"simA_{k}.csv", phase=k) for k in range(2)]
    val = _log(tmp_path, "simA_val.csv", phase=2.0)
    test = _log(tmp_path, "simB_test.csv", phase=3.0)
    out, plot = tmp_path / "ft.npz", tmp_path / "ft.png"
    argv = ["--model", str(ckpt), "--train", *map(str, train), "--val", str(val), "--test", str(test)]
    argv += ["--epochs", "1", "--out", str(out), "--plot", str(plot)]
    assert _main("finetune_on_logs")(argv) == 0
    text = capsys.readouterr().out
    assert "epoch 1: training RMSE" in text and "held-out RMSE: cv" in text
    from hybridtraj.learned import load_checkpoint

    tuned = load_checkpoint(out)
    assert tuned.info["finetune"]["logs"] == [p.name for p in train]
    assert tuned.info["finetune"]["epochs"] == 1
    _png(plot)


def test_finetune_without_a_model_says_so(tmp_path):
    with pytest.raises(SystemExit, match="no learned model to fine-tune"):
        _main("finetune_on_logs")(["--model", str(tmp_path / "missing.npz")])


def test_finetune_windows_are_in_the_models_frame():
    """The script's windows are what the model sees at inference: in the shipped model's heading frame, the
    network's error on them equals the LearnedForecaster's on the same histories (before: 0.27 against 0.18 m)."""
    from hybridtraj.estimators import KalmanFrontEnd
    from hybridtraj.evaluation import make_windows, resample
    from hybridtraj.learned import LearnedForecaster, default_model_path, load_checkpoint
    from hybridtraj.learned.train import window_rmse
    from hybridtraj.synth import simulate_flights

    mod = runpy.run_path(str(EXAMPLES / "finetune_on_logs.py"), run_name="example_finetune_on_logs")
    model = load_checkpoint(default_model_path())
    assert model.config.frame == "heading"
    sim = simulate_flights(2, duration=20.0, rate=10.0, seed=4, vehicle="pointmass", kinds=("circle", "tour"))
    tracks = [sim.track(i) for i in range(len(sim))]
    fe = KalmanFrontEnd()
    ws = mod["windows_from_logs"](tracks, model.config.features, fe, max_noise=0.0, frame="heading", stride=10)
    script = window_rmse(model, ws)
    fc = LearnedForecaster(model, fe)
    errs = []
    for tr in tracks:
        gt, gp = resample(tr)
        win = make_windows(gt, gp, stride=10)
        f = fc.predict(win.hist_t, win.hist_p, win.fut_t)
        errs.append(np.sqrt(np.mean(np.sum((f.positions - win.fut_p) ** 2, axis=-1), axis=-1)))
    assert script == pytest.approx(float(np.mean(np.concatenate(errs))), rel=1e-3)


def test_compare_on_log_gives_a_bag_topic_to_bags_only(shared_dir):
    """`compare_on_log.py flight.ulg run.bag --topic /mocap/pose` (its docstring): the ULog reads its own
    default topic (before: the bag's topic reached the ULog reader, a traceback)."""
    ulog = shared_dir / "data" / "logs" / "sample_px4_events.ulg"
    if not ulog.is_file():
        pytest.skip(f"{ulog} is absent")
    read_log = runpy.run_path(str(EXAMPLES / "compare_on_log.py"), run_name="example_compare_on_log")["read_log"]
    assert len(read_log(ulog, "/mocap/pose")) == len(read_log(ulog)) > 100


def test_the_readme_code_runs_as_written():
    """Every ```python block of the README runs as written, in order, in one namespace (its "Use" block
    named T, P and samples without defining them)."""
    text = (EXAMPLES.parent / "README.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    assert blocks, "the README holds no python block"
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the project's own README
    f = namespace["f"]
    assert f.positions.shape == (10, 3) and f.position_cov.shape == (10, 3, 3)


@pytest.mark.parametrize(
    ("name", "argv", "message"),
    [
        ("compare_on_log", ["{missing}"], "cannot read a log"),
        ("compare_on_log", ["{log}", "--noise", "-0.1"], "argument --noise"),
        ("noise_sweep", ["{log}", "--noise", "0,abc"], "argument --noise"),
        ("noise_sweep", ["{log}", "--stride", "0"], "argument --stride"),
        ("out_of_distribution", ["--duration", "8", "--noise=-0.1"], "argument --noise"),
        ("out_of_distribution", ["--duration", "8", "--noise", ""], "argument --noise"),
        ("finetune_on_logs", ["--train", "{missing}", "--val", "{missing}", "--test", "{missing}"], "cannot read"),
        ("finetune_on_logs", ["--lr", "0"], "argument --lr"),
    ],
)
def test_the_examples_refuse_bad_arguments_with_a_usage_message(tmp_path, capsys, name, argv, message):
    """Before: a traceback (FileNotFoundError, ValidationError, ValueError, StopIteration), some after the work."""
    log = _log(tmp_path, "simA_1.csv")
    argv = [a.format(log=log, missing=tmp_path / "missing.csv") for a in argv]
    with pytest.raises(SystemExit) as exc:
        _main(name)(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
