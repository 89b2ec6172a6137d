"""Two outputs of one command may not name one file (session 29): `compare --json a.png --plot a.png` wrote
the figure over the table, `train --out m.npz --record m.npz` the record over the model. Each case fails
on the code before the fix (the command ran, and the second file replaced the first)."""

from __future__ import annotations

import os

import pytest
from test_review28_cli import _csv, _status  # the same log and exit-status helpers


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["compare", "log.csv", "--methods", "cv", "--json", "new/a.png", "--plot", "new/a.png"],
            "--plot new/a.png: expected a file other than --json new/a.png",
        ),
        (  # the second figure of --plot is an output too
            ["compare", "log.csv", "--methods", "cv", "--plot", "new/a.png", "--json", "new/a_time.png"],
            "--plot new/a.png: its second figure, new/a_time.png: expected a file other than --json new/a_time.png",
        ),
        (  # one file by two spellings
            ["compare", "log.csv", "--methods", "cv", "--json", "new/s.png", "--plot", "new/../new/s.png"],
            "--plot new/../new/s.png: expected a file other than --json new/s.png",
        ),
        (
            ["train", "--flights", "4", "--epochs", "1", "--out", "new/m.npz", "--record", "new/m.npz"],
            "--record new/m.npz: expected a file other than --out new/m.npz",
        ),
    ],
)
def test_two_outputs_naming_one_file_are_refused(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "log.csv")
    before = sorted(os.listdir(tmp_path))
    assert _status(argv) == 2
    assert message in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == before  # refused before the work: no folder, no file


def test_an_existing_file_linked_under_two_names_is_refused(tmp_path, monkeypatch, capsys):
    """A hard link is the same file under another name (os.path.samefile), not only a path that resolves alike."""
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "log.csv")
    (tmp_path / "s.json").write_text("{}")
    os.link(tmp_path / "s.json", tmp_path / "t.png")
    assert _status(["compare", "log.csv", "--methods", "cv", "--json", "s.json", "--plot", "t.png"]) == 2
    assert "--plot t.png: expected a file other than --json s.json" in capsys.readouterr().err
    assert (tmp_path / "s.json").read_text() == "{}"


def test_distinct_outputs_still_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "log.csv")
    assert _status(["compare", "log.csv", "--methods", "cv", "--json", "s.json", "--plot", "s.png"]) == 0
    assert (tmp_path / "s.json").stat().st_size > 0 and (tmp_path / "s.png").stat().st_size > 0
    assert (tmp_path / "s_time.png").exists()


@pytest.mark.parametrize("baseline", ["cv", "quadrotor"])
def test_train_refuses_a_baseline_beside_absolute(baseline, tmp_path, monkeypatch, capsys):
    """`--absolute --baseline cv` trained an absolute model and said nothing of the baseline it ignored."""
    monkeypatch.chdir(tmp_path)
    assert _status(["train", "--absolute", "--baseline", baseline, "--flights", "4", "--out", "m.npz"]) == 2
    err = capsys.readouterr().err
    assert f"--baseline {baseline} is what residuals correct; --absolute predicts absolute velocities" in err
    assert os.listdir(tmp_path) == []


def test_train_model_refuses_a_record_linked_to_its_checkpoint(tmp_path):
    """train_model compared the two paths resolved: a hard link of the checkpoint passed as the record would
    have been written over it after the training."""
    from hybridtraj.exceptions import ValidationError
    from hybridtraj.learned.model import ModelConfig
    from hybridtraj.learned.pipeline import train_model
    from hybridtraj.learned.train import TrainConfig

    (tmp_path / "m.npz").write_bytes(b"an earlier checkpoint")
    os.link(tmp_path / "m.npz", tmp_path / "r.json")
    with pytest.raises(ValidationError, match="record must name another file than out"):
        train_model(
            ModelConfig(hidden_size=8, num_layers=1),
            flights=3,
            train_config=TrainConfig(epochs=1),
            out=tmp_path / "m.npz",
            record=tmp_path / "r.json",
            progress=False,
        )
    assert (tmp_path / "m.npz").read_bytes() == b"an earlier checkpoint"
