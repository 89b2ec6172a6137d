"""The shared argument checks of hybridtraj._validation and the exception hierarchy."""

from __future__ import annotations

import numpy as np
import pytest

from hybridtraj import ModelNotAvailableError, NotFittedError, ValidationError
from hybridtraj._validation import (
    as_float_array,
    check_choice,
    check_covariance,
    check_finite,
    check_int,
    check_positive,
    check_shape,
    check_times,
    describe,
)


def test_exception_hierarchy():
    assert issubclass(ValidationError, ValueError)
    assert issubclass(ModelNotAvailableError, FileNotFoundError)
    assert issubclass(NotFittedError, RuntimeError)


@pytest.mark.parametrize(
    "value, text",
    [
        (None, "None"),
        (np.zeros((2, 3), dtype=np.float32), "array of shape (2, 3) and dtype float32"),
        ([1, 2, 3], "list of length 3"),
        ((1, 2), "tuple of length 2"),
        ("abc", "str 'abc'"),
        (2.5, "float 2.5"),
    ],
)
def test_describe(value, text):
    assert describe(value) == text


def test_describe_is_short():
    assert len(describe("x" * 1000)) == 120


class TestAsFloatArray:
    def test_converts(self):
        a = as_float_array("x", [1, 2, 3])
        assert a.dtype == np.float64
        np.testing.assert_array_equal(a, [1.0, 2.0, 3.0])
        b = as_float_array("x", np.arange(3, dtype=np.int16))
        assert b.dtype == np.float64

    @pytest.mark.parametrize(
        "value, exc, match",
        [
            (None, TypeError, "^x must be an array of real numbers; got None$"),
            ("1.0", TypeError, "^x must be an array of real numbers; got str '1.0'$"),
            (b"1", TypeError, "^x must be an array of real numbers; got bytes"),
            ([[1, 2], [3]], ValidationError, "^x must be a rectangular array of real numbers; got list of length 2"),
            (np.array(["a", "b"]), TypeError, "^x must hold real numbers; got array of shape"),
            (np.array([1 + 2j]), TypeError, "^x must hold real numbers; got array of shape .* complex128"),
            (np.array([object()]), TypeError, "^x must hold real numbers; got .*dtype object"),
            (np.array([True]), TypeError, "^x must hold real numbers, not booleans"),
            (np.array(["2020-01-01"], dtype="datetime64[D]"), TypeError, "^x must hold real numbers"),
        ],
    )
    def test_refuses(self, value, exc, match):
        with pytest.raises(exc, match=match):
            as_float_array("x", value)

    def test_python_integers_past_int64_are_numbers(self):
        """2**70 made an object array, refused as 'not real numbers'; it is a number the range checks judge."""
        np.testing.assert_array_equal(as_float_array("x", [2**70, 0, 1]), [2.0**70, 0.0, 1.0])
        np.testing.assert_array_equal(as_float_array("x", [2**70, 1.5, 2]), [2.0**70, 1.5, 2.0])
        with pytest.raises(ValidationError, match=r"^x must hold real numbers a float can hold; got an integer past"):
            as_float_array("x", [2**1100, 0, 0])
        with pytest.raises(TypeError, match="^x must hold real numbers; got .*dtype object"):
            as_float_array("x", np.array([2**70, "a"], dtype=object))
        from hybridtraj import Forecast, Predictor

        with pytest.raises(ValidationError, match=r"^position must lie within 1e\+09 m of the origin"):
            Predictor("cv").update(0.0, [2**70, 0, 0])
        cov = np.tile(np.eye(3), (2, 1, 1))
        cov[1, 0, 0] = np.nan  # a forecast's covariance comes from no sample: the forecast's hint, as its positions'
        with pytest.raises(ValidationError, match=r"position_cov must be finite; .*\(a forecast of 'mine': its model"):
            Forecast([1.0, 2.0], np.zeros((2, 3)), np.zeros((2, 3)), cov, "mine")


def test_check_finite_names_first_bad_index():
    a = np.zeros((3, 4))
    a[2, 1] = np.inf
    a[2, 3] = np.nan
    with pytest.raises(
        ValidationError, match=r"^arr must be finite; got inf at index \(2, 1\) \(drop or repair that sample\)$"
    ):
        check_finite("arr", a)
    check_finite("arr", np.zeros(5))


