"""Tests of the fixed-structure search (synth/fixed*.py).

Everything a result claims is re-checked here: closed-loop poles of the full
interconnection (derive.lti, itself checked against python-control's feedback),
H-inf norms of synth.weights.weighted_objective (itself checked against
python-control's LFT of the augw generalised plant), the minimal-effort bound
against its closed form.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import warnings

import control as ct
import mpmath as mp
import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from derive import linear_plant, load_parameters
from derive.errors import InputError, SystemTypeError
from synth import fixed
from derive.lti import closed_loop_poles, hinf_norm
from derive.lti.rounding import DESIGN_RTOL, ties
from synth.analysis import controller_poles_report, minimal_effort_bound
from synth.fixed.certify import certify_plant
from synth.fixed.core import (controller_ss, design_plant_set, frequency_data,
                              grid_objective, make_structure, theta_from_ss)
from synth.fixed.seeds import closed_loop_abscissas, stabilising_seeds
from synth.weights import default_weights, weighted_objective
from synth.report import fixed_synth_report
from validate.cli import synth_fixed as synth_fixed_cli

from mismatch import claim, known_mismatch

pytestmark = pytest.mark.slow

warnings.filterwarnings("ignore", category=FutureWarning)


@pytest.fixture(scope="module")
def ps():
    return load_parameters()


@pytest.fixture(scope="module")
def weights(ps):
    return default_weights(ps)


@pytest.fixture(scope="module")
def res2(ps, weights):
    return fixed.fixed_structure_search(ps, order=2, weights=weights, n_seeds=1)


@pytest.fixture(scope="module")
def plants(ps):
    return [(c.name, linear_plant(c.parameters, c.name).ss) for c in ps.cases]


def test_order2_result_is_stable_on_every_case_independently(res2, plants):
    for name, G in plants:
        poles = closed_loop_poles(G, res2.controller)
        assert poles.size == G.nstates + res2.controller.nstates
        assert np.all(poles.real < 0), f"{name}: closed-loop pole {poles[np.argmax(poles.real)]}"
    assert res2.certified


def test_order2_result_is_stable_on_a_denser_load_box_grid(ps, res2):
    nom = ps.nominal
    worst = -math.inf
    for m in np.linspace(0.0, 10.0, 7):
        for h in np.linspace(0.05, 0.16, 9):
            mb = nom.m_b + m
            G = linear_plant(nom.replace(m_b=mb, h_b=h, I_b=mb * h * h), "box").ss
            worst = max(worst, float(np.max(closed_loop_poles(G, res2.controller).real)))
    assert worst < 0
    assert res2.load_box_stable and res2.load_box_worst_abscissa < 0


def test_controller_parity_and_no_integrator(res2):
    K = res2.controller
    assert isinstance(K, ct.StateSpace) and K.nstates == 2
    poles = np.linalg.eigvals(K.A)
    real_rhp = [p for p in poles if abs(p.imag) < 1e-9 and p.real > 0]
    assert len(real_rhp) % 2 == 1                      # parity interlacing (synth.analysis)
    assert np.min(np.abs(poles)) > 1e-6 * np.max(np.abs(poles))   # no integrator
    assert res2.n_real_rhp_poles == len(real_rhp) and not res2.has_integrator


_U = np.finfo(float).eps / 2  # unit roundoff of float64
_RTOL = 1e-9                  # derive.lti.hinf_norm's default: the norm lies in [gamma, (1 + 2 rtol) gamma]


def _weight(W):
    """A weight as synth.weights.weighted_objective takes it: a system, a number (a gain) or None (0)."""
    if W is None:
        return ct.ss([], [], [], [[0.0]])
    return ct.ss([], [], [], [[float(W)]]) if np.isscalar(W) else ct.ss(W)


def _mp_response(sys):
    """s -> D + C (s I - A)^-1 B in the current mpmath precision from sys's float64 matrices; s = None: D."""
    A, B, C = (mp.matrix(np.asarray(m, float).tolist()) if np.size(m) else None for m in (sys.A, sys.B, sys.C))
    d, n = mp.mpf(float(np.asarray(sys.D)[0, 0])), sys.nstates

    def at(s):
        return d if s is None or n == 0 else (C * mp.lu_solve(s * mp.eye(n) - A, B))[0] + d
    return at


