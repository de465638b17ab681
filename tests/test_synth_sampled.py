"""Tests of the sampled, delayed fixed-structure design and its Pareto front.

Everything a design claims is re-computed here with python-control only
(code the design does not use for its numbers): the ZOH plant by
``control.sample_system``, the delay as ``z^-1``, the controller by
``control.sample_system`` from the continuous design, the loop by
``control.feedback``, its poles by ``control.poles``, and |S|, |KS|, |T| on a
dense unit-circle grid by ``control.frequency_response`` -- on every load case
and on a 21 x 21 grid of the load box that differs from the 15 x 15 grid the
certificate uses.

The front of the paper's requirements (Ts = 10 ms, one sample of delay, ||KS||inf <= 3000
V/rad, order 2) and its point's recoverable tilts are those of the paper's pipeline run
(``pipeline_report``, computed once in this file's worker process: the file is in its group),
checked to be that front: the same spec, order and budget, and its point the design that
``sampled_design`` finds here from seeds.
"""

from __future__ import annotations

import json
import math
import warnings

import control as ct
import numpy as np
import pytest

from derive import linear_plant, load_parameters
from derive.controllers import controller_from_dict, controller_to_dict
from derive.errors import InputError, ParameterError
from derive.params import parameters_from_dict
from derive.requirements import DEFAULTS, requirements_from_dict
from derive.loadbox import load_box_of
from mismatch import claim, known_mismatch
from conftest import PAPER_PIPELINE
from sampled_reference import (GAMMA, U, eigenvalues_with_bounds, response_condition, sampled_loop_matrix,
                               spectral_radius_with_bound)
from validate.deploy.sampled_recovery import delay_recovery_bound
from synth.fixed.sampled import (SampledContext, certify_sampled, discrete_controller, discrete_plant,
                                 lower_bounds, sampled_design, sampled_spec)

warnings.filterwarnings("ignore", category=FutureWarning)

pytestmark = pytest.mark.xdist_group(PAPER_PIPELINE)

TS = 0.01   # s, the paper's Arduino loop (section 4.3)
#: fixed:2, the continuous order-2 search result quoted by the design notes:
#: -1581.5 (s+0.1115)(s+6.093)/((s+16.73)(s-0.04253))
FIXED2 = ct.ss(ct.zpk([-0.1115, -6.093], [-16.73, 0.04253], -1581.5))


@pytest.fixture(scope="session")
def ps():
    return load_parameters()


@pytest.fixture(scope="session")
def ctx_d1(ps):
    return SampledContext(ps, sampled_spec(TS, 1), order=2)


@pytest.fixture(scope="session")
def design_d1(ctx_d1):
    return sampled_design(ctx_d1, 3000.0)


# --------------------------------------------------------------------------- independent re-computation

def _box_params(nom, m, h):
    mb = nom.m_b + m
    return nom.replace(m_b=mb, h_b=h, I_b=mb * h * h)


def _independent_plants(ps, n=21):
    out = [(c.name, linear_plant(c.parameters, c.name).ss) for c in ps.cases]
    (m_range, h_range) = load_box_of(ps).bounds
    for m in np.linspace(*m_range, n):
        for h in np.linspace(*h_range, n):
            out.append((f"m{m:.2f}_h{h:.4f}", linear_plant(_box_params(ps.nominal, m, h)).ss))
    return out


def _independent_loop(G, K, ts, delay, method="tustin", prewarp=None):
    """S, KS, T of the sampled loop, built from python-control only."""
    Gd = ct.sample_system(G, ts, method="zoh")
    if delay:
        Gd = ct.series(ct.tf([1.0], [1.0, 0.0], ts), Gd)
    Kd = ct.sample_system(K, ts, method=method, prewarp_frequency=prewarp)
    L = ct.series(Kd, Gd)
    one = ct.ss([], [], [], [[1.0]], dt=ts)
    S = ct.feedback(one, L)
    return S, ct.feedback(Kd, Gd), ct.feedback(L, one)


