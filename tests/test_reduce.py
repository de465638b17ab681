"""reduce: guarantees of every method, checked independently of the method's own numbers."""

import control as ct
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import slycot
from hypothesis import assume, HealthCheck, given, settings
from hypothesis import strategies as st

from derive.controllers import paper_controller
from derive.errors import AssumptionError, InputError, ReductionError
from derive.lti import hinf_norm
from reduce import (METHODS, balancmr, bstmr, frequency_domain_gramians, ncfmr, reduce, stabsep,
                    zhou, zilouchian)
from reduce.balanced import ctrb_factor, hankel_singular_values, obsv_factor
from reduce.bstmr import stochastic_gramians
from reduce.ncfmr import generalized_stability_margin, left_coprime_factors, truncated_coprime_factors
from reduce.zilouchian import lyapunov_gramians, signed_balancing

W = np.logspace(-3, 4, 3000)  # dense grid for the bound checks
WH = np.logspace(-3, 4, 500)  # grid of the property tests (many systems)


def floor(g):
    """Round-off floor of comparing two computed responses: 1e-8 * peak |g| (~1e8 u)."""
    return 1e-8 * float(np.max(np.abs(g)))


def freq(sys, w=W):
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return np.full((len(w),) + D.shape, D, dtype=complex)[:, 0, :] if D.shape[1] > 1 else \
            np.full(len(w), D[0, 0], dtype=complex)
    out = np.array([C @ np.linalg.solve(1j * x * np.eye(n) - A, B) + D for x in w])
    return out[:, 0, 0] if out.shape[1:] == (1, 1) else out[:, 0, :]


def random_system(seed, n_stable, n_unstable, stable_d=True):
    """Minimal SISO system with well-separated poles (|Re| >= 0.2), random basis."""
    rng = np.random.default_rng(seed)
    blocks = []
    re = np.concatenate([-rng.uniform(0.2, 20.0, n_stable), rng.uniform(0.2, 10.0, n_unstable)])
    i = 0
    while i < len(re):
        if i + 1 < len(re) and np.sign(re[i]) == np.sign(re[i + 1]) and rng.random() < 0.4:
            a, b = re[i], rng.uniform(0.5, 5.0)
            blocks.append(np.array([[a, b], [-b, a]]))
            i += 2
        else:
            blocks.append(np.array([[re[i]]]))
            i += 1
    A0 = scipy.linalg.block_diag(*blocks)
    n = A0.shape[0]
    T = rng.normal(size=(n, n)) + 3 * np.eye(n)
    A = T @ A0 @ np.linalg.inv(T)
    B = rng.normal(size=(n, 1))
    C = rng.normal(size=(1, n))
    D = np.array([[rng.uniform(0.5, 2.0) * rng.choice([-1, 1])]]) if stable_d else np.zeros((1, 1))
    return ct.ss(A, B, C, D)


def n_unstable(sys, eps=1e-9):
    return int(np.sum(np.linalg.eigvals(sys.A).real >= -eps)) if sys.nstates else 0


R15 = paper_controller("R15").ss


# ---------------------------------------------------------------------------- stabsep

def test_stabsep_r15_matches_eqs_43_44():
    split = stabsep(R15)
    assert split.unstable.nstates == 3 and split.stable.nstates == 12
    pu = np.sort(np.linalg.eigvals(split.unstable.A).real)
    assert pu[:2].tolist() == [0.0, 0.0] and pu[2] == pytest.approx(0.7906, abs=1e-4)  # eq. (44)
    w = np.logspace(-1, 3, 200)
    g_sum = freq(split.stable, w) + freq(split.unstable, w)
    assert np.max(np.abs(g_sum - freq(R15, w)) / np.abs(freq(R15, w))) < 1e-10
    # against the printed split, eqs. (43)-(44), within the printed rounding
    for part, name in ((split.stable, "R15_stable"), (split.unstable, "R15_unstable")):
        gp = freq(paper_controller(name).ss, w)
        assert np.max(np.abs(freq(part, w) - gp) / np.abs(gp)) < 1e-2


