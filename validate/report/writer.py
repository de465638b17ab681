"""Rendering of a :class:`validate.report.pipeline.RunReport`: ``results.json``, ``report.md``, figures.

``write_run_outputs(report, claims, out_dir)`` writes everything into a fresh
temporary directory beside ``out_dir`` and moves it into place only when it
is complete (:func:`derive.io.atomic_replace_dir`), so an interrupted run
leaves the previous results, never half-written ones.

``results.json`` holds numbers only (no timings), so two runs on the same
machine give the same file.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from derive.controllers import controller_to_dict
from derive.io import atomic_replace_dir, atomic_write_text, dumps_json
from derive.linearize import linear_plant
from derive.paper import PRINTED_PLANTS

from validate.report import figures
from validate.parallel import default_workers, executor

__all__ = ["results_dict", "summary_rows", "render_markdown", "write_run_outputs", "SUMMARY_HEADER"]

SUMMARY_HEADER = ("controller", "order", "real RHP poles", "stable on all loads (max Re)",
                  "stable on printed plants", "worst-case gamma", "KS_inf nominal (V/rad)",
                  "GM range nominal", "PM nominal (deg)", "min recoverable fraction", "load box stable")


def _num(x, spec=".3g"):
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x, spec)


def summary_rows(report):
    """One row per controller (see :data:`SUMMARY_HEADER`)."""
    rows = []
    for v in report.verdicts:
        nom = v.case("nominal")
        stable = "yes" if v.stable_all else ("marginal" if all(c.stable or c.marginal for c in v.cases) else "no")
        rows.append((v.controller.key, str(v.controller.order), str(v.n_real_rhp_poles),
                     f"{stable} ({_num(v.worst_max_real_pole)})",
                     f"{sum(c.stable for c in v.printed_cases)}/{len(v.printed_cases)}",
                     _num(v.worst_gamma, ".4g"), _num(nom.KS_inf, ".4g"),
                     f"{_num(nom.gain_margin_low)}..{_num(nom.gain_margin_high)}" if nom.stable else "-",
                     _num(nom.phase_margin_deg), _num(v.min_recovery_fraction()),
                     _num(v.box.stable_fraction)))
    return rows


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def results_dict(report, claims):
    """The content of ``results.json`` (deterministic: no timings)."""
    verdicts = {}
    for v in report.verdicts:
        d = v.validation.as_dict()
        d.update({
            "origin": v.controller.origin, "note": v.controller.note, "order": v.controller.order,
            "real_rhp_poles": v.n_real_rhp_poles, "stable_all": v.stable_all,
            "stable_all_printed": v.stable_all_printed, "worst_max_real_pole": v.worst_max_real_pole,
            "gammas": dict(v.gammas), "worst_gamma": v.worst_gamma,
            "min_recoverable_fraction": v.min_recovery_fraction(),
            "printed_plants": {c.case: c.as_dict() for c in v.printed_cases},
            "controller": controller_to_dict(v.controller.ss, name=v.controller.key),
        })
        verdicts[v.controller.key] = d
    fixed = []
    for r in report.fixed:
        fixed.append({"order": r.order, "structure": r.structure, "approach": r.approach,
                      "worst_case_gamma": r.worst_case_gamma, "worst_case_plant": r.worst_case_plant,
                      "plant_gammas": dict(r.plant_gammas), "certified": r.certified,
                      "load_box_stable": r.load_box_stable, "ks_norm_nominal": r.ks_norm_nominal,
                      "minimal_effort_bound": r.minimal_effort_bound})
    return {
        "parameters": report.parameters_source,
        "derive": report.derive,
        "parity_interlacing": {"every_stabilizing_controller_unstable":
                               report.parity.every_stabilizing_controller_unstable,
                               "controller_parity": report.parity.controller_parity},
        "performance_limits": {name: {"S_inf_min": lim.sensitivity_peak_min, "T_inf_min": lim.complementary_peak_min,
                                      "KS_inf_min": lim.effort_min,
                                      "integral_action_possible": lim.integral_action_possible}
                               for name, lim in report.limits},
        "weights": report.weights.to_dict(),
        "synthesis": [{"method": r.method, "order": r.order, "gamma": r.gamma, "gamma_checked": r.gamma_checked,
                       "gamma_opt": r.gamma_opt, "closed_loop_stable": r.closed_loop_stable}
                      for r in report.synthesis],
        "fixed_structure": fixed,
        "plant_optima": {o.name: o.gamma for o in report.plant_optima},
        "fixed_targets_order2": ([{"target": t, "bar": b, "measured": m, "met": ok}
                                  for t, b, m, ok in report.fixed_targets(2)]
                                 if any(r.order == 2 for r in report.fixed) else []),
        "reductions": {k: r.as_dict() for k, r in report.reductions},
        "paper_tables": [r.as_dict() for r in report.paper_tables],
        "physical_limits_deg": dict(report.physical_limits),
        "deployment_10ms": {key: {"cases": {c.name: {"discrete_spectral_radius": c.spectral_radius,
                                                      "discrete_stable": c.discrete_stable}
                                            for c in st.sampling.cases},
                                  "prewarp": st.sampling.prewarp,
                                  "float32_problems": list(st.float32.problems)}
                            for key, st in report.deployment},
        "controllers": verdicts,
        "claims": [c.as_dict() for c in claims],
        "pareto_front": _front_json(report),
    }


def _front_json(report):
    if getattr(report, "front", None) is None:
        return None
    from validate.report.front import front_json
    data = front_json(report.front)
    data.pop("elapsed", None)                      # results.json carries no timings
    return data


def _figures(report, fig_dir, workers=None):
    """Write the report's figures (in worker processes); return [(file name, caption)]."""
    derived = {name: linear_plant(params, name).ss for name, params in report.case_parameters}
    printed = {p.case: p.ss for p in PRINTED_PLANTS}
    nominal = dict(report.case_parameters)["nominal"]

    def ss(key):
        return report.verdict(key).controller.ss

    def loads(key):
        return [(name, ss(key), params) for name, params in report.case_parameters]

    specs = [
        ("fig08_09_R15_loads.png", "Figs. 8-9: R(s) of eqs. (41)-(42), initial tilt 2 deg, every load case.",
         loads("paper:R15"), 20.0),
        ("fig11_order4.png", "Fig. 11: the 4th-order controllers of Table 2 (nominal plant).",
         [(k, ss(f"paper:{k}"), nominal) for k in ("balancmr4", "bstmr4")], 20.0),
        ("fig13_order5.png", "Fig. 13: the 5th-order controllers of Table 3 (nominal plant).",
         [(k, ss(f"paper:{k}"), nominal) for k in ("balancmr5", "bstmr5")] + [("R15", ss("paper:R15"), nominal)], 20.0),
        ("fig15_zilouchian2.png", "Fig. 15: Zilouchian's 2nd-order controller (nominal plant).",
         [("zilouchian2", ss("paper:zilouchian2"), nominal)], 60.0),
        ("fig16_zhou2_ncfmr2.png", "Fig. 16: Zhou's and ncfmr's 2nd-order controllers (nominal plant), "
         "over 300 s: Zhou's closed-loop pole at +0.0098 1/s shows only after the paper's 10 s.",
         [(k, ss(f"paper:{k}"), nominal) for k in ("zhou2", "ncfmr2")], 300.0),
        ("fig17_zhou2_loads.png", "Fig. 17: Zhou's 2nd-order controller on every load case, 300 s.",
         loads("paper:zhou2"), 300.0),
    ]
    fixed_keys = [v.controller.key for v in report.verdicts if v.controller.origin == "fixed"]
    if fixed_keys:
        key = fixed_keys[min(1, len(fixed_keys) - 1)]
        specs.append(("fig_fixed_loads.png", f"Our fixed-structure {key} controller on every load case.",
                      loads(key), 20.0))
    out = [("fig05_plants.png", "Fig. 5: Bode diagrams of the five plants, derived and printed.")]
    with executor(default_workers() if workers is None else workers) as pool:
        jobs = [pool.submit(figures.plants_bode_figure, fig_dir / out[0][0], derived, printed)]
        for name, caption, curves, horizon in specs:
            jobs.append(pool.submit(figures.tilt_response_figure, fig_dir / name, caption, curves,
                                    t_final=horizon, U_max=nominal.U_max))
            out.append((name, caption))
        sv = {k: r.singular_values for k, r in report.reductions}
        jobs.append(pool.submit(figures.singular_values_figure, fig_dir / "hsv_reductions.png", sv))
        out.append(("hsv_reductions.png", "Singular values of each reduction of R(s) (method-specific)."))
        if getattr(report, "front", None) is not None:
            from validate.report.front import front_figure
            jobs.append(pool.submit(front_figure, fig_dir / "pareto_front.png", report.front))
            out.append(("pareto_front.png", "Worst-case ||S||inf over the load box against the nominal ||KS||inf "
                        "of the sampled loop: the front and where the other designs sit."))
        for job in jobs:
            job.result()
    return out


