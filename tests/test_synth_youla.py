"""Youla route: coprime factors, Nevanlinna-Pick, the paper's sensitivity design, and R(s) of eqs. (41)-(42)."""

import math

import control as ct
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from derive import load_parameters, linear_plant
from derive.errors import AssumptionError, InfeasibleError, InputError
from synth.coprime import coprime_factors, youla_controller
from synth.nevanlinna_pick import interpolant, optimal_level, pick_matrix, schur_recursion
from derive.lti import closed_loop_poles, hinf_norm
from synth.weights import default_weights
from synth.youla import synthesize_youla

from mismatch import claim, known_mismatch

FAST = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def plant():
    P = load_parameters()
    return linear_plant(P.case("nominal").parameters, "nominal").ss, default_weights(P)


# ------------------------------------------------------------------ coprime factorisation

def _random_plant(draw_poles, draw_zeros, k):
    return ct.ss(ct.zpk(draw_zeros, draw_poles, k))


@FAST
@given(poles=st.lists(st.floats(-8, 8).filter(lambda x: abs(x) > 0.05), min_size=1, max_size=4, unique=True),
       zeros=st.lists(st.floats(-6, 6), max_size=3), k=st.floats(0.2, 5.0),
       q=st.floats(-3, 3, allow_subnormal=False))
def test_coprime_factors_bezout_and_stability(poles, zeros, k, q):
    assume(len(zeros) < len(poles))
    assume(min(abs(a - b) for a in poles for b in poles + [1e9] if a != b) > 0.2 if len(poles) > 1 else True)
    assume(all(abs(z - p) > 0.3 for z in zeros for p in poles))
    G = ct.minreal(_random_plant(poles, zeros, k), verbose=False)
    assume(G.nstates == len(poles))
    cf = coprime_factors(G)
    for f in (cf.N, cf.M, cf.X, cf.Y):
        assert np.all(np.linalg.eigvals(f.A).real < 0)  # factors in RH-inf
    for w in (0.0, 0.07, 1.0, 13.0, 400.0):
        s = 1j * w
        n, m, x, y, g = (complex(f(s)) for f in (cf.N, cf.M, cf.X, cf.Y, G))
        assert abs(n * x + m * y - 1) < 1e-8 * max(1.0, abs(n * x), abs(m * y))  # Bezout, eq. (23)
        if abs(m) > 1e-9:
            assert abs(n / m - g) <= 1e-7 * max(1.0, abs(g))
    # Youla: any stable Q gives a stabilising controller and S = M (Y - N Q)  (eq. (31))
    Q = ct.ss([[-2.0]], [[1.0]], [[1.0 - 2.0 * q]], [[q]])  # (q s + 1)/(s + 2)
    K = youla_controller(cf, Q)
    assert np.all(closed_loop_poles(G, K).real < 0)
    s = 0.5j
    sk, g, m, n, y, qq = (complex(f(s)) for f in (K, G, cf.M, cf.N, cf.Y, Q))
    # rounding scale: the size of the terms that cancel (|M Y| reaches 1e4 for plants with several
    # unstable poles around an RHP zero) times the condition number |GK|/|1 + GK| of evaluating S
    scale = (abs(m * y) + abs(m * n * qq) + 1.0) * (1.0 + abs(g * sk) / abs(1 + g * sk))
    assert abs(1 / (1 + g * sk) - m * (y - n * qq)) < 1e-9 * scale


def test_coprime_rejects_nonminimal_plant():
    G = ct.ss(np.diag([-1.0, 2.0]), [[1.0], [0.0]], [[1.0, 1.0]], [[0.0]])
    with pytest.raises(AssumptionError, match="expected a minimal"):
        coprime_factors(G)


# ------------------------------------------------------------------ Nevanlinna-Pick

@FAST
@given(data=st.lists(st.tuples(st.floats(0.1, 10), st.floats(-5, 5), st.floats(-0.95, 0.95),
                               st.floats(-0.95, 0.95)), min_size=1, max_size=5),
       margin=st.floats(1.001, 1.5))