def test_stabsep_boundary_counts_minus_eps_as_unstable():
    sys = ct.ss(np.diag([-1.0, -1e-3, -1e-5]), np.ones((3, 1)), np.ones((1, 3)), [[0.0]])
    split = stabsep(sys, eps=1e-4)
    assert split.unstable.nstates == 1  # -1e-5 >= -1e-4
    assert split.stable.nstates == 2
    assert stabsep(sys, eps=1e-2).unstable.nstates == 2
    with pytest.raises(ReductionError, match=r"eps: expected a finite number >= 0 but found -1"):
        stabsep(sys, eps=-1)


# --------------------------------------------------------------------------- balancmr

def test_hsv_of_first_order_system_analytic():
    # G = 3/(s + 2): P = 1/4, Q = 9/4, sigma = 3/4
    g = ct.ss([[-2.0]], [[1.0]], [[3.0]], [[0.0]])
    assert hankel_singular_values(ctrb_factor(g.A, g.B), obsv_factor(g.A, g.C))[0] == pytest.approx(0.75)
    # antistable 3/(s - 2): frequency-domain Gramian sigma = 3/4 as well (Zhou et al. 1999)
    gu = ct.ss([[2.0]], [[1.0]], [[3.0]], [[0.0]])
    P, Q = frequency_domain_gramians(gu)
    assert np.sqrt(P[0, 0] * Q[0, 0]) == pytest.approx(0.75)
    # Lyapunov "Gramians" of the unstable system: P = -1/4, signature -1
    Pl, Ql = lyapunov_gramians(gu)
    assert Pl[0, 0] == pytest.approx(-0.25) and Ql[0, 0] == pytest.approx(-2.25)


def test_balancmr_matches_slycot_ab09md_on_r15():
    for order in (3, 4, 5, 8):
        Kr, res = balancmr(R15, order)
        nr, Ar, Br, Cr, ns, hsv = slycot.ab09md("C", "B", "N", 15, 1, 1, R15.A.copy(), R15.B.copy(),
                                                R15.C.copy(), alpha=-res.eps, nr=order)
        assert nr == order and ns == 12
        Ks = ct.ss(Ar[:nr, :nr], Br[:nr], Cr[:, :nr], R15.D)
        g = freq(Ks)
        assert np.max(np.abs(freq(Kr) - g) / np.abs(g)) < 1e-8
        if order > 3:  # AB09MD skips the Hankel singular values when nothing stable is kept
            assert np.allclose(res.singular_values, hsv[:ns], rtol=1e-8)


def test_balancmr_r15_bound_and_kept_poles():
    g = freq(R15)
    for order in (3, 4, 5, 6):
        Kr, res = balancmr(R15, order)
        assert Kr.nstates == order
        err = np.max(np.abs(freq(Kr) - g))
        assert err <= res.error_bound * (1 + 1e-9)
        # the error G_s - G_s,r is stable: H-infinity norm by SLICOT AB13DD, independent of the grid
        split = stabsep(R15)
        gs_r = ct.ss(Kr.A[:order - 3, :order - 3], Kr.B[:order - 3], Kr.C[:, :order - 3], Kr.D)
        e = ct.parallel(split.stable, -gs_r) if order > 3 else ct.parallel(split.stable, ct.ss([], [], [], -Kr.D))
        assert ct.linfnorm(e)[0] <= res.error_bound * (1 + 1e-6)
        kept = np.sort(np.real(res.unstable_poles_kept))
        assert kept[:2].tolist() == [0.0, 0.0] and kept[2] == pytest.approx(0.79064, abs=1e-5)


def test_hsv_invariant_under_similarity():
    rng = np.random.default_rng(3)
    sys = random_system(7, 5, 2)
    T = rng.normal(size=(7, 7)) + 2 * np.eye(7)
    Ti = np.linalg.inv(T)
    sys2 = ct.ss(Ti @ sys.A @ T, Ti @ sys.B, sys.C @ T, sys.D)
    for method in ("balancmr", "bstmr", "ncfmr", "zhou", "zilouchian"):
        s1 = reduce(sys, 4, method=method)[1].singular_values
        s2 = reduce(sys2, 4, method=method)[1].singular_values
        assert np.allclose(s1, s2, rtol=1e-6, atol=1e-10 * max(s1)), method


