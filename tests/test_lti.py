"""Tests of derive.lti, the base layer of the linear analysis, against its theory.

Every result is re-checked with code derive.lti does not use: python-control's
interconnections (feedback, series, c2d), its frequency responses, SLICOT
AB13DD (control.linfnorm) at a loose tolerance, dense frequency grids,
control.stability_margins and control.disk_margins, and textbook Hamiltonian
tests.  Random systems are drawn from numpy generators seeded by hypothesis.
"""

from __future__ import annotations

import math

import control as ct
import mpmath as mp
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from derive.controllers import zpk_to_ss
from derive.errors import InputError, SystemTypeError
from derive.lti import (as_siso, classify_poles, closed_loop_matrix, closed_loop_poles, closed_loop_system,
                        disk_gain_margin, disk_margin, disk_phase_margin_deg, evalfr, freqresp, hinf_norm,
                        is_stable, loop_margins, sigma_max, ss_zpk, stability_tolerance, tustin_constant,
                        tustin_matrices, tustin_roots)
from tests.test_validate_closed_loop import hamiltonian_has_axis_eigs, observer_controller


def random_ss(rng, n, p=1, m=1, stable=None, shift=(0.01, 2.0), dt=0):
    """A random (p x m) state space of order n; ``stable`` True/False moves A's spectrum, None leaves it."""
    A = rng.normal(size=(n, n)) * 2
    if stable is True:
        A = A - (np.max(np.linalg.eigvals(A).real) + rng.uniform(*shift)) * np.eye(n)
    elif stable is False:
        A = A - (np.max(np.linalg.eigvals(A).real) - rng.uniform(*shift)) * np.eye(n)
    return ct.ss(A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), rng.normal(size=(p, m)), dt)


def dense_gain(sys, w):
    fr = sys.frequency_response(w).complex.reshape(sys.noutputs, sys.ninputs, -1)
    return np.array([np.linalg.norm(fr[:, :, k], 2) for k in range(fr.shape[2])])


# --------------------------------------------------------------------------- siso

def test_as_siso_returns_float_matrices_and_names_every_fault():
    A, B, C, D = as_siso(ct.ss([[-1.0]], [[2.0]], [[3.0]], [[0.5]]))
    assert A.shape == (1, 1) and B.shape == (1, 1) and C.shape == (1, 1) and D[0, 0] == 0.5
    with pytest.raises(SystemTypeError, match=r"plant: expected a control.StateSpace but found TransferFunction "
                                              r"\(convert once with derive.controllers.tf_to_ss"):
        as_siso(ct.tf([1], [1, 1]), "plant")
    with pytest.raises(SystemTypeError, match="K: expected a control.StateSpace but found list"):
        as_siso([1.0], "K")
    with pytest.raises(SystemTypeError, match=r"expected a SISO system \(1 input, 1 output\) but found "
                                              r"2 inputs and 1 outputs"):
        as_siso(ct.ss(np.eye(2), np.eye(2), np.ones((1, 2)), np.zeros((1, 2))))
    with pytest.raises(SystemTypeError, match="expected a continuous-time system but found dt = 0.01"):
        as_siso(ct.ss([[0.5]], [[1]], [[1]], [[0]], 0.01))
    with pytest.raises(SystemTypeError, match="expected a discrete-time system but found dt = 0"):
        as_siso(ct.ss([[-1.0]], [[1]], [[1]], [[0]]), time="discrete")
    as_siso(ct.ss([[0.5]], [[1]], [[1]], [[0]], 0.01), time="discrete")
    with pytest.raises(InputError, match="expected finite matrices but found inf or nan entries in A, D"):
        as_siso(ct.ss([[np.nan]], [[1.0]], [[1.0]], [[np.inf]]))
    with pytest.raises(InputError, match="time: expected one of"):
        as_siso(ct.ss([[-1.0]], [[1]], [[1]], [[0]]), time="sampled")


# --------------------------------------------------------------------------- interconnection

@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 4), st.integers(0, 3), st.booleans())
def test_interconnection_poles_equal_control_feedback_poles(seed, n, nk, plant_feedthrough):
    rng = np.random.default_rng(seed)
    G = random_ss(rng, n)
    if not plant_feedthrough:
        G = ct.ss(G.A, G.B, G.C, 0)
    K = random_ss(rng, nk) if nk else ct.ss([], [], [], rng.normal(size=(1, 1)))
    assume(abs(1 + K.D[0, 0] * G.D[0, 0]) > 1e-3)
    mine = np.sort_complex(closed_loop_poles(G, K))
    ref = np.sort_complex(ct.feedback(ct.series(K, G), 1).poles())   # U = K (r - y), negative feedback
    scale = 1 + np.max(np.abs(ref))
    assert mine.size == n + nk
    assert np.allclose(mine, ref, rtol=1e-7, atol=1e-7 * scale)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 100_000))
def test_closed_loop_system_is_T_S_KS(seed):
    rng = np.random.default_rng(seed)
    G, K = random_ss(rng, 3), random_ss(rng, 2)
    cl = closed_loop_system(G, K)
    assert cl.output_labels == ["alpha", "e", "U"] and cl.input_labels == ["r"]
    s = 1j * np.logspace(-1, 2, 7) + 0.3
    g, k = evalfr(G, s), evalfr(K, s)
    S = 1.0 / (1.0 + g * k)
    with np.errstate(all="ignore"):
        ref = np.array([g * k * S, S, k * S])
    got = np.array([evalfr(cl[i, 0], s) for i in range(3)])
    assert np.allclose(got, ref, rtol=1e-8, atol=1e-10)