def _objective_gain(G, K, weights):
    """w -> |[W_S S; W_KS K S; W_T T](j w)| (w = inf: the limit) in mpmath, composed from the parts' own
    matrices (S = 1/(1 + G K), T = G K S): neither weighted_objective's interconnection nor hinf_norm."""
    parts = [_mp_response(s) for s in (G, K, *(_weight(getattr(weights, a)) for a in ("W_S", "W_KS", "W_T")))]

    def at(w):
        s = None if w == math.inf else mp.mpc(0, w)
        g, k, ws, wks, wt = (p(s) for p in parts)
        S = 1 / (1 + g * k)
        return mp.sqrt(abs(ws * S) ** 2 + abs(wks * k * S) ** 2 + abs(wt * g * k * S) ** 2)
    return at


def _float_gain(G, K, weights, w):
    """The same on a frequency grid in float64 (python-control's responses of the parts), to locate peaks."""
    g, k, ws, wks, wt = (ct.frequency_response(s, w).complex.ravel()
                         for s in (G, K, *(_weight(getattr(weights, a)) for a in ("W_S", "W_KS", "W_T"))))
    S = 1 / (1 + g * k)
    return np.sqrt(np.abs(ws * S) ** 2 + np.abs(wks * k * S) ** 2 + np.abs(wt * g * k * S) ** 2)


def _independent_peak(G, K, weights):
    """(value, w): a lower bound on ||[W_S S; W_KS K S; W_T T]||inf by a dense grid (0, 1e-6..1e7 rad/s, inf),
    every grid peak within 1 % of the largest refined by golden section in 30 digits."""
    w = np.logspace(-6, 7, 26001)
    vals = _float_gain(G, K, weights, w)
    gain = _objective_gain(G, K, weights)
    best = max((gain(0.0), 0.0), (gain(math.inf), math.inf))
    inner = np.flatnonzero((vals[1:-1] >= vals[:-2]) & (vals[1:-1] >= vals[2:])) + 1
    phi = (mp.sqrt(5) - 1) / 2
    for i in inner[vals[inner] >= 0.99 * vals.max()]:
        lo, hi = mp.mpf(w[i - 1]), mp.mpf(w[i + 1])
        for _ in range(60):
            a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
            lo, hi = (a, hi) if gain(a) < gain(b) else (lo, b)
        best = max(best, (gain((lo + hi) / 2), float((lo + hi) / 2)))
    return best


def _formed_rounding(G, K, weights, w):
    """Relative first-order bound on how far the response of weighted_objective's float64 realisation lies
    from the exact composition of its parts at w: every formed entry (A - B D_k C, B C_k, B_k C, the weights'
    products with the loop's outputs) takes at most 4 roundings of a sum of products of the parts' entries,
    |dM| <= gamma_4 W with W the same interconnection formed from |parts| (signs chosen so every sum adds
    magnitudes); the response moves by at most gamma_4 || |Y| W_A |X| + |Y| W_B + W_C |X| + W_D || (Y = C (jw - A)^-1,
    X = (jw - A)^-1 B; Higham 2002, Lemma 3.1 and sec. 3.5)."""
    F = weighted_objective(G, K, weights)
    absolute = lambda s, sign=1.0: ct.ss(*(np.abs(np.asarray(m, float)) * f  # noqa: E731
                                          for m, f in zip((s.A, s.B, s.C, s.D), (1.0, sign, 1.0, sign))))
    Wabs = dataclasses.replace(weights, **{a: absolute(_weight(getattr(weights, a))) for a in ("W_S", "W_KS", "W_T")})
    M = weighted_objective(absolute(G), absolute(K, -1.0), Wabs)   # -B_k, -D_k: the loop's minus signs add
    A, B, C, D = (np.asarray(m, float) for m in (F.A, F.B, F.C, F.D))
    WA, WB, WC, WD = (np.abs(np.asarray(m, float)) for m in (M.A, M.B, M.C, M.D))
    assert all(np.all(np.abs(x) <= y * (1 + 8 * _U)) for x, y in ((A, WA), (B, WB), (C, WC), (D, WD)))
    g4 = 4 * _U / (1 - 4 * _U)
    if w == math.inf:
        return g4 * np.linalg.norm(WD) / np.linalg.norm(D)
    Mw = 1j * w * np.eye(A.shape[0]) - A
    X, Y = np.linalg.solve(Mw, B), np.linalg.solve(Mw.T, C.T).T
    H = C @ X + D
    bound = np.abs(Y) @ WA @ np.abs(X) + np.abs(Y) @ WB + WC @ np.abs(X) + WD
    return g4 * np.linalg.norm(bound) / np.linalg.norm(H)


