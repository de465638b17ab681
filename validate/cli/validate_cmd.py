"""``flywheel-bike validate``: one controller on every load case, linear and nonlinear.

``flywheel-bike validate --controller SPEC [--params FILE] [--sampled [--compute-delay S] [--pil]] [--json]``

For each load case of the parameter file: every pole of the interconnection,
stability, margins, H-infinity norms beside the limits of performance that
hold for every stabilising controller (:func:`synth.analysis.performance_limits`),
the recoverable tilt of the saturated nonlinear loop and the physical limit
(:mod:`validate.recoverable`); then robust stability over the continuous
load box (:mod:`validate.robustness`).  With ``--sampled`` the nonlinear
checks hold U for ``--compute-delay`` after each sample instant; ``--pil``
adds the worst step time measured on the simulated ATmega328P
(:mod:`validate.deploy.pil`, the code ``export`` writes at Ts: Tustin,
conditioning anti-windup, or none where conditioning does not apply).

JSON schema (``--json``; non-finite numbers as the strings "inf", "-inf", "nan")::

    {"controller": NAME, "source": SPEC, "order": n_k, "parameters": FILE,
     "sampled": bool, "Ts": s, "compute_delay": s,
     "pil": (only with --pil) {... PILResult.as_dict() ..., "anti_windup", "compute_delay_given",
             "compute_delay_measured"},
     "cases": {CASE: {"poles": [[re, im], ...], "max_real_pole", "stable", "marginal",
                      "axis_poles", "max_real_pole_off_axis", "io": null or {"gain_margin_db",
                      "phase_margin_deg", "disk_margin", "S_inf", "T_inf", "KS_inf", "hidden_residue"},
                      "gain_margin_db", "gain_margin_low", "gain_margin_high",
                      "phase_margin_deg", "disk_margin", "S_inf", "T_inf", "KS_inf",
                      "S_inf_min", "T_inf_min", "KS_inf_min",
                      "recoverable_tilt_deg", "recoverable_first_failure_deg", "linear_gate",
                      "physical_limit_deg", "recoverable_fraction"}},
     "box": {... BoxResult.as_dict() ...}}

With ``--monte-carlo N`` (:mod:`validate.montecarlo`, tolerances from the
file's ``[tolerance]`` table, see docs/monte_carlo.md) the JSON also has
``"monte_carlo": {CASE: {"n", "seed", "stable_fraction", "stable_ci": [lo, hi],
"upright_fraction", "upright_ci": [lo, hi], "sensitivity": {QUANTITY: {"fall",
"unstable"}}, "worst": [{"index", "distance", "stable", "upright", "measure",
"values", "offsets"}, ...]}}`` and ``"monte_carlo_settings"`` (n, seed,
sampled, Ts, tilt_deg, t_sim, sampling, tolerance, engine, seconds).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

from derive.controllers import load_controller
from derive.errors import InputError
from derive.io import dumps_json, progress
from derive.linearize import linear_plant
from derive.loadbox import load_box_of
from derive.params import load_parameters

from derive.lti import as_siso
from validate.closed_loop import ClosedLoopAnalysis, analyze_closed_loop
from validate.recoverable import RecoveryCase, recovery_cases
from validate.robustness import BoxResult, robust_stability_box

__all__ = ["register", "ValidationCase", "ValidationReport", "validate_controller"]


@dataclass(frozen=True)
class ValidationCase:
    """Linear analysis, performance limits and recovery of one controller on one load case."""

    case: str
    linear: ClosedLoopAnalysis
    S_inf_min: float
    T_inf_min: float
    KS_inf_min: float
    recovery: RecoveryCase

    def as_dict(self):
        d = self.linear.as_dict()
        r = self.recovery
        d.update({"S_inf_min": self.S_inf_min, "T_inf_min": self.T_inf_min, "KS_inf_min": self.KS_inf_min})
        if r is None:   # not computed (validate_controller(recovery="robust") on a non-robust controller)
            d.update({k: None for k in ("recoverable_tilt_deg", "recoverable_first_failure_deg", "linear_gate",
                                        "physical_limit_deg", "recoverable_fraction")})
            return d
        d.update({"recoverable_tilt_deg": r.recoverable.tilt_deg,
                  "recoverable_first_failure_deg": r.recoverable.first_failure_deg,
                  "linear_gate": r.recoverable.linear_gate,
                  "physical_limit_deg": r.limit.limit_deg, "recoverable_fraction": r.fraction})
        return d


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`validate_controller`."""

    controller: str
    source: str
    order: int
    parameters: str
    sampled: bool
    Ts: float
    cases: tuple
    box: BoxResult
    compute_delay: float = 0.0

    def as_dict(self):
        return {"controller": self.controller, "source": self.source, "order": self.order,
                "parameters": self.parameters, "sampled": self.sampled, "Ts": self.Ts,
                "compute_delay": self.compute_delay,
                "cases": {c.case: c.as_dict() for c in self.cases}, "box": self.box.as_dict()}