class TestCheckTimes:
    def test_ok(self):
        check_times("t", np.array([0.0, 0.1, 0.3]), min_len=3)
        check_times("t", np.array([[0.0, 1.0], [5.0, 6.0]]))  # along the last axis, per row
        check_times("t", np.array([7.0]))

    def test_too_short(self):
        with pytest.raises(ValidationError, match="^t must hold at least 5 samples; got 4$"):
            check_times("t", np.arange(4.0), min_len=5)

    def test_decreasing_message(self):
        with pytest.raises(
            ValidationError,
            match=r"^t must be strictly increasing; got decreasing times at index 2 \(1.0 then 0.5\); "
            r"sort the samples and drop duplicates$",
        ):
            check_times("t", np.array([0.0, 1.0, 0.5]))

    def test_repeated_in_second_row(self):
        with pytest.raises(ValidationError, match=r"repeated times at index \(1, 1\) \(3.0 then 3.0\)"):
            check_times("t", np.array([[0.0, 1.0, 2.0], [3.0, 3.0, 4.0]]))

    def test_not_finite(self):
        with pytest.raises(ValidationError, match="t must be finite"):
            check_times("t", np.array([0.0, np.inf]))


class TestCheckShape:
    def test_ok(self):
        check_shape("a", np.zeros((4, 3)), (None, 3))
        check_shape("a", np.zeros(4), (None,))

    def test_messages(self):
        with pytest.raises(ValidationError, match=r"^a must have shape \(N, 3\) to match times; got \(4, 2\)$"):
            check_shape("a", np.zeros((4, 2)), (None, 3), "to match times")
        with pytest.raises(ValidationError, match=r"^a must have shape \(N,\); got \(4, 1\)$"):
            check_shape("a", np.zeros((4, 1)), (None,))
        with pytest.raises(ValidationError, match=r"^a must have shape \(3,\); got \(\)$"):
            check_shape("a", np.zeros(()), (3,))


class TestCheckCovariance:
    def test_ok(self):
        check_covariance("c", np.broadcast_to(np.eye(3), (5, 3, 3)))
        check_covariance("c", np.zeros((2, 3, 3)))  # PSD, not PD

    @pytest.mark.parametrize(
        "cov, match",
        [
            (np.zeros((3, 2)), r"c must be a stack of square matrices \(..., n, n\); got shape \(3, 2\)"),
            (np.zeros(3), r"c must be a stack of square matrices"),
            (np.array([[1.0, 0.1], [0.0, 1.0]]), "c must be symmetric; got an asymmetry of 0.1"),
            (np.diag([1.0, -0.01]), "c must be positive semi-definite; got an eigenvalue of -0.01"),
            (np.array([[np.nan, 0.0], [0.0, 1.0]]), "c must be finite"),
        ],
    )
    def test_refuses(self, cov, match):
        with pytest.raises(ValidationError, match=match):
            check_covariance("c", cov)

    def test_tolerance_scales_with_magnitude(self):
        big = np.diag([1e6, 1e6])
        big[0, 1] = 1e-4  # asymmetry 1e-4 on entries of 1e6: rounding level
        check_covariance("c", big)
        check_covariance("c", np.diag([1e6, -1e-4]))  # a tiny negative eigenvalue at that scale


class TestScalars:
    @pytest.mark.parametrize("value", [1, 2.5, np.float32(0.5), np.int64(3)])
    def test_positive_ok(self, value):
        assert check_positive("p", value) == float(value)

    def test_allow_zero(self):
        assert check_positive("p", 0.0, allow_zero=True) == 0.0
        with pytest.raises(ValidationError, match="^p must be a positive finite number; got 0$"):
            check_positive("p", 0)
        with pytest.raises(ValidationError, match="^p must be a non-negative finite number; got -1.0$"):
            check_positive("p", -1.0, allow_zero=True)

    @pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, -3])
    def test_positive_bad_value(self, value):
        with pytest.raises(ValidationError, match="^p must be a positive finite number"):
            check_positive("p", value)

    @pytest.mark.parametrize("value", [True, None, "1", [1.0], np.array(1.0)])
    def test_positive_bad_type(self, value):
        with pytest.raises(TypeError, match="^p must be a real number; got"):
            check_positive("p", value)

    def test_int(self):
        assert check_int("k", np.int32(4), 1) == 4
        with pytest.raises(ValidationError, match="^k must be an integer >= 1; got 0$"):
            check_int("k", 0, 1)
        for bad in (True, 2.0, "2", None):
            with pytest.raises(TypeError, match="^k must be an integer; got"):
                check_int("k", bad, 1)

    def test_choice(self):
        assert check_choice("m", "b", ("a", "b")) == "b"
        with pytest.raises(ValidationError, match="^m must be one of 'a', 'b'; got str 'c'$"):
            check_choice("m", "c", ("a", "b"))
        with pytest.raises(ValidationError, match="^m must be one of 'a', 'b'; got None$"):
            check_choice("m", None, ("a", "b"))
