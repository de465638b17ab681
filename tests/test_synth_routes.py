"""Cross-checks of the LMI and Riccati H-inf routes on the same generalised plant."""


import control as ct
import numpy as np
import pytest

from derive import load_parameters, linear_plant
from derive.errors import AssumptionError, InfeasibleError, SystemTypeError
from synth.analysis import parity_interlacing, performance_limits
from synth.lmi import hinfsyn_lmi, synthesize_lmi
from synth.riccati import check_assumptions, hinfsyn_riccati, synthesize_riccati
from derive.lti import hinf_norm
from synth.weights import MixedSensitivityWeights, default_weights, generalized_plant


@pytest.fixture(scope="module")
def problem():
    P = load_parameters()
    G = linear_plant(P.case("nominal").parameters, "nominal").ss
    return G, default_weights(P)


@pytest.fixture(scope="module")
def riccati(problem):
    return synthesize_riccati(*problem, plant_name="nominal")


@pytest.fixture(scope="module")
def lmi(problem):
    return synthesize_lmi(*problem, plant_name="nominal")


def _architecture_poles(G, K):
    A, B, C = G.A, G.B, G.C
    Acl = np.block([[A - B @ K.D @ C, B @ K.C], [-K.B @ C, K.A]])  # ARCHITECTURE.md
    return np.linalg.eigvals(Acl)


def test_lmi_and_riccati_optima_agree_within_one_percent(riccati, lmi):
    # LMI gamma and Riccati gamma agree within 1 % relative on the same generalised plant
    assert abs(lmi.gamma_opt - riccati.gamma_opt) <= 0.01 * riccati.gamma_opt
    # the Riccati optimum is verified (a controller achieving it exists), the LMI one is an SDP optimum
    # that cannot be below it by more than the solver accuracy
    assert lmi.gamma_opt >= riccati.gamma_opt * (1 - 1e-3)


@pytest.mark.parametrize("route", ["riccati", "lmi"])
def test_reported_gamma_matches_recomputed_norm(route, request, problem):
    res = request.getfixturevalue(route)
    assert res.closed_loop_stable
    # within 1 % of what the method reports, and never above it
    assert abs(res.gamma_checked - res.gamma) <= 0.01 * res.gamma
    assert res.gamma_checked <= res.gamma * (1 + 1e-6)
    # independent recomputation: python-control LFT + frequency grid lower bound
    G, W = problem
    cl = generalized_plant(G, W).lft(res.controller)
    assert hinf_norm(cl)[0] == pytest.approx(res.gamma_checked, rel=1e-6)
    w = np.logspace(-4, 5, 4000)
    fr = cl.frequency_response(w).complex[:, 0, :]
    assert np.max(np.sqrt(np.sum(np.abs(fr) ** 2, axis=0))) <= res.gamma_checked * (1 + 1e-6)


@pytest.mark.parametrize("route", ["riccati", "lmi"])
def test_stability_from_all_interconnection_eigenvalues(route, request, problem):
    res = request.getfixturevalue(route)
    G, W = problem
    poles = _architecture_poles(G, res.controller)
    assert np.all(poles.real < 0)
    assert np.allclose(np.sort_complex(poles), np.sort_complex(np.array(res.closed_loop_poles)))
    assert len(res.closed_loop_poles) == G.nstates + res.order
    assert res.order == generalized_plant(G, W).nstates  # full order
    # parity interlacing: every stabilising controller of this plant is unstable, odd real RHP poles
    kp = np.linalg.eigvals(res.controller.A)
    assert sum(1 for p in kp if abs(p.imag) < 1e-9 and p.real > 0) % 2 == 1
    assert parity_interlacing(G).every_stabilizing_controller_unstable
    # the effort limit holds: ||KS|| >= 1/|G_s(p)|
    KS = ct.feedback(res.controller, G)
    assert hinf_norm(KS)[0] >= performance_limits(G).effort_min