# ------------------------------------------------------------------------------ bstmr

def test_bstmr_relative_error_bound_on_stable_systems():
    for seed in range(4):
        sys = random_system(seed, 7, 0)
        g = freq(sys)
        for order in (2, 4):
            Kr, res = bstmr(sys, order)
            assert all(0 <= s < 1 for s in res.singular_values)
            rel = np.max(np.abs((g - freq(Kr)) / g))
            assert rel <= res.error_bound * (1 + 1e-7)


def test_bstmr_r15_relative_bound_of_stable_part():
    split = stabsep(R15)
    for order in (4, 5):
        Kr, res = bstmr(R15, order)
        k = order - 3
        gs_r = ct.ss(Kr.A[:k, :k], Kr.B[:k], Kr.C[:, :k], Kr.D)
        gs = freq(split.stable)
        assert np.max(np.abs((gs - freq(gs_r)) / gs)) <= res.error_bound * (1 + 1e-7)
        assert res.regularisation == 0.0


def test_bstmr_regularises_strictly_proper_stable_part():
    sys = random_system(11, 6, 1, stable_d=False)
    Kr, res = bstmr(sys, 4)
    assert Kr.nstates == 4 and res.regularisation > 0
    assert "regularised" in res.bound_kind
    with pytest.raises(ReductionError, match=r"beta: expected a finite number >= 0 but found -1"):
        bstmr(sys, 4, beta=-1.0)


def test_bstmr_phase_gramian_is_a_refined_riccati_solution_and_its_factor_reproduces_it():
    # Q solves A_W^T X + X A_W - X S X - W = 0 (X = -Q) to a backward residual of n eps after the
    # Newton steps, and the factor computed from the Lyapunov form (A, C_Q) is a factor of Q: the
    # strictly proper stable part is regularised (R = beta^2), the ill-conditioned case
    from reduce.bstmr import phase_output, riccati_residual
    eps = np.finfo(float).eps
    for seed in range(4):
        g = random_system(30 + seed, 6, 0, stable_d=False)
        beta = 1e-3 * hinf_norm(g)[0]
        Lc, P, Q = stochastic_gramians(g, beta)
        A, B, C = (np.asarray(M, float) for M in (g.A, g.B, g.C))
        R = float(g.D[0, 0]) ** 2 + beta ** 2
        BW = P @ C.T + B * float(g.D[0, 0])
        AW = A - BW @ C / R
        _, r = riccati_residual(AW, BW @ BW.T / R, C.T @ C / R, -Q)
        assert r <= 10 * A.shape[0] * eps
        Lo = obsv_factor(A, phase_output(g, beta, P, Q))
        assert np.linalg.norm(Lo @ Lo.T - Q) <= 1e-8 * np.linalg.norm(Q)


def test_bstmr_phase_gramian_is_psd():
    sys = random_system(5, 6, 0)
    _, P, Q = stochastic_gramians(sys)
    assert np.min(np.linalg.eigvalsh(Q)) > -1e-10 * np.max(np.abs(Q))


# ------------------------------------------------------------------------------ ncfmr

def test_ncf_is_normalised_and_bound_holds():
    for sys in (random_system(2, 4, 3), R15):
        F, Fr, sigma = truncated_coprime_factors(sys, 2)
        gF = freq(F)  # (len(W), 2): [N, M]
        resid = np.max(np.abs(np.sum(np.abs(gF) ** 2, axis=1) - 1.0))
        assert resid < 1e-8  # N N* + M M* = 1
        assert np.max(np.linalg.eigvals(F.A).real) < 0
        # Hankel norm <= H-inf norm (Glover 1984): sigma_1 <= ||F||_inf, which is 1 up to the
        # computed factors' normalisation residual; plus the SVD's own rounding, n eps sigma_1
        assert sigma[0] <= np.sqrt(1.0 + resid) * (1.0 + len(sigma) * np.finfo(float).eps)
        err = np.max(np.linalg.norm(gF - freq(Fr), axis=1))
        Kr, res = ncfmr(sys, 2)
        assert err <= res.error_bound * (1 + 1e-7)
        # G_r = M_r^-1 N_r, realised in closed form
        gFr = freq(Fr)
        assert np.allclose(freq(Kr), gFr[:, 0] / gFr[:, 1], rtol=1e-7)
        assert res.stability_margin == pytest.approx(np.sqrt(max(0.0, 1 - sigma[0] ** 2)))


