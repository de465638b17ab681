"""Decisions on computed numbers (derive.lti.rounding), the peak-frequency tie rule and the
cross-machine comparison of results.json (validate.report.tolerances)."""

import math

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from derive.lti import hinf_norm
from derive.lti.norms import peak_frequency
from derive.lti.rounding import (EPS, FAILS, HOLDS, UNDECIDED, decide_at_most, first_tied_max, product_eig_bound,
                                 rounding_text, sign_beyond, ties)
from validate.report.tolerances import TOLERANCES, compare_results, mask_numbers, tolerance_for


def test_product_eig_bound_is_n_eps_norms_not_the_spectrum():
    # P Q = I for P = diag(1e8, 1e-8), Q = P^-1: max |lambda| = 1 but ||P|| ||Q|| = 1e16
    P = np.diag([1e8, 1e-8])
    assert product_eig_bound(P, np.linalg.inv(P)) == pytest.approx(2 * EPS * 1e16)
    assert product_eig_bound(np.zeros((0, 0)), np.zeros((0, 0))) == 0.0


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 8))
def test_eigenvalues_of_a_perturbed_product_stay_within_the_bound(seed, n):
    # a rank-deficient P Q (one exact zero eigenvalue): the computed one, after relative
    # perturbations of P and Q of a few ulps, stays within n eps ||P|| ||Q|| (times the
    # eigenvalue's condition number, kept O(1) here by an orthogonal similarity)
    rng = np.random.default_rng(seed)
    U = np.linalg.qr(rng.normal(size=(n, n)))[0]
    d = np.concatenate([[0.0], rng.uniform(0.5, 2.0, n - 1)])
    P = U @ np.diag(d) @ U.T
    Q = U @ np.diag(rng.uniform(0.5, 2.0, n)) @ U.T
    Pp = P * (1 + 4 * EPS * rng.uniform(-1, 1, P.shape))
    lam = np.linalg.eigvals(0.5 * (Pp + Pp.T) @ Q)
    assert np.min(np.abs(lam)) <= 10 * product_eig_bound(P, Q)


def test_three_outcomes():
    assert sign_beyond(3e-15, 1e-14) == 0 and sign_beyond(-3e-15, 1e-14) == 0
    assert sign_beyond(2e-14, 1e-14) == 1 and sign_beyond(-2e-14, 1e-14) == -1
    assert decide_at_most(2999.0, 3000.0, 1e-6) == HOLDS
    assert decide_at_most(3000.001, 3000.0, 1e-6) == UNDECIDED
    assert decide_at_most(3001.0, 3000.0, 1e-6) == FAILS
    assert decide_at_most(math.nan, 3000.0, 1e-6) == FAILS
    assert ties(1.0, 1.0 + 1e-7, 1e-6) and not ties(1.0, 1.0 + 1e-5, 1e-6)
    assert ties(math.inf, math.inf, 1e-6) and not ties(math.inf, 1e300, 1e-6)


def test_a_number_at_rounding_level_prints_without_its_sign():
    # the same text for -1.2e-15 and +6.6e-15 against a tolerance of 2e-14
    assert rounding_text(-1.2e-15, 2e-14, "+.3g") == rounding_text(6.6e-15, 2e-14, "+.3g") == "0 (|x| <= 2e-14)"
    assert rounding_text(-0.25, 2e-14, "+.3g") == "-0.25"


def _two_peaks(ratio):
    """|G| with two resonances at 1 and 10 rad/s whose peak heights differ by ``ratio``."""
    return ct.ss(ct.tf([0.2, 0.0], [1.0, 0.2, 1.0]) + ct.tf([2.0 * ratio, 0.0], [1.0, 2.0, 100.0]))


@pytest.mark.parametrize("ratio", [1.0 - 2e-4, 1.0, 1.0 + 2e-4])
def test_peak_frequency_reports_the_lowest_of_tied_peaks(ratio):
    # whichever peak is higher by less than the tie tolerance, the lower frequency is reported
    G = _two_peaks(ratio)
    gamma, _ = hinf_norm(G)
    w, n = peak_frequency(G, gamma, 1e-3)
    assert n == 2 and w == pytest.approx(1.0, rel=1e-2)
    # the reported frequency attains the norm within the tie tolerance
    assert abs(complex(ct.evalfr(G, 1j * w))) >= (1 - 1e-3) * gamma
    # discrete time through the bilinear map: the same rule, in rad/s
    Gd = ct.c2d(G, 0.01)
    gd, _ = hinf_norm(Gd)
    wd, nd = peak_frequency(Gd, gd, 1e-3)
    assert nd == 2 and wd == pytest.approx(1.0, rel=1e-2)