def test_architecture_formula_and_batching():
    rng = np.random.default_rng(7)
    A, B, C = rng.normal(size=(5, 3, 3)), rng.normal(size=(5, 3, 1)), rng.normal(size=(5, 1, 3))
    Ak, Bk, Ck, Dk = rng.normal(size=(2, 2)), rng.normal(size=(2, 1)), rng.normal(size=(1, 2)), rng.normal(size=(1, 1))
    batch = closed_loop_matrix(A, B, C, np.zeros((1, 1)), Ak, Bk, Ck, Dk)
    assert batch.shape == (5, 5, 5)
    for i in range(5):
        arch = np.block([[A[i] - B[i] @ Dk @ C[i], B[i] @ Ck], [-Bk @ C[i], Ak]])   # ARCHITECTURE.md
        assert np.array_equal(batch[i], arch)
        assert np.array_equal(batch[i], closed_loop_matrix(A[i], B[i], C[i], np.zeros((1, 1)), Ak, Bk, Ck, Dk))
    # many controllers for one plant, a static gain
    Dks = rng.normal(size=(4, 1, 1))
    many = closed_loop_matrix(A[0], B[0], C[0], np.zeros((1, 1)), np.zeros((0, 0)), np.zeros((0, 1)),
                              np.zeros((1, 0)), Dks)
    assert many.shape == (4, 3, 3) and np.allclose(many[2], A[0] - Dks[2, 0, 0] * B[0] @ C[0])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.integers(0, 3), st.booleans())
def test_one_loop_is_the_batched_formula_bit_for_bit(seed, nk, plant_feedthrough):
    # the unbatched path (no broadcasting, 1/entry for a SISO loop) is the batched one, to the bit
    rng = np.random.default_rng(seed)
    A, B, C = rng.normal(size=(3, 3)), rng.normal(size=(3, 1)), rng.normal(size=(1, 3))
    D = rng.normal(size=(1, 1)) if plant_feedthrough else np.zeros((1, 1))
    Ak, Bk, Ck, Dk = (rng.normal(size=s) * 10.0 ** rng.uniform(-3, 3) for s in ((nk, nk), (nk, 1), (1, nk), (1, 1)))
    one = closed_loop_matrix(A, B, C, D, Ak, Bk, Ck, Dk)
    batch = closed_loop_matrix(A[None], B[None], C[None], D[None], Ak, Bk, Ck, Dk)
    assert one.shape == (3 + nk, 3 + nk) and np.array_equal(one, batch[0])
    R = np.linalg.inv(np.eye(1) + Dk @ D)                 # the textbook form, to rounding
    ref = np.block([[A - B @ (R @ Dk) @ C, B @ (R @ Ck)], [-Bk @ (C - D @ (R @ Dk) @ C), Ak - Bk @ D @ (R @ Ck)]])
    assert np.allclose(one, ref, rtol=1e-12, atol=1e-12 * (1 + np.max(np.abs(ref))))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 9), st.floats(-6, 6))
def test_stability_tolerance_is_the_balanced_norm_of_scipy(seed, n, log_scale):
    # LAPACK's xGEBAL called directly gives scipy.linalg.matrix_balance's balanced matrix, to the bit
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 10.0 ** (log_scale + rng.uniform(-3, 3, size=(n, 1)))
    ref = 1e-9 * max(1.0, float(np.linalg.norm(sla.matrix_balance(A, permute=False)[0], 1)))
    assert stability_tolerance(A) == ref
    assert stability_tolerance(A.T.copy()) == 1e-9 * max(1.0, float(np.linalg.norm(
        sla.matrix_balance(A.T, permute=False)[0], 1)))
    with pytest.raises(ValueError, match="must not contain infs or NaNs"):
        stability_tolerance(np.where(np.eye(n) > 0, np.nan, A))


def test_ill_posed_loop_and_mixed_time_domains_are_rejected():
    G = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[2.0]])
    with pytest.raises(InputError, match=r"I \+ D_k D is singular"):
        closed_loop_system(G, ct.ss([], [], [], [[-0.5]]))
    with pytest.raises(SystemTypeError, match=r"controller: expected the plant's time domain \(dt = 0\)"):
        closed_loop_system(G, ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1))


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.005, 0.2))
def test_discrete_interconnection_equals_control_feedback_of_c2d(seed, Ts):
    rng = np.random.default_rng(seed)
    G = ct.c2d(ct.ss(random_ss(rng, 3).A, rng.normal(size=(3, 1)), rng.normal(size=(1, 3)), 0), Ts, "zoh")
    K = ct.c2d(random_ss(rng, 2, stable=True), Ts, "tustin")
    cl = closed_loop_system(G, K)
    assert cl.dt == Ts
    mine = np.sort_complex(np.linalg.eigvals(cl.A))
    ref = np.sort_complex(ct.feedback(ct.series(K, G), 1).poles())
    assert np.allclose(mine, ref, rtol=1e-7, atol=1e-9)


# --------------------------------------------------------------------------- frequency response

@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(0, 6), st.integers(1, 3), st.integers(1, 2))
def test_freqresp_equals_control_frequency_response(seed, n, p, m):
    rng = np.random.default_rng(seed)
    sys = random_ss(rng, n, p, m, stable=True) if n else ct.ss([], [], [], rng.normal(size=(p, m)))
    w = np.logspace(-2, 2, 37)
    ref = sys.frequency_response(w).complex.reshape(p, m, -1)
    got = freqresp(sys, w)
    if p == m == 1:
        assert got.shape == (37,) and np.allclose(got, ref[0, 0], rtol=1e-9, atol=1e-12)
    else:
        assert got.shape == (37, p, m) and np.allclose(np.moveaxis(got, 0, -1), ref, rtol=1e-9, atol=1e-12)
        assert np.allclose(sigma_max(sys, w), dense_gain(sys, w), rtol=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.001, 0.5))