def test_nevanlinna_pick_interpolates_at_level(data, margin):
    pts = np.array([complex(a, b) for a, b, _, _ in data])
    vals = np.array([complex(c, d) for _, _, c, d in data])
    d = np.abs(pts[:, None] - pts[None, :]) + np.eye(len(pts)) * 10
    assume(np.min(d) > 0.3)
    g = optimal_level(pts, vals)
    assume(g > 1e-3)
    # level = Pick-matrix optimum: P(g) is PSD and singular
    ev = np.linalg.eigvalsh(pick_matrix(pts, vals, g))
    assert ev.min() >= -1e-7 * max(1.0, ev.max())
    assert abs(ev.min()) <= 1e-6 * max(1.0, ev.max())
    assert np.linalg.eigvalsh(pick_matrix(pts, vals, 0.99 * g)).min() < 0
    sol = interpolant(pts, vals, margin * g)
    for p, v in zip(pts, vals):
        assert abs(sol.evaluate(p) - v) <= 1e-7 * max(1.0, abs(v))
    # bounded by the level on the imaginary axis
    w = np.concatenate([[0.0], np.logspace(-3, 3, 300)])
    assert max(abs(sol.evaluate(1j * x)) for x in w) <= margin * g * (1 + 1e-9)
    # below the Pick optimum the Schur recursion must fail
    with pytest.raises(InfeasibleError, match="no interpolant"):
        schur_recursion(pts, vals, 0.98 * g)


@FAST
@given(data=st.lists(st.tuples(st.floats(0.1, 10), st.floats(-0.9, 0.9)), min_size=1, max_size=4),
       b0=st.floats(-0.9, 0.9), binf=st.floats(-0.9, 0.9), margin=st.floats(1.01, 1.3))
def test_nevanlinna_pick_real_state_space_with_boundary(data, b0, binf, margin):
    pts = np.array([a for a, _ in data])
    vals = np.array([v for _, v in data])
    assume(len(pts) == 1 or np.min(np.abs(pts[:, None] - pts[None, :]) + 10 * np.eye(len(pts))) > 0.3)
    level = margin * max(optimal_level(pts, vals), abs(b0), abs(binf), 1e-3)
    sol = interpolant(pts, vals, level, boundary={0: b0, math.inf: binf}, corner=1.3)
    F = sol.F
    assert F is not None and np.all(np.linalg.eigvals(F.A).real < 0)
    for p, v in zip(pts, vals):
        assert complex(F(p)) == pytest.approx(v, abs=1e-7)
    assert complex(F(0.0)) == pytest.approx(b0, abs=1e-7)
    assert float(F.D[0, 0]) == pytest.approx(binf, abs=1e-9)
    assert hinf_norm(F)[0] <= level * (1 + 1e-7)


def test_nevanlinna_pick_bad_input():
    with pytest.raises(InputError, match="expected points with Re s > 0"):
        optimal_level([-1.0, 2.0], [0.1, 0.2])
    with pytest.raises(InputError, match="expected as many values as points but found"):
        pick_matrix([1.0, 2.0], [0.1])
    with pytest.raises(InfeasibleError, match="boundary value"):
        interpolant([1.0], [0.0], 0.5, boundary={0: 0.7})


# ------------------------------------------------------------------ the paper's design

@pytest.fixture(scope="module")
def youla_plain(plant):
    G, W = plant
    return synthesize_youla(G, W)


def test_youla_plain_sensitivity_design(plant, youla_plain):
    G, W = plant
    res = youla_plain
    assert res.closed_loop_stable
    assert np.all(closed_loop_poles(G, res.controller).real < 0)
    # the design's sensitivity level equals the closed loop's, within the roll-off tolerance
    S = ct.feedback(ct.ss([], [], [], [[1.0]]), G * res.controller)
    assert hinf_norm(S)[0] == pytest.approx(res.gamma_checked, rel=1e-9)
    assert abs(res.gamma_checked - res.gamma) <= 0.01 * res.gamma
    # performance limit: ||S|| >= 1 (S(0) = 1 from the zero at s = 0), so the design is within 1 % of optimal
    assert 1.0 <= res.gamma_checked <= 1.01
    assert res.gamma_opt == pytest.approx(1.0)
    # parity interlacing: one real unstable controller pole
    kp = np.linalg.eigvals(res.controller.A)
    assert sum(1 for p in kp if abs(p.imag) < 1e-9 and p.real > 0) == 1
    # effort is the price (the paper's problem has no effort term): far above the minimum 860 V/rad
    assert hinf_norm(ct.feedback(res.controller, G))[0] > 1e4
    assert res.detail("mixed_gamma") > 10