def validate_controller(controller, parameter_set=None, name="controller", source="", sampled=False, Ts=0.01,
                        box_samples=512, seed=0, t_sim=30.0, report_progress=None, compute_delay=0.0,
                        recovery="all", limits=None):
    """``rep = validate_controller(K, parameter_set=None, name="R15")``: everything ``flywheel-bike validate`` reports.

    Parameters
    ----------
    controller : control.StateSpace
        e (rad) -> U (V).
    parameter_set : ParameterSet, optional
        The paper's parameters by default.
    name, source : str
        For the report.
    sampled, Ts : bool, float
        Nonlinear checks with the Tustin-sampled controller at Ts.
    box_samples, seed : int
        Load-box sampling (:func:`validate.robustness.robust_stability_box`).
    t_sim : float
        Simulation horizon of the recoverable-tilt rule (s).
    report_progress : callable, optional
        Called with a message before each long step (e.g. derive.io.progress).
    compute_delay : float
        Sampled only: U is held for this long (s) after each sample instant.
    recovery : {"all", "robust", "none"}
        ``"robust"``: the nonlinear recoverable tilt only when the controller is
        strictly stable on every load case and over the load box; ``"none"``:
        not at all (the cases' ``recovery`` is then None).
    limits : dict, optional
        Case name -> :class:`validate.recoverable.PhysicalLimit` already computed
        (:func:`validate.recoverable.physical_limit` with its defaults).

    Returns
    -------
    ValidationReport
    """
    from synth.analysis import performance_limits

    as_siso(controller, "controller")
    ps = load_parameters() if parameter_set is None else parameter_set
    say = report_progress or (lambda msg: None)
    say(f"validate {name}: linear analysis on {len(ps.cases)} load cases")
    linear = []
    for c in ps.cases:
        plant = linear_plant(c.parameters, c.name).ss
        linear.append((analyze_closed_loop(plant, controller, c.name), performance_limits(plant)))
    if recovery not in ("all", "robust", "none"):
        raise InputError(f"recovery: expected 'all', 'robust' or 'none' but found {recovery!r}")
    say(f"validate {name}: robust stability over the load box ({box_samples} samples)")
    box = robust_stability_box(controller, nominal=ps.nominal, box=load_box_of(ps), samples=box_samples, seed=seed)
    if recovery == "all" or (recovery == "robust" and box.robustly_stable and all(lin.stable for lin, _ in linear)):
        recov = recovery_cases(controller, ps, sampled=sampled, t_sim=t_sim, progress=say, limits=limits,
                               compute_delay=compute_delay)
    else:
        recov = (None,) * len(linear)
    cases = tuple(ValidationCase(lin.case, lin, lim.sensitivity_peak_min, lim.complementary_peak_min,
                                 lim.effort_min, rec)
                  for (lin, lim), rec in zip(linear, recov))
    return ValidationReport(name, source, int(controller.nstates), ps.source, bool(sampled), float(Ts), cases, box,
                            float(compute_delay))


