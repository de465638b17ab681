"""The proof over the continuous load box (synth.fixed.box_proof), checked against an independent
discretisation (tests/sampled_reference.py: matrix exponentials of the augmented matrix, the loop
closed by hand) on dense grids of the box.

The controller: the order-2 design of the sampled loop at Ts = 10 ms with the board's computation
delay 0.7 ms and the nominal budget ||KS||inf <= 3000 V/rad, stored in
tests/data/order2_ts10ms_tau0p7ms.json, written by

    flywheel-bike synth --method fixed --ts 0.01 --compute-delay 0.0007 --order 2 \\
        --out tests/data/order2_ts10ms_tau0p7ms.json

(the discrete K_d with dt = 0.01 s).  Its gain scaled by k is the family near the stability
boundary: the loop loses stability as k falls below about 0.704, first at the box corner 10 kg,
h_b = 0.16 m.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from derive.controllers import load_controller
from derive.linearize import linear_plant, matrices
from derive.loadbox import LoadBox, load_box_of
from derive.lti.sampling import zoh_delayed
from derive.params import load_parameters
from synth.fixed import box_proof
from synth.fixed.sampled import sampled_spec
from validate.cli import main

from sampled_reference import U, GAMMA, delayed_zoh, response_condition, sampled_loop_matrix, \
    spectral_radius_with_bound

TS, TAU = 0.01, 0.0007
DESIGN = Path(__file__).parent / "data" / "order2_ts10ms_tau0p7ms.json"
PS = load_parameters()
BOX = load_box_of(PS)
SPEC = sampled_spec(TS, compute_delay=TAU)


def _design():
    return load_controller(str(DESIGN)).ss


def _scaled(k):
    K = _design()
    return ct.ss(K.A, K.B, k * K.C, k * K.D, K.dt)


def _radius(K, m, h, box=BOX):
    """(rho, delta): spectral radius of the independent sampled loop at (m, h) and its error bound."""
    G = linear_plant(box.parameters(PS.nominal, m, h, validate=False)).ss
    return spectral_radius_with_bound(sampled_loop_matrix(G, K, TS, TAU))


def _s_peak(K, m, h, w):
    """max |S| over the frequencies w (rad/s) of the independent loop at (m, h), and its relative error bound."""
    G = linear_plant(BOX.parameters(PS.nominal, m, h, validate=False)).ss
    phi, g0, g1 = delayed_zoh(G, TS, TAU)
    n = phi.shape[0]
    Ad = np.block([[phi, g1], [np.zeros((1, n)), np.zeros((1, 1))]])
    Bd = np.vstack([g0, np.ones((1, 1))])
    Cd = np.hstack([np.asarray(G.C, float), np.zeros((1, 1))])
    Gd = ct.ss(Ad, Bd, Cd, np.zeros((1, 1)), dt=TS)
    z = np.exp(1j * np.asarray(w, float) * TS)
    g = np.asarray(Gd(z), complex).reshape(-1)
    k = np.asarray(K(z), complex).reshape(-1)
    s = np.abs(1.0 / (1.0 + g * k))
    i = int(np.argmax(s))
    # relative error of G K (both responses) times |L S|: the error of |S|
    cond = response_condition(Gd, z[i]) + response_condition(K, z[i])
    return float(s[i]), GAMMA * U * cond * abs(g[i] * k[i]) * s[i]


def test_closed_form_plant_is_the_delayed_zoh_plant():
    # the module's closed form (partial fractions with the exact factor z - 1) against the
    # one implementation of the ZOH plant with a delay (matrix exponentials): both are exact
    # to about 1e-12 relative here; 1e-8 leaves room for the conditioning of either
    for tau in (0.0, TAU, 0.004, TS, 0.0127):
        for m, h in ((0.0, 0.05), (10.0, 0.16), (3.0, 0.1)):
            p = BOX.parameters(PS.nominal, m, h)
            A, B, _ = matrices(p)
            Ad, Bd, Cd = zoh_delayed(A, B, np.array([[1.0, 0.0, 0.0]]), TS, tau)
            for th in (1e-4, 0.05, 0.9, 2.5, math.pi):
                z = np.exp(1j * th)
                ref = complex((Cd @ np.linalg.solve(z * np.eye(Ad.shape[0]) - Ad, Bd))[0, 0])
                got = box_proof.plant_response(p, z, TS, tau)
                assert abs(got - ref) <= 1e-8 * abs(ref), (tau, m, h, th, got, ref)


def _random_pieces(rng, count, theta_lo, samples):
    """``count`` pieces of the branch and bound's size (1/16 of the load range, 1/64 of h_b's, an arc
    of pi/64 from ``theta_lo`` up) at random places, each with ``samples`` random points of it:
    ``[((cell, a, b), [(m, h, theta), ...]), ...]``."""
    (m_lo, m_hi), (h_lo, h_hi) = BOX.bounds
    dm, dh, da = (m_hi - m_lo) / 16, (h_hi - h_lo) / 64, math.pi / 64
    out = []
    for _ in range(count):
        m0, h0 = rng.uniform(m_lo, m_hi - dm), rng.uniform(h_lo, h_hi - dh)
        a = rng.uniform(theta_lo, math.pi - da)
        points = [(rng.uniform(m0, m0 + dm), rng.uniform(h0, h0 + dh), rng.uniform(a, a + da))
                  for _ in range(samples)]
        out.append(((((m0, m0 + dm), (h0, h0 + dh)), a, a + da), points))
    return out


@pytest.mark.parametrize("tau", [0.0, TAU, 0.004])
def test_series_enclosure_of_the_plant_holds_on_pieces_and_is_narrower_at_high_frequency(tau):
    # the plant over a piece (cell x arc) from its series in the coefficients of D (no roots, no
    # cancelling terms) against the independent delayed ZOH plant at random points of the piece;
    # at theta >= 0.5 (50 rad/s at Ts = 10 ms) it is narrower than the sum over the roots
    prob = box_proof._Problem(PS, BOX, _design(), TS, tau)
    checked = 0
    for (cell, a, b), points in _random_pieces(np.random.default_rng(7), 24, 0.3, 6):
        plant = prob.cell(cell)
        assert plant.ok, cell
        over, _, _, _, series = plant.terms
        z, _, _, pz, _, _, _ = prob.arc(a, b)
        value = box_proof._series_value(series, prob.arc_series(a, b))
        assert value is not None, (cell, a)
        S2 = value[0]
        G2 = pz * S2
        for m, h, th in points:
            A, B, _ = matrices(BOX.parameters(PS.nominal, m, h, validate=False))
            Gd = ct.ss(*zoh_delayed(A, B, np.array([[1.0, 0.0, 0.0]]), TS, tau), np.zeros((1, 1)), dt=TS)
            zp = np.exp(1j * th)
            ref = complex(np.asarray(Gd(zp)).squeeze())
            bound = GAMMA * U * response_condition(Gd, zp) * abs(ref)
            mid = complex(float(G2.real.mid()), float(G2.imag.mid()))
            assert abs(ref - mid) <= math.hypot(float(G2.real.rad()), float(G2.imag.rad())) + bound, \
                (cell, th, ref, G2)
            checked += 1
        if a >= 0.5:
            S = 0
            for mu, w, *_ in over:
                S = S + w / (z - mu)
            assert box_proof._width(S2) < box_proof._width(S), (cell, a, S2, S)
    assert checked == 24 * 6


def test_series_derivatives_of_the_plant_hold_on_pieces():
    # dS/dz, dS/d(load mass), dS/dh_b over a piece from the series against the same derivatives at
    # random points of it from the other path: the sum over the isolated roots with their
    # derivatives (at a point its balls are narrow)
    prob = box_proof._Problem(PS, BOX, _design(), TS, TAU)
    checked = 0
    for (cell, a, b), points in _random_pieces(np.random.default_rng(11), 16, 0.15, 4):
        plant = prob.cell(cell)
        arc = prob.arc_series(a, b)
        value = box_proof._series_value(plant.terms[4], arc)
        if value is None:          # the series does not converge on this piece: nothing to check
            continue
        derivs = box_proof._series_derivatives(plant.terms[4], arc, value[1])
        assert derivs is not None
        for m, h, th in points:
            terms = box_proof._plant_terms(prob.model, prob.other, box_proof.arb(m), box_proof.arb(h), TS,
                                           prob.f, grads=True)
            zp = box_proof.acb(0, th).exp()
            dz = dmass = dheight = 0
            for mu, w, ((dmu0, dw0), (dmu1, dw1)) in terms:
                r = 1 / (zp - mu)
                dz, dmass, dheight = (dz - w * r * r, dmass + dw0 * r + dmu0 * w * r * r,
                                      dheight + dw1 * r + dmu1 * w * r * r)
            for name, got, ref in zip(("d/dz", "d/dm", "d/dh"), derivs, (dz, dmass, dheight)):
                assert got.overlaps(ref), (name, cell, th, got, ref)
            checked += 1
    assert checked >= 40


@pytest.mark.parametrize("k", [0.75, 2.0])
def test_lower_bound_of_the_return_difference_holds_on_pieces(k):
    # the bound of a piece (cheap and tight: the series, the radial bound) against |1 + G_d K_d| at
    # random points of it, both responses from the independent discretisation, with their error
    # bounds; pieces from z = 1 (the root sum alone) to the Nyquist angle.  At high frequencies the
    # tight bound lies within a few 1e-4 of |1 + L| at a point, so a bound that were too high by
    # more than that would fail here
    K = _scaled(k)
    prob = box_proof._Problem(PS, BOX, K, TS, TAU)
    bounded = 0
    for (cell, a, b), points in _random_pieces(np.random.default_rng(5), 24, 0.0, 3):
        for enough in (math.inf, 0.0):       # the cheap bound alone, and the tight one
            lower, _, _ = prob.F(cell, a, b, enough=enough)
            if lower is None or not lower > 0:
                continue
            bounded += 1
            lo = float(lower)
            for m, h, th in points:
                A, B, _ = matrices(BOX.parameters(PS.nominal, m, h, validate=False))
                Gd = ct.ss(*zoh_delayed(A, B, np.array([[1.0, 0.0, 0.0]]), TS, TAU), np.zeros((1, 1)), dt=TS)
                zp = np.exp(1j * th)
                g, kz = complex(np.asarray(Gd(zp)).squeeze()), complex(np.asarray(K(zp)).squeeze())
                err = GAMMA * U * (response_condition(Gd, zp) + response_condition(K, zp)) * abs(g * kz)
                assert abs(1 + g * kz) + err >= lo, (cell, th, abs(1 + g * kz), lo, enough)
    assert bounded >= 30


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0])
def test_point_spectral_radius_encloses_the_eigenvalues(k):
    # the isolated roots of the characteristic polynomial against the eigenvalues of the
    # independently built loop matrix, each with its error bound
    K = _scaled(k)
    prob = box_proof._Problem(PS, BOX, K, TS, TAU)
    for m, h in ((0.0, 0.05), (10.0, 0.16), (5.0, 0.1)):
        lo, hi = prob.point_radius(m, h)
        rho, delta = _radius(K, m, h)
        assert lo <= hi and lo <= rho + delta and rho - delta <= hi, (m, h, lo, hi, rho, delta)


def test_the_boundary_gain_is_first_crossed_at_the_heavy_high_corner():
    # the statement: between gains 0.70 and 0.75, first at 10 kg, h_b = 0.16 m
    K = _design()
    lo, hi = 0.70, 0.75
    assert _radius(_scaled(lo), 10.0, 0.16)[0] - _radius(_scaled(lo), 10.0, 0.16)[1] > 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        rho, delta = _radius(_scaled(mid), 10.0, 0.16)
        if rho - delta > 1.0:
            lo = mid
        else:
            hi = mid
    assert 0.70 < lo < hi < 0.75
    # just above the corner's threshold every point of a 21 x 21 grid is stable: the corner is first
    Kc = _scaled(hi * 1.002)
    assert all(_radius(Kc, m, h)[0] < 1.0 for m, h in BOX.grid(21, 21))
    assert K is not None


@pytest.fixture(scope="module")
def sweep():
    """certify_box on the gain-scaled design (the ||S|| bound refined to 10 % only, to keep the suite's time)."""
    out = {}
    for k in (0.5, 0.7, 0.7035, 0.71, 0.75, 1.5, 2.0):
        out[k] = box_proof.certify_box(_scaled(k), PS, SPEC, rtol=0.1)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("k", [0.5, 0.7, 0.7035, 0.71, 0.75, 1.5, 2.0])
def test_proof_agrees_with_a_dense_grid_near_the_boundary(sweep, k):
    cert = sweep[k]
    K = _scaled(k)
    if cert.proven:
        # never a proof where the dense independent grid finds an unstable vehicle
        assert cert.witness is None and math.isfinite(cert.S_upper)
        # a 21 x 21 grid, denser than the certificate's 15 x 15 and off its points
        for m, h in BOX.grid(21, 21):
            rho, delta = _radius(K, m, h)
            assert rho - delta < 1.0, (m, h, rho)
        # S_upper bounds every sampled ||S||: a grid of the box and of the circle
        w = np.concatenate([np.geomspace(0.01, math.pi / TS * 0.999, 300)])
        for m, h in BOX.grid(7, 7):
            s, bound = _s_peak(K, m, h, w)
            assert cert.S_upper >= s - bound, (m, h, s, cert.S_upper)
        assert cert.S_lower <= cert.S_upper
    else:
        # a witness, unstable by the independent discretisation
        w = cert.witness
        assert w is not None, cert.reason
        assert BOX.contains(w.load_mass_kg, w.h_b_m)
        rho, delta = _radius(K, w.load_mass_kg, w.h_b_m)
        assert rho - delta > 1.0
        assert abs(rho - w.spectral_radius) <= delta + 1e-9
    # the text says proven only where it is
    assert ("proven Schur stable" in cert.text()) == cert.proven
    assert ("not proven" in cert.text()) == (not cert.proven)
    # below the corner's threshold (0.70408 by the bisection above) the loop is unstable there:
    # no proof; above it, near the boundary included, a proof
    assert cert.proven == (k > 0.7041)


@pytest.mark.slow
def test_branch_and_bound_alone_finds_a_small_unstable_region():
    # with the point probes (corners, centre, seeds) off, only the zero exclusion's failure near
    # the stability boundary leads to the witness.  Gain 0.7035: the loop is unstable only next to
    # the corner 10 kg, 0.16 m, a region under 5 % of the constructed box.  (The unstable set of
    # this family is a corner region at every gain from 0.3 to 20, over loads -8..60 kg and h_b
    # 0.01..0.4 m: no box of it has an unstable island between the grid's points, so the test
    # takes the grid and the probes away instead.)
    K = _scaled(0.7035)
    box = LoadBox((6.0, 10.0), (0.12, 0.16))
    unstable = [(m, h) for m, h in box.grid(41, 41) if _radius(K, m, h, box)[0] > 1.0]
    assert 0 < len(unstable) < 41 * 41 // 20
    cert = box_proof.certify_box(K, PS, SPEC, box=box, probe_points=False)
    assert not cert.proven and cert.witness is not None, cert.reason
    rho, delta = _radius(K, cert.witness.load_mass_kg, cert.witness.h_b_m, box)
    assert rho - delta > 1.0 and box.contains(cert.witness.load_mass_kg, cert.witness.h_b_m)


@pytest.mark.slow
def test_validate_certify_proves_the_order2_design_over_the_paper_box(capsys):
    # bar: --certify proves the order-2 design (Ts = 10 ms, tau = 0.7 ms) stable over the paper's
    # continuous box, with ||S||inf bounded from above beside the best sampled value
    assert main(["validate", "--controller", str(DESIGN), "--sampled", "--ts", "0.01", "--compute-delay",
                 "0.0007", "--certify", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    cert = data["certificate"]
    assert cert["proven"] is True and cert["witness"] is None
    assert cert["cells"] > 0 and cert["box"]["load_mass_kg"] == [0.0, 10.0] and cert["box"]["h_b_m"] == [0.05, 0.16]
    assert cert["S_lower"] <= cert["S_upper"]
    # the grid's worst case is a sampled value: the proof's bound holds it (up to the grid's rounding)
    assert cert["grid"]["S_inf"] <= cert["S_upper"] * (1 + 1e-9)
    # the bar on the worst case (the sampled design): <= 3.15; the proof bounds it from above
    assert cert["S_upper"] <= 3.15


def test_certify_needs_the_sampled_loop(capsys):
    assert main(["validate", "--controller", str(DESIGN), "--certify"]) == 2
    assert "--certify: the proof is of the sampled loop: add --sampled" in capsys.readouterr().err
    assert main(["validate", "--controller", str(DESIGN), "--sampled", "--ts", "0.005", "--certify"]) == 2
    assert "expected dt = Ts = 0.005 s" in capsys.readouterr().err