def test_youla_order_compared_with_paper_R15(plant, youla_plain):
    # paper eqs. (41)-(42): 15th order.  The Youla/Nevanlinna-Pick design of the same problem
    # (min ||S||inf, one RHP pole, boundary zeros at 0 and inf) needs order 2 here.
    from synth.youla import compare_with_paper
    G, W = plant
    cmp = compare_with_paper(G, youla_plain, "R15")
    assert cmp.paper_order == 15 and cmp.design_order == 2
    # eq. (42): B(s) has no s^1 and s^0 terms -> a double pole at 0; one real unstable pole (parity: odd)
    assert cmp.paper_integrators == 2 and cmp.paper_real_rhp_poles == 1
    assert cmp.design_closed_loop_abscissa < -0.1
    assert cmp.design_sensitivity_peak < cmp.paper_sensitivity_peak


@known_mismatch("paper section 3.1/eq. (30): R(s) of eqs. (41)-(42) is presented as the minimum-sensitivity "
                "controller, but its loop's sensitivity peak is well above the Youla/Nevanlinna-Pick design's")
def test_paper_R15_attains_minimal_sensitivity(plant, youla_plain):
    from synth.youla import compare_with_paper
    G, W = plant
    cmp = compare_with_paper(G, youla_plain, "R15")
    assert cmp.paper_sensitivity_peak == pytest.approx(1.161, abs=5e-4)   # max|S(jw)|, 1e-4..1e4 rad/s
    assert cmp.design_sensitivity_peak == pytest.approx(1.004, abs=5e-4)  # ||S||inf >= 1 is the bound
    claim(cmp.paper_sensitivity_peak <= 1.01, "R15 attains the minimal sensitivity")


@known_mismatch("paper eqs. (41)-(42): R(s) has a double pole at s = 0 (B(s) has no s^1, s^0 terms); with "
                "the plant zero at s = 0 the loop keeps a closed-loop pole at s = 0 (to rounding): not "
                "asymptotically stable")
def test_paper_R15_closed_loop_is_asymptotically_stable(plant, youla_plain):
    from derive.controllers import paper_controller
    G, W = plant
    poles = closed_loop_poles(G, paper_controller("R15").ss)
    assert abs(np.max(poles.real)) < 1e-13                                  # measured -2.8e-15
    assert youla_plain.spectral_abscissa == pytest.approx(-0.118, abs=5e-4)  # the Youla design's
    claim(np.max(poles.real) < -1e-6, "R15's closed loop is asymptotically stable")


def test_youla_weighted_sensitivity(plant):
    G, W = plant
    res = synthesize_youla(G, W, sensitivity_weight="W_S")
    assert res.closed_loop_stable
    # |W_S(0)| = |W_S(inf)| = 1/M_s = 0.5 bound the weighted level (S(0) = S(inf) = 1)
    assert res.gamma_opt == pytest.approx(0.5)
    assert abs(res.gamma_checked - res.gamma) <= 0.01 * res.gamma


def test_youla_rejects_unsupported_weight(plant):
    G, W = plant
    with pytest.raises(AssumptionError, match="biproper"):
        synthesize_youla(G, W, sensitivity_weight=ct.ss(ct.tf([1.0], [1.0, 1.0])))
    with pytest.raises(AssumptionError, match="minimum phase"):
        synthesize_youla(G, W, sensitivity_weight=ct.ss(ct.tf([1.0, -1.0], [1.0, 2.0])))


@FAST
@given(p=st.floats(-8.0, 8.0).filter(lambda x: abs(x) > 0.3), a=st.floats(0.3, 8.0), z=st.floats(-4.0, 4.0),
       k=st.floats(0.3, 3.0))
def test_youla_random_plants(p, a, z, k):
    # G = k (s - z)/((s - p)(s + a)), relative degree 1, stable (p < 0) or unstable (p > 0);
    # includes RHP zeros (interior Nevanlinna-Pick point with value W(z) = 1)
    assume(abs(z - p) > 0.5 and abs(z) > 0.05 and abs(z + a) > 0.2 and abs(p + a) > 0.2)
    G = ct.ss(ct.zpk([z], [p, -a], k))
    res = synthesize_youla(G)
    assert res.closed_loop_stable
    # ||S|| >= 1 (zero at infinity); RHP zero z with unstable pole p: ||S|| >= |z + p|/|z - p| (Blaschke)
    bound = abs(z + p) / abs(z - p) if (z > 0 and p > 0) else 1.0
    assert res.gamma_opt == pytest.approx(bound, rel=1e-6)
    assert res.gamma_checked >= bound * (1 - 1e-9)
    assert abs(res.gamma_checked - res.gamma) <= 0.01 * res.gamma