def test_worst_case_gamma_recomputed_exactly(res2, plants, weights):
    # The expected values come from another path: the weighted closed loop composed from the parts' own
    # matrices (S = 1/(1 + G K) in 30 digits, not weighted_objective's interconnection), its peak found by a
    # dense grid and golden-section refinement (not hinf_norm).  What each reported gamma_i (certify_plant:
    # hinf_norm of weighted_objective) promises, with eta_form (_formed_rounding) the rounding of forming the
    # interconnection and eta_eval (tests.test_lti._lu_rounding, over the given and the balanced realisation
    # as hinf_norm evaluates) that of evaluating it:
    # * attained: gamma_i <= f(omega_i) (1 + eta_eval)(1 + eta_form) at the reported frequency;
    # * no higher peak: the norm is at most (1 + 2 rtol) gamma_i, so every value the independent search
    #   finds satisfies f(w) <= (1 + 2 rtol) gamma_i (1 + eta_form(w)).
    # Most plants peak at w = inf (||D|| = 2.16710); case4's peak near 3.4 rad/s is 6e-5 above it.
    from test_lti import _lu_rounding
    import scipy.linalg as sla
    certs = {c.name: c for c in res2.detail("certificates") if c.role == "objective"}
    assert set(certs) == {name for name, _ in plants}
    independent = {}
    with mp.workdps(30):
        for name, G in plants:
            g_i, w_i = res2.gamma_of(name), certs[name].gamma_frequency
            assert g_i == certs[name].gamma
            gain = _objective_gain(G, res2.controller, weights)
            F = weighted_objective(G, res2.controller, weights)
            A, B, C, D = (np.asarray(m, float) for m in (F.A, F.B, F.C, F.D))
            if math.isinf(w_i):
                eta_eval = 2 * _U                                   # ||D||_2 of the feedthrough column
            else:
                _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
                eta_eval = max(_lu_rounding(A, B, C, D, w_i),
                               _lu_rounding((A * sc[None, :]) / sc[:, None], B / sc[:, None], C * sc[None, :], D, w_i))
            eta_w = _formed_rounding(G, res2.controller, weights, w_i)
            assert g_i <= float(gain(w_i)) * (1 + eta_eval) * (1 + eta_w), (name, "gamma not attained")
            peak, w_peak = _independent_peak(G, res2.controller, weights)
            eta_p = _formed_rounding(G, res2.controller, weights, w_peak)
            assert float(peak) <= (1 + 2 * _RTOL) * g_i * (1 + eta_p), (name, "a higher peak", w_peak)
            independent[name] = (float(peak), eta_p)
    # the worst case is the largest gamma_i, and no plant's independent peak exceeds its bracket
    assert res2.worst_case_gamma == max(c.gamma for c in certs.values())
    # the plant named is the first, in file order, whose gamma ties with the worst case within
    # DESIGN_RTOL (nominal's 2.16710 and case4's 2.16723 tie: which is larger is the design's last digits)
    first = next(n for n, _ in plants if ties(certs[n].gamma, res2.worst_case_gamma, DESIGN_RTOL))
    assert res2.worst_case_plant == first
    for name, (peak, eta_p) in independent.items():
        assert peak <= (1 + 2 * _RTOL) * res2.worst_case_gamma * (1 + eta_p), name


