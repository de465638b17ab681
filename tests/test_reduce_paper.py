"""Our reductions of paper:R15 against the printed Tables 2-4 (reduce.paper_tables).

A row is reproduced when our controller's frequency response is within what
the printed 4-digit rounding of R15 can explain (see reduce.paper_tables).
Rows that do not reproduce are pinned as known mismatches with their measured numbers asserted.
"""

import numpy as np
import pytest

from reduce.paper_tables import PAPER_ROWS, compare_with_paper

from mismatch import claim, known_mismatch


def row(name):
    return {r.row: r for r in compare_with_paper()}[name]


#: Rows that do not reproduce, with what we measure: relative response difference (grid
#: 1e-2..1e3 rad/s), the spread that the printed rounding of R15 explains, the closest printed
#: row, and the poles off s = 0 (ours, and printed in the paper's table).
NOT_REPRODUCED = {
    "balancmr4": dict(table="Table 2 row 1", distance=0.135, spread=0.0283, closest="balancmr4",
                      ours=[-200.56, 0.7906], printed=[-200.69, 0.7908]),
    "bstmr4": dict(table="Table 2 row 2", distance=3.11, spread=0.00906, closest="bstmr5",
                   ours=[-203.71, 0.7906], printed=[-200.29, 0.7908]),
    "balancmr5": dict(table="Table 3 row 1", distance=0.470, spread=0.00894, closest="bstmr5",
                      ours=[-199.96, -11.59, 0.7906], printed=[-200.11, -8.58, 0.7904]),
    "zhou2": dict(table="Table 4 row 1", distance=4549.0, spread=0.0006, closest="bstmr5",
                  ours=[], printed=[-200.01, -4.49]),
    "zilouchian2": dict(table="Table 4 row 3", distance=1572.0, spread=0.0006, closest="bstmr5",
                        ours=[], printed=[-200.09, 0.791]),
}


def _off_origin(poles):
    return sorted(p.real for p in poles if abs(p) > 1e-6)


@pytest.mark.parametrize("name", [
    pytest.param(r[0], marks=known_mismatch(f"{NOT_REPRODUCED[r[0]]['table']}: our reduction of R15 by the "
                                            "same method and order is not the printed row"))
    if r[0] in NOT_REPRODUCED else r[0] for r in PAPER_ROWS])
def test_row_reproduces(name):
    r = row(name)
    if name in NOT_REPRODUCED:
        m = NOT_REPRODUCED[name]
        assert r.rel_distance == pytest.approx(m["distance"], rel=5e-3)
        assert r.rounding_spread == pytest.approx(m["spread"], rel=0.02, abs=5e-5)
        assert r.closest_row == m["closest"]
        assert _off_origin(r.ours_poles) == pytest.approx(m["ours"], abs=0.01)
        assert _off_origin(r.paper_poles) == pytest.approx(m["printed"], abs=0.01)
    claim(r.reproduced, f"{name}: relative difference {r.rel_distance:.3g} within the rounding spread "
                        f"{r.rounding_spread:.3g}")


def test_reproduced_rows_match_poles_and_zeros():
    # Table 3 row 2 and Table 4 row 2: poles and zeros within the rounding of the printed R15
    for name in ("bstmr5", "ncfmr2"):
        r = row(name)
        assert r.closest_row == name
        assert r.pole_distance < 0.25 and r.zero_distance < 0.1
    r = row("ncfmr2")
    unstable = [p for p in r.ours_poles if p.real > 0]
    assert len(unstable) == 1 and unstable[0].real == pytest.approx(2.2177, abs=0.01)  # Table 4, row 2


def test_balancmr5_and_bstmr5_rows_look_swapped_or_mislabelled():
    # finding: our balancmr5 and bstmr5 are both within 0.004 of the printed bstmr5 row, and neither
    # is near the printed balancmr5 row (0.47)
    assert row("balancmr5").closest_row == "bstmr5"
    assert row("balancmr5").closest_distance < 0.01
    assert row("balancmr5").rel_distance > 0.4


def test_records_are_frozen_and_complete():
    rows = compare_with_paper()
    assert [r.row for r in rows] == [p[0] for p in PAPER_ROWS]
    with pytest.raises(AttributeError):
        rows[0].row = "x"
    for r in rows:
        assert len(r.ours_poles) == r.order and len(r.paper_poles) == r.order
        assert np.isfinite(r.rel_distance) and r.rounding_spread >= 0
        d = r.as_dict()
        assert d["row"] == r.row and len(d["ours_poles"]) == r.order


def test_cross_distances_consistent_with_records():
    from reduce.paper_tables import cross_distances
    d = {(a, b): v for a, b, v in cross_distances()}
    assert len(d) == 49
    for r in compare_with_paper():
        mine = f"{r.method}{r.order}"
        assert d[(mine, r.row)] == pytest.approx(r.rel_distance)
        assert min((v, b) for (a, b), v in d.items() if a == mine)[1] == r.closest_row