def test_generalized_stability_margin_grid_cross_check():
    from derive import linear_plant, load_parameters
    P = linear_plant(load_parameters().nominal, "nominal").ss
    K = paper_controller("ncfmr2").ss
    b = generalized_stability_margin(P, K)
    w = np.logspace(-4, 4, 4000)
    gp, gk = freq(P, w), freq(K, w)
    # || [P; 1] (1 + K P)^-1 [K, 1] || at each w: rank one, = sqrt(|P|^2+1) sqrt(|K|^2+1) / |1 + K P|
    peak = np.max(np.sqrt(np.abs(gp) ** 2 + 1) * np.sqrt(np.abs(gk) ** 2 + 1) / np.abs(1 + gk * gp))
    assert 0 < b <= 1.0 / peak * (1 + 1e-6)
    assert b == pytest.approx(1.0 / peak, rel=1e-2)
    # R15 is not internally stabilising (plant zero at 0 meets its double pole at 0)
    assert generalized_stability_margin(P, R15) == 0.0


# ------------------------------------------------------------------------------- zhou

def test_zhou_gramians_two_routes_agree():
    for seed in range(5):
        sys = random_system(seed, 4, 3)
        P1, Q1 = frequency_domain_gramians(sys, "split")
        P2, Q2 = frequency_domain_gramians(sys, "riccati")
        assert np.allclose(P1, P2, rtol=1e-6, atol=1e-9 * np.max(np.abs(P1)))
        assert np.allclose(Q1, Q2, rtol=1e-6, atol=1e-9 * np.max(np.abs(Q1)))
        # and the defining integral (adaptive quadrature of two entries)
        n = sys.nstates

        fP = lambda w: abs(np.linalg.solve(1j * w * np.eye(n) - sys.A, sys.B)[0, 0]) ** 2
        fQ = lambda w: abs(np.linalg.solve((1j * w * np.eye(n) - sys.A).T, sys.C.T)[-1, 0]) ** 2
        assert scipy.integrate.quad(fP, -np.inf, np.inf, limit=500)[0] / (2 * np.pi) == pytest.approx(P1[0, 0], rel=1e-7)
        assert scipy.integrate.quad(fQ, -np.inf, np.inf, limit=500)[0] / (2 * np.pi) == pytest.approx(Q1[-1, -1], rel=1e-7)


def test_zhou_linf_bound_and_unstable_count():
    for seed in range(4):
        sys = random_system(seed, 5, 3)
        g = freq(sys)
        for order in (1, 3, 5):
            Kr, res = zhou(sys, order)
            assert Kr.nstates == order
            err = ct.linfnorm(ct.parallel(sys, -Kr))[0]  # L-infinity norm, SLICOT AB13DD
            assert err <= res.error_bound * (1 + 1e-6)
            assert np.max(np.abs(g - freq(Kr))) <= res.error_bound * (1 + 1e-6)
            ev = np.linalg.eigvals(Kr.A)
            assert np.min(np.abs(ev.real)) > 1e-8  # no imaginary-axis poles
            ku = int(res.notes.split("of which ")[1].split()[0])
            assert int(np.sum(ev.real > 0)) == ku


def test_zhou_keeps_imaginary_axis_poles_of_r15():
    Kr, res = zhou(R15, 4)
    ev = np.linalg.eigvals(Kr.A)
    assert np.sum(ev == 0) == 2
    with pytest.raises(ReductionError, match=r"keeps the 2 imaginary-axis poles .* must be >= 2 but found 1"):
        zhou(R15, 1)
    g = freq(R15)
    assert np.max(np.abs(g - freq(Kr))) <= res.error_bound * (1 + 1e-9)


