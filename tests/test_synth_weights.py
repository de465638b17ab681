"""Tests of synth.weights: knobs, load-case cover, feasibility checks, generalised plant."""

import dataclasses

import numpy as np
import pytest

from derive import load_parameters, linear_plant
from derive.errors import AssumptionError, InputError, SystemTypeError
from derive.lti import closed_loop_poles, hinf_norm
from synth.weights import (WeightKnobs, default_weights, generalized_plant, multiplicative_spread,
                           weighted_objective, gamma_lower_bounds)
from tests.test_synth_analysis import observer_controller


@pytest.fixture(scope="module")
def setup():
    P = load_parameters()
    plants = [linear_plant(c.parameters, c.name).ss for c in P.cases]
    return P, plants, default_weights(P)


def test_weights_frozen_and_knob_values(setup):
    P, plants, W = setup
    with pytest.raises(dataclasses.FrozenInstanceError):
        W.W_S = None
    k = W.knobs
    assert abs(complex(W.W_S(0.0))) == pytest.approx(1 / k.peak_sensitivity)
    assert abs(float(W.W_S.D[0, 0])) == pytest.approx(1 / k.peak_sensitivity)
    # U_max = 15 V (parameter file); effort allowance tilt_scale/U_max between the drift and roll-off corners
    assert abs(complex(W.W_KS(0.0))) == pytest.approx(k.drift_gain * k.tilt_scale / 15.0)
    assert abs(float(W.W_KS.D[0, 0])) == pytest.approx(k.noise_rolloff_gain * k.tilt_scale / 15.0)
    mid = np.sqrt(k.drift_frequency * k.noise_rolloff_frequency)
    assert abs(complex(W.W_KS(1j * mid))) == pytest.approx(k.tilt_scale / 15.0, rel=0.1)
    assert abs(complex(W.W_T(1j * k.unmodelled_frequency))) == pytest.approx(1.0, rel=1e-9)
    for w in (W.W_S, W.W_KS, W.W_T):
        assert np.all(np.linalg.eigvals(w.A).real < 0)
    d = W.to_dict()
    assert set(d) == {"knobs", "u_max", "W_S", "W_KS", "W_T"}


def test_uncertainty_weight_covers_load_cases_on_dense_grid(setup):
    P, plants, W = setup
    w = np.logspace(-4, 5, 3000)
    f0 = np.array([complex(plants[0](1j * x)) for x in w])
    worst = np.zeros_like(w)
    for G in plants[1:]:
        fi = np.array([complex(G(1j * x)) for x in w])
        worst = np.maximum(worst, np.abs(fi / f0 - 1))
    wt = np.abs(np.array([complex(W.W_T(1j * x)) for x in w]))
    assert np.all(wt >= W.knobs.uncertainty_margin * worst * (1 - 1e-9))
    # the spread is real: the load cases change the plant by tens of percent
    assert 0.3 < worst.max() < 1.0
    assert np.allclose(multiplicative_spread(plants, w[::10]), worst[::10])


def test_infeasible_sensitivity_weight_is_rejected(setup):
    P, plants, W = setup
    with pytest.raises(AssumptionError, match=r"W_S\(0\) \* S\(0\) = 1\.111"):
        default_weights(P, WeightKnobs(peak_sensitivity=0.9))


def test_infeasible_effort_weight_is_rejected(setup):
    P, plants, W = setup
    # tilt_scale 0.02 rad: 0.02/15 * 860 V/rad > 1
    with pytest.raises(AssumptionError, match=r"W_KS\(p=6\.866\) / \|G_s\(p\)\| = 1\.[0-9]+"):
        default_weights(P, WeightKnobs(tilt_scale=0.02))


def test_bad_knobs():
    P = load_parameters()
    with pytest.raises(InputError, match="tilt_scale: expected a positive finite number but found -1"):
        default_weights(P, WeightKnobs(tilt_scale=-1))
    with pytest.raises(InputError, match=r"sensitivity_band: expected \(w_lo, w_hi\)"):
        default_weights(P, WeightKnobs(sensitivity_band=3))
    with pytest.raises(SystemTypeError, match="expected a ParameterSet"):
        default_weights(42)


def test_generalized_plant_layout_and_closed_loop(setup):
    P, plants, W = setup
    G = plants[0]
    Pg = generalized_plant(G, W)
    assert Pg.input_labels == ["w", "u"]
    assert Pg.output_labels == ["z_S", "z_KS", "z_T", "y"]
    K = observer_controller(G, [-5, -8, -12], [-20, -25, -30])
    cl = weighted_objective(G, K, W)
    assert np.all(np.linalg.eigvals(cl.A).real < 0)
    # independent: transfer functions evaluated pointwise, U = K (r - alpha)
    for x in (0.03, 1.0, 7.0, 60.0, 900.0):
        s = 1j * x
        g, k = complex(G(s)), complex(K(s))
        S = 1 / (1 + g * k)
        ref = np.array([W.W_S(s) * S, W.W_KS(s) * k * S, W.W_T(s) * g * k * S], complex)
        got = np.array([complex(cl[i, 0](s)) for i in range(3)])
        assert np.allclose(got, ref, rtol=1e-8, atol=1e-12)
    # python-control's own LFT (u = K y) agrees
    lft = Pg.lft(K)
    assert hinf_norm(lft)[0] == pytest.approx(hinf_norm(cl)[0], rel=1e-6)


def test_closed_loop_poles_match_architecture_formula(setup):
    P, plants, W = setup
    G = plants[0]
    K = observer_controller(G, [-5, -8, -12], [-20, -25, -30])
    A, B, C = G.A, G.B, G.C
    Acl = np.block([[A - B @ K.D @ C, B @ K.C], [-K.B @ C, K.A]])  # ARCHITECTURE.md
    assert np.allclose(np.sort_complex(closed_loop_poles(G, K)), np.sort_complex(np.linalg.eigvals(Acl)))


def test_gamma_lower_bounds_hold_for_a_stabilizing_controller(setup):
    P, plants, W = setup
    G = plants[0]
    K = observer_controller(G, [-5, -8, -12], [-20, -25, -30])
    g = hinf_norm(weighted_objective(G, K, W))[0]
    assert g >= max(gamma_lower_bounds(G, W).values())