def test_peak_frequency_without_a_tie_is_the_peak():
    G = _two_peaks(1.5)                  # the peak at 10 rad/s is 1.5 times higher
    gamma, w_norm = hinf_norm(G)
    w, n = peak_frequency(G, gamma, 1e-3)
    assert n == 1 and w == pytest.approx(w_norm, rel=1e-4) and w == pytest.approx(10.0, rel=1e-2)


def test_tolerance_table_first_match_wins():
    assert tolerance_for("controllers/paper:R15/cases/0/poles/0/0")[0] == 1e-9
    assert tolerance_for("recommended/worst_case/S_inf")[0] == 1e-4
    assert tolerance_for("recommended/controller/num/0")[0] == 1e-3
    assert math.isinf(tolerance_for("controllers/paper:R15/box/worst_load_mass_kg")[0])
    assert math.isinf(tolerance_for("controllers/synth:lmi/controller/A/0/0")[0])
    assert TOLERANCES[-1][0] == "**"
    # a recoverable fraction: one bisection step of 0.01 deg (validate.recoverable) over a limit of 2 deg
    assert tolerance_for("controllers/fixed:1/min_recoverable_fraction")[1] == pytest.approx(0.01 / 2.0)


def test_compare_results_enforces_the_table():
    a = {"controllers": {"paper:R15": {"gamma": 2.0, "stable": True, "n": 3, "why": "gamma 2.0 at 3 rad/s"}},
         "recommended": {"worst_case": {"S_inf": 4.0}}}
    same = {"controllers": {"paper:R15": {"gamma": 2.0 * (1 + 1e-10), "stable": True, "n": 3,
                                          "why": "gamma 2.00001 at 3.1 rad/s"}},
            "recommended": {"worst_case": {"S_inf": 4.0 * (1 + 5e-5)}}}
    assert compare_results(a, same) == []
    worse = {"controllers": {"paper:R15": {"gamma": 2.0 * (1 + 1e-8), "stable": False, "n": 4,
                                           "why": "gamma 2.0 at 3 rad/s, marginal"}},
             "recommended": {"worst_case": {"S_inf": 4.0 * (1 + 2e-4)}}}
    where = [p for p, _ in compare_results(a, worse)]
    assert where == ["controllers/paper:R15/gamma", "controllers/paper:R15/stable", "controllers/paper:R15/n",
                     "controllers/paper:R15/why", "recommended/worst_case/S_inf"]
    assert mask_numbers("case2 -1.2e-15, case3 +6.6e-15") == "case# #, case# #"


def test_compare_results_singular_values_at_their_rounding_level():
    a = {"reductions": {"z2": {"singular_values": [10.0, 0.1, 0.0], "rounding_level": 0.05}}}
    b = {"reductions": {"z2": {"singular_values": [10.0, 0.11, 0.04], "rounding_level": 0.05}}}
    assert compare_results(a, b) == []
    c = {"reductions": {"z2": {"singular_values": [10.0, 0.2, 0.0], "rounding_level": 0.05}}}
    assert [p for p, _ in compare_results(a, c)] == ["reductions/z2/singular_values/1"]