def test_result_metadata_is_json_ready(riccati):
    from derive.io import dumps_json
    meta = riccati.metadata()
    text = dumps_json(meta)
    assert '"method": "riccati"' in text or '"method":"riccati"' in text
    assert meta["order"] == riccati.order and meta["gamma"] == riccati.gamma


def test_riccati_assumption_a2_named(problem):
    G, W = problem
    bad = MixedSensitivityWeights(W_S=W.W_S, W_KS=ct.ss(ct.tf([1e-3], [1, 1])), W_T=W.W_T)
    with pytest.raises(AssumptionError, match=r"\(A2\) D12 must have full column rank 1"):
        synthesize_riccati(G, bad)


def test_riccati_assumption_a3_zero_at_origin_named(problem):
    # W_KS with a zero at s = 0 together with the plant zero at s = 0: P12 loses rank at s = 0
    G, W = problem
    bad = MixedSensitivityWeights(W_S=W.W_S, W_KS=ct.ss(ct.tf([1e-3, 0], [1, 1])), W_T=W.W_T)
    with pytest.raises(AssumptionError, match=r"\(A3\) P12 .* imaginary axis at s = 0"):
        synthesize_riccati(G, bad)


def test_riccati_assumption_a1_named():
    # an unstable mode that u cannot reach
    A = np.diag([1.0, -1.0])
    B = np.array([[1.0, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0], [1.0, 1.0]])
    D = np.array([[0.0, 1.0], [1.0, 0.0]])
    with pytest.raises(AssumptionError, match=r"\(A1\) \(A, B2\) is not stabilisable: mode\(s\) 1"):
        check_assumptions(ct.ss(A, B, C, D))


def test_riccati_infeasible_fails_fast_with_clear_message(problem):
    G, W = problem
    P = generalized_plant(G, W)
    with pytest.raises(InfeasibleError, match=r"no verified stabilising controller with gamma <= 0\.9"):
        hinfsyn_riccati(P, gamma_max=0.9)


def test_bad_inputs():
    with pytest.raises(SystemTypeError, match="expected a control.StateSpace generalised plant"):
        hinfsyn_lmi(np.eye(3))
    P = ct.ss(-np.eye(1), np.ones((1, 2)), np.ones((2, 1)), np.zeros((2, 2)))
    with pytest.raises(AssumptionError, match="expected 0 < ncon < 2"):
        hinfsyn_lmi(P, nmeas=1, ncon=2)
    with pytest.raises(AssumptionError, match="backoff: expected a factor > 1"):
        hinfsyn_lmi(P, backoff=1.0)


def test_lmi_matches_riccati_on_a_small_textbook_problem():
    # G = 1/(s - 1), W_S = (0.5 s + 1)/(s + 0.01), W_KS = 0.1: both routes, same optimum
    G = ct.ss(ct.tf([1], [1, -1]))
    P = ct.augw(G, ct.ss(ct.tf([0.5, 1], [1, 0.01])), ct.ss([], [], [], [[0.1]]), None)
    r = hinfsyn_riccati(P)
    s = hinfsyn_lmi(P)
    assert s.gamma_opt == pytest.approx(r.gamma_opt, rel=1e-3)
    assert hinf_norm(P.lft(s.K))[0] <= s.gamma * (1 + 1e-6)


@pytest.mark.parametrize("case", ["case1", "case2", "case3", "case4"])
def test_lmi_and_riccati_agree_on_every_load_case(case, problem):
    G0, W = problem
    G = linear_plant(load_parameters().case(case).parameters, case).ss
    r = synthesize_riccati(G, W, plant_name=case)
    s = synthesize_lmi(G, W, plant_name=case)
    assert r.closed_loop_stable and s.closed_loop_stable
    assert abs(s.gamma_opt - r.gamma_opt) <= 0.01 * r.gamma_opt
    assert abs(s.gamma_checked - s.gamma) <= 0.01 * s.gamma
    assert abs(r.gamma_checked - r.gamma) <= 0.01 * r.gamma