def test_worst_case_is_not_below_the_per_plant_optima(ps, weights, res2):
    # No single controller can beat any plant's own full-order optimum.
    optima = fixed.plant_optima(ps, weights)
    for o in optima:
        assert o.gamma_checked == pytest.approx(o.gamma, rel=1e-3)
        assert res2.gamma_of(o.name) >= o.gamma_lower * (1 - 1e-6)


def test_grid_value_is_a_lower_bound_and_close(res2):
    assert res2.grid_gamma <= res2.worst_case_gamma * (1 + 1e-5)   # eigen-decomposition vs LU rounding
    assert res2.grid_gamma >= 0.95 * res2.worst_case_gamma


def test_ks_norm_respects_minimal_effort_bound(res2, plants):
    from synth.analysis import performance_limits
    G = plants[0][1]
    lim = performance_limits(G)
    bound = 1.0 / abs(lim.stable_version_at_poles[0])
    assert res2.minimal_effort_bound == pytest.approx(bound, rel=1e-6)
    for name, Gi in plants:      # theorem: every stabilising controller needs at least this
        c = certify_plant(name, Gi, res2.controller, default_weights(load_parameters()), with_margins=False)
        assert c.ks_norm >= minimal_effort_bound(Gi) * (1 - 1e-6)


def test_gain_margin_interval_brackets_stability(res2, plants):
    K = res2.controller
    for (name, (lo, hi), _pm), (_, G) in zip(res2.margins, plants):
        assert lo < 1 < hi
        inside = [lo * 1.02, 1.0] + ([hi / 1.02] if np.isfinite(hi) else [10.0])
        for k in inside:
            Kk = ct.ss(K.A, K.B, k * K.C, k * K.D)
            assert np.max(closed_loop_poles(G, Kk).real) < 0, (name, k)
        Kk = ct.ss(K.A, K.B, lo / 1.02 * K.C, lo / 1.02 * K.D)
        assert np.max(closed_loop_poles(G, Kk).real) >= 0, (name, "below lower margin")


def test_convex_history_never_increases(ps, weights):
    res = fixed.fixed_structure_search(ps, order=2, weights=weights, approach="convex", n_seeds=1,
                                       rounds=1, max_iter=8, reduced_seeds=False)
    h = np.array(res.objective_history)
    assert h.size >= 2 and np.all(np.diff(h) <= 1e-9 * h[:-1])
    assert h[-1] < h[0]
    assert res.certified


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=5, max_size=5), st.floats(0.5, 20.0))
def test_state_space_round_trip_of_parameters(theta, w0):
    s = make_structure("tf", 2)
    th = np.array(theta)
    K = controller_ss(th, s, w0)
    back = theta_from_ss(K, s, w0)
    assert np.allclose(back, th, atol=1e-6 * (1 + np.max(np.abs(th))))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=5, max_size=5))
def test_closed_loop_poles_match_control_feedback(theta):
    G = linear_plant(load_parameters().nominal, "nominal").ss
    K = controller_ss(np.array(theta), make_structure("tf", 2), 6.9)
    mine = np.sort_complex(closed_loop_poles(G, K))
    ref = np.sort_complex(ct.feedback(ct.series(K, G), 1).poles())   # python-control's own interconnection
    assert np.allclose(mine, ref, rtol=1e-6, atol=1e-6 * (1 + np.max(np.abs(ref))))


