"""The symbolic model against eqs. (1)-(13), and its CasADi twin against sympy."""

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from derive import (disturbed_dynamics_function, dynamics_function, equations_of_motion, linear_plant,
                    linearization, load_parameters, tf_coefficients)
from derive.linearize import _numeric_functions, printed_matrices
from derive.mechanics import VehicleLagrangian, symbols


def _paper_symbols():
    s = symbols()
    return s, {n: s[n] for n in ("I_b", "h_b", "I_f", "h_f", "m_b", "m_f", "T_e", "T_m", "R", "k", "g")}


def test_energies_are_eqs_4_and_5():
    s, p = _paper_symbols()
    eom = equations_of_motion()
    ad, dd = s.alpha.diff(s.t), s.delta.diff(s.t)
    E = p["m_b"] * p["h_b"] ** 2 + p["m_f"] * p["h_f"] ** 2 + p["I_b"] + p["I_f"]
    T4 = E * ad**2 / 2 + p["I_f"] * dd**2 / 2 + p["I_f"] * ad * dd  # paper eq. (4)
    V5 = p["g"] * sp.cos(s.alpha) * (p["m_b"] * p["h_b"] + p["m_f"] * p["h_f"])  # paper eq. (5)
    assert sp.simplify(eom.kinetic - T4) == 0
    assert sp.simplify(eom.potential - V5) == 0


def test_lagrange_equations_are_eqs_7_and_10():
    s, p = _paper_symbols()
    eom = equations_of_motion()
    t = s.t
    add, ddd, dd = s.alpha.diff(t, 2), s.delta.diff(t, 2), s.delta.diff(t)
    E = p["m_b"] * p["h_b"] ** 2 + p["m_f"] * p["h_f"] ** 2 + p["I_b"] + p["I_f"]
    F = p["m_b"] * p["h_b"] + p["m_f"] * p["h_f"]
    eq7 = E * add + p["I_f"] * ddd - p["g"] * sp.sin(s.alpha) * F  # paper eq. (7), tau_d = 0
    eq10 = p["I_f"] * add + p["I_f"] * ddd - p["k"] * p["T_m"] * (s.U - p["T_e"] * dd) / p["R"]  # eq. (10)
    got7 = eom.lagrange_equations[0].subs(s.tau_d, 0)
    got10 = eom.lagrange_equations[1]
    assert sp.simplify(got7 - eq7) == 0
    assert sp.simplify(got10 - eq10) == 0


def test_accelerations_are_sympy_simplify_of_the_solved_lagrange_equations():
    # the derivation solves with sympy.linsolve and forms one fraction each (sympy.together); that is
    # term for term what sympy.solve + sympy.simplify give, so every number computed from them is too
    s, _ = _paper_symbols()
    eom = equations_of_motion()
    t = s.t
    ad, dd = s.alpha.diff(t), s.delta.diff(t)
    eqs = VehicleLagrangian().method.form_lagranges_equations()
    sol = sp.solve(list(eqs), [ad.diff(t), dd.diff(t)], dict=True)[0]
    x1, x2, x3 = eom.state
    u, tau = eom.inputs
    to_state = [(ad, x2), (dd, x3), (s.alpha, x1), (s.U, u), (s.tau_d, tau)]
    ref = tuple(sp.simplify(sol[a.diff(t)].subs(to_state)) for a in (ad, dd))
    assert eom.accelerations == ref
    assert tuple(eom.rhs) == (x2,) + ref
    # eq. (7) solved for the tilt acceleration with U = tau_d = 0 and no flywheel spin: g F sin(alpha) / (E - I_f)
    p = {n: s[n] for n in ("I_b", "h_b", "m_b", "h_f", "m_f", "g")}
    F = p["m_b"] * p["h_b"] + p["m_f"] * p["h_f"]
    E_minus_If = p["m_b"] * p["h_b"] ** 2 + p["m_f"] * p["h_f"] ** 2 + p["I_b"]
    free = eom.accelerations[0].subs({u: 0, tau: 0, x3: 0})
    assert sp.simplify(free - p["g"] * F * sp.sin(x1) / E_minus_If) == 0


def test_linearisation_A_is_printed_eq_13():
    lin = linearization()
    A_printed, _ = printed_matrices()
    assert sp.simplify(lin.A - A_printed) == sp.zeros(3, 3)


def test_printed_B_of_eq_13_has_sign_and_symbol_errors():
    """Derived B = -(printed B) with R_m read as T_m: the documented errata."""
    lin = linearization()
    _, B_printed = printed_matrices()
    s = symbols()
    corrected = -B_printed.subs(sp.Symbol("R_m", positive=True), s["T_m"])
    assert sp.simplify(lin.B - corrected) == sp.zeros(3, 1)
    assert sp.simplify(lin.B[1] + B_printed[1]) == 0  # row 2: opposite sign


