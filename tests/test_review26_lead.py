"""Findings of session 26's own review (beside the reviewers' files test_review26_*.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hybridtraj._validation import check_position_range
from hybridtraj.exceptions import ValidationError


def test_a_position_beyond_range_is_named_as_a_plain_number():
    """The message printed NumPy's repr, ``np.float64(1000000000000.0) m``."""
    p = np.zeros((21, 3))
    p[3, 1] = 1e12
    with pytest.raises(ValidationError, match=r"got 1000000000000\.0 m at index \(3, 1\)") as info:
        check_position_range("positions", p)
    assert "np.float64" not in str(info.value)


def test_the_figures_give_times_in_the_flight_for_unix_stamped_logs(tmp_path, monkeypatch):
    """A log stamped in Unix time (a ULog, a bag) drew "time in the flight (s)" from 1.7e9 s (an axis offset
    of +1.7e9) and titled its 3-D view "t = 1710773364.6-1710773376.6 s"; now both count from the first sample,
    as for a flight stamped from 0."""
    import hybridtraj.plotting as plotting
    import hybridtraj.plotting._figures as figures
    from hybridtraj import Predictor, Track
    from hybridtraj.evaluation import InputCorruption, evaluate

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.04, 0.06, 300))
    p = np.column_stack([4 * np.cos(0.5 * t), 4 * np.sin(0.5 * t), 2 + 0.2 * t])
    fcs = {"cv": Predictor("cv").forecaster}
    drawn = {}
    for offset in (0.0, 1.7e9):
        flights = [("a", Track(t + offset, p, name="f"))]
        ev = evaluate(fcs, flights, InputCorruption(noise_std=0.05), stride=2, seed=5)
        figs = []
        monkeypatch.setattr(figures, "_save", lambda fig, out, figs=figs: (figs.append(fig), Path(out))[1])
        plotting.plot_evaluation(ev, flights, fcs, tmp_path / "f.png")
        ax3 = figs[0].axes[0]
        ax_e, ax_v = figs[1].axes[:2]
        drawn[offset] = (ax3.get_title(), ax_v.get_xlim(), ax_e.lines[0].get_xdata(), ax_v.lines[0].get_xdata())
    title, xlim, xe, xv = drawn[1.7e9]
    assert title == drawn[0.0][0] and "in the flight" in title and "17" not in title.split("t = ")[1]
    np.testing.assert_allclose(xlim, drawn[0.0][1], atol=1e-5)
    np.testing.assert_allclose(xe, drawn[0.0][2], atol=1e-5)
    np.testing.assert_allclose(xv, drawn[0.0][3], atol=1e-5)
    assert xlim[0] < 1.0  # from the first sample, as the label says
