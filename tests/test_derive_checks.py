"""The shared scalar checks: one message form for a positive finite number."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from derive.checks import is_finite_real, positive_number
from derive.errors import InputError


@pytest.mark.parametrize("value, shown", [
    (0.0, "0.0"), (-1, "-1"), (math.nan, "nan"), (math.inf, "inf"), (-math.inf, "-inf"),
    ("ten", "'ten'"), (None, "None"), (True, "True"), ([0.01], r"\[0.01\]"), ("0", "'0'"),
])
def test_positive_number_names_what_was_expected_and_found(value, shown):
    with pytest.raises(InputError, match=rf"^sampling time Ts: expected a positive finite number of seconds "
                                         rf"but found {shown}$"):
        positive_number(value, "sampling time Ts", "seconds")


def test_positive_number_without_unit():
    with pytest.raises(InputError, match=r"^weight knob tilt_scale: expected a positive finite number but found -1$"):
        positive_number(-1, "weight knob tilt_scale")


@given(st.floats(min_value=5e-324, max_value=1e308))
def test_positive_number_returns_the_float(x):
    assert positive_number(x, "x") == x
    assert positive_number(repr(x), "x") == x  # the text of a number (a command-line argument)
    assert positive_number(np.float64(x), "x") == x


def test_is_finite_real():
    assert all(is_finite_real(v) for v in (0, -3, 2.5, np.float64(1.0)))
    assert not any(is_finite_real(v) for v in (True, False, math.nan, math.inf, "1", None, [1.0], 1j))


def test_positive_number_can_collect_instead_of_raising():
    problems = []
    assert positive_number("0.5", "--ts", "seconds", problems) == 0.5 and problems == []
    assert positive_number(-2, "--ts", "seconds", problems) is None
    assert positive_number("x", "U_max", "volts", problems) is None
    assert problems == ["--ts: expected a positive finite number of seconds but found -2",
                        "U_max: expected a positive finite number of volts but found 'x'"]