def test_discrete_freqresp_equals_control_on_the_unit_circle(seed, Ts):
    rng = np.random.default_rng(seed)
    sys = ct.c2d(random_ss(rng, 3, stable=True), Ts, "zoh")
    w = np.linspace(0.01, math.pi / Ts, 50)
    assert np.allclose(freqresp(sys, w), sys.frequency_response(w).complex.ravel(), rtol=1e-9, atol=1e-12)


def test_batched_and_eig_methods():
    rng = np.random.default_rng(3)
    systems = [random_ss(rng, 3, stable=True) for _ in range(4)]
    A = np.array([s.A for s in systems])
    B, C, D = (np.array([getattr(s, k) for s in systems]) for k in "BCD")
    s = 1j * np.logspace(-1, 1, 9)
    batch = evalfr((A, B, C, D), s)
    assert batch.shape == (4, 9)
    for i, sys in enumerate(systems):
        assert np.array_equal(batch[i], evalfr(sys, s))       # the same LU solves, bit for bit
        assert np.allclose(evalfr(sys, s, method="eig"), batch[i], rtol=1e-9)
    with pytest.raises(InputError, match="method 'eig': expected a single SISO system"):
        evalfr((A, B, C, D), s, method="eig")
    with pytest.raises(InputError, match="method: expected one of"):
        evalfr(systems[0], s, method="horner")
    # a point on a pole gives nan, not an exception
    pole = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])
    out = freqresp(pole, [0.0, 1.0])
    assert np.isnan(out[0]) and out[1] == pytest.approx(-1j)


# --------------------------------------------------------------------------- H-infinity norm

@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 7), st.integers(1, 2), st.booleans())
def test_hinf_norm_bounds_a_dense_grid_and_is_attained(seed, n, p, feedthrough):
    rng = np.random.default_rng(seed)
    sys = random_ss(rng, n, p, 1, stable=True)
    if not feedthrough:
        sys = ct.ss(sys.A, sys.B, sys.C, 0)
    gamma, omega = hinf_norm(sys)
    w = np.logspace(-3, 3, 4000)
    assert dense_gain(sys, w).max() <= gamma * (1 + 1e-8)
    at = np.linalg.norm(np.asarray(sys.D)) if math.isinf(omega) else dense_gain(sys, [omega])[0]
    assert at == pytest.approx(gamma, rel=1e-9)                       # attained where it says
    assert not hamiltonian_has_axis_eigs(sys, gamma * 1.01)
    assert float(ct.linfnorm(sys, tol=1e-6)[0]) == pytest.approx(gamma, rel=1e-5)
    # without the cross-checks: the Hamiltonian's own bracket [g, (1 + 2 rtol) g] of the norm, and a
    # gain evaluated where it says (the value a design's grid refinement places its points at)
    g2, omega2 = hinf_norm(sys, cross_check=False)
    assert gamma / (1 + 2e-9) <= g2 <= gamma * (1 + 2e-9)
    at2 = np.linalg.norm(np.asarray(sys.D)) if math.isinf(omega2) else dense_gain(sys, [omega2])[0]
    assert at2 == pytest.approx(g2, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.integers(0, 10_000))
def test_hinf_norm_is_an_upper_bound_of_the_frequency_response(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.01, 2.0)) * np.eye(n)   # stable
    sys = ct.ss(A, rng.normal(size=(n, 1)), rng.normal(size=(1, n)), rng.normal(size=(1, 1)))
    g, _ = hinf_norm(sys)
    w = np.logspace(-3, 3, 2000)
    resp = np.abs(sys.frequency_response(w).complex.ravel())
    assert g >= np.max(resp) * (1 - 1e-9)
    assert g == pytest.approx(float(ct.linfnorm(sys, tol=1e-6)[0]), rel=1e-5)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6))
def test_hinf_norm_of_two_outputs_never_below_a_dense_grid(seed, n):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 3
    A = A - (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.01, 2.0)) * np.eye(n)  # stable
    sys = ct.ss(A, rng.normal(size=(n, 1)), rng.normal(size=(2, n)), rng.normal(size=(2, 1)) * 0.1)
    w = np.logspace(-4, 4, 6000)
    fr = sys.frequency_response(w).complex[:, 0, :]
    grid = np.max(np.sqrt(np.sum(np.abs(fr) ** 2, axis=0)))
    assert hinf_norm(sys)[0] >= grid * (1 - 1e-9)


def test_hinf_norm_where_ab13dd_at_tol_1e_10_fails():
    # a random 6th-order sensitivity (numpy seed 403): control.linfnorm (SLICOT AB13DD) at tol=1e-10
    # returns 1.0000000007; a dense grid and AB13DD at tol=1e-6 give 1.6119
    rng = np.random.default_rng(403)
    n = int(rng.integers(1, 5))
    A = rng.normal(size=(n, n)) * 2
    B = rng.normal(size=(n, 1))
    C = rng.normal(size=(1, n))
    plant = ct.ss(A, B, C, 0)
    K = observer_controller(plant, -1 - np.arange(n) * 0.7, -4 - np.arange(n) * 0.9)
    S = closed_loop_system(plant, K)[1, 0]
    gamma, w_peak = hinf_norm(S)
    w = np.linspace(0.9 * w_peak, 1.1 * w_peak, 4001)
    grid = np.max(np.abs(S.frequency_response(w).complex.ravel()))
    assert grid <= gamma * (1 + 1e-8) and gamma <= grid * (1 + 1e-6)
    assert gamma == pytest.approx(1.6119, abs=1e-4)
    assert float(ct.linfnorm(S, tol=1e-6)[0]) == pytest.approx(gamma, rel=1e-6)
    # the same loop through python-control's feedback (another realisation)
    S2 = ct.feedback(ct.ss([], [], [], [[1.0]]), plant * K)
    assert hinf_norm(S2)[0] == pytest.approx(gamma, rel=1e-8)


