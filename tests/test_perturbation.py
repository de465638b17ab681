"""Rounding cannot flip a verdict: inputs perturbed by a few ulps, realisations transformed.

A machine with other BLAS kernels computes every intermediate with other last bits; these
tests emulate that by perturbing the inputs of each stage whose verdicts rounding could reach
by a relative 1e-14 (several seeds) and by random well-conditioned similarity transforms of
the realisations, and require the same verdicts, and the same numbers within the tolerance
the schema states for their kind (:mod:`validate.report.tolerances`).
"""

import control as ct
import numpy as np
import pytest

from derive import linear_plant, load_parameters
from derive.controllers import paper_controller
from reduce import reduce
from validate.closed_loop import analyze_closed_loop

SEEDS = (1, 2, 3)
PAPER_CONTROLLERS = ("R15", "balancmr4", "bstmr4", "balancmr5", "bstmr5", "zhou2", "ncfmr2", "zilouchian2")
REDUCTIONS = (("balancmr", 4), ("bstmr", 4), ("balancmr", 5), ("bstmr", 5), ("zhou", 2), ("ncfmr", 2),
              ("zilouchian", 2))


def _perturbed(sys, seed, rel=1e-14, similarity=True):
    """sys with every matrix entry perturbed by ``rel`` (relative) and, optionally, a random
    similarity T = I + 0.1 R (well conditioned) applied exactly in floating point."""
    rng = np.random.default_rng(seed)
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    A, B, C = (M * (1 + rel * rng.uniform(-1, 1, M.shape)) for M in (A, B, C))
    if similarity and A.size:
        n = A.shape[0]
        T = np.eye(n) + 0.1 * rng.normal(size=(n, n)) / np.sqrt(n)
        Ti = np.linalg.inv(T)
        A, B, C = T @ A @ Ti, T @ B, C @ Ti
    return ct.ss(A, B, C, D)


@pytest.fixture(scope="module")
def r15():
    return paper_controller("R15").ss


@pytest.mark.slow
@pytest.mark.parametrize("method, order", REDUCTIONS)
def test_reductions_of_r15_keep_their_verdicts_under_rounding(r15, method, order):
    K0, res0 = reduce(r15, order, method=method)
    for seed in SEEDS:
        K1, res1 = reduce(_perturbed(r15, seed, similarity=False), order, method=method)
        assert len(res1.unstable_poles_kept) == len(res0.unstable_poles_kept)
        s0, s1 = np.array(res0.singular_values), np.array(res1.singular_values)
        assert s0.shape == s1.shape
        if np.isfinite(res0.rounding_level):
            # sigma^2 each within the rounding bound (derive.lti.rounding.product_eig_bound)
            rl = max(res0.rounding_level, res1.rounding_level)
            assert np.all(np.abs(s0 ** 2 - s1 ** 2) <= 2 * rl * rl)
            assert np.array_equal(s0 == 0, s1 == 0)
        else:
            # square-root methods: each sigma_i to n eps sigma_1 (SVD of the factors' product),
            # relative 1e-4 where it is far above that (the schema's tolerance for reductions)
            big = s0 > 1e-6 * s0[0]
            assert np.allclose(s1[big], s0[big], rtol=1e-4)


@pytest.mark.slow
def test_stochastic_singular_values_of_the_own_vehicles_design_under_rounding():
    # the reductions of the own vehicle start from its RH-inf design, whose stable part is strictly
    # proper: bstmr regularises it (R = beta^2), and the Riccati equation of Q is ill conditioned.
    # Its sigma_6 = 7.6e-4 moved by 5e-4 relative for a 1e-12 change of the controller (and by
    # 1.5e-3 between two BLAS kernels) while Q came from the Schur solution and its factor from
    # Q's eigendecomposition; every sigma far above n eps sigma_1 must hold the schema's 1e-4
    from pathlib import Path

    from synth.riccati import synthesize_riccati
    from synth.weights import default_weights
    ps = load_parameters(Path(__file__).parent / "data" / "small_vehicle.toml")
    G = linear_plant(ps.nominal, "nominal").ss
    K = synthesize_riccati(G, default_weights(ps), plant_name="nominal").controller
    _, res0 = reduce(K, 5, method="bstmr")
    assert res0.regularisation > 0
    s0 = np.array(res0.singular_values)
    big = s0 > 1e-6 * s0[0]
    assert np.sum(big) == s0.size - 1          # sigma_7 ~ 5e-12 is compared by the bound below only
    for seed in SEEDS:
        _, res1 = reduce(_perturbed(K, seed), 5, method="bstmr")
        s1 = np.array(res1.singular_values)
        assert np.allclose(s1[big], s0[big], rtol=1e-4)
        assert np.all(np.abs(s1 - s0) <= 1e-4 * s0[0])
        assert res1.error_bound == pytest.approx(res0.error_bound, rel=1e-4)