def test_nominal_plant_is_eq_36():
    plant = linear_plant(load_parameters().nominal)
    num, den = tf_coefficients(plant.ss)
    printed_num, printed_den = [-0.223, 0.0], [1.0, 0.1284, -47.2, -5.589]  # paper eq. (36)
    assert len(num) == 2 and num[1] == 0.0  # zero at s = 0, relative degree 2
    assert num[0] == pytest.approx(printed_num[0], rel=5e-3)
    for got, want in zip(den[1:], printed_den[1:]):
        assert got == pytest.approx(want, rel=5e-3)
    poles = np.sort(np.linalg.eigvals(plant.ss.A).real)
    assert poles[-1] == pytest.approx(6.87, abs=0.01)  # the one real unstable pole (card)
    assert np.all(poles[:-1] < 0)


def test_regeneration_does_not_redo_symbolic_work():
    ps = load_parameters()
    linear_plant(ps.nominal)
    before = _numeric_functions.cache_info()
    for case in ps.cases:
        linear_plant(case.parameters.replace(m_b=case.parameters.m_b * 1.1))
    after = _numeric_functions.cache_info()
    assert after.misses == before.misses
    assert after.hits == before.hits + len(ps.cases)


_params = st.fixed_dictionaries({
    "I_b": st.floats(0.01, 1.0), "h_b": st.floats(0.02, 0.4), "I_f": st.floats(0.005, 0.1),
    "h_f": st.floats(0.05, 0.4), "m_b": st.floats(2.0, 40.0), "m_f": st.floats(0.5, 8.0),
    "T_e": st.floats(0.01, 0.2), "T_m": st.floats(0.01, 0.2), "R": st.floats(0.1, 5.0),
    "k": st.floats(0.5, 10.0), "g": st.floats(9.0, 10.0)})
_state = st.tuples(st.floats(-1.2, 1.2), st.floats(-5, 5), st.floats(-300, 300))


@settings(max_examples=40, deadline=None)
@given(_params, _state, st.floats(-15, 15), st.floats(-2, 2))
def test_casadi_function_equals_sympy_rhs(pdict, x, u, tau):
    eom = equations_of_motion()
    nominal = load_parameters().nominal
    params = nominal.replace(**pdict)
    subs = dict(zip(eom.state, x))
    subs.update(dict(zip(eom.inputs, (u, tau))))
    subs.update(dict(zip(eom.params, params.vector())))
    want = np.array([float(v) for v in eom.rhs.subs(subs)])
    got = np.array(disturbed_dynamics_function()(x, u, tau, params.vector())).ravel()
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(_params)
def test_casadi_jacobian_at_equilibrium_is_the_linearisation(pdict):
    params = load_parameters().nominal.replace(**pdict)
    f = dynamics_function()
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
    xdot = f(x, u, params.vector())
    jac = ca.Function("linearisation_check", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    A, B = (np.array(m) for m in jac(np.zeros(3), 0.0))
    plant = linear_plant(params)
    np.testing.assert_allclose(A, plant.ss.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, plant.ss.B, rtol=1e-12, atol=1e-12)


def test_casadi_functions_are_named():
    assert dynamics_function().name() == "flywheel_bike_dynamics"
    assert disturbed_dynamics_function().name() == "flywheel_bike_dynamics_disturbed"
    assert dynamics_function().name_in() == ["x", "u", "p"]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.floats(-15.0, 15.0))
def test_buffered_function_is_the_same_evaluation_as_a_call(x, u):
    from derive.casadi_model import BufferedFunction, rk4_hold_function
    from derive.params import load_parameters
    F = rk4_hold_function(0.01, 10)
    p = np.array(load_parameters().nominal.vector(), float)
    f = BufferedFunction(F)
    got = f(np.array(x), u, p)
    want = np.asarray(F(np.array(x), u, p)).ravel()
    assert np.array_equal(got, want, equal_nan=True)       # the same operations on the same numbers
    again = f(np.array(x) + 1e-3, u, p)                 # the inputs are copied in at every call
    assert np.array_equal(again, np.asarray(F(np.array(x) + 1e-3, u, p)).ravel(), equal_nan=True)
    assert np.array_equal(got, want, equal_nan=True)       # an earlier result is not overwritten


def test_buffered_function_errors():
    from derive.casadi_model import BufferedFunction, rk4_hold_function
    with pytest.raises(TypeError, match="expected a casadi.Function but found int"):
        BufferedFunction(3)
    with pytest.raises(TypeError, match="expected 3 arguments but found 2"):
        BufferedFunction(rk4_hold_function(0.01, 10))(np.zeros(3), 0.0)
