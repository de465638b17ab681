"""``synth --method fixed --ts ...``: the sampled, delayed design and its Pareto front on the command line.

    flywheel-bike synth --method fixed --ts 0.01 --delay 1 [--discretization tustin|zoh]
                        [--prewarp RAD_S] [--ks-max V_PER_RAD] [--pareto] [--order N]
                        [--params FILE] [--case NAME] [--out FILE] [--json]

Without ``--ts`` the continuous search runs as before.  ``--ks-max`` defaults
to the parameter file's ``[requirements] ks_max`` (3000 V/rad when absent).
``--pareto`` traces the front (:func:`synth.fixed.pareto.pareto_front`) and
reports the point at ``--ks-max`` as the design.  ``--json`` keeps the keys
of the continuous search and adds ``ts``, ``delay``, ``discretization``,
``prewarp``, ``ks_max``, ``worst_case`` {S_inf, T_inf, KS_inf, disk_margin,
...}, ``lower_bounds`` and, with ``--pareto``, ``front``.  The controller
(``controller`` and ``--out``) is the discrete K_d with ``"dt"``; the
continuous design it was sampled from is in its metadata
(``continuous_design``).
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from derive.errors import InputError

__all__ = ["add_sampled_arguments", "synth_sampled", "sampled_result_to_json", "format_sampled",
           "sampled_spec_from_args"]


def add_sampled_arguments(parser):
    """The sampled-loop options of ``synth --method fixed`` (idempotent per option)."""
    have = {a for act in parser._actions for a in act.option_strings}
    opts = [("--ts", dict(type=float, default=None, metavar="SECONDS",
                          help="fixed: design the sampled loop at this sampling time (default: continuous)")),
            ("--delay", dict(type=int, default=None, metavar="SAMPLES",
                             help="fixed: computation delay in whole samples, 0 or 1 (default 0; needs --ts)")),
            ("--discretization", dict(default="tustin", choices=("tustin", "zoh"),
                                      help="fixed: controller discretisation (default tustin)")),
            ("--prewarp", dict(type=float, default=None, metavar="RAD_PER_S",
                               help="fixed: Tustin prewarping frequency (rad/s)")),
            ("--ks-max", dict(type=float, default=None, metavar="V_PER_RAD", dest="ks_max",
                              help="fixed: budget on the nominal ||KS||inf (default: [requirements] ks_max)")),
            ("--pareto", dict(action="store_true",
                              help="fixed: trace worst-case ||S||inf against the ||KS||inf budget"))]
    for flag, kw in opts:
        if flag not in have:
            parser.add_argument(flag, **kw)


def sampled_spec_from_args(args):
    """(spec, problems): the :class:`SampledSpec` of the flags, or None with every problem named."""
    from synth.fixed.sampled import sampled_spec

    ts = getattr(args, "ts", None)
    delay = getattr(args, "delay", None)
    problems = []
    if ts is None:
        if delay is not None:
            problems.append("--delay: needs --ts (a computation delay in samples of the sampled loop)")
        if getattr(args, "pareto", False):
            problems.append("--pareto: needs --ts (the front is of the sampled loop)")
        if getattr(args, "prewarp", None) is not None:
            problems.append("--prewarp: needs --ts")
        return None, problems
    try:
        spec = sampled_spec(ts, 0 if delay is None else delay, getattr(args, "discretization", "tustin"),
                            getattr(args, "prewarp", None))
    except InputError as exc:
        flags = {"sampling time Ts": "--ts", "delay": "--delay", "discretization": "--discretization",
                 "prewarp": "--prewarp"}
        text = str(exc)
        for k, f in flags.items():
            text = text.replace(f"{k}:", f"{f}:")
        return None, [text]
    return spec, problems


def _case_rows(d):
    return {name: {"spectral_radius": rho, "S_inf": s, "T_inf": t, "KS_inf": ks}
            for name, rho, s, t, ks in d.cases}


def sampled_result_to_json(d, parameter_set, case="nominal", front=None, lower=None):
    """data = sampled_result_to_json(design, ps, case): the JSON document of a sampled design."""
    from derive.controllers import controller_to_dict
    from synth.analysis import parity_interlacing
    from derive import linear_plant
    from derive.lti import closed_loop_system, hinf_norm
    from synth.fixed.sampled import discrete_plant, lower_bounds

    c = parameter_set.case(case)
    G = linear_plant(c.parameters, c.name).ss
    Gd = discrete_plant(G, d.spec)
    Kd = d.discrete
    M = closed_loop_system(Gd, Kd)                 # outputs alpha (T), e (S), U (KS)
    poles = np.linalg.eigvals(np.asarray(M.A, float))
    from derive.lti import is_stable
    stable = is_stable(np.asarray(M.A, float), d.spec.ts)
    norms = None
    if stable:
        norms = {"S": hinf_norm(M[1, 0])[0], "KS": hinf_norm(M[2, 0])[0], "T": hinf_norm(M[0, 0])[0]}
    lb = lower or lower_bounds(parameter_set, d.spec)
    wc = d.worst_case
    pip = parity_interlacing(G)
    rows = _case_rows(d)
    L = ct.series(Kd, Gd)
    margins = {}
    w = np.logspace(-3, math.log10(0.999 * math.pi / d.spec.ts), 1500)
    for name, _, _, _, _ in d.cases:
        Gc = discrete_plant(linear_plant(parameter_set.case(name).parameters, name).ss, d.spec)
        dm, dgm, dpm = ct.disk_margins(ct.series(Kd, Gc), w, skew=0.0)
        margins[name] = {"gain_margin": [1.0 / float(dgm), float(dgm)], "phase_margin_deg": float(dpm),
                         "disk_margin_balanced": float(dm)}
    del L
    meta = {"method": "fixed", "structure": d.structure, "order": d.order, "sampled": d.spec.to_dict(),
            "ks_max": d.ks_max, "worst_case": wc.to_dict(),
            "sign_convention": "U = K (r - alpha), negative feedback",
            "continuous_design": {k: np.asarray(getattr(d.controller, k), float).tolist() for k in "ABCD"}}
    kpoles = np.linalg.eigvals(np.asarray(Kd.A, float))
    data = {
        "method": "fixed", "case": c.name, "gamma": wc.S_inf, "gamma_checked": wc.S_inf, "gamma_opt": None,
        "order": d.order, "closed_loop_stable": bool(d.certified and wc.stable),
        "spectral_abscissa": float(np.max(np.log(np.abs(poles))) / d.spec.ts),
        "spectral_radius": float(np.max(np.abs(poles))),
        "closed_loop_poles": [[p.real, p.imag] for p in poles],
        "norms": norms,
        "limits": {"sensitivity_peak_min": lb.s, "complementary_peak_min": dict(lb.t)[c.name],
                   "effort_min": dict(lb.ks)[c.name], "integral_action_possible": False},
        "parity_interlacing": {"strongly_stabilizable": pip.strongly_stabilizable,
                               "controller_parity": [list(x) for x in pip.controller_parity]},
        "details": {"design_value": d.design_value, "elapsed": d.elapsed, "objective_history": list(d.history),
                    "theta": list(d.theta), "design_points": list(d.design_points)},
        "controller": controller_to_dict(Kd, meta, name=f"fixed_{d.structure}{d.order}_ts{d.spec.ts:g}_d{d.spec.delay}"),
        "worst_case_gamma": wc.S_inf, "worst_case_plant": wc.S_plant, "structure": d.structure,
        "approach": "sampled-slsqp",
        "plant_gammas": {n: r["S_inf"] for n, r in rows.items()},
        "ks_norm_nominal": wc.KS_inf, "minimal_effort_bound": lb.ks_nominal,
        "load_box_stable": wc.stable, "load_box_worst_abscissa": float(math.log(wc.spectral_radius) / d.spec.ts),
        "load_box_grid": list(wc.box_grid),
        "controller_poles": [[p.real, p.imag] for p in kpoles],
        "margins": margins,
        "ts": d.spec.ts, "delay": d.spec.delay, "discretization": d.spec.method, "prewarp": d.spec.prewarp,
        "ks_max": d.ks_max, "worst_case": wc.to_dict(), "cases": rows, "lower_bounds": lb.to_dict(),
    }
    if front is not None:
        data["front"] = front.to_dict()
    return data


def format_sampled(d, front=None):
    """Human-readable table of a sampled design (and its front)."""
    wc = d.worst_case
    lines = [f"fixed-structure controller for the sampled loop: order {d.order} ({d.structure}), "
             f"{d.spec.describe()} ({d.elapsed:.1f} s)",
             f"  budget ||KS||inf <= {d.ks_max:.1f} V/rad (nominal, met: {d.meets_budget}; "
             f"value {wc.KS_inf:.1f})",
             f"  worst case over the load cases and the load box ({wc.box_grid[0]}x{wc.box_grid[1]} grid + "
             f"local search, {wc.n_points} points): ||S||inf {wc.S_inf:.4f} on {wc.S_plant} "
             f"(disk margin {wc.disk_margin:.4f}; python-control {wc.disk_margin_control:.4f}), "
             f"||T||inf {wc.T_inf:.4f} on {wc.T_plant}",
             f"  strictly stable everywhere: {wc.stable} (largest |z| {wc.spectral_radius:.6f})",
             f"  {'case':<10}{'|z| max':>10}{'||S||inf':>10}{'||T||inf':>10}{'||KS||inf':>11}"]
    for name, rho, s, t, ks in d.cases:
        lines.append(f"  {name:<10}{rho:>10.6f}{s:>10.4f}{t:>10.4f}{ks:>11.1f}")
    if front is not None:
        lines.append(f"  Pareto front ({len(front.points)} points, monotone: {front.monotone}, "
                     f"certified: {front.certified}, {front.elapsed:.1f} s); lower bounds: ||KS||inf >= "
                     f"{front.lower_bounds.ks_nominal:.1f} V/rad (nominal), ||S||inf >= {front.lower_bounds.s:.3g}")
        lines.append(f"  {'budget':>10}{'||KS||inf':>11}{'||S||inf':>10}{'||T||inf':>10}{'disk m.':>9}  worst plant")
        for p in front.points:
            w = p.design.worst_case
            lines.append(f"  {p.budget:>10.1f}{w.KS_inf:>11.1f}{w.S_inf:>10.4f}{w.T_inf:>10.4f}"
                         f"{w.disk_margin:>9.4f}  {w.S_plant}{' (carried)' if p.carried else ''}")
    return "\n".join(lines)


def synth_sampled(args):
    """status = synth_sampled(args): the handler of ``synth --method fixed --ts ...``."""
    from derive import load_parameters
    from derive.io import dumps_json, progress
    from synth.fixed.pareto import pareto_front
    from synth.fixed.sampled import SampledContext, lower_bounds, sampled_design

    spec, problems = sampled_spec_from_args(args)
    ps = load_parameters(getattr(args, "params", None))
    case = getattr(args, "case", None) or "nominal"
    try:
        ps.case(case)
    except InputError as exc:
        problems.append(f"--case: {exc}")
    order = getattr(args, "order", 2)
    structure = getattr(args, "structure", "tf")
    if order not in (1, 2, 3):
        problems.append(f"--order: expected 1, 2 or 3 but found {order}")
    req = ps.requirements
    ks_max = getattr(args, "ks_max", None)
    if ks_max is None:
        ks_max = req.ks_max if req is not None else 3000.0
    if spec is not None:
        lb = lower_bounds(ps, spec)
        if not (math.isfinite(ks_max) and ks_max > lb.ks_nominal):
            problems.append(f"--ks-max: expected a budget above the lower bound ||KS||inf >= 1/|G_s(p)| = "
                            f"{lb.ks_nominal:.6g} V/rad of the nominal plant ({spec.describe()}) but found "
                            f"{ks_max:g}")
    if problems:
        raise InputError("; ".join(problems))
    ctx = SampledContext(ps, spec, order=order, structure=structure)
    front = None
    if getattr(args, "pareto", False):
        progress(f"Pareto front of order {order}: {spec.describe()} ...")
        front = pareto_front(ps, order=order, spec=spec, ks_max=ks_max, structure=structure,
                             verbose=True, context=ctx)
        d = next(p.design for p in front.points if p.budget == float(ks_max))
    else:
        progress(f"sampled fixed-structure design: order {order}, {spec.describe()}, "
                 f"||KS||inf <= {ks_max:g} V/rad ...")
        d = sampled_design(ctx, ks_max, verbose=True)
    data = sampled_result_to_json(d, ps, case, front=front)
    out = getattr(args, "out", None)
    if out:
        from derive.controllers import save_controller
        save_controller(out, d.discrete, metadata=data["controller"]["metadata"],
                        name=data["controller"].get("name"))
    if getattr(args, "json", False):
        print(dumps_json(data))
        return 0
    print(format_sampled(d, front))
    return 0