def test_zhou_shift_bound_on_shifted_line():
    alpha = 0.5
    Kr, res = zhou(R15, 2, imaginary_axis="shift", alpha=alpha)
    w = np.logspace(-3, 4, 2000)

    def at(sys, s):
        n = sys.nstates
        return np.array([(sys.C @ np.linalg.solve(x * np.eye(n) - sys.A, sys.B))[0, 0] + sys.D[0, 0] for x in s])

    s = alpha + 1j * np.concatenate([-w[::-1], w])
    assert np.max(np.abs(at(R15, s) - at(Kr, s))) <= res.error_bound * (1 + 1e-9)
    assert "Re s = alpha" in res.bound_kind


# ------------------------------------------------------------------------- zilouchian

def balanceable(seed, ns, nu):
    """random_system with a balanced structure (P Q real positive spectrum), or None."""
    sys = random_system(seed, ns, nu)
    P, Q = lyapunov_gramians(sys)
    lam = np.linalg.eigvals(P @ Q)
    ok = np.all(np.abs(lam.imag) <= 1e-6 * np.max(np.abs(lam))) and np.all(lam.real > 0)
    return sys if ok else None


BALANCEABLE = [s for s in (balanceable(seed, 4, 3) for seed in range(60)) if s is not None][:4]


def test_zilouchian_balanced_structure_and_inertia():
    assert len(BALANCEABLE) == 4
    for sys in BALANCEABLE:
        P, Q = lyapunov_gramians(sys)
        assert np.allclose(sys.A @ P + P @ sys.A.T + sys.B @ sys.B.T, 0, atol=1e-8 * np.abs(P).max())
        assert int(np.sum(np.linalg.eigvalsh(P) < 0)) == n_unstable(sys)  # inertia theorem
        T, Ti, sigma, signs, bound = signed_balancing(P, Q)
        assert np.all(sigma ** 2 > bound)  # every sigma_i above rounding level here
        assert np.allclose(T @ Ti, np.eye(7), atol=1e-8)
        assert np.allclose(T @ P @ T.T, np.diag(signs * sigma), atol=1e-7 * sigma[0])
        assert np.allclose(Ti.T @ Q @ Ti, np.diag(signs * sigma), atol=1e-7 * sigma[0])
        assert int(np.sum(signs < 0)) == n_unstable(sys)


def test_zilouchian_equals_balanced_truncation_for_stable_systems():
    sys = random_system(4, 6, 0)
    K1, r1 = zilouchian(sys, 3)
    K2, r2 = balancmr(sys, 3)
    # the same sigma_i^2 within the rounding bound of eig(P Q), n eps ||P|| ||Q|| (square-root
    # balancing computes them more accurately); one at rounding level here, reported as 0
    s1, s2 = np.array(r1.singular_values), np.array(r2.singular_values)
    assert np.all(np.abs(s1 ** 2 - s2 ** 2) <= r1.rounding_level ** 2)
    assert np.all((s1 == 0) == (s2 <= r1.rounding_level))
    assert np.allclose(freq(K1), freq(K2), rtol=1e-6)
    assert np.isnan(r1.error_bound)


def test_zilouchian_differs_from_zhou_on_unstable_systems():
    sys = BALANCEABLE[0]
    s1 = zilouchian(sys, 3)[1].singular_values
    s2 = zhou(sys, 3)[1].singular_values
    assert not np.allclose(s1, s2, rtol=1e-3)


def test_zilouchian_reports_missing_balanced_structure():
    sys = random_system(0, 4, 3)  # P Q has complex eigenvalues here
    P, Q = lyapunov_gramians(sys)
    lam = np.linalg.eigvals(P @ Q)
    assert np.max(np.abs(lam.imag)) > 1e-3 * np.max(np.abs(lam))  # independent check of the claim
    with pytest.raises(AssumptionError, match=r"no balanced structure: P Q must have real positive eigenvalues"):
        zilouchian(sys, 3)


