"""The whole pipeline: derive → synth → reduce → fixed-structure → validate.

``report = run_pipeline(parameter_set)`` returns a frozen :class:`RunReport`
with every number the report, the claims ledger and ``results.json`` show.
Everything is deterministic (seeded sampling and searches), so two runs give
the same ``results.json``.

Controllers assessed
--------------------
For every vehicle:

* the RH∞ designs on the nominal plant of the file (Youla/Nevanlinna–Pick, LMI, Riccati);
* the fixed-structure designs of orders 1–3 for all load cases and the load box at once (for a
  file of more than :data:`synth.cases.DESIGN_CASES` cases: designed on representative and binding
  cases, certified on every one, :func:`synth.cases.fixed_search_all_cases`).

For a vehicle of the user's own (no preset): the highest-order RH∞ design
that stabilises the nominal plant, the smallest gamma of them (:func:`high_order_design`) reduced by all
five methods to orders 2–5 (:data:`OWN_REDUCTIONS`; a method whose
assumptions fail at some order is listed with its reason).

For the paper's vehicle (``preset = "vu-nguyen-2021"``): the paper's printed
controllers (``paper:R15`` and the rows of Tables 2–4) and our reductions of
``paper:R15`` with the paper's methods and orders, the comparison with
Tables 2–4 and the deployment studies of section 4.3.

Each controller is checked on the derived load cases (from the parameter
file), over the file's load box (:func:`derive.loadbox.load_box_of`) and on
every reference transfer function the file gives (closed-loop poles of the
full interconnection); the checks (load box, recoverable tilt, physical
limit) are those of ``flywheel-bike validate``
(:func:`validate.validation.validate_controller`).  For the user's own
vehicle the nonlinear recoverable tilt (the costly check: batches of
nonlinear simulations per load case) is computed for the RH∞ and
fixed-structure designs that are strictly stable on every load case and over
the load box, not for the reductions (``flywheel-bike validate`` gives it for
any controller).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from dataclasses import replace as _replace

from derive.controllers import paper_controller
from derive.errors import FlywheelBikeError
from derive.io import Heartbeat, progress as _stderr
from derive.linearize import linear_plant
from derive.loadbox import load_box_of
from derive.lti import hinf_norm
from derive.lti.rounding import DESIGN_RTOL, ties
from derive.lti.threads import single_blas_thread
from derive.summary import derive_report
from reduce import reduce as reduce_controller
from reduce.paper_tables import compare_with_paper as compare_tables
from synth.analysis import controller_poles_report, parity_interlacing, performance_limits
from synth.api import synthesize
from synth.cases import fixed_search_all_cases
from synth.fixed import plant_optima
from synth.weights import default_weights, weighted_objective

from validate.closed_loop import analyze_closed_loop
from validate.recoverable import case_limits
from validate.deploy import deployment_study, discretize, sampled_closed_loop
from validate.engine import default_workers, executor
from validate.parallel import tick, ticks
from validate.validation import validate_controller

__all__ = ["ControllerUnderTest", "ControllerVerdict", "RunReport", "run_pipeline", "PAPER_SET",
           "REDUCTION_SET", "OWN_REDUCTIONS", "PAPER_PRESET", "high_order_design"]

#: The preset of the paper's vehicle (``preset = "vu-nguyen-2021"`` in ``[parameters]``).
PAPER_PRESET = "vu-nguyen-2021"
#: (method, order) of the reductions of the pipeline's own high-order design: all five methods, orders 2-5.
OWN_REDUCTIONS = tuple((m, n) for m in ("balancmr", "bstmr", "zhou", "ncfmr", "zilouchian") for n in (2, 3, 4, 5))

#: The paper's printed controllers that the report assesses (eqs. (41)-(42), Tables 2-4).
PAPER_SET = ("R15", "balancmr4", "bstmr4", "balancmr5", "bstmr5", "zhou2", "ncfmr2", "zilouchian2")
#: (method, order) of the paper's reductions, redone by us on paper:R15.
REDUCTION_SET = (("balancmr", 4), ("bstmr", 4), ("balancmr", 5), ("bstmr", 5), ("zhou", 2),
                 ("ncfmr", 2), ("zilouchian", 2))
FIXED_ORDERS = (1, 2, 3)
#: Load cases per job of the plant optima (each case's full-order H-inf optimum).
OPTIMA_CHUNK = 25
#: Load cases per job of physical limits (validate.recoverable.case_limits): a worker builds the
#: optimal-control problems once, so a few cases share one job.
LIMIT_CHUNK = 8


def _chunks(seq, size):
    return [tuple(seq[i:i + size]) for i in range(0, len(seq), size)]


@dataclass(frozen=True)
class ControllerUnderTest:
    """A controller the report assesses."""

    key: str        # "paper:R15", "reduced:balancmr4", "synth:lmi", "fixed:2"
    origin: str     # "paper", "reduced", "synthesis", "fixed"
    order: int
    ss: object      # control.StateSpace
    note: str = ""


@dataclass(frozen=True)
class ControllerVerdict:
    """Everything measured for one controller.

    ``validation`` is the :class:`validate.validation.ValidationReport` of
    ``flywheel-bike validate`` (derived load cases, recoverable tilt, load
    box); ``printed_cases`` adds the paper's printed plants.
    """

    controller: ControllerUnderTest
    validation: object      # ValidationReport
    printed_cases: tuple    # ClosedLoopAnalysis per reference plant of the file (eqs. (36)-(40) for the paper)
    gammas: tuple           # (case, weighted mixed-sensitivity gamma) per derived case
    n_real_rhp_poles: int
    seconds: float

    @property
    def cases(self):
        return tuple(c.linear for c in self.validation.cases)

    @property
    def recovery(self):
        return tuple(c.recovery for c in self.validation.cases)

    @property
    def box(self):
        return self.validation.box

    @property
    def stable_all(self):
        return all(c.stable for c in self.cases)

    @property
    def stable_all_printed(self):
        return all(c.stable for c in self.printed_cases)

    @property
    def robust(self):
        """Strictly stable on every load case and over the whole load box."""
        return bool(self.stable_all and self.box.robustly_stable)

    @property
    def worst_disk_margin(self):
        """The smallest disk margin over the load cases (0 when some loop is not stable)."""
        return min((c.disk_margin if c.stable else 0.0) for c in self.cases)

    @property
    def worst_max_real_pole(self):
        return max(c.max_real_pole for c in self.cases)

    @property
    def worst_gamma(self):
        return max(g for _, g in self.gammas)

    def case(self, name):
        return next(c for c in self.cases if c.case == name)

    def min_recovery_fraction(self):
        """Smallest recoverable fraction over the load cases (nan when not computed)."""
        if any(r is None for r in self.recovery):
            return float("nan")
        return min(r.fraction for r in self.recovery)


@dataclass(frozen=True)
class RunReport:
    """Result of :func:`run_pipeline`."""

    parameters_source: str
    case_parameters: tuple   # (case name, VehicleParameters), nominal first
    derive: dict
    parity: object
    limits: tuple            # (case, PerformanceLimits)
    weights: object
    synthesis: tuple         # SynthesisResult of youla, lmi, riccati
    fixed: tuple             # FixedStructureResult per order
    plant_optima: tuple      # synth.fixed.PlantOptimum per case (the lower bound of any single controller)
    reductions: tuple        # (key, ReductionResult)
    paper_tables: tuple      # reduce.paper_tables.PaperComparison
    verdicts: tuple          # ControllerVerdict
    physical_limits: tuple   # (case, limit_deg)
    deployment: tuple        # (controller key, validate.deploy.DeploymentStudy) at Ts = 10 ms
    zhou2_sampled: object    # validate.deploy.SampledLoopCheck of paper:zhou2 at 10 ms (section 4.3), paper only
    timings: tuple           # (stage, seconds)
    front: object = None     # validate.report.front.FrontSection: the sampled loop's Pareto front
    preset: str = None       # the file's preset (PAPER_PRESET for the paper's vehicle)
    load_box: object = None  # derive.loadbox.LoadBox the controllers were checked on
    high_order: str = None   # key of the controller that the reductions start from
    reduction_failures: tuple = ()   # (key, reason) of reductions whose method's assumptions fail
    parameter_set: object = None     # the ParameterSet of the run
    front_recovery: tuple = ()       # validate.deploy.sampled_recovery.SampledRecoveryCase per load case:
                                     # the front's point for the requirements in the sampled, delayed loop
    board_delay: object = None       # validate.deploy.timing.BoardDelay when the delay was measured
    delay_check: object = None       # validate.deploy.timing.DelayCheck: the recommended point on the chip
    rates: object = None             # validate.report.rates.RateChoice when [requirements] ts = "choose"
    box_proof: object = None         # synth.fixed.box_proof.BoxCertificate of the recommended point (prove=True)

    @property
    def is_paper(self):
        return self.preset == PAPER_PRESET

    def verdict(self, key):
        return next(v for v in self.verdicts if v.controller.key == key)

    def fixed_targets(self, order=2):
        """Targets of the fixed-structure controller of ``order``: (target, bar, measured, met).

        The bars: strictly stable on every case and the load box; worst-case γ
        within 5 % of the largest per-plant full-order optimum (the lower bound
        of any single controller); recoverable tilt >= 95 % of the physical
        limit; ||KS||∞ within twice the minimal effort 1/|G_s(p)| (Glover's
        bound, :func:`synth.analysis.performance_limits`).
        """
        v = self.verdict(f"fixed:{order}")
        fx = next(r for r in self.fixed if r.order == order)
        bound = max(o.gamma for o in self.plant_optima)
        effort = dict(self.limits)["nominal"].effort_min
        ks = v.case("nominal").KS_inf
        frac = v.min_recovery_fraction()
        return (
            (f"strictly stable on all {len(v.cases)} load cases and the load box", "all stable",
             f"plants max Re {v.worst_max_real_pole:+.3g}; box stable fraction {v.box.stable_fraction:.3f}, "
             f"worst {v.box.worst_max_real_pole:+.3g}", v.stable_all and v.box.robustly_stable),
            ("worst-case gamma <= 1.05 x max per-plant optimum", f"<= {1.05 * bound:.4g} (1.05 x {bound:.4g})",
             f"{v.worst_gamma:.4g} ({fx.worst_case_plant})", v.worst_gamma <= 1.05 * bound),
            ("recoverable tilt >= 95 % of the physical limit on every case", ">= 0.95",
             f"min fraction {frac:.4f}", frac >= 0.95),
            ("KS_inf <= 2 x 1/|G_s(p)| on the nominal plant", f"<= {2 * effort:.5g} V/rad (2 x {effort:.5g})",
             f"{ks:.5g} V/rad", ks <= 2 * effort),
        )


def _named(ss, name):
    """``ss`` under an explicit name (python-control's automatic "sys[N]" differs between runs)."""
    import control as ct
    return ct.ss(ss.A, ss.B, ss.C, ss.D, name=name)


def reference_plants(parameter_set):
    """``[(case, ss), ...]``: the reference transfer functions of the file as state space."""
    return [(c.name, c.reference.ss) for c in parameter_set.cases if getattr(c, "reference", None) is not None]


def high_order_design(synthesis):
    """The pipeline's own high-order controller, the one the reductions start from: among the RH∞
    designs that stabilise the nominal plant, those of the largest order; of them the one with the
    smallest certified gamma, designs within :data:`derive.lti.rounding.DESIGN_RTOL` of it tying and
    the tie going to Riccati, then LMI, then Youla (Riccati's controller is the same on every machine
    to rounding; the LMI's is defined only to its SDP's tolerance); None when none stabilises."""
    rank = {"riccati": 0, "lmi": 1, "youla": 2}
    ok = [r for r in synthesis if r.closed_loop_stable]
    if not ok:
        return None
    top = max(r.order for r in ok)
    ok = [r for r in ok if r.order == top]
    best = min(r.gamma_checked for r in ok)
    tied = [r for r in ok if ties(r.gamma_checked, best, DESIGN_RTOL) or r.gamma_checked == best]
    return min(tied, key=lambda r: rank.get(r.method, 9))


def assess(controller, parameter_set, weights, progress=None, recovery="all", limits=None):
    """``verdict = assess(controller, parameter_set, weights)``: the checks of one controller.

    Runs :func:`validate.validation.validate_controller` (what ``flywheel-bike
    validate`` reports) and adds the reference plants of the file and the
    weighted mixed-sensitivity level γ on every derived load case.
    ``recovery="robust"`` computes the nonlinear recoverable tilt only when
    the controller is strictly stable on every load case and over the load box;
    ``limits`` are the physical limits per case when already computed.
    """
    t0 = time.perf_counter()
    K = controller.ss
    validation = validate_controller(K, parameter_set, name=controller.key, source=controller.note,
                                     report_progress=progress, recovery=recovery, limits=limits)
    gammas = tuple((c.name, hinf_norm(weighted_objective(linear_plant(c.parameters, c.name).ss, K, weights))[0])
                   for c in parameter_set.cases)
    printed = tuple(analyze_closed_loop(G, K, name) for name, G in reference_plants(parameter_set))
    return ControllerVerdict(controller, validation, printed, gammas, controller_poles_report(K)[1],
                             time.perf_counter() - t0)


def run_pipeline(parameter_set, progress=_stderr, fixed_orders=FIXED_ORDERS, workers=None, scheduler=None,
                 prove=False):
    """``report = run_pipeline(load_parameters())``: run every stage, return a :class:`RunReport`.

    Parameters
    ----------
    parameter_set : derive.params.ParameterSet
    progress : callable(str), optional
        Told about each long step (stderr by default).
    fixed_orders : tuple of int
        Orders of the fixed-structure search.
    workers : int, optional
        Processes for the independent jobs (fixed-structure searches, the
        assessment of each controller, the deployment studies); every job is
        deterministic, so the result does not depend on it.  Default
        :func:`default_workers`.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler to run the jobs on instead
        (:func:`validate.engine.executor`).
    prove : bool
        Prove the recommended point's sampled loop Schur stable over the continuous load box and
        bound its worst-case ||S||inf from above (:func:`synth.fixed.box_proof.prove_sampled_loop`,
        one job: 4 s of CPU for the 4 kg vehicle of ``tests/data/small_vehicle.toml``, 7 s for the
        order-2 design at Ts = 10 ms on the paper's box, on this project's 2-core machine); without it
        the certificate is the grid's.
    """
    workers = default_workers() if workers is None else int(workers)
    engine = f"Dask {scheduler}" if scheduler else f"{workers} worker process{'es' if workers > 1 else ''}"
    timings = []
    say = progress or (lambda _msg: None)

    heartbeat = Heartbeat(say)

    def stage(name):
        timings.append((name, time.perf_counter()))
        heartbeat.track(name)
        say(f"[run] {name} ...")

    # one BLAS thread (derive.lti.threads): every matrix of the run is small
    with heartbeat, single_blas_thread():
        return _run_stages(parameter_set, fixed_orders, workers, scheduler, engine, timings, say, stage, heartbeat,
                           prove)


def _run_stages(parameter_set, fixed_orders, workers, scheduler, engine, timings, say, stage, heartbeat, prove):
    board = None
    if parameter_set.requirements.measured:
        from validate.deploy.timing import resolve_requirements
        stage("computation delay of the board (controller step on the simulated chip plus the sensor read)")
        req, board = resolve_requirements(parameter_set.requirements, parameter_set)
        parameter_set = _replace(parameter_set, requirements=req)
    req = parameter_set.requirements
    say(f"[run] designing for {req.describe_delay()}: {req.origin()}")
    rates = None
    if req.choose:
        parameter_set, rates = _choose_rate(parameter_set, workers, scheduler, stage)
    stage("derive")
    # The linearisation's numeric functions, which every job needs: the worker processes forked now
    # inherit them.  The nonlinear model's CasADi function is left to the jobs that simulate: each
    # process loads it from the cache directory (derive.cache), and on a fresh machine the first
    # such job derives it (some 2 s) while the other worker runs the front, instead of every
    # process waiting for this one to derive it.
    linear_plant(parameter_set.nominal, "nominal")
    weights = default_weights(parameter_set)
    with executor(workers, scheduler) as pool:
        # the jobs that need only the vehicle start now, while this process derives, designs and
        # reduces (the cores would otherwise wait for it): both physical limits of each case (a
        # few cases a job, so that one process builds the optimal-control problems for them), the
        # fixed-structure searches (highest order first; designed on at most DESIGN_CASES
        # representative cases plus the binding ones, certified on all), each case's own
        # full-order optimum (in chunks of cases)
        req = parameter_set.requirements
        # the sampled loop's front first: the longest job, and it needs only the vehicle (where
        # the other designs sit on it is a job of its own, once they are known)
        from validate.report.front import FrontSection, front_markers, requirements_front
        front_job = pool.submit(requirements_front, parameter_set) if rates is None else None
        limit_jobs = [pool.submit(case_limits, tuple((c.name, c.parameters) for c in chunk), req.ts,
                                  req.tau / req.ts)
                      for chunk in _chunks(parameter_set.cases, LIMIT_CHUNK)]
        fixed_jobs = {n: pool.submit(fixed_search_all_cases, parameter_set, order=n, weights=weights, seed=0)
                      for n in sorted(fixed_orders, reverse=True)}
        optima_jobs = [pool.submit(plant_optima, _replace(parameter_set, cases=chunk), weights)
                       for chunk in _chunks(parameter_set.cases, OPTIMA_CHUNK)]
        derived = derive_report(parameter_set)
        nominal_plant = linear_plant(parameter_set.nominal, "nominal").ss
        parity = parity_interlacing(nominal_plant)
        limits = tuple((c.name, performance_limits(linear_plant(c.parameters, c.name).ss))
                       for c in parameter_set.cases)

        stage("synth (youla, lmi, riccati on the nominal plant)")
        synthesis = tuple(synthesize(m, nominal_plant, weights, plant_name="nominal")
                          for m in ("youla", "lmi", "riccati"))

        paper = parameter_set.preset == PAPER_PRESET
        box = load_box_of(parameter_set)
        reductions, reduced, failures = [], [], []
        if paper:
            stage("reduce paper:R15 (Tables 2-4)")
            r15 = paper_controller("R15").ss
            for method, order in REDUCTION_SET:
                try:  # one failing method is listed with its reason, never aborts the run
                    ss, rec = reduce_controller(r15, order, method=method)
                except FlywheelBikeError as exc:
                    failures.append((f"reduced:{method}{order}", str(exc)))
                    continue
                reductions.append((f"{method}{order}", rec))
                reduced.append(ControllerUnderTest(f"reduced:{method}{order}", "reduced", ss.nstates, ss,
                                                   f"our {method} of paper:R15 to order {order}"))
            try:
                tables = compare_tables()
            except FlywheelBikeError as exc:
                failures.append(("paper Tables 2-4", str(exc)))
                tables = ()
            high = "paper:R15"
        else:
            tables = ()
            big = high_order_design(synthesis)
            high = f"synth:{big.method}" if big is not None else None
            stage(f"reduce {high or 'nothing (no RH-inf design stabilises the nominal plant)'} "
                  f"(5 methods, orders 2-5)")
            for method, order in (OWN_REDUCTIONS if big is not None else ()):
                key = f"{method}{order}"
                if order >= big.order:
                    failures.append((f"reduced:{key}", f"order {order} >= the order {big.order} of {high}"))
                    continue
                try:
                    ss, rec = reduce_controller(big.controller, order, method=method)
                except FlywheelBikeError as exc:
                    failures.append((f"reduced:{key}", str(exc)))
                    continue
                reductions.append((key, rec))
                reduced.append(ControllerUnderTest(f"reduced:{key}", "reduced", ss.nstates, ss,
                                                   f"{method} of {high} to order {order}"))

        controllers = []
        if paper:
            controllers += [ControllerUnderTest(f"paper:{n}", "paper", paper_controller(n).order,
                                                paper_controller(n).ss, "as printed") for n in PAPER_SET]
        controllers += reduced
        controllers += [ControllerUnderTest(f"synth:{r.method}", "synthesis", r.order, r.controller,
                                            f"RH-inf {r.method} on the nominal plant") for r in synthesis]
        recovery = "all" if paper else "robust"
        n_refs = len(reference_plants(parameter_set))

        stage(f"fixed-structure search (orders {', '.join(map(str, fixed_orders))}), validation of every controller "
              f"on {len(parameter_set.cases)} load cases"
              + (f" and {n_refs} reference plants" if n_refs else "")
              + (", deployment at Ts = 10 ms" if paper else "")
              + f" ({engine})")
        # each assessment ticks once per load case and twice more (linear analysis, load box); the
        # counter is shared with local worker processes only (none with a Dask scheduler)
        per_job = len(parameter_set.cases) + 2
        n_assess = len(controllers) + len(fixed_orders)
        start = ticks()
        heartbeat.track(f"validation of {n_assess} controllers on {len(parameter_set.cases)} load cases",
                        lambda: (ticks() - start, n_assess * per_job), unit="controller-case checks")
        # then the longest jobs first, so that none of them starts last: where the printed and
        # reduced controllers sit on the front, the RH-inf assessments (their fast modes make
        # the recoverable-tilt simulations long); each search's own jobs when it is done; the many
        # short assessments (printed and reduced controllers) last
        others_job = pool.submit(front_markers, parameter_set,
                                 tuple((k.key, k.ss) for k in controllers if k.origin in ("paper", "reduced")))
        case_limit_rows = [row for job in limit_jobs for row in job.result()]
        phys_limits = {name: limit for name, limit, _ in case_limit_rows}
        delayed_limits = {name: delayed for name, _, delayed in case_limit_rows if delayed is not None}

        def submit_assess(ks):
            return {k.key: pool.submit(assess, k, parameter_set, weights, tick, limits=phys_limits,
                                       recovery="none" if (k.origin == "reduced" and not paper) else recovery)
                    for k in ks}

        submitted = submit_assess(k for k in controllers if k.origin == "synthesis")
        ncfmr_job = (pool.submit(deployment_study, "paper:ncfmr2", prewarp=150.0, params=parameter_set)
                     if paper else None)
        fixed_done, fixed_assess = {}, {}
        for n, job in fixed_jobs.items():
            r = fixed_done[n] = job.result()
            k = ControllerUnderTest(f"fixed:{r.order}", "fixed", r.order, r.controller,
                                    f"fixed-structure order {r.order} ({r.approach})")
            fixed_assess[n] = (k, pool.submit(assess, k, parameter_set, weights, tick, recovery=recovery,
                                              limits=phys_limits))
        fixed = tuple(fixed_done[n] for n in fixed_orders)
        say("[run]   fixed-structure search done")
        fixed_controllers = [fixed_assess[n][0] for n in fixed_orders]
        fixed2_job = next((pool.submit(deployment_study, _named(k.ss, "fixed_2"), prewarp=None,
                                       params=parameter_set)
                           for k in fixed_controllers if k.key == "fixed:2"), None) if paper else None
        # where the fixed-structure designs sit on the front: a job, not after the pool
        markers_job = pool.submit(front_markers, parameter_set, tuple((k.key, k.ss) for k in fixed_controllers))
        front = FrontSection(rates.chosen.front if front_job is None else front_job.result(), others_job.result(),
                             parameter_set.requirements)
        recovery_jobs = _front_recovery(pool, front, parameter_set, phys_limits,
                                        delayed_limits or phys_limits)
        proof_job = _front_proof(pool, front, parameter_set) if prove else None
        submitted.update(submit_assess(k for k in controllers if k.key not in submitted))
        jobs = [(k, submitted[k.key]) for k in controllers] + [fixed_assess[n] for n in fixed_orders]
        verdicts = []
        for k, job in jobs:
            verdicts.append(job.result())
            say(f"[run]   validated {k.key}")
        deployment = ([("fixed:2", fixed2_job.result())] if fixed2_job is not None else [])
        if ncfmr_job is not None:
            deployment.append(("paper:ncfmr2", ncfmr_job.result()))
        front_recovery = tuple(job.result() for job in recovery_jobs)
        fixed_markers = markers_job.result()
        delay_check = _delay_check(board, front, parameter_set)
        box_proof = None if proof_job is None else proof_job.result()
        optima = tuple(o for job in optima_jobs for o in job.result())
    front = _replace(front, others=front.others + fixed_markers)
    limits_deg = tuple((c.name, phys_limits[c.name].limit_deg) for c in parameter_set.cases)
    zhou2_sampled = (sampled_closed_loop(discretize("paper:zhou2", 0.01, "tustin"), parameter_set)
                     if paper else None)
    timings.append(("end", time.perf_counter()))
    spans = tuple((timings[i][0], timings[i + 1][1] - timings[i][1]) for i in range(len(timings) - 1))
    return RunReport(parameter_set.source, tuple((c.name, c.parameters) for c in parameter_set.cases), derived,
                     parity, limits, weights, synthesis, fixed, optima, tuple(reductions), tables,
                     tuple(verdicts), limits_deg, tuple(deployment), zhou2_sampled, spans, front,
                     parameter_set.preset, box, high, tuple(failures), parameter_set, front_recovery,
                     board, delay_check, rates, box_proof)


def _front_proof(pool, section, parameter_set):
    """The job proving the front's point for the requirements over the continuous load box (None
    when no point meets them)."""
    from synth.fixed.box_proof import prove_sampled_loop
    from validate.report.front import recommend_from_front
    rec = recommend_from_front(section.front, section.requirements)
    if rec.point is None or not rec.met:
        return None
    d = rec.point.design
    return pool.submit(_proof_only, prove_sampled_loop, d.discrete, parameter_set, d.spec)


def _proof_only(prove, K, parameter_set, spec):
    return prove(K, parameter_set, spec)[1]


def _choose_rate(parameter_set, workers, scheduler, stage):
    """``ps, choice``: the front at each candidate sampling time (:func:`validate.report.rates.choose_rate`)
    and the parameter set with the chosen one in its requirements."""
    from derive.errors import InputError
    from validate.report.rates import choose_rate, rate_specs
    req = parameter_set.requirements
    stage(f"sampling time: the front at each of Ts = {', '.join(f'{t:g}' for t in req.ts_candidates)} s")
    with executor(workers, scheduler) as pool:
        choice = choose_rate(parameter_set, rate_specs(req.ts_candidates, req.tau), req, pool=pool)
    if choice.chosen is None or choice.chosen.point is None:
        raise InputError(f"requirements.ts: no candidate sampling time fits the computation delay "
                         f"{1e3 * req.tau:.4g} ms and has a certified front point: "
                         + "; ".join(f"Ts = {o.ts:g} s: " + ("delay >= Ts" if not o.fits
                                                              else "; ".join(o.verdict.problems))
                                     for o in choice.options))
    origin = req.origin()
    req = _replace(req, ts=choice.chosen.ts, delay_origin=origin)
    return _replace(parameter_set, requirements=req), choice


def _delay_check(board, section, parameter_set):
    """The recommended point's own step on the chip against the measured delay it was designed for
    (:func:`validate.deploy.timing.check_board_delay`); None when the delay was not measured or no
    point meets the requirements."""
    from validate.deploy.timing import check_board_delay
    from validate.report.front import recommend_from_front
    if board is None:
        return None
    rec = recommend_from_front(section.front, section.requirements)
    if rec.point is None:
        return None
    return check_board_delay(section.requirements, parameter_set, rec.point.design.discrete,
                             f"the recommended front:{rec.point.design.order}")


def _front_recovery(pool, section, parameter_set, limits, delayed_limits):
    """Recoverable tilt of the front's point for the requirements in the sampled, delayed loop: the jobs,
    one per load case (:func:`validate.deploy.sampled_recovery.sampled_recovery_case`), submitted; ()
    when no point meets the requirements (the recommendation is then a continuous design)."""
    from validate.deploy.sampled_recovery import sampled_recovery_case
    from validate.report.front import recommend_from_front
    rec = recommend_from_front(section.front, section.requirements)
    if rec.point is None or not rec.met:
        return ()
    Kd, delay = rec.point.design.discrete, section.requirements.tau / section.requirements.ts
    jobs = [pool.submit(sampled_recovery_case, Kd, delay, c.name, c.parameters, limit=limits[c.name],
                        delayed_limit=delayed_limits.get(c.name)) for c in parameter_set.cases]
    return jobs
