"""Tests of validate.robustness: the continuous load box."""

import numpy as np
import pytest

import derive
from derive.controllers import load_controller
from derive.errors import InputError, SystemTypeError
from validate.robustness import LoadBox, box_max_real_pole, box_parameters, robust_stability_box


@pytest.fixture(scope="module")
def ps():
    return derive.load_parameters()


def _grid_values(K, nominal, n=21):
    masses = np.linspace(0, 10, n)
    heights = np.linspace(0.05, 0.16, n)
    return np.array([[box_max_real_pole(K, m, h, nominal) for h in heights] for m in masses])


@pytest.mark.parametrize("case,load", [("case1", 1.8), ("case2", 2.9), ("case3", 5.0), ("case4", 10.0)])
def test_box_contains_the_printed_load_cases(ps, case, load):
    # section 3.2: load mass added to m_b, stated CoG height, I_b = m_b h_b^2 (as in the parameter file)
    lc = ps.case(case).parameters
    p = box_parameters(ps.nominal, load, lc.h_b)
    for name in ("m_b", "h_b", "I_b"):
        assert getattr(p, name) == pytest.approx(getattr(lc, name), rel=1e-9)
    np.testing.assert_allclose(derive.linear_plant(p).ss.A, derive.linear_plant(lc).ss.A, rtol=1e-9)


def test_ncfmr2_robust_and_worst_case_beats_a_grid(ps):
    K = load_controller("paper:ncfmr2").ss
    res = robust_stability_box(K, ps.nominal, samples=64, seed=1)
    grid = _grid_values(K, ps.nominal)
    assert res.robustly_stable and res.stable_fraction == 1.0
    assert res.worst_max_real_pole >= grid.max() - 1e-9      # search at least as bad as a 21x21 grid
    assert res.worst_max_real_pole < 0
    # the search's objective (the abscissa alone) is the classification's abscissa, to the bit
    assert res.worst_max_real_pole == box_max_real_pole(K, res.worst_load_mass, res.worst_h_b, ps.nominal)


def test_zilouchian2_partly_stable_fraction_matches_grid(ps):
    K = load_controller("paper:zilouchian2").ss
    res = robust_stability_box(K, ps.nominal, samples=256, seed=0)
    grid = _grid_values(K, ps.nominal, n=31)
    assert not res.robustly_stable
    assert res.worst_max_real_pole >= grid.max() - 1e-9
    assert abs(res.stable_fraction - np.mean(grid < 0)) < 0.06
    assert 0 < res.stable_fraction < 1


def test_deterministic_and_seeded(ps):
    K = load_controller("paper:zhou2").ss
    a = robust_stability_box(K, ps.nominal, samples=32, seed=5)
    b = robust_stability_box(K, ps.nominal, samples=32, seed=5)
    assert a == b
    assert a.stable_fraction == 0.0 and a.worst_max_real_pole > 0   # Table 4 row 1: unstable on the whole box


def test_R15_marginal_on_the_whole_box(ps):
    # eqs. (41)-(42): the hidden pole at s = 0 is structural, the rest is stable everywhere
    res = robust_stability_box(load_controller("paper:R15").ss, ps.nominal, samples=32)
    assert res.stable_fraction == 0.0 and res.marginal_fraction == 1.0
    assert res.worst_max_real_pole_off_axis < 0 and abs(res.worst_max_real_pole) < 1e-9


def test_a_box_of_zero_width_is_its_point(ps):
    # one load case: the box is one point; its grid repeats no point and the samples are that point's
    from derive.linearize import linear_plant
    from derive.lti import classify_poles, closed_loop_system
    point = LoadBox(load_mass=(2.0, 2.0), h_b=(0.1, 0.1))
    assert point.grid(15, 15) == [(2.0, 0.1)]
    line = LoadBox(load_mass=(0.0, 10.0), h_b=(0.1, 0.1))
    assert line.grid(5, 15) == [(m, 0.1) for m in np.linspace(0.0, 10.0, 5)]
    K = load_controller("paper:ncfmr2").ss
    res = robust_stability_box(K, ps.nominal, box=point, samples=64)
    st = classify_poles(closed_loop_system(linear_plant(point.parameters(ps.nominal, 2.0, 0.1)).ss, K).A)
    assert res.samples == 68 and (res.worst_load_mass, res.worst_h_b) == (2.0, 0.1)
    assert abs(res.worst_max_real_pole - st.abscissa) <= st.tolerance   # the classification's error bound
    assert res.stable_fraction == (1.0 if st.abscissa < -st.tolerance else 0.0)


def test_bad_inputs(ps):
    K = load_controller("paper:ncfmr2").ss
    with pytest.raises(InputError, match="load_mass: expected a range"):
        LoadBox(load_mass=(5.0, 1.0), h_b=(0.05, 0.16))
    with pytest.raises(SystemTypeError, match="box: expected LoadBox"):
        robust_stability_box(K, ps.nominal, box=(0, 10))
    with pytest.raises(InputError, match="samples, local_searches"):
        robust_stability_box(K, ps.nominal, samples=0)


@pytest.mark.parametrize("name", ["R15", "bstmr5", "zilouchian2", "ncfmr2"])
def test_the_off_axis_abscissa_alone_is_the_classifications(ps, name):
    # the local search's objective: the same number as classify_poles' abscissa_off_boundary, bit
    # for bit, at points of the box (R15 and its reductions keep a pole on the axis everywhere)
    from derive.loadbox import load_box_of
    from validate.robustness import _ClosedLoopSpectrum

    spectrum = _ClosedLoopSpectrum(load_controller(f"paper:{name}").ss)
    box = load_box_of(ps)
    rng = np.random.default_rng(7)
    for m, h in zip(rng.uniform(*box.load_mass, 40), rng.uniform(*box.h_b, 40)):
        p = box.parameters(ps.nominal, m, h, validate=False)
        assert spectrum.abscissa_off_axis(p) == spectrum(p)[1]