def test_zilouchian_r15_keeps_axis_poles_and_signature_rule():
    Kr, res = zilouchian(R15, 4)
    ev = np.linalg.eigvals(Kr.A)
    assert np.sum(ev == 0) == 2
    kneg = int(res.notes.split("; ")[2].split(" of the")[0])
    assert int(np.sum(ev.real > 1e-9)) == kneg == 1


def test_zilouchian_rounding_level_states_are_zero_and_truncated():
    # constructed: two states barely reachable (B entries 1e-13), one of them unstable, so
    # their sigma_i^2 ~ 1e-26 lie far below n eps ||P|| ||Q||, whatever sign rounding gives
    A = np.diag([-1.0, 2.0, -3.0, -5.0])
    B = np.array([[1.0], [1e-13], [1e-13], [1.0]])
    C = np.ones((1, 4))
    sys = ct.ss(A, B, C, [[0.0]])
    Kr, res = zilouchian(sys, 2)
    assert res.singular_values[2:] == (0.0, 0.0)
    assert min(res.singular_values[:2]) > res.rounding_level > 0
    assert np.max(np.linalg.eigvals(Kr.A).real) < 0  # the kept states are the two stable ones
    with pytest.raises(ReductionError, match=r"order 3 asked for but only 2 of the 4 Lyapunov "
                                             r"singular values are above their rounding level"):
        zilouchian(sys, 3)


def test_zilouchian_rejects_mirror_pole_pairs():
    sys = ct.ss(np.diag([-1.0, 1.0, -3.0]), np.ones((3, 1)), np.ones((1, 3)), [[1.0]])
    with pytest.raises(AssumptionError, match=r"Lyapunov equations are singular: poles -?1 and -?1 add up to ~0"):
        zilouchian(sys, 2)


# ------------------------------------------------------------- properties (hypothesis)

@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), ns=st.integers(2, 6), nu=st.integers(1, 3),
       method=st.sampled_from(sorted(METHODS)), data=st.data())
def test_random_unstable_systems_order_and_poles(seed, ns, nu, method, data):
    sys = random_system(seed, ns, nu)
    n = sys.nstates
    lo = nu if method in ("balancmr", "bstmr") else 0
    order = data.draw(st.integers(lo, n - 1))
    if method == "zilouchian":
        # independent of signed_balancing: the eigenvalues of P Q against n eps ||P|| ||Q||
        P, Q = lyapunov_gramians(sys)
        lam = np.linalg.eigvals(P @ Q)
        bound = n * np.finfo(float).eps * np.linalg.norm(P, 2) * np.linalg.norm(Q, 2)
        zero = np.abs(lam) <= bound
        if np.any(~zero & ((np.abs(lam.imag) > bound) | (lam.real <= 0))):
            with pytest.raises(AssumptionError, match="no balanced structure"):
                reduce(sys, order, method=method)
            return
        if order > np.count_nonzero(~zero):
            with pytest.raises(ReductionError, match="above their rounding level"):
                reduce(sys, order, method=method)
            return
    Kr, res = reduce(sys, order, method=method)
    assert Kr.nstates == order and res.order == order
    ev = np.linalg.eigvals(Kr.A) if order else np.zeros(0)
    if method in ("balancmr", "bstmr"):
        # every unstable pole is kept, unchanged
        pu = np.sort_complex(np.linalg.eigvals(sys.A)[np.linalg.eigvals(sys.A).real > 0])
        kept = np.sort_complex(ev[ev.real > 0])
        assert len(kept) == nu and np.allclose(kept, pu, rtol=1e-6, atol=1e-8)
        if method == "balancmr":
            g = freq(sys, WH)
            assert np.max(np.abs(g - freq(Kr, WH))) <= res.error_bound * (1 + 1e-6) + floor(g)
    elif method == "zhou":
        ku = int(res.notes.split("of which ")[1].split()[0])
        assert int(np.sum(ev.real > 0)) == ku <= nu
        g = freq(sys, WH)
        assert np.max(np.abs(g - freq(Kr, WH))) <= res.error_bound * (1 + 1e-6) + floor(g)
    elif method == "zilouchian":
        kneg = int(res.notes.split("; ")[2].split(" of the")[0]) if order else 0
        assert int(np.sum(ev.real > 0)) == kneg
    else:  # ncfmr: the factor error bound (not the pole count) is the promise
        F, Fr, _ = truncated_coprime_factors(sys, order)
        err = np.max(np.linalg.norm(freq(F, WH) - freq(Fr, WH), axis=1))
        assert err <= res.error_bound * (1 + 1e-6) + 1e-8  # factors have peak gain 1