def register(subparsers):
    """Add ``validate`` to the ``flywheel-bike`` subcommands."""
    p = subparsers.add_parser(
        "validate", help="closed-loop analysis, recoverable tilt and load-box robustness of a controller",
        description="All interconnection poles, margins, H-inf norms, recoverable tilt of the saturated "
                    "nonlinear loop vs the physical limit, on every load case, and robust stability over "
                    "the continuous load box.")
    p.add_argument("--controller", required=True, metavar="SPEC",
                   help="controller file (JSON) or paper:NAME (e.g. paper:R15, paper:ncfmr2)")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML); the paper's values by default")
    p.add_argument("--json", action="store_true", help="print only JSON on stdout")
    p.add_argument("--sampled", action="store_true",
                   help="nonlinear checks with the controller sampled at Ts (Tustin, ZOH) instead of continuous")
    p.add_argument("--Ts", type=float, default=0.01, help="sampling period in s (default 0.01)")
    p.add_argument("--compute-delay", type=float, default=0.0, dest="compute_delay", metavar="SECONDS",
                   help="with --sampled: time from the sample instant to the new U (sensor read + computation), "
                        "0 <= delay < Ts; default 0")
    p.add_argument("--pil", action="store_true",
                   help="with --sampled: add the worst step time of the exported code measured on the simulated "
                        "ATmega328P (avr-gcc, simavr) to --compute-delay")
    p.add_argument("--box-samples", type=int, default=512, help="load-box samples (default 512)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the load-box sampling and of the Monte Carlo (default 0)")
    p.add_argument("--monte-carlo", type=int, metavar="N", default=None,
                   help="also draw N vehicles per load case from the file's [tolerance] table and report the "
                        "stable and upright fractions (95 %% Wilson intervals)")
    p.add_argument("--tilt", type=float, metavar="DEG", default=2.0,
                   help="Monte Carlo: initial tilt from rest in deg (default 2)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="Monte Carlo: run the chunks on this Dask scheduler instead of local worker processes")
    p.add_argument("--workers", type=int, default=None,
                   help="Monte Carlo: local worker processes (default: the cores, at most 4)")
    p.add_argument("--figure", metavar="PNG", default=None, help="Monte Carlo: write its figure to this file")
    p.set_defaults(func=_run)


def _fmt(x, spec=".4g"):
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return "-" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return format(x, spec)


def _human(rep):
    out = [f"Controller {rep.controller} ({rep.source}), order {rep.order}; parameters {rep.parameters}",
           f"Nonlinear checks: {'sampled at Ts = %g s (Tustin, ZOH)' % rep.Ts if rep.sampled else 'continuous controller'}, "
           + (f"compute delay {rep.compute_delay:.6g} s, " if rep.compute_delay else "")
           + "|U| <= U_max",
           ""]
    head = ("case", "max Re pole", "stable", "GM dB", "PM deg", "disk", "|S|inf", "|T|inf", "|KS|inf V/rad",
            "(min |KS|)", "recov deg", "limit deg", "fraction")
    rows = []
    starred = False
    for c in rep.cases:
        d = c.as_dict()
        st = "yes" if d["stable"] else ("marginal" if d["marginal"] else "no")
        src, mark = d, ""
        if not d["stable"] and d.get("io"):
            src, mark, starred = d["io"], "*", True
        rows.append((c.case, _fmt(d["max_real_pole"], ".3g"), st, _fmt(src["gain_margin_db"], ".3g") + mark,
                     _fmt(src["phase_margin_deg"], ".3g") + mark, _fmt(src["disk_margin"], ".3g") + mark,
                     _fmt(src["S_inf"], ".3g") + mark, _fmt(src["T_inf"], ".3g") + mark,
                     _fmt(src["KS_inf"], ".4g") + mark, _fmt(d["KS_inf_min"], ".4g"),
                     _fmt(d["recoverable_tilt_deg"], ".2f"), _fmt(d["physical_limit_deg"], ".2f"),
                     _fmt(d["recoverable_fraction"], ".1%") if math.isfinite(d["recoverable_fraction"]) else "-"))
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    out.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows]
    out.append("")
    if starred:
        out.append("* marginal loop: margins and norms of the input-output maps, its axis modes being hidden "
                   "(JSON: cases.NAME.io); the strict values are nan / inf")
    out.append("(marginal: stable apart from semisimple poles on the imaginary axis; max Re pole off the axis: "
               + ", ".join(f"{c.case} {_fmt(c.linear.max_real_pole_off_axis, '.3g')}" for c in rep.cases) + ")")
    b = rep.box
    out.append(f"Load box: load {b.box.load_mass[0]:g}-{b.box.load_mass[1]:g} kg, h_b {b.box.h_b[0]:g}-"
               f"{b.box.h_b[1]:g} m, {b.box.inertia_rule}; {b.samples} samples (seed {b.seed}) + local search")
    out.append(f"  worst max Re pole {_fmt(b.worst_max_real_pole, '.4g')} at load {b.worst_load_mass:.3g} kg, "
               f"h_b {b.worst_h_b:.4g} m; off the axis {_fmt(b.worst_max_real_pole_off_axis, '.4g')}")
    out.append(f"  stable fraction {b.stable_fraction:.1%} (+- {b.stable_fraction_se:.1%}), stable or marginal "
               f"{b.marginal_fraction:.1%}; robustly stable: {'yes' if b.robustly_stable else 'no'}")
    return "\n".join(out)