def test_verified_riccati_on_a_variant_where_unchecked_gamma_search_fails():
    # without the drift term of W_KS, python-control 0.10.2's hinfsyn returns gamma 1.0178 with an
    # UNSTABLE closed loop (measured, bench/bench_synth.py); the verified bisection must not
    from synth.weights import WeightKnobs
    P = load_parameters()
    G = linear_plant(P.case("nominal").parameters, "nominal").ss
    W = default_weights(P, WeightKnobs(drift_gain=1.0001))
    r = synthesize_riccati(G, W)
    assert r.closed_loop_stable
    assert abs(r.gamma_checked - r.gamma) <= 0.01 * r.gamma
    s = synthesize_lmi(G, W)
    assert abs(s.gamma_opt - r.gamma_opt) <= 0.01 * r.gamma_opt



def test_lmi_inaccurate_solution_is_recorded_not_shown():
    # the small vehicle's reconstruction SDP ends "optimal_inaccurate" (Clarabel): cvxpy's
    # UserWarning about it must not reach the user; the status is in the details, and the
    # controller is judged by the exact re-check (closed-loop poles, H-inf norm)
    import warnings
    from pathlib import Path

    from synth.weights import weighted_objective
    ps = load_parameters(str(Path(__file__).parent / "data" / "small_vehicle.toml"))
    G, W = linear_plant(ps.nominal, "nominal").ss, default_weights(ps)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        res = synthesize_lmi(G, W, plant_name="nominal")
    status = res.detail("solver_status").split(", ")
    assert len(status) == 2 and set(status) <= {"optimal", "optimal_inaccurate"}
    assert res.closed_loop_stable
    assert res.gamma_checked == pytest.approx(hinf_norm(weighted_objective(G, res.controller, W))[0], rel=1e-9)
    assert res.gamma_checked <= res.gamma


def test_lmi_level_is_the_verified_riccati_optimum_and_rounding_cannot_move_it(problem, riccati, lmi):
    # the first SDP's optimum is known only to the interior-point solver's accuracy; the level the
    # controller is rebuilt at is backoff times the Riccati bisection's verified optimum, so a
    # plant perturbed by a relative 1e-14 (what other BLAS kernels do) gives the same level and a
    # checked norm within the schema's 1e-4 for RH-inf designs
    assert lmi.detail("level_source") == "riccati verified optimum"
    assert lmi.gamma == pytest.approx(lmi.detail("backoff") * riccati.gamma_opt, rel=1e-15)
    assert lmi.gamma > lmi.gamma_opt
    G, W = problem
    rng = np.random.default_rng(7)
    Gp = ct.ss(*(np.asarray(M, float) * (1 + 1e-14 * rng.uniform(-1, 1, np.shape(M)))
                 for M in (G.A, G.B, G.C, G.D)))
    other = synthesize_lmi(Gp, W, plant_name="nominal")
    assert other.gamma == pytest.approx(lmi.gamma, rel=1e-12)
    assert other.gamma_checked == pytest.approx(lmi.gamma_checked, rel=1e-4)
    assert other.gamma_checked <= other.gamma


def test_lmi_level_falls_back_to_the_sdp_optimum_where_the_reference_leaves_no_room(problem, lmi):
    # a reference at or below the SDP's own optimum (here: half of it) leaves the reconstruction no
    # room: the controller is built at backoff times the SDP's optimum, as without a reference
    from synth.weights import generalized_plant
    G, W = problem
    sol = hinfsyn_lmi(generalized_plant(G, W), reference=0.5 * lmi.gamma_opt)
    assert sol.level_source == "sdp"
    assert sol.gamma == pytest.approx(sol.backoff * sol.gamma_opt, rel=1e-15)
    assert hinf_norm(generalized_plant(G, W).lft(sol.K))[0] <= sol.gamma * (1 + 1e-6)
