"""Findings of session 26's own review (beside the reviewers' files test_review26_*.py)."""

from __future__ import annotations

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