def _run(args):
    if args.box_samples < 1:
        raise InputError(f"--box-samples: expected an integer >= 1 but found {args.box_samples}")
    if not (math.isfinite(args.Ts) and args.Ts > 0):
        raise InputError(f"--Ts: expected a positive sampling period in s but found {args.Ts}")
    delay = args.compute_delay
    if (delay or args.pil) and not args.sampled:
        raise InputError("--compute-delay and --pil apply to the sampled controller: add --sampled")
    if not (math.isfinite(delay) and 0 <= delay < args.Ts):
        raise InputError(f"--compute-delay: expected 0 <= delay < Ts = {args.Ts:g} s but found {delay}")
    tools = None
    if args.pil:
        from validate.deploy import pil
        tools = pil.find_toolchain()  # a missing tool fails before any work
    ps = load_parameters(args.params)
    K = load_controller(args.controller)
    mc = getattr(args, "monte_carlo", None)
    if mc is not None:
        from validate import montecarlo
        from validate.engine import check_scheduler
        montecarlo.check_monte_carlo(ps, args.monte_carlo, args.seed, args.sampled, args.Ts, args.tilt)
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
        if args.workers is not None and args.workers < 1:
            raise InputError(f"--workers: expected an integer >= 1 but found {args.workers}")
    pil_info = None
    if args.pil:
        res, scheme = _measure_step(K, ps, args.Ts, tools)
        pil_info = {**res.as_dict(), "anti_windup": scheme, "compute_delay_given": delay,
                    "compute_delay_measured": res.step_time_worst}
        delay += res.step_time_worst
        if delay >= args.Ts:
            raise InputError(f"--compute-delay {pil_info['compute_delay_given']:g} s plus the measured worst step "
                             f"{res.step_time_worst:.6g} s = {delay:.6g} s is not below Ts = {args.Ts:g} s")
    rep = validate_controller(K.ss, ps, name=K.name, source=str(args.controller), sampled=args.sampled, Ts=args.Ts,
                              box_samples=args.box_samples, seed=args.seed, report_progress=progress,
                              compute_delay=delay)
    data = {**rep.as_dict(), **({"pil": pil_info} if pil_info else {})}
    text = None
    if not args.json:
        text = _human(rep) + (f"\n{res.text()}\n  (anti-windup {scheme}; the nonlinear checks use compute delay "
                              f"{delay:.6g} s = {pil_info['compute_delay_given']:g} s given + "
                              f"{res.step_time_worst:.6g} s measured)" if pil_info else "")
    if mc is not None:
        study = montecarlo.monte_carlo(K.ss, ps, args.monte_carlo, seed=args.seed, sampled=args.sampled, Ts=args.Ts,
                                       tilt_deg=args.tilt, workers=args.workers, scheduler=args.scheduler,
                                       name=K.name, progress=progress, compute_delay=delay)
        sd = study.as_dict()
        data["monte_carlo"] = sd.pop("cases")
        data["monte_carlo_settings"] = sd
        if args.figure:
            montecarlo.monte_carlo_figure(study, args.figure)
        if text is not None:
            text += "\n\n" + montecarlo.format_study(study)
    sys.stdout.write((dumps_json(data) if args.json else text) + "\n")
    return 0


def _measure_step(K, ps, Ts, tools):
    """``res, scheme = _measure_step(K, ps, Ts, tools)``: processor in the loop of the code export writes at Ts."""
    from validate import deploy
    from validate.deploy import pil
    dc = deploy.discretize(K.ss, Ts, "tustin", name=K.name)
    try:
        real, scheme = deploy.sos_realization(dc, u_max=ps.nominal.U_max, anti_windup="conditioning"), "conditioning"
    except InputError:  # conditioning needs D != 0 and minimum-phase zeros; the step without it
        real, scheme = deploy.sos_realization(dc, u_max=ps.nominal.U_max, anti_windup="none"), "none"
    progress(f"processor in the loop: {K.name} on the simulated {pil.MCU} (avr-gcc, simavr) ...")
    return pil.processor_in_the_loop(real, ps, tools=tools), scheme