def test_grid_objective_never_exceeds_exact_norm(ps, weights, res2):
    plants = design_plant_set(ps, load_box="none")
    s = make_structure("tf", 2)
    th = np.array(res2.detail("theta"))
    fd = frequency_data(plants, weights, np.logspace(-3, 5, 300), res2.detail("w0"))
    f = grid_objective(th, s, fd)
    for i, p in enumerate(plants.plants):
        exact = hinf_norm(weighted_objective(p.ss, res2.controller, weights))[0]
        # derive.lti.hinf_norm: within [gamma, (1 + 2e-9) gamma]; the grid objective evaluates the
        # responses by their eigen-decompositions, a different rounding
        assert np.max(f[i]) <= exact * (1 + 1e-5)


def test_seeds_stabilise_every_design_plant(ps):
    plants = design_plant_set(ps, load_box="stability", n_box=3)
    s = make_structure("tf", 2)
    seeds = stabilising_seeds(s, 6.87, plants, seed=3, count=2)
    for th in seeds:
        assert np.all(closed_loop_abscissas(th, s, 6.87, plants) < 0)
        _, n_rhp, n_int = controller_poles_report(controller_ss(th, s, 6.87))
        assert n_rhp % 2 == 1 and n_int == 0


def test_search_is_deterministic(ps, weights):
    a, b = (fixed.fixed_structure_search(ps, order=3, weights=weights, approach="local", n_seeds=1)
            for _ in range(2))
    assert a.worst_case_gamma == b.worst_case_gamma
    assert np.array_equal(a.controller.A, b.controller.A) and np.array_equal(a.controller.D, b.controller.D)


def test_json_schema(res2):
    from derive.io import dumps_json
    data = json.loads(dumps_json(fixed_synth_report(res2)))
    for key in ("method", "gamma", "gamma_checked", "order", "closed_loop_stable", "controller",
                "worst_case_gamma", "worst_case_plant"):
        assert key in data
    assert data["method"] == "fixed" and data["order"] == 2
    assert data["worst_case_plant"] in data["plant_gammas"]
    assert {"A", "B", "C", "D", "num", "den"} <= set(data["controller"])


@pytest.mark.parametrize("kw, match", [
    ({"order": 4}, "expected 1, 2 or 3"),
    ({"order": 3, "structure": "pd"}, "has order 2"),
    ({"structure": "pid"}, "expected one of"),
    ({"approach": "magic"}, "approach: expected one of"),
    ({"load_box": "all"}, "load_box: expected"),
])
def test_bad_input_is_rejected(ps, weights, kw, match):
    with pytest.raises(InputError, match=match):
        fixed.fixed_structure_search(ps, weights=weights, **kw)


def test_bad_weights_and_parameter_set(ps):
    class W:
        W_S = 0.5
        W_KS = 1e-3
    with pytest.raises(SystemTypeError, match="has no W_T"):
        fixed.fixed_structure_search(ps, weights=W())
    with pytest.raises(SystemTypeError, match="ParameterSet"):
        fixed.fixed_structure_search(object())


def test_cli_handler_rejects_bad_order():
    p = argparse.ArgumentParser()
    synth_fixed_cli.add_fixed_arguments(p)
    args = p.parse_args(["--order", "5"])
    args.json = True
    with pytest.raises(InputError, match="order"):
        synth_fixed_cli.synth_fixed(args)


@pytest.mark.parametrize("structure, order", [("tf", 1), ("pd", 2), ("tf", 3)])
def test_other_structures_are_certified_independently(ps, weights, plants, structure, order):
    res = fixed.fixed_structure_search(ps, order=order, structure=structure, weights=weights,
                                       approach="local", n_seeds=1)
    K = res.controller
    assert K.nstates == order
    if structure == "pd":
        assert np.allclose(K.D, 0.0)                    # strictly proper PD-like form
    poles = np.linalg.eigvals(K.A)
    assert sum(1 for p in poles if abs(p.imag) < 1e-9 and p.real > 0) % 2 == 1
    assert np.min(np.abs(poles)) > 0
    gammas = {}
    for name, G in plants:
        assert np.all(closed_loop_poles(G, K).real < 0), name
        gammas[name] = hinf_norm(weighted_objective(G, K, weights))[0]
    assert res.worst_case_gamma == pytest.approx(max(gammas.values()), rel=0.01)
    assert res.certified