def test_hinf_norm_of_unstable_and_static_systems():
    assert hinf_norm(ct.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]])) == (math.inf, 0.0)
    assert hinf_norm(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])) == (math.inf, 0.0)   # a pole at 0
    assert hinf_norm(ct.ss([], [], [], [[-3.0]])) == (3.0, math.inf)
    assert hinf_norm(ct.ss([[-1.0]], [[0.0]], [[1.0]], [[0.0]])) == (0.0, 0.0)
    with pytest.raises(SystemTypeError, match="expected a control.StateSpace but found TransferFunction"):
        hinf_norm(ct.tf([1], [1, 1]))
    with pytest.raises(InputError, match="rtol: expected a number in"):
        hinf_norm(ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), rtol=0)


def test_hinf_norm_of_a_sharp_resonance():
    # a lightly damped mode: |G| peaks at 1/(2 zeta) = 5000 near w = 30 rad/s, far above the pole-grid
    # points 0.99 w_n and 1.01 w_n; the inclusive imaginary-axis test must still find it
    wn, zeta = 30.0, 1e-4
    sys = ct.ss([[0.0, 1.0], [-wn * wn, -2 * zeta * wn]], [[0.0], [wn * wn]], [[1.0, 0.0]], [[0.0]])
    gamma, omega = hinf_norm(sys)
    exact = 1.0 / (2 * zeta * math.sqrt(1 - zeta * zeta))
    assert gamma == pytest.approx(exact, rel=1e-8)
    assert omega == pytest.approx(wn * math.sqrt(1 - 2 * zeta * zeta), rel=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 5), st.floats(0.001, 0.5))
def test_discrete_hinf_norm_bounds_the_unit_circle(seed, n, Ts):
    rng = np.random.default_rng(seed)
    sysd = ct.c2d(random_ss(rng, n, stable=True), Ts, "zoh")
    gamma, omega = hinf_norm(sysd)
    w = np.linspace(0.0, math.pi / Ts, 20001)
    grid = np.abs(sysd.frequency_response(w).complex.ravel())
    assert grid.max() <= gamma * (1 + 1e-8)
    assert 0.0 <= omega <= math.pi / Ts * (1 + 1e-12)
    assert abs(freqresp(sysd, [omega])[0]) == pytest.approx(gamma, rel=1e-8)
    assert float(ct.linfnorm(sysd, tol=1e-6)[0]) == pytest.approx(gamma, rel=1e-5)


def test_discrete_hinf_norm_of_unstable_systems_is_infinite():
    assert hinf_norm(ct.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]], 0.1)) == (math.inf, 0.0)
    assert hinf_norm(ct.ss([[-1.5]], [[1.0]], [[1.0]], [[0.0]], True)) == (math.inf, 0.0)


# --------------------------------------------------------------------------- margins

def _stable_loop(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4))
    G = ct.ss(rng.normal(size=(n, n)) * 2, rng.normal(size=(n, 1)), rng.normal(size=(1, n)), 0)
    assume(np.linalg.matrix_rank(ct.ctrb(G.A, G.B)) == n and np.linalg.matrix_rank(ct.obsv(G.A, G.C)) == n)
    try:
        K = observer_controller(G, -1 - np.arange(n) * 0.7, -4 - np.arange(n) * 0.9)
    except Exception:  # noqa: BLE001 - placement failure on an ill-conditioned draw
        assume(False)
    assume(is_stable(closed_loop_system(G, K).A))
    return G, K


@st.composite
def unstable_loops(draw):
    """(G, K): an open-loop unstable plant G(s) = b s N(s)/D(s) of order 2..4 and an observer-based K placing
    every closed-loop pole on the negative real axis at or left of -0.5.  Built, not filtered, so that:
    * the loop is stable (separation principle: the poles of A - B F and A - L C);
    * a finite lower gain margin 0 < k_low < 1 exists: at k -> 0 the closed loop has G's unstable pole, at
      k = 1 it is stable, so some pole crosses the axis in between;
    * it crosses at a finite nonzero frequency, i.e. at a phase crossover (Im L = 0, Re L < 0), the case
      loop_margins searches: G(0) = 0 keeps the closed-loop polynomial's value at s = 0 fixed (D_G(0) D_K(0),
      nonzero as the loop at k = 1 is stable), and L strictly proper keeps its degree;
    * G is minimal: its zeros (0 and 10..30 rad/s, either sign) lie apart from its poles (0.2..8 rad/s)."""
    n = draw(st.integers(2, 4))
    mag = st.floats(0.2, 8.0)
    poles = [complex(draw(mag))]                      # the unstable pole
    while len(poles) < n:
        if n - len(poles) >= 2 and draw(st.booleans()):
            r, ang = draw(mag), draw(st.floats(0.2, 2.9))  # a complex pair in either half-plane
            poles += [r * complex(math.cos(ang), math.sin(ang)), r * complex(math.cos(ang), -math.sin(ang))]
        else:
            poles.append(complex(draw(mag) * draw(st.sampled_from([-1.0, 1.0]))))
    extra = draw(st.lists(st.floats(10.0, 30.0), max_size=n - 2))
    zeros = [0.0] + [z * draw(st.sampled_from([-1.0, 1.0])) for z in extra]
    gain = draw(st.floats(0.5, 20.0)) * draw(st.sampled_from([-1.0, 1.0]))
    G = ct.ss(ct.zpk(zeros, poles, gain))
    gaps = st.lists(st.floats(0.3, 2.0), min_size=n, max_size=n)
    state = -0.5 - np.cumsum(draw(gaps))             # distinct, so that ct.place can place them
    observer = -2.0 - 2 * np.cumsum(draw(gaps))
    return G, observer_controller(G, state, observer)