def test_compare_results_realisations_normwise():
    # a similarity transformation T computed in floating point perturbs T A T^-1 by about
    # eps cond(T) ||A|| in norm: a small entry of a matrix with large ones moves relative to the norm
    rng = np.random.default_rng(5)
    A = np.diag([-3.0e4, -2.0, -0.5]) + rng.normal(size=(3, 3))
    T = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    Ti = np.linalg.inv(T)
    B, C, D = np.ones((3, 1)), np.array([[3.0e4, 6.9, 0.2274]]), np.zeros((1, 1))

    def rec(A_, B_, C_):
        return {"controllers": {"reduced:x": {"controller": {"A": A_.tolist(), "B": B_.tolist(), "C": C_.tolist(),
                                                             "D": D.tolist()}}}}
    a = rec(T @ A @ Ti, T @ B, C @ Ti)
    b = rec(T @ A @ Ti + 1e-9 * 3e4 * rng.uniform(-1, 1, (3, 3)), T @ B, (C + np.array([[0, 0, 2.4e-5]])) @ Ti)
    assert compare_results(a, b) == []
    # beyond the row's rtol of the norm, an entry is a difference; outside a state-space record, the
    # same numbers are compared one by one
    c = rec(T @ A @ Ti, T @ B, (C + np.array([[0, 0, 10.0]])) @ Ti)
    assert {p.rsplit("/", 2)[0] for p, _ in compare_results(a, c)} == {"controllers/reduced:x/controller/C"}
    plain = {"controllers": {"reduced:x": {"values": [[3.0e4, 0.2274]]}}}
    moved = {"controllers": {"reduced:x": {"values": [[3.0e4, 0.2274 + 2.4e-5]]}}}
    assert [p for p, _ in compare_results(plain, moved)] == ["controllers/reduced:x/values/0/1"]


def test_compare_results_nearly_double_poles_by_their_mean_and_spread():
    # a nearly defective pair of a non-normal matrix: a perturbation of norm d ||A|| moves its
    # members by ~M d ||A|| / sqrt|c| and their mean by ~d ||A|| (Stewart & Sun 1990, ch. V); a
    # designed controller's closed loop is compared by the mean and the spread of such a cluster,
    # so the members' motion is not a difference
    rng = np.random.default_rng(3)
    M, c = 1e4, -0.02
    where = "controllers/synth:youla/reference_plants/nominal"
    moved = 0
    for _ in range(20):
        A = np.array([[-6.8555, M], [c / M, -6.8555]])
        B = A + 10.0 ** rng.uniform(-12.5, -11.5) * np.linalg.norm(A, 2) * rng.uniform(-1, 1, (2, 2))

        def doc(X):
            rows = [[z.real, z.imag] for z in sorted(np.linalg.eigvals(X), key=lambda z: z.imag)] + [[-100.0, 0.0]]
            return {"controllers": {"synth:youla": {"reference_plants": {"nominal": {"poles": rows}}}}}

        ra, rb = (np.array(doc(X)["controllers"]["synth:youla"]["reference_plants"]["nominal"]["poles"])
                  for X in (A, B))
        moved += np.max(np.abs(ra[:2, 1] - rb[:2, 1])) > 1e-3 * abs(ra[0, 1])
        assert compare_results(doc(A), doc(B)) == [], where
    assert moved >= 5                    # pole by pole, these draws differ beyond 1e-3 of the member
    # a cluster that really moved is found, a single pole pole by pole, and a changed cluster structure
    a = {"x": {"poles": [[-6.8555, 0.1415], [-6.8555, -0.1415], [-100.0, 0.0]]}}
    b = {"x": {"poles": [[-6.9, 0.1415], [-6.9, -0.1415], [-100.0, 0.0]]}}
    assert [p for p, _ in compare_results(a, b)] == ["x/poles/0"]
    c = {"x": {"poles": [[-6.8555, 0.1415], [-6.8555, -0.1415], [-100.2, 0.0]]}}
    assert [p for p, _ in compare_results(a, c)] == ["x/poles/2/0"]
    d = {"x": {"poles": [[-6.8555, 0.1415], [-6.8555, -0.1415], [-6.9, 0.0]]}}
    assert "pole clusters differ" in compare_results(a, d)[0][1]


def test_first_tied_max_names_the_first_of_tied_maxima():
    # values that a design equalises (to rounding) name the first in the given order, whatever the last bits
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = 74.81 * (1 + 1e-12 * rng.uniform(-1, 1, 5))
        v[0] = 60.0
        assert first_tied_max(v) == 1
    assert first_tied_max([1.0, 2.0, 2.0 * (1 + 2e-3)]) == 2     # beyond DESIGN_RTOL: the largest
    assert first_tied_max([1.0, np.inf, np.inf]) == 1