@pytest.fixture(scope="module")
def cases():
    return [(c.name, linear_plant(c.parameters, c.name).ss) for c in load_parameters().cases]


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_CONTROLLERS)
def test_stability_and_margin_verdicts_of_the_printed_controllers_under_rounding(cases, name):
    K = paper_controller(name).ss
    for case, G in cases:
        a0 = analyze_closed_loop(G, K, case)
        for seed in SEEDS:
            a1 = analyze_closed_loop(_perturbed(G, 10 * seed), _perturbed(K, seed), case)
            assert (a1.stable, a1.marginal, a1.axis_poles) == (a0.stable, a0.marginal, a0.axis_poles), \
                (name, case, seed)
            if a0.stable:
                for attr in ("S_inf", "T_inf", "KS_inf", "disk_margin"):
                    assert getattr(a1, attr) == pytest.approx(getattr(a0, attr), rel=1e-6), (name, case, attr)


def _perturbed_parameters(ps, seed, rel=1e-14):
    """The parameter set with every dynamic parameter of every case and of the nominal vehicle
    moved by a relative ``rel`` (a few ulps): what other BLAS kernels do to the first steps."""
    import dataclasses

    from derive.params import DYNAMIC_PARAMETER_NAMES

    rng = np.random.default_rng(seed)

    def move(p):
        return p.replace(**{n: getattr(p, n) * (1 + rel * rng.uniform(-1, 1)) for n in DYNAMIC_PARAMETER_NAMES})

    cases = tuple(dataclasses.replace(c, parameters=move(c.parameters)) for c in ps.cases)
    return dataclasses.replace(ps, nominal=cases[0].parameters, cases=cases)


@pytest.mark.slow
def test_order1_design_is_the_same_under_rounding_and_keeps_its_stability_margin():
    # Order 1 has its optimum on the stability boundary of a load-box corner: the design keeps the
    # stated margin there (synth.fixed.local.STABILITY_MARGIN), so that corner's verdict and norm are
    # not rounding's, and the polish converges to one KKT point, the same from perturbed inputs.
    from pathlib import Path

    from derive.lti.rounding import DESIGN_RTOL, ties
    from synth.cases import fixed_search_all_cases
    from synth.fixed.core import design_plant_set, make_structure
    from synth.fixed.local import STABILITY_MARGIN
    from synth.fixed.search import _w0
    from synth.fixed.seeds import closed_loop_abscissas
    from validate.report.tolerances import tolerance_for

    ps = load_parameters(Path(__file__).parent / "data" / "small_vehicle.toml")
    runs = [fixed_search_all_cases(p, order=1) for p in (ps, _perturbed_parameters(ps, 1))]
    rtol_design = tolerance_for("controllers/fixed:1/controller/D/0/0")[0]
    for res in runs:
        theta = np.array(res.detail("theta"))
        a = closed_loop_abscissas(theta, make_structure("tf", 1), _w0(ps), design_plant_set(ps))
        assert np.max(a) <= -STABILITY_MARGIN * (1 - 1e-6)
        assert res.certified and all(np.isfinite(g) for _, g in res.plant_gammas)
    (g0, g1) = (r.worst_case_gamma for r in runs)
    # the design equalises the load cases' norms: the worst plant is named by the tie rule (the first
    # case, in file order, within derive.lti.rounding.DESIGN_RTOL of the largest), on both
    for res in runs:
        gam = dict(res.plant_gammas)
        first = next(c.name for c in ps.cases if ties(gam[c.name], res.worst_case_gamma, DESIGN_RTOL))
        assert res.worst_case_plant == first
        assert res.worst_case_gamma == max(gam[c.name] for c in ps.cases)
    assert g1 == pytest.approx(g0, rel=1e-4)        # the schema's row for certified worst cases
    for M in ("A", "B", "C", "D"):
        assert np.allclose(getattr(runs[1].controller, M), getattr(runs[0].controller, M), rtol=rtol_design, atol=0)
    for (n0, x0), (n1, x1) in zip(runs[0].plant_gammas, runs[1].plant_gammas):
        assert n0 == n1 and x1 == pytest.approx(x0, rel=rtol_design)