@settings(max_examples=25, deadline=None)
@given(unstable_loops())
def test_gain_margins_are_the_destabilising_factors(loop):
    # every example asserts: k_low is finite by construction (unstable_loops), k_high where loop_margins finds
    # one.  Each margin k is checked just inside (stable) and just outside (unstable) by the relative step
    # delta = min(1e-3, |log k|/4), which keeps the inside point between k and 1 when k is within 0.4 % of 1.
    # A crossing pole goes from the axis at k to Re <= -0.5 at k = 1, so at delta it lies about
    # delta k |d lambda/dk| >= delta * 0.5/|log k| off the axis (first order), far beyond the stability
    # tolerance 1e-9 ||A_cl||.  Between the margins the loop is stable: a log grid checks there is no nearer
    # destabilising factor that loop_margins missed.
    G, K = loop
    assert is_stable(closed_loop_system(G, K).A)
    m = loop_margins(G, K)
    assert 0 < m.gain_margin_low < 1 < m.gain_margin_high
    steps = {}
    for k, inside in ((m.gain_margin_low, 1.0), (m.gain_margin_high, -1.0)):
        if math.isinf(k):
            continue
        delta = min(1e-3, abs(math.log(k)) / 4)
        steps[k] = delta
        assert is_stable(closed_loop_system(G, K * (k * (1 + inside * delta))).A), (k, "inside")
        assert not is_stable(closed_loop_system(G, K * (k * (1 - inside * delta))).A), (k, "outside")
    lo = m.gain_margin_low * (1 + steps[m.gain_margin_low])
    hi = m.gain_margin_high * (1 - steps[m.gain_margin_high]) if m.gain_margin_high in steps else 1e3
    for k in np.geomspace(lo, hi, 9):
        assert is_stable(closed_loop_system(G, K * k).A), (k, "between the margins")


def test_margins_agree_with_control_stability_margins():
    import derive
    G = derive.linear_plant(derive.load_parameters().nominal, "nominal").ss
    K = observer_controller(G, [-8, -9, -3], [-20, -21, -22])
    m = loop_margins(G, K)
    gm, pm, *_ = ct.stability_margins(ct.series(K, G))
    assert 20 * math.log10(gm) == pytest.approx(m.gain_margin_db, abs=1e-5)
    assert pm == pytest.approx(m.phase_margin_deg, abs=1e-5)
    assert 0 < m.gain_margin_low < 1 < m.gain_margin_high


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.integers(0, 100_000), st.sampled_from([0.0, 0.5, -0.5]))
def test_disk_margin_against_control_disk_margins(seed, skew):
    G, K = _stable_loop(seed)
    alpha = disk_margin(G, K, skew)
    L = ct.series(K, G)
    w = np.logspace(-3, 4, 20000)
    dm, dgm, dpm = ct.disk_margins(L, w, skew=skew)
    # python-control evaluates on the grid: its minimum over the grid cannot be below the exact value;
    # alpha = 1/gamma with the norm bracketed in [gamma, (1 + 2 rtol) gamma], rtol = 1e-9 (hinf_norm), so
    # the exact value is at least alpha / (1 + 2e-9)
    assert dm >= alpha / (1 + 2e-9)
    assert dm == pytest.approx(alpha, rel=1e-3)
    lo, hi = disk_gain_margin(alpha, skew)
    assert lo < 1 < hi
    if math.isfinite(hi) and math.isfinite(dgm):
        assert 20 * math.log10(min(1 / lo, hi)) == pytest.approx(dgm, rel=2e-3, abs=1e-6)
    if math.isfinite(dpm):
        assert disk_phase_margin_deg(alpha, skew) == pytest.approx(dpm, rel=2e-3, abs=1e-6)


def test_disk_margin_of_an_unstable_loop_is_zero():
    G = ct.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]])
    assert disk_margin(G, ct.ss([], [], [], [[0.5]])) == 0.0
    assert disk_margin(G, ct.ss([], [], [], [[3.0]])) > 0.0
    assert disk_phase_margin_deg(2 * math.tan(math.radians(30))) == pytest.approx(60.0)


# --------------------------------------------------------------------------- zpk

@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(0, 6))
def test_zpk_round_trip(seed, n):
    rng = np.random.default_rng(seed)
    sys = random_ss(rng, n) if n else ct.ss([], [], [], rng.normal(size=(1, 1)))
    z, p, k = ss_zpk(sys)
    assert np.allclose(np.sort_complex(p), np.sort_complex(np.linalg.eigvals(sys.A)) if n else p)
    back = zpk_to_ss(z, p, k)
    s = 1j * np.logspace(-1, 1, 11) + 0.37
    ref = evalfr(sys, s)
    assert np.allclose(evalfr(back, s), ref, rtol=1e-6, atol=1e-9 * (1 + np.max(np.abs(ref))))


def test_zpk_minimal_drops_cancelling_pairs():
    # (s + 1)/((s + 1)(s + 2)) realised with both modes
    sys = ct.ss([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]], [[0.0, 1.0]], [[0.0]])
    z, p, k = ss_zpk(sys, minimal_tol=1e-9)
    assert z.size == 0 and np.allclose(p, [-2.0]) and k == pytest.approx(1.0)
    z, p, k = ss_zpk(sys)
    assert p.size == 2