def _unit_circle_max(sys, ts, n=3000):
    """max |G(e^{j w ts})| on a dense grid: C (zI - A)^-1 B + D by numpy's batched solve of the
    python-control realisation (neither derive.lti's response nor its interconnection)."""
    w = np.unique(np.concatenate([np.logspace(-3, math.log10(math.pi / ts * 0.9999), n),
                                  np.linspace(0.5, 0.9999, n // 3) * math.pi / ts]))
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    z = np.exp(1j * w * ts)
    X = np.linalg.solve(z[:, None, None] * np.eye(A.shape[0])[None] - A[None], np.broadcast_to(B, (z.size,) + B.shape))
    return float(np.max(np.abs((C[None] @ X)[:, 0, 0] + D[0, 0])))


@pytest.fixture(scope="session")
def independent_d1(ps, design_d1):
    rows = []
    for name, G in _independent_plants(ps):
        S, KS, T = _independent_loop(G, design_d1.controller, TS, 1)
        rho = float(np.max(np.abs(ct.poles(S))))
        rows.append((name, rho, _unit_circle_max(S, TS), _unit_circle_max(T, TS), _unit_circle_max(KS, TS)))
    return rows


@pytest.mark.slow
def test_every_discrete_pole_inside_the_unit_circle_independently(independent_d1, design_d1):
    worst = max(independent_d1, key=lambda r: r[1])
    assert worst[1] < 1.0, f"{worst[0]}: |z| = {worst[1]}"
    assert design_d1.worst_case.stable
    assert design_d1.worst_case.spectral_radius < 1.0


@pytest.mark.slow
def test_dense_unit_circle_norms_never_above_the_certificate(independent_d1, design_d1):
    wc = design_d1.worst_case
    s = max(independent_d1, key=lambda r: r[2])
    t = max(independent_d1, key=lambda r: r[3])
    assert s[2] <= wc.S_inf * (1 + 1e-6), f"||S|| {s[2]} on {s[0]} above the certificate {wc.S_inf}"
    assert t[3] <= wc.T_inf * (1 + 1e-6), f"||T|| {t[3]} on {t[0]} above the certificate {wc.T_inf}"
    # the certificate is attained (exact norm of its worst plant), not a loose bound
    assert s[2] >= wc.S_inf * (1 - 2e-2)
    nominal = independent_d1[0]
    assert nominal[0] == "nominal"
    assert nominal[4] <= wc.KS_inf * (1 + 1e-6)
    assert wc.KS_inf <= 3000.0 * (1 + 1e-6)
    assert wc.disk_margin == pytest.approx(1.0 / wc.S_inf)
    # python-control's disk margin of skew +1 is 1/||S||inf of the worst plant
    assert wc.disk_margin_control == pytest.approx(wc.disk_margin, rel=1e-3)


# --------------------------------------------------------------------------- bars (the paper's file)

@pytest.mark.slow
def test_bar_one_sample_delay_ks_3000(design_d1):
    # bar: order 2, Ts = 10 ms, Tustin, one sample of delay, ||KS|| <= 3000 V/rad: ||S|| <= 4.1
    assert design_d1.certified
    assert design_d1.worst_case.S_inf <= 4.1


@pytest.mark.slow
def test_fixed2_on_the_delayed_loop_reproduces_the_quoted_number(ctx_d1):
    # quoted: today's fixed:2 reaches worst-case ||S|| 16.7 with one sample of delay
    wc, _ = certify_sampled(FIXED2, ctx_d1)
    assert wc.stable
    assert wc.S_inf == pytest.approx(16.7, abs=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("delay, ks_max, bar", [(0, 3000.0, 3.1), (1, 6000.0, 2.8)])
def test_bars_without_delay_and_with_a_larger_budget(ps, delay, ks_max, bar):
    d = sampled_design(SampledContext(ps, sampled_spec(TS, delay), order=2), ks_max)
    assert d.certified
    assert d.worst_case.KS_inf <= ks_max * (1 + 1e-6)
    assert d.worst_case.S_inf <= bar


@pytest.mark.slow
def test_design_ends_at_one_point_whatever_its_start(ps, design_d1):
    # the optimum is flat: along its valley the worst case moves by 1e-5 while the coefficients
    # move by 3e-3 and each load case's ||S|| by 3e-3, so a search stopped short ends where its
    # path puts it.  The same budget reached from a neighbour of the front (a warm start, as the
    # front walks) and from a start moved by 1 % must end at the same design, within the
    # tolerance results.json states for a designed controller: certified figures 1e-4, the
    # controller's response and its other figures 1e-3 (validate.report.tolerances)
    ctx = SampledContext(ps, sampled_spec(TS, 1), order=2)
    neighbour = sampled_design(ctx, 2855.0)
    rng = np.random.default_rng(7)
    starts = [neighbour.theta, np.array(design_d1.theta) * (1 + 0.01 * rng.uniform(-1, 1, len(design_d1.theta)))]
    w = np.linspace(1e-3, math.pi / TS * 0.999, 2000)
    ka = np.squeeze(design_d1.discrete(np.exp(1j * w * TS)))
    for th in starts:
        d = sampled_design(SampledContext(ps, sampled_spec(TS, 1), order=2), 3000.0, theta0=th)
        assert d.certified
        for key in ("S_inf", "T_inf", "KS_inf"):
            assert getattr(d.worst_case, key) == pytest.approx(getattr(design_d1.worst_case, key), rel=1e-4), key
        for row, ref in zip(d.cases, design_d1.cases):
            assert row[0] == ref[0] and np.allclose(row[2:], ref[2:], rtol=1e-3), row
        kb = np.squeeze(d.discrete(np.exp(1j * w * TS)))
        assert np.max(np.abs(kb - ka) / np.abs(ka)) <= 1e-3


@pytest.mark.slow
def test_a_converged_grid_design_meets_its_budget_at_dc(ps, design_d1):
    # the plant's zero at s = 0 gives S(1) = 1 and KS(1) = K_d(1): with the controller's slow
    # unstable pole the ||KS|| peak sits at w = 0, below a grid that starts at 1e-2 rad/s (seen:
    # 3006.5 there against 2999.7 on such a grid).  Converged on a fresh design grid, with no
    # certificate's budget correction, the design must meet its budget exactly
    from synth.fixed.core import controller_ss
    from synth.fixed.sampled import CONVERGE_ROUNDS, _converge
    ctx = SampledContext(ps, sampled_spec(TS, 1), order=2)
    th, _, _, rounds = _converge(ctx, np.array(design_d1.theta), ctx.grid, 3000.0)
    assert rounds < CONVERGE_ROUNDS
    K = controller_ss(th, ctx.struct, ctx.w0)
    wc, _ = certify_sampled(K, ctx, margins=False)
    assert wc.stable and wc.KS_inf <= 3000.0 * (1 + 1e-6)
    assert abs(complex(np.squeeze(discrete_controller(K, ctx.spec)(1.0)))) <= 3000.0 * (1 + 1e-6)


# --------------------------------------------------------------------------- the front

@pytest.fixture(scope="session")
def front_d1(pipeline_report, ctx_d1):
    """pareto_front(ps, order=2, spec=ctx_d1.spec, ks_max=3000): the paper pipeline's front, which is that call."""
    front = pipeline_report.front.front
    assert front.spec == ctx_d1.spec and front.order == 2 and front.structure == "tf"
    assert pipeline_report.front.requirements.ks_max == 3000.0 and 3000.0 in [p.budget for p in front.points]
    return front


@pytest.mark.slow
def test_front_monotone_certified_and_within_budgets(front_d1):
    pts = front_d1.points
    assert len(pts) >= 8
    budgets = [p.budget for p in pts]
    assert budgets == sorted(budgets)
    s = [p.S_inf for p in pts]
    assert all(b <= a * (1 + 1e-9) for a, b in zip(s, s[1:])), s
    for p in pts:
        assert p.design.certified
        assert p.KS_inf <= p.budget * (1 + 1e-6)
        assert p.S_inf >= front_d1.lower_bounds.s
        assert p.KS_inf >= front_d1.lower_bounds.ks_nominal
    assert front_d1.monotone and front_d1.certified


@pytest.mark.slow
def test_front_not_dominated_by_other_designs(ps, ctx_d1, front_d1):
    from derive.controllers import PAPER_CONTROLLER_NAMES, paper_controller
    from reduce import reduce as reduce_controller
    from synth.api import synthesize
    from synth.weights import default_weights
    others = {"fixed:2": FIXED2}
    others.update({f"paper:{n}": paper_controller(n).ss for n in PAPER_CONTROLLER_NAMES})
    r15 = paper_controller("R15").ss
    for method, order in (("balancmr", 4), ("bstmr", 5), ("ncfmr", 2), ("zhou", 2)):
        others[f"reduced:{method}{order}"] = reduce_controller(r15, order, method=method)[0]
    G = linear_plant(ps.nominal, "nominal").ss
    for method in ("riccati", "youla"):
        others[f"synth:{method}"] = synthesize(method, G, default_weights(ps), plant_name="nominal").controller
    for name, K in others.items():
        wc, _ = certify_sampled(K, ctx_d1, local_search=False, margins=False)
        if not wc.stable:
            continue
        for p in front_d1.points:
            dominated = wc.KS_inf <= p.KS_inf and wc.S_inf < p.S_inf
            assert not dominated, (f"{name} (||KS|| {wc.KS_inf:.1f}, ||S|| {wc.S_inf:.4f}) dominates the "
                                   f"front point at {p.budget:.0f} (||KS|| {p.KS_inf:.1f}, ||S|| {p.S_inf:.4f})")


# --------------------------------------------------------------------------- building blocks

def test_discrete_plant_is_zoh_times_delay(ps):
    G = linear_plant(ps.nominal).ss
    spec = sampled_spec(TS, 1)
    Gd = discrete_plant(G, spec)
    ref = ct.series(ct.tf([1.0], [1.0, 0.0], TS), ct.sample_system(G, TS, method="zoh"))
    w = np.logspace(-2, math.log10(0.99 * math.pi / TS), 50)
    a = ct.frequency_response(Gd, w).complex.ravel()
    b = ct.frequency_response(ref, w).complex.ravel()
    assert np.allclose(a, b, rtol=1e-9, atol=0)


@pytest.mark.parametrize("method, prewarp", [("tustin", None), ("tustin", 40.0), ("zoh", None)])
def test_controller_response_on_the_unit_circle_is_the_sampled_controller(ps, method, prewarp):
    ctx = SampledContext(ps, sampled_spec(TS, 0, method, prewarp), order=2, certify_grid=(2, 2))
    from synth.fixed.sampled import theta_of
    th = theta_of(FIXED2, ctx)
    w = np.logspace(-2, math.log10(0.99 * math.pi / TS), 40)
    K, dK = ctx.controller_response(th, w)
    ref = ct.frequency_response(discrete_controller(FIXED2, ctx.spec), w).complex.ravel()
    assert np.allclose(K, ref, rtol=1e-6)
    # derivative against a central difference of the exact response
    j = 2
    h = 1e-6 * abs(th[j])
    tp, tm = th.copy(), th.copy()
    tp[j] += h
    tm[j] -= h
    Kp, _ = ctx.controller_response(tp, w)
    Km, _ = ctx.controller_response(tm, w)
    assert np.allclose(dK[:, j], (Kp - Km) / (2 * h), rtol=1e-3, atol=1e-6 * np.max(np.abs(dK[:, j])))


def test_a_controller_pole_at_the_tustin_singularity_is_rejected():
    # s = 2/Ts has no Tustin image (I - A Ts/2 singular): the optimiser's matrices are NaN, which its
    # constraints read as unstable, and nothing raises or warns; a pole a rounding away from it has
    # an image far outside the unit circle, (c + s)/(c - s) with c - s at rounding level
    import warnings

    from synth.fixed.sampled import _controller_matrices
    c = 2.0 / TS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = _controller_matrices(ct.ss([[c]], [[1.0]], [[1.0]], [[0.5]]), sampled_spec(TS, 1))
        near = _controller_matrices(ct.ss([[c * (1 + 1e-14)]], [[1.0]], [[1.0]], [[0.5]]), sampled_spec(TS, 1))
    assert all(np.all(np.isnan(M)) for M in out)
    assert np.all(np.isfinite(near[0])) and abs(near[0][0, 0]) > 1e12
    # away from it, the image of the pole is (c + s)/(c - s)
    Ad = _controller_matrices(ct.ss([[0.5 * c]], [[1.0]], [[1.0]], [[0.5]]), sampled_spec(TS, 1))[0]
    assert Ad[0, 0] == pytest.approx((c + 0.5 * c) / (c - 0.5 * c), rel=1e-12)


def test_lower_bounds_hold_for_a_stabilising_design(ps, ctx_d1):
    lb = lower_bounds(ps, ctx_d1.spec)
    wc, table = certify_sampled(FIXED2, ctx_d1, local_search=False, margins=False)
    assert wc.stable
    ks = dict(lb.ks)
    t = dict(lb.t)
    for name, rho, s, tt, k in table:
        assert k >= ks[name] * (1 - 1e-9)
        assert tt >= t[name] * (1 - 1e-9)
        assert s >= lb.s
    # the effort bound from the residue equals 1/|G_s(p_d)| with G_s = G (z - p)/(1 - p z) evaluated near p
    G = discrete_plant(linear_plant(ps.nominal).ss, ctx_d1.spec)
    p = max(np.abs(ct.poles(G)))
    z = p * (1 + 1e-7)
    Gs = complex(ct.evalfr(G, z)) * (z - p) / (1 - p * z)
    assert 1 / abs(Gs) == pytest.approx(lb.ks_nominal, rel=1e-5)


def _worst_case_json(wc):
    return json.dumps(wc.to_dict(), sort_keys=True)


def test_kept_norms_are_the_norms_of_the_same_loops(ps):
    from derive.lti import closed_loop_system, hinf_norm
    from synth.fixed.sampled import _plant_ss

    ctx = SampledContext(ps, sampled_spec(TS, 1), order=2, certify_grid=(3, 3))
    Kd = discrete_controller(FIXED2, ctx.spec)
    seen = set()
    for p in ctx.cases[:2] + ctx.dense[:2]:
        M = closed_loop_system(_plant_ss(p, TS), Kd)
        for k in range(3):                                     # T, S, KS
            ref = hinf_norm(M[k, 0])
            assert ctx.hinf(M[k, 0]) == ref                   # first call: computed
            assert ctx.hinf(M[k, 0]) == ref                   # second call: kept, the same numbers
            seen.add(ref)
    assert len(seen) == 12                                     # every loop kept apart from the others
    # an unstable loop keeps (inf, 0.0)
    bad = closed_loop_system(_plant_ss(ctx.cases[0], TS), ct.ss([], [], [], [[1e-3]], dt=TS))
    assert ctx.hinf(bad[1, 0]) == hinf_norm(bad[1, 0]) == (math.inf, 0.0)


def test_certificate_with_kept_work_equals_the_certificate_from_scratch(ps):
    """The norms, box responses and local-search values kept in a context change no number: a
    certificate after other work in the same context equals one from a fresh context."""
    spec = sampled_spec(TS, 1)
    warm = SampledContext(ps, spec, order=2, certify_grid=(5, 5))
    K2 = ct.ss(ct.zpk([-0.1115, -6.093], [-16.73, 0.04253], -1500.0))
    certify_sampled(K2, warm)                                  # fills the context with another loop's work
    first = certify_sampled(FIXED2, warm)
    again = certify_sampled(FIXED2, warm)
    fresh = certify_sampled(FIXED2, SampledContext(ps, spec, order=2, certify_grid=(5, 5)))
    assert first[0].stable and first[0].n_points > 5 * 5 + len(ps.cases)   # the local search ran
    assert _worst_case_json(first[0]) == _worst_case_json(again[0]) == _worst_case_json(fresh[0])
    assert first[1] == again[1] == fresh[1]


def test_box_search_on_kept_responses_is_the_search_on_new_ones(ps):
    """The box search evaluates each named plant once, on its kept unit-circle response: the same
    point as the search that evaluates every visit anew."""
    import scipy.optimize

    from derive.lti import is_stable
    from synth.fixed.sampled import _box_local_search, _controller_matrices, _loop_A, _response

    ctx = SampledContext(ps, sampled_spec(TS, 1), order=2, certify_grid=(3, 3))
    Km = _controller_matrices(FIXED2, ctx.spec)
    (m_lo, m_hi), (h_lo, h_hi) = ctx.box.bounds
    Kz = _response(*Km, ctx.dense_w, TS)
    p_new = ctx.plant_at(0.5 * (m_lo + m_hi) + 1e-3, h_lo)
    assert np.array_equal(ctx.dense_responses((p_new,))[0], ctx._response(p_new, ctx.dense_w))

    def neg_s(v):                                              # no kept values
        p = ctx.plant_at(min(max(v[0], m_lo), m_hi), min(max(v[1], h_lo), h_hi))
        if not is_stable(_loop_A(p.A, p.B, p.C, Km), TS):
            return -1e6
        return -float(np.max(np.abs(1.0 / (1.0 + ctx._response(p, ctx.dense_w) * Kz))))

    for m0, h0 in ((m_lo, h_hi), (0.5 * (m_lo + m_hi), 0.5 * (h_lo + h_hi))):
        r = scipy.optimize.minimize(neg_s, [m0, h0], method="Powell", bounds=[(m_lo, m_hi), (h_lo, h_hi)],
                                    options={"maxfev": 24, "xtol": 1e-3, "ftol": 1e-4})
        ref = (float(min(max(r.x[0], m_lo), m_hi)), float(min(max(r.x[1], h_lo), h_hi)))
        assert _box_local_search(ctx, Km, m0, h0) == (ref, r.nfev)


def test_spec_collects_every_problem():
    with pytest.raises(InputError, match=r"sampling time Ts: .* found -1.*delay: expected 0 or 1 .* found 2"):
        sampled_spec(-1, 2)
    with pytest.raises(InputError, match=r"prewarp: applies to the Tustin method only"):
        sampled_spec(TS, 0, "zoh", 10.0)
    with pytest.raises(InputError, match=r"prewarp: expected a frequency in \(0, pi/Ts\)"):
        sampled_spec(TS, 0, "tustin", 1000.0)
    with pytest.raises(InputError, match=r"discretization: expected one of"):
        sampled_spec(TS, 0, "foh")


def test_budget_below_the_lower_bound_is_refused(ctx_d1):
    with pytest.raises(InputError, match=r"ks_max: expected a budget above the lower bound"):
        sampled_design(ctx_d1, 100.0)


def test_discrete_controller_file_round_trip():
    Kd = ct.sample_system(FIXED2, TS, method="tustin")
    data = controller_to_dict(Kd, {"m": 1}, name="k")
    assert data["dt"] == TS
    back = controller_from_dict(json.loads(json.dumps(data)))
    assert back.ss.dt == TS
    w = np.logspace(-2, 2, 20)
    assert np.allclose(ct.frequency_response(back.ss, w).complex, ct.frequency_response(Kd, w).complex)
    tf_only = {k: v for k, v in data.items() if k not in "ABCD"}
    assert controller_from_dict(tf_only).ss.dt == TS
    with pytest.raises(Exception, match=r"dt: expected a positive sampling time"):
        controller_from_dict({**data, "dt": -0.01})
    bad = dict(data, num=[2 * v for v in data["num"]])
    with pytest.raises(Exception, match=r"num/den disagree .* at w = .* rad/s"):   # checked on the unit circle
        controller_from_dict(bad)
    assert "dt" not in controller_to_dict(FIXED2)


def test_requirements_defaults_and_problems(ps):
    assert ps.requirements == DEFAULTS
    assert (DEFAULTS.ts, DEFAULTS.delay, DEFAULTS.ks_max, DEFAULTS.min_disk_margin, DEFAULTS.order) == \
        (0.01, 1, 3000.0, None, 2)
    req, problems = requirements_from_dict({"ts": 0.005, "delay": 0, "ks_max": 4000, "min_disk_margin": 0.3,
                                            "order": 3})
    assert not problems and req.ts == 0.005 and req.order == 3 and req.min_disk_margin == 0.3
    req, problems = requirements_from_dict({"ts": -1, "delay": 2, "ks_max": "x", "order": 4, "colour": 1,
                                            "min_disk_margin": 1.5})
    assert req is None
    text = "\n".join(problems)
    for key in ("ts", "delay", "ks_max", "order", "colour", "min_disk_margin"):
        assert f"requirements.{key}" in text
    raw = {"parameters": {k: getattr(ps.nominal, k) for k in ps.nominal.as_dict()},
           "requirements": {"delay": 3}}
    with pytest.raises(ParameterError, match=r"requirements\.delay: expected 0 or 1"):
        parameters_from_dict(raw)
    raw["requirements"] = {"ks_max": 2500.0}
    assert parameters_from_dict(raw).requirements.ks_max == 2500.0


# --------------------------------------------------------------------------- command line

def _cli(argv, capsys):
    from validate.cli import main
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("flags, message", [
    (["--ts", "0.01", "--delay", "2"], r"--delay: expected 0 or 1"),
    (["--ts", "-0.01"], r"--ts: expected a positive finite number of seconds but found -0.01"),
    (["--ts", "0.01", "--ks-max", "500"], r"--ks-max: expected a budget above the lower bound .* found 500"),
    (["--delay", "1"], r"--delay: needs --ts"),
    (["--pareto"], r"--pareto: needs --ts"),
])
def test_bad_flags_exit_2_naming_the_problem(flags, message, capsys):
    code, out, err = _cli(["synth", "--method", "fixed", *flags], capsys)
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    import re
    assert re.search(message, err), err


@pytest.mark.slow
def test_cli_json_keeps_todays_keys_and_adds_the_sampled_ones(capsys, tmp_path):
    out_file = tmp_path / "k.json"
    code, out, _ = _cli(["synth", "--method", "fixed", "--ts", "0.01", "--delay", "1", "--ks-max", "3000",
                         "--json", "--out", str(out_file)], capsys)
    assert code == 0
    data = json.loads(out)
    today = {"method", "case", "gamma", "gamma_checked", "gamma_opt", "order", "closed_loop_stable",
             "spectral_abscissa", "closed_loop_poles", "norms", "limits", "parity_interlacing", "details",
             "controller", "worst_case_gamma", "worst_case_plant", "structure", "approach", "plant_gammas",
             "ks_norm_nominal", "minimal_effort_bound", "load_box_stable", "load_box_worst_abscissa",
             "load_box_grid", "controller_poles", "margins"}
    assert today <= set(data)
    assert {"ts", "delay", "worst_case"} <= set(data)
    assert {"S_inf", "T_inf", "KS_inf", "disk_margin"} <= set(data["worst_case"])
    assert data["ts"] == 0.01 and data["delay"] == 1
    assert data["worst_case"]["S_inf"] <= 4.1
    assert data["worst_case"]["KS_inf"] <= 3000.0 * (1 + 1e-6)
    assert data["controller"]["dt"] == 0.01
    K = controller_from_dict(json.loads(out_file.read_text()))
    assert K.ss.dt == 0.01
    # the file's discrete controller closes a stable loop on every load case (python-control only)
    for c in load_parameters().cases:
        Gd = ct.series(ct.tf([1.0], [1.0, 0.0], 0.01),
                       ct.sample_system(linear_plant(c.parameters).ss, 0.01, method="zoh"))
        S = ct.feedback(ct.ss([], [], [], [[1.0]], dt=0.01), ct.series(K.ss, Gd))
        assert np.max(np.abs(ct.poles(S))) < 1


@pytest.mark.slow
def test_report_front_section_figure_and_table(ps, front_d1, tmp_path):
    from validate.report.front import FrontSection, front_figure, front_json, front_markers, front_table
    marks = front_markers(ps, (("fixed:2", FIXED2), ("paper:zhou2", __import__("derive.controllers", fromlist=["x"])
                                                      .paper_controller("zhou2").ss)))
    section = FrontSection(front_d1, marks, ps.requirements)
    png = front_figure(tmp_path / "front.png", section)
    assert png.stat().st_size > 1000
    text = "\n".join(front_table(section))
    assert "fixed:2" in text and "paper:zhou2" in text
    assert text.count("\n| ") >= len(front_d1.points) + len(ps.cases)
    data = json.loads(json.dumps(front_json(section)))
    assert len(data["points"]) == len(front_d1.points)
    assert data["others"]["fixed:2"]["S_inf"] == pytest.approx(16.7, abs=0.05)
    # zhou2 is a stable controller: it cannot stabilise the plant (parity interlacing), sampled or not
    assert data["others"]["paper:zhou2"]["stable"] is False


# --------------------------------------------------------------------------- nonlinear sampled, delayed loop

def test_tustin_preimage_is_exact(design_d1):
    from validate.deploy.sampled_recovery import delayed_loop_controller, tustin_preimage
    for delay in (0, 1):
        L = delayed_loop_controller(design_d1.discrete, delay)
        back = ct.sample_system(tustin_preimage(L), TS, method="tustin")
        w = np.logspace(-2, math.log10(0.99 * math.pi / TS), 60)
        assert np.allclose(ct.frequency_response(back, w).complex, ct.frequency_response(L, w).complex,
                           rtol=1e-8, atol=1e-9)


@pytest.fixture(scope="session")
def recovery_d1(ps, design_d1, front_d1, pipeline_report):
    """sampled_recovery_cases(design_d1.discrete, 1, ps): the paper pipeline's recovery of its front point,
    which is design_d1 (the point at the requirements' budget, designed from seeds, bit for bit)."""
    from validate.report.front import recommend_from_front
    point = recommend_from_front(front_d1, pipeline_report.front.requirements).point
    assert point.budget == 3000.0 and not point.carried
    assert np.array_equal(point.design.theta, design_d1.theta)
    assert [r.case for r in pipeline_report.front_recovery] == [c.name for c in ps.cases]
    return pipeline_report.front_recovery


@pytest.mark.slow
def test_delayed_loop_recovers_what_the_delay_allows(ps, recovery_d1):
    from validate.deploy.sampled_recovery import delay_recovery_bound
    for c, r in zip(ps.cases, recovery_d1):
        bound = delay_recovery_bound(c.parameters, TS, 1)
        assert r.recoverable.linear_gate == "stable"
        # within the multisection's 0.01 deg of the best any input can do after one empty sample
        assert r.fraction >= bound - 0.01 / r.limit.limit_deg - 1e-3, (c.name, r.fraction, bound)


@pytest.mark.slow
@known_mismatch("one sample of delay from rest costs exp(-p Ts) = 0.92-0.94 of the undelayed physical "
                "limit for any controller: the 95 % bar cannot be met")
def test_delayed_loop_recovers_95_percent_of_the_physical_limit(ps, recovery_d1):
    fractions = [r.fraction for r in recovery_d1]
    # what theory allows any controller with one sample of delay: exp(-p Ts) of the undelayed
    # limit (first order; the multisection's 0.01 deg on top), below the 95 % bar on every case
    bounds = [delay_recovery_bound(c.parameters, TS, 1) for c in ps.cases]
    assert max(bounds) < 0.95
    for r, b in zip(recovery_d1, bounds):
        assert r.fraction <= b + 0.01 / r.limit.limit_deg + 1e-3, (r.case, r.fraction, b)
    claim(min(fractions) >= 0.95, f"smallest recovered fraction {min(fractions):.4f} < 0.95")


@pytest.mark.slow
def test_delayed_loop_recovers_95_percent_of_the_delayed_physical_limit(recovery_d1):
    # the bar of the sampled-loop design, against what any input can do with the same delay
    fractions = [r.delayed_fraction for r in recovery_d1]
    assert min(fractions) >= 0.95, fractions


@pytest.mark.slow
def test_delayed_physical_limit_bounds_the_delayed_loop(recovery_d1):
    """No controller with the delay recovers more than the delayed limit: the recovered tilt stays below
    the smallest tilt the delayed optimal-control problem could not bring back."""
    for r in recovery_d1:
        assert r.delayed_limit.lead == pytest.approx(TS) and r.limit.lead == 0.0
        assert r.recoverable.tilt_deg < r.delayed_limit.infeasible_deg, r.case
        assert r.delayed_limit.limit_deg < r.limit.limit_deg, r.case


@pytest.mark.slow
def test_delay_ceiling_matches_the_delayed_physical_limit(ps, recovery_d1):
    """exp(-p Ts) (unstable-mode growth during the empty sample, first order in the tilt) against the ratio
    of the two optimal-control limits: each limit is bracketed to 0.01 deg, and sin(alpha) = alpha to
    alpha^2/6 < 1e-3 at 4-5 deg."""
    from validate.recoverable import TILT_TOLERANCE_DEG
    for c, r in zip(ps.cases, recovery_d1):
        tol = TILT_TOLERANCE_DEG * (1 + r.limit_ratio) / r.limit.limit_deg + 1e-3
        assert r.limit_ratio == pytest.approx(r.ceiling, abs=tol), (c.name, r.limit_ratio, r.ceiling)


def test_delayed_physical_limit_input_checks():
    from validate.recoverable import delayed_physical_limit
    with pytest.raises(InputError, match=r"ts: expected a positive sampling time in s but found -0.01"):
        delayed_physical_limit(None, -0.01, 1)
    with pytest.raises(InputError, match=r"delay: expected a number of samples >= 0 but found -1"):
        delayed_physical_limit(None, 0.01, -1)


@pytest.mark.slow
def test_recommendation_follows_the_requirements(front_d1):
    from derive.requirements import Requirements
    from validate.report.front import recommend_from_front
    rec = recommend_from_front(front_d1, Requirements(ks_max=3000.0))
    assert rec.met and rec.point.KS_inf <= 3000.0 * (1 + 1e-6)
    assert rec.point.S_inf == min(p.S_inf for p in front_d1.points if p.KS_inf <= 3000.0 * (1 + 1e-6))
    rec = recommend_from_front(front_d1, Requirements(ks_max=3000.0, min_disk_margin=0.35))
    assert not rec.met and "min_disk_margin = 0.35 cannot be met within ks_max = 3000" in rec.problems[0]
    rec = recommend_from_front(front_d1, Requirements(ks_max=1000.0))
    assert rec.point is None and "ks_max = 1000 V/rad cannot be met" in rec.problems[0]


@pytest.mark.slow
def test_export_uses_a_discrete_design_as_it_is(design_d1, tmp_path):
    from derive.controllers import save_controller
    from validate.deploy import discretize
    path = tmp_path / "kd.json"
    save_controller(path, design_d1.discrete, name="kd")
    dc = discretize(str(path), TS)
    assert dc.discrete.dt == TS
    w = np.logspace(-2, 2, 30)
    assert np.allclose(ct.frequency_response(dc.discrete, w).complex,
                       ct.frequency_response(design_d1.discrete, w).complex)
    with pytest.raises(InputError, match=r"discrete at dt = 0.01 s but Ts = 0.005 s was asked"):
        discretize(str(path), 0.005)


# --------------------------------------------------------------------------- command line: success paths of the flags

def _run(argv):
    """``(status, stdout, stderr)`` of ``flywheel-bike ARGV`` (for module-scoped fixtures, where capsys is not)."""
    import contextlib
    import io
    from validate.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _written_controllers(path):
    """(K_d, K_c): the written discrete controller and the continuous design it was sampled from (metadata)."""
    from derive.controllers import load_controller
    K = load_controller(str(path))
    cont = K.metadata["continuous_design"]
    return K.ss, ct.ss(*(np.array(cont[k], float) for k in "ABCD"))


@pytest.fixture(scope="module")
def zoh_front_cli(tmp_path_factory):
    # one run for two flags: the ZOH controller discretisation and the Pareto front (of that loop)
    path = tmp_path_factory.mktemp("zoh_front") / "k.json"
    code, out, err = _run(["synth", "--method", "fixed", "--ts", "0.01", "--discretization", "zoh", "--pareto",
                           "--json", "--out", str(path)])
    assert code == 0, err
    data = json.loads(out)
    return data, json.loads(path.read_text()), *_written_controllers(path)


@pytest.fixture(scope="module")
def prewarp_cli(tmp_path_factory):
    path = tmp_path_factory.mktemp("prewarp") / "k.json"
    code, out, err = _run(["synth", "--method", "fixed", "--ts", "0.01", "--prewarp", "100", "--json",
                           "--out", str(path)])
    assert code == 0, err
    data = json.loads(out)
    return data, json.loads(path.read_text()), *_written_controllers(path)


def _assert_stable_on_every_case(ps, Kd):
    """The written discrete controller closes a stable loop with every load case's ZOH plant (delay 0), from
    the loop built without validate (tests/sampled_reference.py), |z| + its error bound < 1."""
    for c in ps.cases:
        rho, delta = spectral_radius_with_bound(sampled_loop_matrix(linear_plant(c.parameters).ss, Kd, TS))
        assert rho + delta < 1, (c.name, rho, delta)


def _relative_gap(Kd, z, Kc, s):
    """|Kd(z) - Kc(s)| / |Kc(s)| by python-control's evaluation, and its first-order bound when Kd is the
    exact image of Kc's data: both evaluations (GAMMA u each, weighted by the realisation's condition number)
    plus forming Kd (matrix exponentials or the Tustin solve: 10 n u normwise)."""
    gap = abs(complex(ct.evalfr(Kd, z)) - complex(ct.evalfr(Kc, s))) / abs(complex(ct.evalfr(Kc, s)))
    n = Kd.nstates
    bound = (GAMMA + 10 * n) * U * response_condition(Kd, z) + GAMMA * U * response_condition(Kc, s)
    return gap, bound


@pytest.mark.slow
def test_cli_zoh_discretization_writes_the_zoh_image_of_its_continuous_design(ps, zoh_front_cli):
    from scipy.optimize import linear_sum_assignment
    data, raw, Kd, Kc = zoh_front_cli
    assert data["discretization"] == "zoh" and data["ts"] == TS and data["delay"] == 0
    assert raw["dt"] == TS and Kd.dt == TS
    assert raw["metadata"]["sampled"] == {"ts": TS, "delay": 0, "compute_delay": 0.0, "method": "zoh", "prewarp": None}
    # what the zero-order hold maps exactly: every pole p to exp(p Ts), the feedthrough D unchanged, the DC
    # gain unchanged (Kd(1) = D - C A^-1 B = Kc(0)); Tustin would move all three
    p, dp = eigenvalues_with_bounds(Kc.A, forming=0)       # the file's data: nothing formed
    z, dz = eigenvalues_with_bounds(Kd.A)
    i, j = linear_sum_assignment(np.abs(z[:, None] - np.exp(p[None, :] * TS)))
    e = np.exp(p[j] * TS)
    assert np.all(np.abs(z[i] - e) <= dz[i] + TS * np.abs(e) * dp[j] + 2 * U * np.abs(e)), (z, e)
    assert float(Kd.D[0, 0]) == float(Kc.D[0, 0])
    gap, bound = _relative_gap(Kd, 1.0, Kc, 0.0)
    assert gap <= bound, (gap, bound)
    tustin = ct.sample_system(Kc, TS, method="tustin")
    assert np.min(np.abs(np.linalg.eigvals(tustin.A)[:, None] - z[None, :])) > np.max(dz)  # not the Tustin map
    _assert_stable_on_every_case(ps, Kd)


@pytest.mark.slow
def test_cli_pareto_front_is_monotone_within_its_budgets_and_ends_in_the_written_design(ps, zoh_front_cli):
    from synth.fixed.pareto import MIN_POINTS
    from synth.fixed.sampled import BUDGET_RTOL
    data, raw, Kd, _ = zoh_front_cli
    front = data["front"]
    assert front["spec"] == {"ts": TS, "delay": 0, "compute_delay": 0.0, "method": "zoh",
                             "prewarp": None} and front["order"] == 2
    pts = front["points"]
    budgets = [p["budget"] for p in pts]
    assert len(pts) >= MIN_POINTS and budgets == sorted(set(budgets))
    assert data["ks_max"] == 3000.0 and 3000.0 in budgets       # [requirements] default, on the front
    lb = front["lower_bounds"]
    s = [p["worst_case"]["S_inf"] for p in pts]
    # monotone by construction, exactly: where a design certifies worse it is replaced by its predecessor
    assert all(b <= a for a, b in zip(s, s[1:])), s
    assert front["monotone"] and front["certified"]
    for k, p in enumerate(pts):
        wc = p["worst_case"]
        assert p["certified"] and wc["stable"] and wc["spectral_radius"] < 1
        assert wc["KS_inf"] <= p["budget"] * (1 + BUDGET_RTOL)   # the design's budget rule (meets_budget)
        assert wc["S_inf"] >= lb["S_inf"] and wc["KS_inf"] >= lb["KS_inf"]["nominal"]
        if p["carried"]:
            assert k > 0 and wc == pts[k - 1]["worst_case"]
    # the design the command reports and writes is the front's point at --ks-max
    at = pts[budgets.index(3000.0)]
    assert data["worst_case"] == at["worst_case"] and raw["metadata"]["worst_case"] == at["worst_case"]
    # ... and the written controller holds it, checked without validate: on every load case the dense
    # unit-circle grid (a lower bound of each norm) stays within the certified worst case, S within
    # hinf_norm's (1 + 2 rtol) bracket (rtol 1e-9), nominal KS within the budget rule, each up to the
    # rounding of python-control's evaluation (GAMMA u times the realisation's condition number)
    w = np.unique(np.concatenate([np.logspace(-3, math.log10(math.pi / TS * 0.9999), 3000),
                                  np.linspace(0.5, 0.9999, 1000) * math.pi / TS]))
    one = ct.ss([], [], [], [[1.0]], dt=TS)
    for c in ps.cases:
        Gd = ct.sample_system(linear_plant(c.parameters).ss, TS, method="zoh")
        for sys, limit in ((ct.feedback(one, ct.series(Kd, Gd)), at["worst_case"]["S_inf"] * (1 + 2e-9)),
                           (ct.feedback(Kd, Gd), 3000.0 * (1 + BUDGET_RTOL) if c.name == "nominal" else None)):
            if limit is None:
                continue
            mag = np.abs(ct.frequency_response(sys, w).complex.ravel())
            k = int(np.argmax(mag))
            z = np.exp(1j * w[k] * TS)
            assert mag[k] <= limit * (1 + GAMMA * U * response_condition(sys, z)), (c.name, mag[k], limit)
    _assert_stable_on_every_case(ps, Kd)


@pytest.mark.slow
def test_cli_prewarp_makes_the_controller_exact_at_that_frequency(ps, prewarp_cli):
    data, raw, Kd, Kc = prewarp_cli
    W = 100.0
    assert data["prewarp"] == W and data["discretization"] == "tustin"
    assert raw["dt"] == TS and raw["metadata"]["sampled"] == {"ts": TS, "delay": 0, "compute_delay": 0.0,
                                                              "method": "tustin", "prewarp": W}
    # prewarped Tustin, s = (W / tan(W Ts / 2)) (z - 1)/(z + 1), maps z = exp(j W Ts) to s = j W exactly
    zW = np.exp(1j * W * TS)
    gap, bound = _relative_gap(Kd, zW, Kc, 1j * W)
    assert gap <= bound, (gap, bound)
    # ... which plain Tustin does not (its frequency warping at W Ts = 1 rad is 8 %)
    plain = ct.sample_system(Kc, TS, method="tustin")
    gap_plain, bound_plain = _relative_gap(plain, zW, Kc, 1j * W)
    assert gap_plain > bound_plain
    _assert_stable_on_every_case(ps, Kd)
