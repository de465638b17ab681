"""Many load cases: representative design cases, certification on every case, the cheaper recovery search."""

import numpy as np
import pytest

from derive.controllers import paper_controller
from derive.linearize import linear_plant
from derive.lti import classify_poles, closed_loop_system, hinf_norm
from derive.params import load_parameters, parameters_from_dict
from synth.cases import DESIGN_CASES, fixed_search_all_cases, representative_cases
from synth.weights import default_weights, weighted_objective
from validate.recoverable import DEG, linear_gate, recoverable_tilt, recovered, tail_rows
from validate.simulator import ClosedLoopSimulator

NOMINAL = {"I_b": 0.1105, "h_b": 0.105, "I_f": 0.03289, "h_f": 0.205, "m_b": 10.024, "m_f": 3.976,
           "T_e": 0.045, "T_m": 0.045, "R": 0.52, "k": 1.0, "g": 9.81, "U_max": 15.0}  # paper Table 1


def _sweep(n, seed=0):
    """The paper's nominal vehicle and ``n`` load cases drawn from its load box (0-10 kg, h_b 0.05-0.16 m)."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        load, h = float(rng.uniform(0.0, 10.0)), float(rng.uniform(0.05, 0.16))
        m = NOMINAL["m_b"] + load
        cases.append({"name": f"gen{i:03d}", "description": "generated", "m_b": m, "h_b": h, "I_b": m * h * h})
    return parameters_from_dict({"parameters": dict(NOMINAL), "load_case": cases})


def test_representative_cases_are_all_cases_of_a_small_file():
    ps = load_parameters()
    assert representative_cases(ps) == tuple(c.name for c in ps.cases)


def test_representative_cases_of_a_sweep_hold_its_extremes():
    ps = _sweep(40)
    names = representative_cases(ps)
    assert len(names) == DESIGN_CASES and names[0] == "nominal" and len(set(names)) == DESIGN_CASES
    by = {c.name: c.parameters for c in ps.cases}
    for key in ("m_b", "h_b"):
        values = [getattr(p, key) for p in by.values()]
        chosen = [getattr(by[n], key) for n in names]
        # farthest-point order reaches both ends of every parameter that spans the sweep
        assert max(chosen) >= np.quantile(values, 0.9) and min(chosen) <= np.quantile(values, 0.1)


@pytest.mark.slow
def test_search_on_a_subset_is_certified_on_every_case():
    ps = _sweep(14)
    w = default_weights(ps)
    res = fixed_search_all_cases(ps, order=2, weights=w, seed=0)
    design = res.detail("design_cases")
    assert len(design) < len(ps.cases)
    gammas = dict(res.plant_gammas)
    worst = 0.0
    for c in ps.cases:
        G = linear_plant(c.parameters, c.name).ss
        # every case: all poles of the full interconnection, and gamma recomputed here
        assert classify_poles(closed_loop_system(G, res.controller).A).stable
        g = hinf_norm(weighted_objective(G, res.controller, w))[0]
        assert gammas[c.name] == pytest.approx(g, rel=1e-6)
        worst = max(worst, g)
    assert res.certified and res.worst_case_gamma == pytest.approx(worst, rel=1e-6)
    if not res.detail("missed_cases"):
        # the active set closed: no case outside the design set is worse than the design's worst case
        assert max(gammas[n] for n in design) == pytest.approx(res.worst_case_gamma, rel=1e-3)


def test_tail_in_one_product_agrees_with_the_step_by_step_tail():
    ps = load_parameters()
    K = paper_controller("R15").ss
    p = ps.cases[2].parameters
    g = linear_gate(K, p)
    sim = ClosedLoopSimulator(K)
    phi = g.tail_step(sim.Ts)
    x0 = np.zeros((12, 3))
    x0[:, 0] = np.linspace(0.5, 4.0, 12) * DEG
    res = sim.simulate(x0, 30.0, params=p, record_every=5)
    loop = recovered(res, phi, g.C, g.D, p.U_max, p.T_e, g.nk, 5.0)
    fast = recovered(res, phi, g.C, g.D, p.U_max, p.T_e, g.nk, 5.0, rows=tail_rows(phi, g.C, g.D, g.nk))
    assert loop.any() and not loop.all()
    np.testing.assert_array_equal(loop, fast)


def test_recovery_search_finds_the_multisection_bracket_with_fewer_simulations():
    ps = load_parameters()
    K = paper_controller("R15").ss
    p = ps.cases[1].parameters
    sim = ClosedLoopSimulator(K)
    r = recoverable_tilt(K, p, simulator=sim)
    # the full multisection (every tilt of every round simulated), redone here
    g = linear_gate(K, p)
    phi = g.tail_step(sim.Ts)

    def ok(tilts):
        x0 = np.zeros((len(tilts), 3))
        x0[:, 0] = np.asarray(tilts) * DEG
        return recovered(sim.simulate(x0, 30.0, params=p, record_every=5), phi, g.C, g.D, p.U_max, p.T_e,
                         g.nk, 5.0)

    lo, hi = 0.0, 20.0
    while hi - lo > 0.01:
        grid = np.linspace(lo, hi, 18)[1:-1]
        fails = np.flatnonzero(~ok(grid))
        k = int(fails[0]) if fails.size else len(grid)
        lo, hi = (float(grid[-1]), hi) if k == len(grid) else (float(grid[k - 1]) if k else lo, float(grid[k]))
    assert (r.tilt_deg, r.first_failure_deg) == (lo, hi)
    assert r.simulations <= 1 + 16 + 2 * 5   # the first round in full, then bisection over 16 tilts