# --------------------------------------------------------------------------- stability

def test_stability_classification():
    st_ = classify_poles(np.diag([-1.0, -2.0]))
    assert st_.stable and not st_.marginal and st_.abscissa == -1.0 and st_.boundary_poles == 0
    st_ = classify_poles(np.diag([0.0, -2.0]))          # a semisimple pole at s = 0
    assert not st_.stable and st_.marginal and st_.boundary_poles == 1 and st_.abscissa_off_boundary == -2.0
    st_ = classify_poles(np.array([[0.0, 1.0], [0.0, 0.0]]))   # a double integrator (Jordan block)
    assert not st_.stable and not st_.marginal and st_.boundary_poles == 2
    st_ = classify_poles(np.diag([1e-12, -1.0]))       # within the tolerance of the axis
    assert not st_.stable and st_.marginal
    st_ = classify_poles(np.diag([0.1, -1.0]))
    assert not st_.stable and not st_.marginal
    tol = stability_tolerance(np.diag([-1.0]))
    assert tol == pytest.approx(1e-9)
    assert not is_stable(np.diag([-0.5 * tol])) and is_stable(np.diag([-2 * tol]))
    assert is_stable(np.zeros((0, 0)))


def test_discrete_stability_classification():
    assert is_stable(np.diag([0.5, -0.9]), dt=0.01)
    st_ = classify_poles(np.diag([1.0, 0.5]), dt=0.01)     # a semisimple pole at z = 1
    assert not st_.stable and st_.marginal and st_.abscissa == 1.0 and st_.abscissa_off_boundary == 0.5
    st_ = classify_poles(np.array([[-1.0, 1.0], [0.0, -1.0]]), dt=True)   # a Jordan block at z = -1
    assert not st_.stable and not st_.marginal
    assert not is_stable(np.diag([1.2]), dt=0.1)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 6))
def test_stability_agrees_with_the_spectrum_of_random_loops(seed, n):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    ev = np.linalg.eigvals(A)
    assume(np.min(np.abs(ev.real)) > 1e-6)
    assert is_stable(A) == bool(np.all(ev.real < 0))
    Ad = A / (np.max(np.abs(ev)) * rng.uniform(0.5, 1.5))
    evd = np.linalg.eigvals(Ad)
    assume(np.min(np.abs(np.abs(evd) - 1)) > 1e-6)
    assert is_stable(Ad, dt=0.01) == bool(np.all(np.abs(evd) < 1))


def test_ss_zpk_of_a_discrete_system_factorises_its_z_transfer_function():
    import control as ct
    import numpy as np
    from derive.lti import ss_zpk
    Kd = ct.sample_system(ct.ss(ct.zpk([-0.1115, -6.093], [-16.73, 0.04253], -1581.5)), 0.01, "tustin")
    zeros, poles, gain = ss_zpk(Kd)
    z = np.exp(1j * np.linspace(0.01, 3.0, 7))
    ref = np.array([complex(np.squeeze(Kd(zz))) for zz in z])
    got = gain * np.prod(z[:, None] - zeros[None, :], axis=1) / np.prod(z[:, None] - poles[None, :], axis=1)
    assert np.allclose(got, ref, rtol=1e-9)
    assert np.allclose(np.sort(np.abs(poles)), np.sort(np.abs(np.linalg.eigvals(Kd.A))))



@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 5), st.integers(0, 2), st.sampled_from([None, 40.0]))
def test_ss_zpk_with_the_tustin_roots_matches_the_gain_of_the_bilinear_map(seed, n, rel_degree, prewarp):
    # K(s) = k prod(s - z_i)/prod(s - p_j), s = c (z - 1)/(z + 1):
    # K_d(z) = k prod(c - z_i)/prod(c - p_j) * prod(z - z_i')/prod(z - p_j') * (z + 1)^(n - m),
    # z' = (c + z)/(c - z) (Astrom & Wittenmark, Computer-Controlled Systems, section 8.2)
    rng = np.random.default_rng(seed)
    m = max(n - rel_degree, 0)
    zc, pc = -rng.uniform(0.1, 30.0, m), -rng.uniform(0.1, 30.0, n)
    k = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-2, 4)
    ts = 0.01
    c = 2.0 / ts if prewarp is None else prewarp / math.tan(prewarp * ts / 2)
    Kd = ct.sample_system(zpk_to_ss(zc, pc, k), ts, "tustin", prewarp_frequency=prewarp)
    zd = np.concatenate([(c + zc) / (c - zc), -np.ones(n - m)])
    pd = (c + pc) / (c - pc)
    zeros, poles, gain = ss_zpk(Kd, zeros=zd, poles=pd)
    assert np.array_equal(zeros, zd) and np.array_equal(poles, pd)
    assert gain == pytest.approx(k * np.prod(c - zc) / np.prod(c - pc), rel=1e-9)
    assert ss_zpk(Kd)[2] == pytest.approx(gain, rel=1e-6)   # the same rational function, its own roots
    with pytest.raises(InputError, match="ss_zpk: expected both zeros and poles or neither but found only zeros"):
        ss_zpk(Kd, zeros=zd)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 5), st.sampled_from([None, 40.0, 250.0]))
