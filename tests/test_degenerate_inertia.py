"""A small flywheel inertia I_f: exact plant structure, or a message naming I_f and what it needs to be."""

import mpmath as mp
import numpy as np
import pytest

from derive.errors import AssumptionError, ParameterError
from derive.linearize import linear_plant, tf_coefficients
from derive.params import load_parameters, parameters_from_dict
from synth.weights import default_weights

# I_f from the smallest value the conditioning check accepts with the paper's other values
# (B[2] <= 1e6 needs I_f >= 8.65e-8 kg m^2) up to ten times the body's inertia
WINDOW = (8.7e-8, 1e-7, 3e-7, 1e-6, 3e-6, 1e-5, 3e-5, 1e-4, 1e-3, 0.03289, 1.0)


def _paper_with(I_f):
    return load_parameters().nominal.replace(I_f=I_f)


@pytest.mark.parametrize("I_f", WINDOW)
def test_plant_keeps_its_structure_for_every_accepted_inertia(I_f):
    p = _paper_with(I_f)
    G = linear_plant(p).ss
    num, den = tf_coefficients(G)
    # relative degree 2 and the zero at s = 0 (delta is cyclic), whatever the motor pole
    assert len(num) == 2 and num[1] == 0.0
    # b1 = C A B = -k T_m/(R (E - I_f)) (eq. (13), derived B), computed here from the parameters
    assert num[0] == pytest.approx(-p.k * p.T_m / (p.R * (p.E - p.I_f)), rel=1e-12)
    # the coefficients reproduce the state space's frequency response, evaluated in 50 digits
    # (a double-precision solve loses 1e-5 here: the motor pole near -4.5e4 1/s)
    mp.mp.dps = 50
    A, B, C = (mp.matrix(m.tolist()) for m in (G.A, G.B, G.C))
    s = np.array([0.3j, 5j, 200j, 1e4j])
    tf = np.polyval(num, s) / np.polyval(den, s)
    exact = np.array([complex((C * mp.inverse(mp.mpc(complex(x)) * mp.eye(3) - A) * B)[0]) for x in s])
    np.testing.assert_allclose(tf, exact, rtol=1e-9)


def _file(I_f):
    nominal = {n: getattr(load_parameters().nominal, n) for n in
               ("I_b", "h_b", "h_f", "m_b", "m_f", "T_e", "T_m", "R", "k", "g", "U_max")}
    return parameters_from_dict({"parameters": dict(nominal, I_f=I_f)})


def test_too_small_inertia_is_a_parameter_error_naming_the_inertia_it_needs():
    with pytest.raises(ParameterError, match=r"B\[2\] .* I_f = 3e-08.* I_f >= 8\.6\de-08 kg m\^2 brings it within"):
        _file(3e-8)


@pytest.mark.parametrize("I_f", (1e-7, 1e-6, 1e-5))
def test_design_impossible_for_a_small_flywheel_names_the_inertia_it_needs(I_f):
    # minimal effort ||KS|| >= 1/|G_s(p)| grows as I_f -> 0: the weights cannot be met
    with pytest.raises(AssumptionError, match=rf"I_f >= 8\.\d+e-05 kg m\^2 \(parameter I_f = {I_f:.3g} kg m\^2"):
        default_weights(_file(I_f))


def test_inertia_at_the_named_bound_makes_the_weights_feasible():
    with pytest.raises(AssumptionError) as info:
        default_weights(_file(1e-6))
    need = float(str(info.value).split("I_f >= ")[1].split(" ")[0])
    default_weights(_file(need * 1.01))   # no error


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-6, 6))
def test_coefficients_reproduce_random_systems_of_any_scale(seed, log_scale):
    import control as ct
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    A = rng.standard_normal((n, n)) * 10 ** log_scale
    B, C = rng.standard_normal((n, 1)), rng.standard_normal((1, n))
    D = rng.standard_normal((1, 1)) if rng.random() < 0.3 else np.zeros((1, 1))
    num, den = tf_coefficients(ct.ss(A, B, C, D))
    assert den[0] == 1.0 and len(den) == n + 1 and len(num) <= n + 1
    mp.mp.dps = 50
    Am, Bm, Cm = (mp.matrix(m.tolist()) for m in (A, B, C))
    for w in (0.37, 3.1, 29.0):
        x = 1j * w * 10 ** log_scale
        exact = complex((Cm * mp.inverse(mp.mpc(x) * mp.eye(n) - Am) * Bm)[0]) + D[0, 0]
        got = np.polyval(num, x) / np.polyval(den, x)
        # the bound of a well-conditioned random system: relative to |C| |(sI - A)^-1| |B| + |D|
        scale = (np.abs(C) @ np.abs(np.linalg.inv(x * np.eye(n) - A)) @ np.abs(B)).item() + abs(D[0, 0])
        assert abs(got - exact) <= 1e-7 * scale