def test_cli_handler_prints_only_json(capsys):
    p = argparse.ArgumentParser()
    synth_fixed_cli.add_fixed_arguments(p)
    args = p.parse_args(["--order", "3", "--approach", "local"])
    args.json = True
    assert synth_fixed_cli.synth_fixed(args) == 0
    out = capsys.readouterr().out
    data = json.loads(out)
    assert data["method"] == "fixed" and data["order"] == 3
    assert data["worst_case_gamma"] == pytest.approx(max(data["plant_gammas"][n] for n in
                                                         ("nominal", "case1", "case2", "case3", "case4")))


#: The order-2 design targets of the fixed-structure search (docs/howto/paper.md):
#: worst-case gamma within 5 % of the largest per-case full-order optimum, and nominal
#: ||KS||inf within twice the minimal-effort bound 1/|G_s(p)| (Skogestad & Postlethwaite, sec. 5.10).
GAMMA_TARGET_RATIO = 1.05
EFFORT_TARGET_RATIO = 2.0


@known_mismatch("order-2 gamma target not met with the default weights: the binding term is "
                "|W_KS(inf) K(inf)| at high frequency")
def test_order2_target_worst_case_gamma_within_5_percent_of_per_plant_optima(ps, weights, res2):
    best = max(o.gamma for o in fixed.plant_optima(ps, weights))
    assert res2.worst_case_plant == "nominal"      # its ||D|| 2.16710 ties with case4's 2.16723 (tie rule)
    assert res2.worst_case_gamma == pytest.approx(2.167, rel=2e-3)
    assert best == pytest.approx(1.153, rel=2e-3)
    assert abs(weights.W_KS.frequency_response([1e9]).complex.ravel()[0]) == pytest.approx(1.333e-3, rel=1e-3)
    assert abs(float(np.asarray(res2.controller.D)[0, 0])) == pytest.approx(1581, rel=2e-3)   # V/rad
    claim(res2.worst_case_gamma <= GAMMA_TARGET_RATIO * best, "order-2 gamma target met")


@known_mismatch("order-2 effort target not met with the default weights: most of ||KS||inf is the "
                "feedthrough |K(inf)| (the default W_KS allows 7500 V/rad at mid frequency)")
def test_order2_target_effort_within_twice_the_minimal_bound(res2):
    assert res2.ks_norm_nominal == pytest.approx(2761, rel=2e-3)          # V/rad
    assert res2.minimal_effort_bound == pytest.approx(860.8, rel=1e-3)    # 1/|G_s(p)|, V/rad
    assert abs(float(np.asarray(res2.controller.D)[0, 0])) == pytest.approx(1581, rel=2e-3)   # |K(inf)|, V/rad
    claim(res2.ks_norm_nominal <= EFFORT_TARGET_RATIO * res2.minimal_effort_bound, "order-2 effort target met")


@settings(max_examples=30, deadline=None)
@given(st.floats(0.1, 20.0), st.floats(0.1, 20.0), st.floats(0.05, 30.0), st.floats(-10.0, 10.0),
       st.floats(0.01, 100.0))
def test_minimal_effort_bound_matches_the_closed_form_on_random_plants(p, a, b, z, k):
    assume(abs(z + p) > 0.1 and abs(p - a) > 1e-3)     # the zero -z must not cancel the pole p
    G = ct.ss(ct.tf([k, k * z], np.polymul([1.0, -p], np.polymul([1.0, a], [1.0, b]))))
    mine = minimal_effort_bound(G)
    # G = k (s + z)/((s - p)(s + a)(s + b)): G_s(p) = k (p + z)/(2 p (p + a)(p + b)) (Skogestad &
    # Postlethwaite 2005, sec. 5.10)
    ref = 2 * p * abs(p + a) * abs(p + b) / (abs(k) * abs(p + z))
    assert mine == pytest.approx(ref, rel=1e-6)
