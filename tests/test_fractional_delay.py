"""A computation delay of any length: the sampled plant (derive.lti.sampling) and the design for it."""

import json
import math

import control as ct
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from derive import linear_plant, load_parameters
from derive.errors import InputError
from derive.lti import closed_loop_matrix
from derive.lti.sampling import delay_states, split_delay, zoh_delayed
from derive.loadbox import load_box_of
from mismatch import claim, known_mismatch
from validate.cli import main

PS = load_parameters()
G = linear_plant(PS.nominal, "nominal").ss
TS = 0.01


def _abc(sys):
    return tuple(np.asarray(M, float) for M in (sys.A, sys.B, sys.C))


def test_split_delay():
    assert split_delay(0.0, TS) == (0, 0.0)
    assert split_delay(3 * 0.01, 0.01) == (3, 0.0)            # 0.030000000000000002 s is 3 samples
    d, f = split_delay(0.0007, TS)
    assert d == 0 and f == pytest.approx(0.0007)
    d, f = split_delay(0.0127, TS)
    assert d == 1 and f == pytest.approx(0.0027)
    assert [delay_states(t, TS) for t in (0.0, 0.0007, 0.01, 0.0127)] == [0, 1, 1, 2]
    with pytest.raises(InputError, match=r"computation delay: expected a finite number of seconds >= 0 but found -0.001"):
        split_delay(-0.001, TS)


def test_zero_and_whole_sample_delays_are_the_zoh_plant_and_its_shift():
    A, B, C = _abc(G)
    Gz = ct.sample_system(G, TS, method="zoh")
    Ad, Bd, Cd = zoh_delayed(A, B, C, TS, 0.0)
    assert np.allclose(Ad, Gz.A, rtol=1e-12, atol=1e-15) and np.allclose(Bd, Gz.B, rtol=1e-12, atol=1e-18)
    # one and two whole samples: G_zoh(z) z^-d (same response on the unit circle)
    z = np.exp(1j * np.linspace(0.01, 3.1, 40))
    g0 = np.array([complex(ct.evalfr(Gz, zi)) for zi in z])
    for d in (1, 2):
        sys = ct.ss(*zoh_delayed(A, B, C, TS, d * TS), np.zeros((1, 1)), dt=TS)
        g = np.array([complex(ct.evalfr(sys, zi)) for zi in z])
        assert np.allclose(g, g0 * z ** -d, rtol=1e-9)


@pytest.mark.parametrize("tau", [1e-7, TS - 1e-7])
def test_fractional_delay_tends_to_the_neighbouring_whole_sample_loops(tau):
    # poles of the loop with a static gain: continuous in tau at both ends of (0, Ts)
    A, B, C = _abc(G)
    K = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-900.0]]))
    whole = 0 if tau < TS / 2 else 1

    def poles(Ad, Bd, Cd):
        return np.sort_complex(np.linalg.eigvals(closed_loop_matrix(Ad, Bd, Cd, np.zeros((1, 1)), *K)))

    near = poles(*zoh_delayed(A, B, C, TS, tau))
    ref = poles(*zoh_delayed(A, B, C, TS, whole * TS))
    if whole == 0:
        ref = np.sort_complex(np.concatenate([ref, [0.0]]))   # the extra delay state's pole at z = 0
    assert np.allclose(near, ref, atol=1e-4)


@pytest.mark.parametrize("tau", [0.0007, 0.004, 0.0127])
def test_fractional_discretisation_agrees_with_the_continuous_plant_and_delayed_hold(tau):
    # independent: integrate x' = A x + B u(t - tau), u piecewise constant on the samples
    A, B, C = _abc(G)
    Ad, Bd, Cd = zoh_delayed(A, B, C, TS, tau)
    rng = np.random.default_rng(5)
    u = rng.uniform(-1.0, 1.0, 12)
    n = A.shape[0]
    x = np.zeros(n)
    z = np.zeros(Ad.shape[0])
    for k in range(len(u)):
        def held(t):
            j = int(math.floor((k * TS + t - tau) / TS + 1e-12))
            return u[j] if 0 <= j < len(u) else 0.0
        # integrate over the sample, split at the switching instant of the held input
        cuts = sorted({0.0, TS, *(c for c in ((tau % TS),) if 0 < c < TS)})
        for a, b in zip(cuts[:-1], cuts[1:]):
            uj = held(0.5 * (a + b))
            sol = scipy.integrate.solve_ivp(lambda t, xx: A @ xx + B[:, 0] * uj, (a, b), x, rtol=1e-12, atol=1e-14,
                                            method="DOP853")
            x = sol.y[:, -1]
        z = Ad @ z + Bd[:, 0] * u[k]
        assert np.allclose(z[:n], x, rtol=1e-7, atol=1e-12), k


def _independent_plant(params, tau):
    """The delayed ZOH plant from matrix exponentials of the augmented system (not zoh_delayed)."""
    from derive.linearize import matrices
    A, B, _ = (np.asarray(M, float) for M in matrices(params))
    n = A.shape[0]

    def phi_gamma(t):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = A * t, B * t
        E = scipy.linalg.expm(M)
        return E[:n, :n], E[:n, n:]

    P1, G1 = phi_gamma(tau)
    P2, G2 = phi_gamma(TS - tau)
    Ad = np.block([[P2 @ P1, P2 @ G1], [np.zeros((1, n)), np.zeros((1, 1))]])
    Bd = np.vstack([G2, np.ones((1, 1))])
    Cd = np.hstack([np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1))])
    return Ad, Bd, Cd