def render_markdown(report, claims, figure_list, timings=None):
    """The text of ``report.md``."""
    L = ["# flywheel-bike report", "",
         f"Parameters: `{report.parameters_source}`. Paper: Vu & Nguyen, Math. Probl. Eng. 2021, 6693807.", "",
         "Sign convention U = K(s)(r - alpha). *Stable* means every pole of the full interconnection "
         "(plant and controller states) has Re < 0; *marginal*: poles on the imaginary axis, none to the right. "
         "Recoverable tilt: largest initial tilt from rest that the saturated (|U| <= U_max) nonlinear loop "
         "brings back below 0.1 deg (rule in `validate/recoverable.py`), as a fraction of the physical "
         "limit (any input with |U| <= U_max, optimal control).", "",
         "## Controllers side by side", "", _table(SUMMARY_HEADER, summary_rows(report)), "",
         "gamma is the weighted mixed-sensitivity level of `synth.weights.default_weights` on the derived load "
         "cases (inf when unstable); the lower bound of any single controller is the largest per-plant optimum.",
         ""]
    L += ["## The paper's claims", "", _table(("#", "claim", "source", "verdict", "deciding numbers"),
          [(c.number, c.claim, c.source, f"**{c.verdict}**", c.evidence) for c in claims]), ""]
    L += ["## Plants: derived vs printed (eqs. (36)-(40))", ""]
    rows = []
    for c in report.derive["paper_comparison"]:
        rows.append((c["case"], c["source"], " ".join(_num(v, ".4g") for v in [c["printed_num"][0]] + c["printed_den"][1:]),
                     " ".join(_num(v, ".4g") for v in [c["derived_num"][0]] + c["derived_den"][1:]),
                     f"{c['max_relative_error']:.2%}", "yes" if c["reproduces"] else "**no**"))
    L += [_table(("case", "source", "printed b1 a2 a1 a0", "derived b1 a2 a1 a0", "max rel. error", "reproduces"), rows), ""]
    L += ["## Limits of performance (every stabilising controller)", ""]
    L += [_table(("case", "S_inf >=", "T_inf >=", "KS_inf >= (V/rad)", "integral action possible"),
                 [(n, _num(l.sensitivity_peak_min), _num(l.complementary_peak_min), _num(l.effort_min, ".4g"),
                   "yes" if l.integral_action_possible else "no") for n, l in report.limits]), ""]
    L += [f"Parity interlacing: every stabilising controller is unstable: "
          f"{'yes' if report.parity.every_stabilizing_controller_unstable else 'no'}.", ""]
    L += ["## RH-inf synthesis on the nominal plant", ""]
    L += [_table(("method", "order", "gamma (method)", "gamma re-checked", "closed loop stable"),
                 [(r.method, r.order, _num(r.gamma, ".5g"), _num(r.gamma_checked, ".5g"),
                   "yes" if r.closed_loop_stable else "no") for r in report.synthesis]), ""]
    if report.fixed:
        L += ["## Fixed-structure controllers (all load cases at once)", ""]
        L += [_table(("order", "approach", "worst-case gamma", "attained on", "certified", "load box stable",
                      "KS_inf nominal", "minimal-effort bound"),
                     [(r.order, r.approach, _num(r.worst_case_gamma, ".5g"), r.worst_case_plant,
                       "yes" if r.certified else "no", "yes" if r.load_box_stable else "no",
                       _num(r.ks_norm_nominal, ".4g"), _num(r.minimal_effort_bound, ".4g")) for r in report.fixed]), ""]
        if any(r.order == 2 for r in report.fixed):
            L += ["", "Design targets of the fixed-structure search for order 2 (lower bound of any single controller: the largest per-plant "
                  "full-order optimum, " + ", ".join(f"{o.name} {o.gamma:.4g}" for o in report.plant_optima) + "):", ""]
            L += [_table(("target", "bar", "measured", "met"),
                         [(t, b, m, "yes" if ok else "**no**") for t, b, m, ok in report.fixed_targets(2)]), ""]
    L += ["## Reductions of R(s) against Tables 2-4", ""]
    L += [_table(("row", "table", "our method", "distance to printed", "closest printed row", "rounding spread",
                  "reproduced"),
                 [(r.row, r.table, f"{r.method} {r.order}", _num(r.rel_distance), f"{r.closest_row} ({_num(r.closest_distance)})",
                   _num(r.rounding_spread), "yes" if r.reproduced else "**no**") for r in report.paper_tables]), ""]
    L += ["Distance: max relative difference of frequency responses on 400 points, 1e-2..1e3 rad/s.", ""]
    L += ["## Recoverable tilt per load case (deg; physical limit in brackets)", ""]
    names = [n for n, _ in report.case_parameters]
    limits = dict(report.physical_limits)
    header = ("controller",) + tuple(f"{n} [{_num(limits.get(n), '.3g')}]" for n in names)
    L += [_table(header, [(v.controller.key,) + tuple(_num(r.recoverable.tilt_deg) for r in v.recovery)
                          for v in report.verdicts]), ""]
    if report.deployment:
        L += ["## Deployment at Ts = 10 ms (section 4.3): continuous and sampled side by side", ""]
        for key, study in report.deployment:
            L += [f"### {key}", "", "```", study.text(), "```", ""]
    if getattr(report, "front", None) is not None:
        from validate.report.front import front_table
        L += ["## The sampled loop: effort against robustness (Pareto front)", ""] + front_table(report.front) + [""]
    L += ["## Figures", ""]
    for name, caption in figure_list:
        L += [f"![{caption}](figures/{name})", "", f"*{caption}*", ""]
    if timings:
        L += ["## Timings (this run)", "", _table(("stage", "s"), [(n, f"{t:.1f}") for n, t in timings]), ""]
    return "\n".join(L) + "\n"


def write_run_outputs(report, claims, out_dir, timings=None):
    """Write ``results.json``, ``report.md`` and ``figures/`` atomically into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.build-{os.getpid()}-", dir=out_dir.parent))
    try:
        fig_list = _figures(report, build / "figures")
        atomic_write_text(build / "results.json", dumps_json(results_dict(report, claims)) + "\n")
        atomic_write_text(build / "report.md", render_markdown(report, claims, fig_list, timings))
        atomic_replace_dir(build, out_dir)
    except BaseException:
        shutil.rmtree(build, ignore_errors=True)
        raise
    return out_dir
