"""Tests of synth.analysis (parity interlacing, performance limits) against theory."""

import math

import control as ct
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from derive import load_parameters, linear_plant
from derive.errors import SystemTypeError
from synth.analysis import parity_interlacing, performance_limits
from derive.lti import closed_loop_poles, hinf_norm


def observer_controller(G, poles_f, poles_l):
    """Observer-based stabilising controller in the project convention U = K (r - alpha)."""
    A, B, C = (np.asarray(m, float) for m in (G.A, G.B, G.C))
    F = ct.place(A, B, poles_f)
    L = ct.place(A.T, C.T, poles_l).T
    # u = -F xh, xh' = A xh + B u + L (alpha - C xh), alpha = -e
    return ct.ss(A - B @ F - L @ C, -L, -F, np.zeros((1, 1)))


@pytest.fixture(scope="module")
def nominal():
    P = load_parameters()
    return linear_plant(P.case("nominal").parameters, "nominal").ss


def test_nominal_plant_is_not_strongly_stabilizable(nominal):
    pip = parity_interlacing(nominal)
    # zeros at s = 0 and s = inf, one real RHP pole p ~ 6.87 between (paper eq. (36))
    assert pip.real_rhp_zeros == (0.0, math.inf)
    assert len(pip.real_rhp_poles) == 1 and 6.8 < pip.real_rhp_poles[0] < 6.9
    assert pip.intervals == ((0.0, math.inf, 1),)
    assert not pip.strongly_stabilizable
    assert pip.every_stabilizing_controller_unstable
    assert pip.controller_parity == ((0.0, math.inf, "odd"),)


def test_every_stabilizing_controller_of_nominal_has_odd_unstable_poles(nominal):
    # theory: parity of real RHP controller poles in (0, inf) is odd for ANY stabilising K
    for pf, pl in [([-5, -8, -12], [-20, -25, -30]), ([-2, -3, -9], [-10, -11, -12]),
                   ([-1, -7, -30], [-40, -50, -60])]:
        K = observer_controller(nominal, pf, pl)
        assert np.all(closed_loop_poles(nominal, K).real < 0)
        kp = np.linalg.eigvals(K.A)
        n_real_rhp = sum(1 for p in kp if abs(p.imag) < 1e-9 and p.real > 0)
        assert n_real_rhp % 2 == 1


def test_strongly_stabilizable_examples():
    # 1/(s-1): only the zero at infinity, no interval -> stable K = 2 stabilises
    G = ct.ss(ct.tf([1], [1, -1]))
    pip = parity_interlacing(G)
    assert pip.strongly_stabilizable and pip.intervals == ()
    assert np.all(closed_loop_poles(G, ct.ss([], [], [], [[2.0]])).real < 0)
    # (s-3)/((s-1)(s-2)): poles 1, 2 below the zero at 3; none in (3, inf) -> strongly stabilisable
    pip = parity_interlacing(ct.ss(ct.tf([1, -3], [1, -3, 2])))
    assert len(pip.intervals) == 1 and pip.intervals[0][0] == pytest.approx(3.0)
    assert pip.intervals[0][1:] == (math.inf, 0) and pip.strongly_stabilizable
    # (s-1)/((s-2)(s+1)): pole 2 between zeros 1 and inf -> not
    pip = parity_interlacing(ct.ss(ct.tf([1, -1], [1, -1, -2])))
    assert len(pip.intervals) == 1 and pip.intervals[0][0] == pytest.approx(1.0)
    assert pip.intervals[0][1:] == (math.inf, 1) and not pip.strongly_stabilizable
    # complex RHP poles do not count: (s-1)/((s-1-2j)(s-1+2j)(s+3))... zero 1, inf, no real poles
    pip = parity_interlacing(ct.ss(ct.zpk([1.0], [1 + 2j, 1 - 2j, -3.0], 1.0)))
    assert pip.strongly_stabilizable