@pytest.mark.slow
def test_order2_design_for_the_board_delay_meets_its_bar(tmp_path, capsys):
    # the loop the board runs: Ts = 10 ms, the new duty applied 0.7 ms after the sample (the IMU
    # read and the step), nominal ||KS||inf <= 3000 V/rad; bar: worst-case ||S||inf over the load
    # box <= 3.15, every pole strictly inside the unit circle; checked here on an independent
    # discretisation and a denser box grid than the certificate's
    out = tmp_path / "k.json"
    assert main(["synth", "--method", "fixed", "--ts", "0.01", "--compute-delay", "0.0007", "--order", "2",
                 "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["compute_delay"] == 0.0007 and data["worst_case"]["stable"]
    assert data["worst_case"]["S_inf"] <= 3.15 and data["ks_norm_nominal"] <= 3000.0 * (1 + 1e-6)
    K = json.loads(out.read_text())
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(K[k], float)) for k in "ABCD")
    assert K["dt"] == 0.01
    box = load_box_of(PS)
    w = np.linspace(1e-3, math.pi / TS * 0.999, 3000)
    zz = np.exp(1j * w * TS)
    worst = 0.0
    for m, h in box.grid(21, 21):
        p = box.parameters(PS.nominal, m, h, validate=False)
        Ad, Bd, Cd = _independent_plant(p, 0.0007)
        Acl = closed_loop_matrix(Ad, Bd, Cd, np.zeros((1, 1)), Ak, Bk, Ck, Dk)
        assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1.0, (m, h)
        gp = np.array([(Cd @ np.linalg.solve(zi * np.eye(Ad.shape[0]) - Ad, Bd))[0, 0] for zi in zz[::10]])
        kz = np.array([(Ck @ np.linalg.solve(zi * np.eye(Ak.shape[0]) - Ak, Bk))[0, 0] + Dk[0, 0] for zi in zz[::10]])
        worst = max(worst, float(np.max(np.abs(1.0 / (1.0 + gp * kz)))))
    assert worst <= 3.15


@pytest.mark.slow
@known_mismatch("the order-2 optimum of the sampled program at Ts = 5 ms, 0.7 ms of computation delay, "
                "nominal ||KS||inf <= 3000 V/rad is 2.857: 7 of the 8 best seeds end there (the eighth at "
                "5.41), and so do Tustin prewarped at 7 rad/s and ZOH; the bar 2.85 is met from about "
                "3005 V/rad (2.852 at 3005, 2.847 at 3010)")
def test_order2_design_at_5ms_for_the_board_delay_meets_its_bar():
    # bar: the same design as the 10 ms one at Ts = 5 ms, worst-case ||S||inf over the box <= 2.85
    from synth.fixed.sampled import SampledContext, sampled_design, sampled_spec
    d = sampled_design(SampledContext(PS, sampled_spec(0.005, compute_delay=0.0007), order=2), 3000.0)
    assert d.certified and d.worst_case.KS_inf <= 3000.0 * (1 + 1e-6)
    # the design's certified figures hold to 1e-4 across machines (docs/reference/results-json.md)
    assert d.worst_case.S_inf == pytest.approx(2.8570, rel=1e-4)
    claim(d.worst_case.S_inf <= 2.85, f"worst-case ||S||inf {d.worst_case.S_inf:.4f} > 2.85")


def test_compute_delay_flag_errors(capsys):
    assert main(["synth", "--method", "fixed", "--compute-delay", "0.0007"]) == 2
    assert "--compute-delay: needs --ts" in capsys.readouterr().err
    assert main(["synth", "--method", "fixed", "--ts", "0.01", "--compute-delay", "-1"]) == 2
    assert "--compute-delay: expected a number of seconds >= 0 but found -1.0" in capsys.readouterr().err
    assert main(["synth", "--method", "fixed", "--ts", "0.01", "--delay", "1", "--compute-delay", "0.001"]) == 2
    assert "not both" in capsys.readouterr().err


@pytest.mark.parametrize("whole", [1, 2, 4])
def test_effort_lower_bound_with_whole_samples_of_delay_grows_by_the_unstable_pole(whole):
    """z^-d G(z) has the residue p^-d res at the unstable pole p, so the nominal bound
    ||KS||inf >= |1 - p^2| / |res| grows by |p|^d (two or more delay states are a Jordan block at 0)."""
    from synth.fixed.sampled import lower_bounds, sampled_spec
    base = lower_bounds(PS, sampled_spec(TS, 0))
    delayed = lower_bounds(PS, sampled_spec(TS, 0, compute_delay=whole * TS))
    for c, (name, k0), (_, kd) in zip(PS.cases, base.ks, delayed.ks):
        A = np.asarray(linear_plant(c.parameters).ss.A, float)
        p = math.exp(TS * max(np.linalg.eigvals(A).real))      # the ZOH maps the unstable pole to exp(p Ts)
        assert kd == pytest.approx(k0 * p ** whole, rel=1e-9), name
