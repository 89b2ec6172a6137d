"""Review 28, lead: training that diverges is a failure of the work (exit 1), not of the arguments (exit 2)."""

from __future__ import annotations

import os

import pytest

from hybridtraj import TrainingDivergedError, ValidationError
from hybridtraj.cli import main


def test_training_divergence_is_its_own_error_a_runtime_error_not_a_validation_error():
    assert issubclass(TrainingDivergedError, RuntimeError)
    assert not issubclass(TrainingDivergedError, ValidationError)


def test_a_diverged_training_exits_1_with_its_message_and_leaves_no_folder(tmp_path, monkeypatch, capsys):
    """`_run` mapped the ValidationError that train() raised for divergence to status 2, 'a command line that
    does not fit', although the options were fine and the run itself failed."""
    import hybridtraj.learned.pipeline as pipeline

    def diverge(cfg, **kw):
        raise TrainingDivergedError("training diverged: no epoch gave a finite validation RMSE (val_rmse [nan])")

    monkeypatch.setattr(pipeline, "train_model", diverge)
    out = tmp_path / "new" / "m.npz"
    assert main(["train", "--out", str(out), "--quiet", "--flights", "20"]) == 1
    assert "hybridtraj train: training diverged: no epoch gave a finite validation RMSE" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == []  # the folder made for --out is removed again


@pytest.mark.parametrize("exc", [ValidationError("bad windows")])
def test_a_refusal_of_the_library_still_exits_2(exc, tmp_path, monkeypatch):
    import hybridtraj.learned.pipeline as pipeline

    def refuse(cfg, **kw):
        raise exc

    monkeypatch.setattr(pipeline, "train_model", refuse)
    assert main(["train", "--out", str(tmp_path / "m.npz"), "--quiet", "--flights", "20"]) == 2


@pytest.mark.parametrize(("name", "value"), [("noise_floor", 1e-300), ("noise_std", 1e-200), ("noise_std", 1e200)])
def test_a_noise_level_whose_variance_a_float_cannot_hold_is_refused(name, value):
    """KalmanFrontEnd(noise_floor=1e-300) was accepted: its square is 0, which the modular filter refused
    later ("r must hold one positive finite measurement variance") and the fused pass ran with (about 1 m of
    drift on a constant position)."""
    from hybridtraj.estimators import KalmanFrontEnd

    with pytest.raises(ValidationError, match=rf"^{name} must be a standard deviation whose square"):
        KalmanFrontEnd(**{name: value})
    fe = KalmanFrontEnd()
    with pytest.raises(ValidationError, match=rf"^{name} must be a standard deviation whose square"):
        setattr(fe, name, value)


def test_noise_levels_a_float_squares_are_still_taken():
    from hybridtraj.estimators import KalmanFrontEnd

    fe = KalmanFrontEnd(noise_floor=1e-100, noise_std=0.0)
    assert fe.noise_floor == 1e-100 and fe.noise_std == 0.0
    assert KalmanFrontEnd(noise_std=1e100).noise_std == 1e100
