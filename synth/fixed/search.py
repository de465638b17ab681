"""Fixed-structure low-order robust controllers by direct search, for all load cases at once.

``res = fixed_structure_search(load_parameters(), order=2)`` searches a proper
controller of order 1, 2 or 3 (structure ``"tf"``) or the filtered PD-like
form (``"pd"``, order 2) that minimises the worst case over the design plants
(the five load cases, optionally samples of the load box) of the weighted
mixed-sensitivity objective

    gamma_i(K) = || [W_S S_i ; W_KS K S_i ; W_T T_i] ||inf

of :mod:`synth.weights`, with closed-loop stability of every design plant (the
five cases and the load-box samples) as a hard requirement.

Approaches (``approach=``)
--------------------------
``"convex"`` (a)
    convex-concave SOCP iteration with cvxpy + Clarabel
    (:mod:`synth.fixed.convex`): the closed-loop characteristic function
    Psi_i = (y den_i + x num_i)/F_i is linear in the controller coefficients;
    |Psi_i| is replaced by its linear lower bound Re(conj(Psi_c) Psi)/|Psi_c|
    around the current controller, and Re(conj(Psi_c) Psi) > 0 is a
    Nyquist-winding stability certificate (the new characteristic
    polynomial has as many RHP roots as the old one: none);
``"local"`` (b)
    local nonsmooth polishing: SLSQP on the epigraph of the max over plants and
    grid frequencies of log |.| with closed-loop spectral-abscissa constraints
    (:mod:`synth.fixed.local`);
``"convex+local"``
    (a) then (b) from its result (the default: the best of both).

Both run on frequency grids that are refined at the exact peak frequencies
between rounds.  Certification is independent of the optimiser
(:mod:`synth.fixed.certify`): closed-loop eigenvalues of the full
interconnection on every plant, exact H-inf norms (:func:`derive.lti.hinf_norm`),
gain/phase margins, a dense grid over the load box.

Seeds respect what :mod:`synth.analysis` proved: an odd number of real
unstable controller poles (parity interlacing) and no integrator
(:mod:`synth.fixed.seeds`).  The result is deterministic for a given ``seed``.

References
----------
A. Karimi, C. Kammer, "A data-driven approach to robust control of
multivariable systems by convex optimization", Automatica 85 (2017) 227-233
(convex-concave frequency-domain H-inf with a stability certificate).
P. Apkarian, D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51 (2006) 71-86.
J. V. Burke, D. Henrion, A. S. Lewis, M. L. Overton, HIFOO, IFAC ROCOND 2006.
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed., 2005,
sec. 5.10 (minimal input usage ||KS|| >= 1/|G_s(p)|).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import control as ct
import numpy as np

from derive.errors import InfeasibleError, InputError, SystemTypeError
from derive.lti import classify_poles, closed_loop_system, hinf_norm, is_stable
from derive.lti.rounding import first_tied_max
from synth.analysis import controller_poles_report, minimal_effort_bound
from synth.fixed.certify import certify_plant
from synth.weights import weighted_objective
from synth.fixed.core import (controller_ss, design_plant_set, frequency_data, grid_objective,
                         load_box_plants, make_structure, theta_from_ss)
from synth.fixed.local import STABILITY_MARGIN
from synth.fixed.seeds import closed_loop_abscissas, reduced_optimum_seeds, stabilising_seeds

__all__ = ["FixedStructureResult", "fixed_structure_search", "certify_fixed", "plant_optima",
           "PlantOptimum", "APPROACHES"]

APPROACHES = ("convex", "local", "convex+local")


@dataclass(frozen=True)
class FixedStructureResult:
    """Outcome of :func:`fixed_structure_search` (every number certified independently).

    Attributes
    ----------
    controller : control.StateSpace
        K, in the convention U = K (r - alpha).
    order, structure, approach : int, str, str
    worst_case_gamma : float
        max over the objective plants of the exact gamma_i (:func:`derive.lti.hinf_norm`).
    worst_case_plant : str
        The plant attaining it.
    plant_gammas : tuple of (name, gamma)
        Exact gamma for each plant of the design set (objective and stability roles).
    grid_gamma : float
        The optimiser's own (grid) value of the worst case, for comparison.
    certified : bool
        Every design plant and every load-box certification point is strictly
        stable and |worst_case_gamma - max gamma_i| is consistent.
    stable_on_plants : tuple of (name, bool)
    load_box_stable : bool
        Strictly stable on every point of the dense load-box grid.
    load_box_worst_abscissa : float
        Largest closed-loop real part over that grid [1/s].
    load_box_grid : (int, int)
    ks_norm_nominal : float
        ||K S||inf on the nominal plant [V/rad].
    minimal_effort_bound : float
        1/|G_s(p)| on the nominal plant [V/rad].
    margins : tuple of (name, (gm_low, gm_high), pm_deg)
    controller_poles : tuple of complex
    n_real_rhp_poles : int
    has_integrator : bool
    objective_history : tuple of float
        Worst-case grid objective after each outer iteration / round.
    seed : int
    elapsed : float
        seconds
    details : tuple of (str, object)
    """

    controller: ct.StateSpace
    order: int
    structure: str
    approach: str
    worst_case_gamma: float
    worst_case_plant: str
    plant_gammas: tuple
    grid_gamma: float
    certified: bool
    stable_on_plants: tuple
    load_box_stable: bool
    load_box_worst_abscissa: float
    load_box_grid: tuple
    ks_norm_nominal: float
    minimal_effort_bound: float
    margins: tuple
    controller_poles: tuple
    n_real_rhp_poles: int
    has_integrator: bool
    objective_history: tuple
    seed: int
    elapsed: float
    weights: object = None
    details: tuple = field(default_factory=tuple)

    def gamma_of(self, name):
        return dict(self.plant_gammas)[name]

    def detail(self, key, default=None):
        return dict(self.details).get(key, default)


def _resolve_weights(parameter_set, weights):
    if weights is None:
        from synth.weights import default_weights
        return default_weights(parameter_set)
    for attr in ("W_S", "W_KS", "W_T"):
        if not hasattr(weights, attr):
            raise SystemTypeError(f"weights: expected an object with W_S, W_KS and W_T but "
                                  f"{type(weights).__name__} has no {attr}")
    return weights


def _check_parameter_set(ps):
    if not getattr(ps, "cases", None):
        raise SystemTypeError(f"parameter_set: expected a derive ParameterSet with load cases "
                              f"but found {type(ps).__name__}")


def certify_fixed(K, parameter_set, weights, plants=None, box_grid=(11, 12), with_margins=True):
    """certs, box = certify_fixed(K, ps, weights): exact certificates and the load-box sweep.

    Returns a list of :class:`synth.fixed.certify.PlantCertificate` (one per
    design plant; the five cases first) and ``(stable, worst_abscissa)`` over a
    ``box_grid`` grid of the load box (eigenvalues of the full interconnection).
    """
    if plants is None:
        plants = design_plant_set(parameter_set, load_box="none")
    certs = [certify_plant(p.name, p.ss, K, weights, role=p.role,
                           with_margins=with_margins and p.role == "objective")
             for p in plants.plants]
    worst, stable = -np.inf, True
    for _, G in load_box_plants(parameter_set, *box_grid):
        st = classify_poles(closed_loop_system(G, K).A)
        worst, stable = max(worst, st.abscissa), stable and st.stable
    return certs, (stable, worst)


#: Structures with at most this many coefficients (order 1: three) end with :func:`_exact_polish`.
#: Their objective has a flat valley in which the convex-concave and local steps stop short, at a
#: point that rounding decides (own vehicle, order 1: worst gamma 75.10 to 77.43 on four BLAS
#: kernels, the third coefficient anywhere from 332 to 598).  After the polish: own vehicle
#: 74.810347 and the paper's file 192.69626 under the Haswell, Nehalem and Sandybridge kernels,
#: coefficients within 2e-5.  The stability margin costs order 1 what it gained on the boundary:
#: 74.24 (own) and 189.41 (paper) were reached with a load-box corner's loop at abscissa -2e-6.
#: Orders 2 and 3 were measured to agree across kernels to 1e-11 without it.
EXACT_POLISH_MAX_PARAMETERS = 3
#: Restarts of the exact polish's SLSQP where it stops short of convergence (:func:`_exact_polish`).
EXACT_POLISH_RESTARTS = 4


def _exact_polish(theta, value, struct, w0, plants, weights, maxiter=50):
    """``theta, gamma = _exact_polish(theta, gamma, ...)``: SLSQP on the exact worst-case gamma.

    The epigraph form of the grid polish (:func:`synth.fixed.local.polish`), on exact norms:

        minimise s  subject to  s >= log gamma_i(theta)    (objective plants)
                                -abscissa_j(theta)/w0 >= STABILITY_MARGIN   (every design plant)

    (s = log t: the epigraph variable on the scale of the constraints; with t itself, of the
    size of the norms, SLSQP took three restarts and 123 iterations to the same point on the
    own vehicle's order 1, against one run of 39),

    with gamma_i = :func:`derive.lti.hinf_norm` of the weighted objective and its gradient
    exact at the peak frequency (the gradient of a simple largest singular value at a fixed
    frequency, :func:`synth.fixed.local.log_objective_and_gradient`; the peak's own shift does
    not enter to first order).  The stability margin is
    :data:`synth.fixed.local.STABILITY_MARGIN`: a polish that only kept the loops stable drove a
    load-box corner onto the boundary (abscissa -2e-6 and -1e-8 on two BLAS kernels, its norm
    finite on one and infinite on the other), and a derivative-free simplex with that margin as a
    barrier stopped wherever it met it (74.81 and 76.21 on two kernels); the KKT point of this
    problem is the same on every kernel (74.810347 under Haswell, Sandybridge, Prescott and Nehalem, also from
    inputs perturbed by 1e-14; coefficients within 5e-6).  SLSQP is restarted where it stops short
    (:data:`EXACT_POLISH_RESTARTS`).  A result is kept if it keeps the margin and is better than
    the start, or the start lacks the margin.

    References
    ----------
    D. Kraft, "A software package for sequential quadratic programming", DFVLR-FB 88-28 (1988).
    P. Apkarian, D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51 (2006) 71-86.
    """
    import scipy.optimize

    from synth.fixed.local import log_objective_and_gradient

    x0 = np.asarray(theta, float)
    scale = np.abs(x0) + 1e-6 * max(1.0, float(np.max(np.abs(x0))))
    objective = plants.objective
    rows = [k for k, p in enumerate(plants.plants) if p.role == "objective"]
    cache = {}

    def norms(t):
        key = t.tobytes()
        if key not in cache:
            Kt = controller_ss(t, struct, w0)
            cache.clear()
            cache[key] = [hinf_norm(weighted_objective(p.ss, Kt, weights)) for p in objective]
        return cache[key]

    def con_perf(z):
        g = np.array([gw[0] for gw in norms(z[:-1] * scale)])
        return z[-1] - np.log(np.where(np.isfinite(g), g, 1e300))

    def con_perf_jac(z):
        t = z[:-1] * scale
        J = np.zeros((len(objective), z.size))
        for r, (k, (g, w)) in enumerate(zip(rows, norms(t))):
            # a peak at w = inf is the high-frequency limit ||D||: its gradient is that of a frequency
            # far above every pole (1e6 w0); a peak at w = 0, that of a frequency far below them
            w = 1e6 * w0 if math.isinf(w) else (w if w > 0 else 1e-6 * w0)
            fd = frequency_data(plants, weights, [w], w0)
            _, dlog = log_objective_and_gradient(t, struct, fd, [k])
            J[r, :-1] = -dlog[0] * scale
        J[:, -1] = 1.0
        return J

    def con_stab(z):
        return -closed_loop_abscissas(z[:-1] * scale, struct, w0, plants) - STABILITY_MARGIN

    def con_stab_jac(z):
        base = con_stab(z)
        J = np.zeros((base.size, z.size))
        for j in range(z.size - 1):
            zp = z.copy()
            zp[j] += 1e-7 * max(1.0, abs(z[j]))
            J[:, j] = (con_stab(zp) - base) / (zp[j] - z[j])
        return J

    def worst(x):
        g = max(gw[0] for gw in norms(x))
        ok = np.max(closed_loop_abscissas(x, struct, w0, plants)) <= -STABILITY_MARGIN * (1 - 1e-6)
        return float(g) if ok and np.isfinite(g) else math.inf

    # the start may lack the margin (the grid polish holds it on the grid's iterates only): then any
    # result that keeps it is taken; if none does, the start is returned as it came
    best_x, best_g = x0, worst(x0)
    # the cases' norms are equal at the optimum (order 1: their common peak at w = inf), so SLSQP's
    # active constraints are nearly dependent and its line search can stop short: it is restarted from
    # where it stopped (at most RESTARTS times) until it ends converged or gains nothing
    for _ in range(1 + EXACT_POLISH_RESTARTS):
        z0 = np.concatenate([best_x / scale, [math.log(best_g) if np.isfinite(best_g) else
                                              float(np.nanmax(-con_perf(np.append(best_x / scale, 0.0))))]])
        with np.errstate(all="ignore"):
            res = scipy.optimize.minimize(
                lambda z: z[-1], z0, jac=lambda z: np.eye(z.size)[-1], method="SLSQP",
                constraints=[{"type": "ineq", "fun": con_perf, "jac": con_perf_jac},
                             {"type": "ineq", "fun": con_stab, "jac": con_stab_jac}],
                options={"maxiter": maxiter, "ftol": 1e-12})
        t = res.x[:-1] * scale
        g = worst(t)
        if not g < best_g:
            break
        gain = (best_g - g) / g
        best_x, best_g = t, g
        if res.status == 0 or gain < 1e-9:
            break
    if not math.isfinite(best_g):
        return x0, float(value)
    return np.asarray(best_x, float), float(best_g)


def _w0(parameter_set):
    from derive import linear_plant
    G = linear_plant(parameter_set.nominal, "nominal").ss
    return float(max(np.linalg.eigvals(G.A).real))


def _refine_grid(w, theta, struct, w0, plants, weights):
    """(grid, exact_worst) -- add exact peak frequencies (and neighbours) of every objective plant."""
    K = controller_ss(theta, struct, w0)
    new = [w]
    worst = 0.0
    for p in plants.objective:
        try:
            g, f = hinf_norm(weighted_objective(p.ss, K, weights))
        except Exception:  # noqa: BLE001 - unstable loop: nothing to add
            worst = np.inf
            continue
        worst = max(worst, g)
        if np.isfinite(f) and f > 0:
            new.append(f * np.array([0.97, 0.99, 0.997, 1.0, 1.003, 1.01, 1.03]))
    return np.unique(np.concatenate(new)), worst


def fixed_structure_search(parameter_set, order=2, structure="tf", weights=None,
                           approach="convex+local", seed=0, load_box="stability", n_box=3,
                           n_seeds=2, grid=None, rounds=2, max_iter=40, seed_controller=None,
                           box_grid=(11, 12), reduced_seeds=True, max_extra_rounds=4, refine_tol=1e-3,
                           verbose=False, design_cases=None):
    """res = fixed_structure_search(parameter_set, order=2, structure="tf", weights=None, approach="convex+local", seed=0)

    Search a fixed-structure controller minimising the worst-case weighted
    mixed-sensitivity H-inf norm over the load cases (module docstring).

    Parameters
    ----------
    parameter_set : derive.params.ParameterSet
        Its cases (nominal + load cases) are the objective plants.
    order : int
        1, 2 or 3 (``"tf"``); 2 for ``"pd"``.
    structure : {"tf", "pd"}
    weights : object with W_S, W_KS, W_T, optional
        Default :func:`synth.weights.default_weights(parameter_set)`.
    approach : {"convex", "local", "convex+local"}
    seed : int
        Seeds the deterministic generator of the stabilising starting points.
    load_box : {"stability", "objective", "none"}
        Role of the ``n_box`` x ``n_box`` load-box samples in the design.
    n_seeds : int
        Number of stabilising starting points; each gets one round, the best
        (exact worst case) continues.
    grid : array, optional
        Initial frequency grid [rad/s] (default 1e-4..1e6, 150 points).
    rounds : int
        Grid refinements at the exact peak frequencies; up to ``max_extra_rounds``
        more while the exact worst case exceeds the grid value by more than
        ``refine_tol`` (relative).
    max_iter : int
        Iterations per round (SOCP iterations for "convex", SLSQP iterations for "local").
    seed_controller : control.StateSpace, optional
        Start (also) from this controller (must have ``order`` states).
    box_grid : (int, int)
        Load-box certification grid (mass x height).
    reduced_seeds : bool
        Also start from the nominal full-order optimum reduced to ``order``
        (:func:`synth.fixed.seeds.reduced_optimum_seeds`).
    design_cases : sequence of str, optional
        Names of the load cases the search designs on (the nominal case always);
        all by default.  The result is certified on every case of
        ``parameter_set`` either way, and its worst case is over all of them
        (:func:`synth.cases.fixed_search_all_cases` chooses the subset).

    Returns
    -------
    FixedStructureResult

    Raises
    ------
    InputError
        bad order/structure/approach.
    InfeasibleError
        no stabilising seed found, or no certified controller.
    """
    t0 = time.perf_counter()
    _check_parameter_set(parameter_set)
    struct = make_structure(structure, order)
    if approach not in APPROACHES:
        raise InputError(f"approach: expected one of {APPROACHES} but found {approach!r}")
    weights = _resolve_weights(parameter_set, weights)
    plants = every_plant = design_plant_set(parameter_set, load_box=load_box, n_box=n_box)
    if design_cases is not None:
        names = {c.name for c in parameter_set.cases}
        unknown = sorted(set(design_cases) - names)
        if unknown:
            raise InputError(f"design_cases: expected names of load cases but found {unknown}")
        keep = set(design_cases) | {parameter_set.cases[0].name}
        plants = type(plants)(tuple(p for p in plants.plants if p.role != "objective" or p.name in keep))
    w0 = _w0(parameter_set)
    w = np.logspace(-4, 6, 150) if grid is None else np.asarray(grid, float)

    seeds = []
    if seed_controller is not None:
        th = theta_from_ss(seed_controller, struct, w0)
        if np.max(closed_loop_abscissas(th, struct, w0, plants)) >= 0:
            raise InputError("seed_controller: it does not stabilise every design plant")
        seeds.append(th)
    if reduced_seeds and len(seeds) < n_seeds:
        seeds += reduced_optimum_seeds(struct, w0, plants, weights)[: n_seeds - len(seeds)]
    if len(seeds) < n_seeds:
        try:
            seeds += stabilising_seeds(struct, w0, plants, seed=seed, count=n_seeds - len(seeds))
        except InfeasibleError:
            if not seeds:
                raise

    from synth.fixed.convex import convex_concave
    from synth.fixed.local import polish

    def one_round(th, grid_k, history):
        fd = frequency_data(plants, weights, grid_k, w0)
        if approach in ("convex", "convex+local"):
            th, h = convex_concave(th, struct, w0, plants, fd, max_iter=max_iter)
            history += h
        if approach in ("local", "convex+local"):
            th, h = polish(th, struct, w0, plants, fd, maxiter=max_iter)
            history += h
        grid_k, exact = _refine_grid(grid_k, th, struct, w0, plants, weights)
        Kk = controller_ss(th, struct, w0)
        if not all(is_stable(closed_loop_system(p.ss, Kk).A) for p in plants.plants):
            exact = np.inf
        return th, grid_k, exact

    # stage 1: one round from every seed; stage 2: only the best continues (rounds + refinements)
    first = []
    for k, th in enumerate(seeds):
        history = []
        th, grid_k, exact = one_round(th, w, history)
        if verbose:
            from derive.io import progress
            progress(f"fixed {structure}{order} seed {k}: after round 1 exact worst case {exact:.4f}")
        first.append((exact, k, th, grid_k, history))
    first.sort(key=lambda e: (e[0], e[1]))
    exact, k, th, grid_k, history = first[0]
    best = None
    if np.isfinite(exact):
        for r in range(1, rounds + max_extra_rounds):
            fd_chk = frequency_data(plants, weights, grid_k, w0)
            g_grid = float(np.max(grid_objective(th, struct, fd_chk)[fd_chk.objective_mask]))
            if r >= rounds and exact <= g_grid * (1 + refine_tol):
                break
            th_new, grid_new, exact_new = one_round(th, grid_k, history)
            grid_k = grid_new
            if exact_new <= exact:
                th, exact = th_new, exact_new
        fd = frequency_data(plants, weights, grid_k, w0)
        val = float(np.max(grid_objective(th, struct, fd)[fd.objective_mask]))
        best = (th, val, history, exact, grid_k)
    if best is None:
        raise InfeasibleError(f"fixed-structure search ({structure}, order {order}): no stabilising "
                              f"result from {len(seeds)} seeds")
    th, grid_val, history, exact, grid_k = best
    if th.size <= EXACT_POLISH_MAX_PARAMETERS:
        th, exact = _exact_polish(th, exact, struct, w0, plants, weights)
        history.append(exact)
        grid_k, _ = _refine_grid(grid_k, th, struct, w0, plants, weights)
        fd = frequency_data(plants, weights, grid_k, w0)
        grid_val = float(np.max(grid_objective(th, struct, fd)[fd.objective_mask]))
    K = controller_ss(th, struct, w0)
    certs, (box_ok, box_worst) = certify_fixed(K, parameter_set, weights, every_plant, box_grid)
    obj = [c for c in certs if c.role == "objective"]
    # the design equalises several plants' norms (order 1: the five cases to 1e-8): the worst plant is
    # named by the tie rule, not by the last bits
    worst = obj[first_tied_max([c.gamma for c in obj])]
    worst_gamma = max(float(c.gamma) for c in obj)
    poles, n_rhp, n_int = controller_poles_report(K)
    nominal = every_plant.plants[0]
    certified = bool(all(c.stable for c in certs) and box_ok and np.isfinite(worst_gamma))
    return FixedStructureResult(
        controller=K, order=struct.order, structure=struct.name, approach=approach,
        worst_case_gamma=worst_gamma, worst_case_plant=worst.name,
        plant_gammas=tuple((c.name, float(c.gamma)) for c in certs), grid_gamma=grid_val,
        certified=certified, stable_on_plants=tuple((c.name, c.stable) for c in certs),
        load_box_stable=box_ok, load_box_worst_abscissa=box_worst, load_box_grid=tuple(box_grid),
        ks_norm_nominal=float(obj[0].ks_norm), minimal_effort_bound=minimal_effort_bound(nominal.ss),
        margins=tuple((c.name, c.gain_margin, c.phase_margin_deg) for c in obj),
        controller_poles=tuple(complex(p) for p in poles), n_real_rhp_poles=n_rhp,
        has_integrator=bool(n_int), objective_history=tuple(history), seed=int(seed),
        elapsed=time.perf_counter() - t0, weights=weights,
        details=(("theta", tuple(float(v) for v in th)), ("w0", w0), ("n_seeds", len(seeds)),
                 ("load_box", load_box), ("grid_points", int(grid_k.size)),
                 ("certificates", tuple(certs))))


@dataclass(frozen=True)
class PlantOptimum:
    """Full-order optimum of one plant: ``gamma`` (verified), bracket ``gamma_lower``, ``method``."""

    name: str
    gamma: float
    gamma_lower: float
    gamma_checked: float
    order: int
    method: str


def plant_optima(parameter_set, weights=None):
    """optima = plant_optima(ps, weights): each load case's own full-order H-inf optimum.

    Uses :func:`synth.riccati.hinfsyn_riccati` (verified bisection on SB10FD) on
    :func:`synth.weights.generalized_plant`; the level is re-checked here with
    :func:`synth.weights.weighted_objective` and :func:`derive.lti.hinf_norm`.  No single
    controller of any order can have a worst case below max(gamma) over the
    cases: that maximum is the lower bound of the worst-case gamma target.
    """
    _check_parameter_set(parameter_set)
    weights = _resolve_weights(parameter_set, weights)
    from derive import linear_plant
    from synth.riccati import hinfsyn_riccati
    from synth.weights import generalized_plant

    out = []
    for c in parameter_set.cases:
        G = linear_plant(c.parameters, c.name).ss
        sol = hinfsyn_riccati(generalized_plant(G, weights))
        cert = certify_plant(c.name, G, sol.K, weights, with_margins=False)
        out.append(PlantOptimum(c.name, float(sol.gamma), float(sol.gamma_lower), float(cert.gamma),
                                int(sol.K.nstates), "riccati (SB10FD bisection)"))
    return tuple(out)