def test_tustin_roots_are_the_roots_of_control_sample_system(seed, n, prewarp):
    rng = np.random.default_rng(seed)
    zc, pc = -rng.uniform(0.1, 30.0, n - 1), -rng.uniform(0.1, 30.0, n)
    K = zpk_to_ss(zc, pc, 2.5)
    Kd = ct.sample_system(K, 0.01, "tustin", prewarp_frequency=prewarp)
    zd, pd = tustin_roots(zc, pc, 0.01, prewarp)
    assert np.allclose(np.sort_complex(pd), np.sort_complex(np.linalg.eigvals(Kd.A)), rtol=1e-9, atol=1e-12)
    assert len(zd) == n and zd[-1] == -1.0                       # the zero at infinity goes to z = -1
    assert np.allclose(np.sort_complex(zd), np.sort_complex(np.asarray(ct.zeros(Kd), complex)), rtol=1e-7, atol=1e-9)
    if prewarp is not None:                                      # prewarped: exact at w0
        assert complex(Kd(np.exp(1j * prewarp * 0.01))) == pytest.approx(complex(K(1j * prewarp)), rel=1e-9)
    assert tustin_constant(0.01) == 200.0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 5), st.sampled_from([1e-3, 0.01, 0.1]))
def test_tustin_matrices_are_the_bilinear_image_of_scipy_and_of_the_frequency_map(seed, n, ts):
    import scipy.signal

    rng = np.random.default_rng(seed)
    K = random_ss(rng, n)
    A, B, C, D = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    A = A * 10.0 ** rng.uniform(-1, 3)                    # poles from well below to beyond 2/Ts
    M = np.eye(n) - A * ts / 2
    assume(np.linalg.cond(M) < 1e8)
    mine = tustin_matrices(A, B, C, D, ts)
    ref = scipy.signal.cont2discrete((A, B, C, D), ts, method="bilinear")[:4]
    # both solve M X = R by LU with partial pivoting (backward stable, growth <= 2^(n-1)): each
    # within cond(M) 2^(n-1) 3n u of the exact X, so within twice that of each other
    bound = 2 * np.linalg.cond(M) * 2 ** (n - 1) * 3 * n * _U
    for name, x, y in zip("ABC", mine[:3], ref[:3]):
        assert np.linalg.norm(x - y) <= bound * np.linalg.norm(y) + 1e-300, name
    # D_d = D + C B_d / 2: B_d's difference through C, plus the rounding of the product and the sum
    cb = 0.5 * np.linalg.norm(C) * np.linalg.norm(ref[1])
    assert np.linalg.norm(mine[3] - ref[3]) <= cb * bound + 2 * (n + 1) * _U * (np.linalg.norm(D) + cb) + 1e-300
    # Tustin's rule: K_d(exp(j w Ts)) = K(j (2/Ts) tan(w Ts/2)), from the frequency responses (a check of
    # the map itself, with a loose tolerance far above the matrices' rounding, which is bounded above)
    w = np.linspace(0.05, 0.95, 7) * math.pi / ts
    Kd = ct.ss(*mine, dt=ts)
    for wk in w:
        s = 1j * (2 / ts) * math.tan(wk * ts / 2)
        want = complex((C @ np.linalg.solve(s * np.eye(n) - A, B) + D)[0, 0])
        assert complex(np.squeeze(Kd(np.exp(1j * wk * ts)))) == pytest.approx(want, rel=1e-6 * np.linalg.cond(M),
                                                                             abs=1e-9)


_U = np.finfo(float).eps / 2  # unit roundoff of float64


def _mp_gain(A, B, C, D):
    """w -> sigma_max(G(jw)) = ||C (jwI - A)^-1 B + D||_2 (one input) in the current mpmath precision."""
    A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (A, B, C, D))
    n = A.rows

    def gain(w):
        y = C * mp.lu_solve(mp.mpc(0, w) * mp.eye(n) - A, B) + D
        return mp.sqrt(sum(abs(y[i, 0]) ** 2 for i in range(y.rows)))
    return gain


def _mp_hamiltonian_eigs(A, B, C, D, level):
    """Eigenvalues (mpmath) and ||H||_F of the Hamiltonian of level `level` (Zhou, Doyle & Glover 1996,
    section 4.4): for stable A and level > ||D||, ||G||inf < level iff none lies on the imaginary axis."""
    A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (A, B, C, D))
    n, g = A.rows, mp.mpf(level)
    Ri = (g ** 2 * mp.eye(D.cols) - D.T * D) ** -1
    Ah, top = A + B * Ri * D.T * C, B * Ri * B.T
    Q = C.T * (mp.eye(D.rows) + D * Ri * D.T) * C
    H = mp.zeros(2 * n, 2 * n)
    for i in range(n):
        for j in range(n):
            H[i, j], H[i, n + j], H[n + i, j], H[n + i, n + j] = Ah[i, j], top[i, j], -Q[i, j], -Ah[j, i]
    return mp.eig(H, left=False, right=False), mp.mnorm(H, "f")


def _lu_rounding(A, B, C, D, w):
    """First-order relative error bound of sigma_max(G(jw)) computed by an LU solve (partial pivoting)
    of (jwI - A) X = B: Higham 2002, Theorem 9.4, |dM| <= gamma_3n |L||U| (>= |M|, which covers forming
    M too), then C X + D (gamma_n |C||X|) and the 2-norm of the column (2 u)."""
    n = A.shape[0]
    M = 1j * w * np.eye(n) - A
    P, L, U = sla.lu(M)
    X, Y = np.linalg.solve(M, B), np.linalg.solve(M.T, C.T).T      # (jwI - A)^-1 B and C (jwI - A)^-1
    G = C @ X + D
    bound = np.abs(Y) @ P @ (np.abs(L) @ np.abs(U)) @ np.abs(X) + np.abs(C) @ np.abs(X) + np.abs(D)
    g = (3 * n + 1) * _U / (1 - (3 * n + 1) * _U)
    return g * np.linalg.norm(bound, 2) / np.linalg.norm(G, 2) + 2 * _U


