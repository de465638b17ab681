"""The one text form of numbers and tables (report.md and the command line)."""

import math

import numpy as np
import pytest

from derive.formatting import complex_number, markdown_table, number, polynomial, text_table


@pytest.mark.parametrize("x, spec, text", [
    (None, ".3g", "-"), (math.nan, ".3g", "-"), (math.inf, ".1%", "inf"), (-math.inf, ".3g", "-inf"),
    (True, ".3g", "yes"), (np.False_, ".3g", "no"), (0.123456, ".3g", "0.123"), (np.float64(2.5e5), ".4g", "2.5e+05"),
    (7, ".2f", "7.00"), (0.689, ".1%", "68.9%"),
])
def test_number(x, spec, text):
    assert number(x, spec) == text


def test_complex_number_drops_a_zero_imaginary_part_and_the_sign_of_zero():
    assert complex_number(-6.876 + 0j) == "-6.876"
    assert complex_number(complex(-0.0, 0.0)) == "0"
    assert complex_number(-1.5 + 2.25j, ".6g") == "-1.5+2.25j"
    assert complex_number(3 - 1e-7j) == "3-1e-07j"


def test_polynomial_highest_power_first_zero_terms_left_out():
    assert polynomial([1.0, 0.1284, -47.21, -5.589]) == "1 s^3 +0.1284 s^2 -47.21 s -5.589"
    assert polynomial([-0.223, 0.0]) == "-0.223 s"
    assert polynomial([1.0, 199.774, 0.0], ".6g", leading_plus=True) == "+1 s^2 +199.774 s"
    assert polynomial([0.0, 0.0]) == "0"
    assert polynomial([2.0, 1.0], var="z") == "2 z +1"


def test_markdown_table():
    assert markdown_table(("a", "bb"), [(1, "x"), ("-", 2.5)]) == "| a | bb |\n|---|---|\n| 1 | x |\n| - | 2.5 |"


def test_text_table_aligns_every_column_to_its_widest_cell():
    lines = text_table(("case", "x"), [("nominal", "1.5"), ("c1", "-0.25")]).split("\n")
    assert lines == ["case     x    ", "-------  -----", "nominal  1.5  ", "c1       -0.25"]
    assert text_table(("h",), []) == "h\n-"