def test_effort_minimum_matches_the_stated_value_and_an_independent_formula(nominal):
    lim = performance_limits(nominal)
    p = lim.unstable_poles[0].real
    # independent: G_s = G (s - p)/(s + p) as a minimal realisation, evaluated at s = p
    Gs = ct.minreal(nominal * ct.ss(ct.tf([1, -p], [1, p])), tol=1e-6, verbose=False)
    assert Gs.nstates == 3
    assert np.all(np.linalg.eigvals(Gs.A).real < 0)
    g_p = complex(Gs(p))
    assert lim.effort_min == pytest.approx(1 / abs(g_p), rel=1e-6)
    assert 850 < lim.effort_min < 870  # 1/|G_s(p)| = 860.8 V/rad on the nominal plant (Skogestad & Postlethwaite sec. 5.10)


def test_effort_bound_holds_for_stabilizing_controllers(nominal):
    lim = performance_limits(nominal)
    for pf, pl in [([-5, -8, -12], [-20, -25, -30]), ([-7, -7.5, -8], [-9, -10, -11])]:
        K = observer_controller(nominal, pf, pl)
        KS = ct.feedback(K, nominal)
        S = ct.feedback(ct.ss([], [], [], [[1.0]]), nominal * K)
        T = ct.feedback(nominal * K, ct.ss([], [], [], [[1.0]]))
        assert hinf_norm(KS)[0] >= lim.effort_min * (1 - 1e-9)
        assert hinf_norm(S)[0] >= 1.0 - 1e-9
        assert hinf_norm(T)[0] >= 1.0 - 1e-9


def test_sensitivity_bounds_and_integral_action(nominal):
    lim = performance_limits(nominal)
    assert lim.sensitivity_peak_min == 1.0 and lim.complementary_peak_min == 1.0
    assert lim.sensitivity_at_zero_frequency == 1.0
    assert not lim.integral_action_possible
    assert "s = 0" in lim.integral_action_reason
    # Blaschke bounds: zero z = 1, pole p = 2 -> ||S|| >= |z + p|/|z - p| = 3, ||T|| >= 3
    lim2 = performance_limits(ct.ss(ct.tf([1, -1], [1, -1, -2])))
    assert lim2.sensitivity_peak_min == pytest.approx(3.0)
    assert lim2.complementary_peak_min == pytest.approx(3.0)
    assert lim2.integral_action_possible
    # stable minimum-phase biproper plant: no bound
    lim3 = performance_limits(ct.ss(ct.tf([1, 2], [1, 1])))
    assert lim3.sensitivity_peak_min == 0.0 and lim3.effort_min == 0.0


def test_bad_input():
    with pytest.raises(SystemTypeError, match="expected a control.StateSpace"):
        parity_interlacing(np.eye(2))
    with pytest.raises(SystemTypeError, match=r"G: expected a SISO system \(1 input, 1 output\) but found 1 inputs and 2 outputs"):
        performance_limits(ct.ss(np.eye(1) * -1, [[1.0]], [[1.0], [2.0]], [[0.0], [0.0]]))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=st.floats(0.2, 10.0), a=st.floats(0.2, 10.0), z=st.floats(-5.0, 5.0), k=st.floats(0.5, 5.0))
def test_effort_bound_random_unstable_plants(p, a, z, k):
    # G = k (s - z)/((s - p)(s + a)); every stabilising observer controller respects ||KS|| >= 1/|G_s(p)|
    assume(abs(z - p) > 0.5 and abs(z) > 1e-3)  # away from cancellation and the s = 0 tolerance
    G = ct.ss(ct.zpk([z], [p, -a], k))
    lim = performance_limits(G)
    Gs_p = k * (p - z) / ((p + p) * (p + a))
    assert lim.effort_min == pytest.approx(1 / abs(Gs_p), rel=1e-6)
    pip = parity_interlacing(G)
    assert pip.strongly_stabilizable == (not (z >= 0 and z < p))