def test_hinf_norm_where_ab13dd_overestimates():
    # a nearly flat (all-pass like) weighted closed loop met in the Riccati bisection on load case 4: its
    # exact gain falls by 3e-10 (relative) from w = 0, where it peaks, to 10 rad/s, about the rounding of
    # a double evaluation on the given realisation (a dense double grid peaks at 1.3 rad/s).  AB13DD (control.linfnorm) overestimates the norm by
    # an amount rounding decides (4.6e-6 to 6.3e-6 at w = 0 on some BLAS kernels, 2e-8 at w = 3.26 on
    # Haswell); a verified level was rejected because of it.  Whatever AB13DD does, hinf_norm promises (norms.py):
    # the norm lies in [gamma, (1 + 2 rtol) gamma] and |G(j omega)| = gamma.  Checked with exact data in
    # 30-digit arithmetic, independently of AB13DD, of LAPACK and of hinf_norm's algorithm:
    # * upper end: the Hamiltonian of level (1 + 2 rtol) gamma has no imaginary-axis eigenvalue (Boyd,
    #   Balakrishnan & Kabamba 1989; Zhou, Doyle & Glover 1996, sec. 4.4).  In 30 digits an eigenvalue on
    #   the axis comes out with |Re| of the order of 1e-30 ||H|| kappa, or (1e-30 ||H||^2)^(1/2) when double
    #   (a tangency; Golub & Van Loan 2013, sec. 7.2), far below the threshold 1e-12 ||H||_F used;
    # * the same through the gain: an exact local maximisation of the gain around the peak of a dense grid
    #   (a lower bound on the norm) stays below (1 + 2 rtol) gamma;
    # * lower end: gamma is the gain at omega up to the rounding of its double evaluation, whose first-order
    #   bound eta (Higham 2002, Thm 9.4, _lu_rounding) is taken over the given and the balanced realisation
    #   (hinf_norm evaluates on the balanced one): an overestimate such as AB13DD's exceeds it.
    from pathlib import Path
    import json
    d = json.loads((Path(__file__).parent / "data" / "ab13dd_overestimate.json").read_text())
    sys = ct.ss(*(np.array(d[k], float) for k in "ABCD"))
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    rtol = 1e-9
    gamma, omega = hinf_norm(sys, rtol=rtol)
    assert math.isfinite(gamma) and math.isfinite(omega)
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)   # powers of 2: an exact similarity
    balanced = ((A * sc[None, :]) / sc[:, None], B / sc[:, None], C * sc[None, :], D)
    eta = max(_lu_rounding(A, B, C, D, omega), _lu_rounding(*balanced, omega))
    with mp.workdps(30):
        gain = _mp_gain(*balanced)
        attained = gain(omega)
        assert gamma <= attained * (1 + eta)                             # gamma is attained at omega
        w = np.concatenate([[0.0], np.logspace(-8, 6, 20001)])           # the grid only locates the peak
        k = int(np.argmax(sigma_max(balanced, w)))
        lo, hi = mp.mpf(w[max(k - 1, 0)]), mp.mpf(w[min(k + 1, w.size - 1)])
        phi = (mp.sqrt(5) - 1) / 2
        for _ in range(40):                                              # golden section: lo, hi -> the peak
            a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
            lo, hi = (a, hi) if gain(a) < gain(b) else (lo, b)
        peak = max(gain(lo), gain(hi), gain(mp.mpf(w[k])), gain(0), attained)   # each <= ||G||inf
        assert peak <= (1 + 2 * rtol) * gamma
        assert (1 + 2 * rtol) * gamma > float(np.linalg.norm(D, 2))     # the Hamiltonian test applies
        eigs, size = _mp_hamiltonian_eigs(*balanced, (1 + 2 * rtol) * gamma)
        nearest = min(abs(e.real) for e in eigs)
        assert nearest > mp.mpf(10) ** -12 * size, f"axis eigenvalue: ||G||inf >= (1 + 2 rtol) gamma = {gamma}"


@settings(max_examples=60, deadline=None)
@given(st.floats(0.02, 0.6), st.floats(-2.0, 3.0), st.floats(0.5, 1.5), st.floats(0.5, 1.5))
def test_zoom_peak_finds_the_resonance_peak_within_its_bracket(zeta, log_wn, left, right):
    # 1 / (s^2 + 2 zeta wn s + wn^2): peak at wn sqrt(1 - 2 zeta^2), height 1 / (2 zeta sqrt(1 - zeta^2) wn^2)
    # (zeta < 1/sqrt(2)); any bracket around the peak on which the gain is unimodal
    from derive.lti.norms import _zoom_peak
    wn = 10.0 ** log_wn
    wp = wn * math.sqrt(1 - 2 * zeta * zeta)
    height = 1.0 / (2 * zeta * math.sqrt(1 - zeta * zeta) * wn * wn)
    A = np.array([[0.0, 1.0], [-wn * wn, -2 * zeta * wn]])
    B, C, D = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    a, b = wp * (1 - 0.3 * left), wp * (1 + 0.3 * right)
    g, w = _zoom_peak(A, B, C, D, a, b)
    assert a <= w <= b
    # the final bracket (1e-10 b), or the top's flatness: there g = g_p (1 - O((dw / (zeta wp))^2)), so rounding
    # (eps g) leaves the argmax undecided within about sqrt(eps) zeta wp
    assert abs(w - wp) <= 1e-10 * b + 10 * math.sqrt(np.finfo(float).eps) * zeta * wp
    assert g <= height * (1 + 1e-12) and g >= height * (1 - 1e-10)