# ------------------------------------------------------------------------- bad input

def test_reduce_rejects_bad_requests():
    with pytest.raises(ReductionError, match=r"unknown reduction method 'hankel'; expected one of balancmr, bstmr"):
        reduce(R15, 4, method="hankel")
    with pytest.raises(ReductionError, match=r"order 15 is not below the input's order 15"):
        reduce(R15, 15, method="ncfmr")
    with pytest.raises(ReductionError, match=r"order: expected an integer but found 2.5"):
        reduce(R15, 2.5, method="ncfmr")
    with pytest.raises(ReductionError, match=r"order: expected an integer >= 0 but found -1"):
        reduce(R15, -1, method="zhou")
    with pytest.raises(ReductionError, match=r"balancmr: keeps all 3 unstable poles .* order must be >= 3 but found 2"):
        reduce(R15, 2, method="balancmr")
    bad = ct.ss([[np.nan]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(InputError, match=r"balancmr: expected finite matrices but found inf or nan entries in A"):
        reduce(bad, 0, method="balancmr")
    with pytest.raises(ReductionError, match=r"unexpected keyword"):
        reduce(R15, 4, method="ncfmr", beta=1.0)


def test_reduce_accepts_controller_objects():
    Kr, res = reduce(paper_controller("R15"), 4, method="zhou")
    assert Kr.nstates == 4 and res.method == "zhou"


# ------------------------------------------------------------------- analytic answers

def test_ncf_of_integrator_analytic():
    # G = 1/s: Z = 1, H = -1, N = 1/(s+1), M = s/(s+1); HSV of [N M] = 1/sqrt(2), b_max = 1/sqrt(2)
    g = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])
    F, Z = left_coprime_factors(g)
    assert Z[0, 0] == pytest.approx(1.0)
    w = np.logspace(-2, 2, 50)
    s = 1j * w
    gF = freq(F, w)
    assert np.allclose(gF[:, 0], 1 / (s + 1)) and np.allclose(gF[:, 1], s / (s + 1))
    Kr, res = ncfmr(ct.ss(np.diag([0.0, -5.0]), [[1.0], [1.0]], [[1.0, 0.0]], [[0.0]]), 1)
    assert Kr.nstates == 1
    _, _, sigma = truncated_coprime_factors(g, 0)
    assert sigma[0] == pytest.approx(2 ** -0.5)


def test_bst_singular_value_analytic():
    # G = (s + 2)/(s + 1): P = 1/2, Riccati 2.25 Q^2 - 5 Q + 1 = 0 -> Q = 2/9, sigma = 1/3
    g = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    _, P, Q = stochastic_gramians(g)
    assert P[0, 0] == pytest.approx(0.5) and Q[0, 0] == pytest.approx(2 / 9)
    g2 = ct.ss(np.diag([-1.0, -50.0]), [[1.0], [1.0]], [[1.0, 1e-3]], [[1.0]])
    Kr, res = bstmr(g2, 1)
    assert res.singular_values[0] == pytest.approx(1 / 3, rel=1e-3)


@pytest.mark.parametrize("method", ["balancmr", "bstmr", "zhou", "zilouchian"])
def test_eps_is_validated(method):
    with pytest.raises(ReductionError, match=r"eps: expected a finite number >= 0 but found -0.1"):
        reduce(R15, 4, method=method, eps=-0.1)
