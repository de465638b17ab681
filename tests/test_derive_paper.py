"""Eqs. (36)-(40): the transfer functions from the stated parameters against the printed ones."""

import json

import pytest

from derive import load_parameters
from derive.paper import COEFFICIENT_TOLERANCE, compare_with_paper
from validate.cli import main

from mismatch import claim, known_mismatch


@pytest.fixture(scope="module")
def comparison():
    return {c.case: c for c in compare_with_paper(load_parameters())}


@pytest.mark.parametrize("case", ["nominal", "case1", "case3"])
def test_case_reproduces(comparison, case):
    c = comparison[case]
    assert c.max_relative_error <= COEFFICIENT_TOLERANCE, c


@pytest.mark.parametrize("case, ours, printed, error, eq", [
    pytest.param("case2", (-0.1044, 0.1231, -34.12, -4.040), (-0.3735, 0.1352, -61.37, -7.352), 0.72, "(38)",
                 marks=known_mismatch("paper eq. (38), Case 2 (2.9 kg at h_b = 0.16 m): the printed plant does "
                                      "not follow from the stated load; it needs h_b = 0.050 m "
                                      "(test_fits_explain_the_mismatches)"), id="case2"),
    pytest.param("case4", (-0.1163, 0.1236, -42.44, -5.025), (-0.1774, 0.1264, -64.72, -7.663), 0.34, "(40)",
                 marks=known_mismatch("paper eq. (40), Case 4 (10 kg at h_b = 0.12 m): the printed plant does "
                                      "not follow from the stated load; it needs I_b far below m_b h_b^2 "
                                      "(test_fits_explain_the_mismatches)"), id="case4"),
])
def test_printed_plant_reproduces(comparison, case, ours, printed, error, eq):
    c = comparison[case]
    assert c.derived_num[0] == pytest.approx(ours[0], abs=5e-5)                       # ours
    assert c.derived_den[1:] == pytest.approx(ours[1:], rel=5e-4)
    assert (c.printed_num[0], *c.printed_den[1:]) == printed                            # paper eq. (38), (40)
    assert c.max_relative_error == pytest.approx(error, abs=5e-3)
    claim(c.max_relative_error <= COEFFICIENT_TOLERANCE, f"eq. {eq} reproduces")


def test_fits_reproduce_the_printed_cases(comparison):
    """The fits that explain the two mismatches; each fitted model is re-derived and re-checked."""
    c2, c4 = comparison["case2"].fit, comparison["case4"].fit
    assert c2.height_only_h_b == pytest.approx(0.050, abs=5e-4)
    assert c2.height_only_residual < 0.01
    assert c4.inertia_only_I_b == pytest.approx(0.0323, abs=2e-4)
    assert c4.inertia_only_residual < 1e-3
    # Case 4's F = m_b h_b + m_f h_f is as stated; only E - I_f differs.
    assert c4.F == pytest.approx(c4.stated_F, rel=1e-3)
    assert abs(c4.D / c4.stated_D - 1) > 0.3


def test_derive_json_schema(capsys):
    assert main(["derive", "--json"]) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert list(data["cases"]) == ["nominal", "case1", "case2", "case3", "case4"]
    nominal = data["cases"]["nominal"]
    for key in ("num", "den", "A", "B", "C", "D", "poles"):
        assert key in nominal
    assert nominal["den"][0] == 1.0  # monic, descending powers
    assert len(data["reference_comparison"]) == 5
    assert [c["reproduces"] for c in data["reference_comparison"]] == [True, True, False, True, False]
    assert [c["coefficients"] for c in data["reference_comparison"]] == [["b1", "a2", "a1", "a0"]] * 5
    assert "deriving" in err  # progress goes to stderr only


def test_derive_human_output(capsys):
    assert main(["derive"]) == 0
    out, _ = capsys.readouterr()
    assert "DOES NOT reproduce" in out and "R_m" in out
