"""The Pareto front of the deployed loop in the report: figure, table, and where other designs sit.

``section = front_section(parameter_set, others)`` traces the front of the
requirements' order (``[requirements]``, :mod:`derive.requirements`: order 2,
Ts = 10 ms, one sample of delay by default) with
:func:`synth.fixed.pareto.pareto_front`, and places every other controller
of the pipeline (the paper's, our reductions, the continuous ``fixed:N``) on
the same axes: its certified worst-case discrete ||S||inf over the load box
against its nominal discrete ||KS||inf, both for the same sampled, delayed
loop (:func:`synth.fixed.sampled.certify_sampled`; Tustin at Ts).  A design
whose loop is unstable somewhere in the box is listed, not drawn.

The table also carries the lower bounds no controller can beat
(:func:`synth.fixed.sampled.lower_bounds`): ||KS||inf >= 1/|G_s(p_d)| per
load case, ||T||inf >= p_d^(d+1) (the ZOH's lag and the delay) and
||S||inf >= 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FrontSection", "front_section", "requirements_front", "front_markers", "front_figure", "front_table",
           "front_json", "FrontRecommendation", "recommend_from_front"]


@dataclass(frozen=True)
class FrontRecommendation:
    """The front's point that meets the requirements (``point``, None if none does), whether every
    requirement is ``met``, and ``problems``: each requirement that cannot be met, by how much;
    ``requirements``: the :class:`derive.requirements.Requirements` it was judged against."""

    point: object
    met: bool
    problems: tuple
    requirements: object = None

    def to_dict(self):
        """The verdict: ``met``, ``problems``, ``budget`` of the point (None without one), ``requirements``."""
        return {"met": self.met, "problems": list(self.problems),
                "budget": None if self.point is None else self.point.budget,
                "requirements": None if self.requirements is None else self.requirements.to_dict()}


def recommend_from_front(front, requirements):
    """rec = recommend_from_front(front, req): the point with the largest disk margin within ``ks_max``.

    If no certified point meets ``ks_max``, the smallest ||KS||inf on the front
    is reported with the shortfall; if the chosen point's disk margin
    1/||S||inf is below ``min_disk_margin``, the budget the front needs for it
    (its first point that reaches it) or the best margin of the whole front.
    """
    problems = []
    pt = front.best_within(requirements.ks_max)
    if pt is None:
        ok = [p for p in front.points if p.design.certified]
        low = min((p.KS_inf for p in ok), default=float("nan"))
        problems.append(f"ks_max = {requirements.ks_max:g} V/rad cannot be met by the order-{front.order} front: its "
                        f"smallest certified ||KS||inf is {low:.1f} V/rad ({low - requirements.ks_max:+.1f}); "
                        f"no controller can go below {front.lower_bounds.ks_nominal:.1f} V/rad")
        return FrontRecommendation(None, False, tuple(problems), requirements)
    dm = requirements.min_disk_margin
    if dm is not None and pt.disk_margin < dm:
        reach = [p for p in front.points if p.design.certified and p.disk_margin >= dm]
        if reach:
            problems.append(f"min_disk_margin = {dm:g} cannot be met within ks_max = {requirements.ks_max:g} V/rad: "
                            f"the best there is {pt.disk_margin:.4f} ({pt.disk_margin - dm:+.4f}); the front reaches "
                            f"it at ||KS||inf = {reach[0].KS_inf:.1f} V/rad")
        else:
            best = max(front.points, key=lambda p: p.disk_margin)
            problems.append(f"min_disk_margin = {dm:g} cannot be met by the order-{front.order} front: the best is "
                            f"{best.disk_margin:.4f} ({best.disk_margin - dm:+.4f}) at ||KS||inf = "
                            f"{best.KS_inf:.1f} V/rad")
    return FrontRecommendation(pt, not problems, tuple(problems), requirements)


@dataclass(frozen=True)
class FrontSection:
    """The front and the markers: ``others`` is a tuple of (key, WorstCase)."""

    front: object
    others: tuple
    requirements: object


def requirements_front(parameter_set, requirements=None, context=None):
    """front = requirements_front(ps): the front of the requirements' order, sampling time, delay and budget
    (:func:`synth.fixed.pareto.pareto_front`)."""
    from synth.fixed.pareto import pareto_front
    from synth.fixed.sampled import SampledContext, requirements_spec

    req = requirements or parameter_set.requirements
    ctx = context or SampledContext(parameter_set, requirements_spec(req), order=req.order)
    return pareto_front(parameter_set, order=req.order, spec=ctx.spec, ks_max=req.ks_max, context=ctx)


def front_section(parameter_set, others=(), requirements=None, front=None):
    """section = front_section(ps, [(key, K_continuous), ...]): the front and where ``others`` sit
    (``front``: the requirements' front when already traced, e.g. by the choice of the sampling time
    or by :func:`requirements_front`)."""
    from synth.fixed.sampled import SampledContext, requirements_spec

    req = requirements or parameter_set.requirements
    spec = requirements_spec(req) if front is None else front.spec
    ctx = SampledContext(parameter_set, spec, order=req.order)
    if front is None:
        front = requirements_front(parameter_set, req, ctx)
    return FrontSection(front, front_markers(parameter_set, others, req, ctx), req)


def front_markers(parameter_set, others, requirements=None, context=None):
    """((key, WorstCase or reason), ...): where each continuous controller sits on the sampled loop."""
    from synth.fixed.sampled import SampledContext, certify_sampled, requirements_spec

    req = requirements or parameter_set.requirements
    ctx = context or SampledContext(parameter_set, requirements_spec(req), order=req.order)
    marks = []
    for key, K in others:
        try:
            wc, _ = certify_sampled(K, ctx, local_search=False, margins=False)
        except Exception as exc:  # noqa: BLE001 - a controller that cannot be sampled is reported, not drawn
            marks.append((key, str(exc)))
            continue
        marks.append((key, wc))
    return tuple(marks)


def front_figure(path, section):
    """Write the front figure (PNG, atomic) and return its path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from validate.report.figures import _save

    f = section.front
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ks = [p.KS_inf for p in f.points]
    s = [p.S_inf for p in f.points]
    ax.step(ks, s, where="post", color="C0", lw=1.5, label=f"front, order {f.order} ({f.spec.describe()})")
    ax.plot(ks, s, "o", color="C0")
    ax.axvline(f.lower_bounds.ks_nominal, color="k", ls=":", lw=1,
               label=f"||KS||inf >= 1/|G_s(p_d)| = {f.lower_bounds.ks_nominal:.0f} V/rad (nominal)")
    ax.axhline(f.lower_bounds.s, color="k", ls="--", lw=0.8, label="||S||inf >= 1")
    colors = {"paper": "C3", "reduced": "C2", "fixed": "C1", "synth": "C4"}
    for key, wc in section.others:
        if isinstance(wc, str) or not wc.stable or not math.isfinite(wc.S_inf):
            continue
        kind = key.split(":")[0]
        ax.plot(wc.KS_inf, wc.S_inf, "s" if kind == "paper" else "^", color=colors.get(kind, "C5"), ms=6)
        ax.annotate(key, (wc.KS_inf, wc.S_inf), fontsize=7, xytext=(3, 3), textcoords="offset points")
    if section.requirements is not None:
        ax.axvline(section.requirements.ks_max, color="C0", ls="-.", lw=0.8,
                   label=f"requirement ks_max = {section.requirements.ks_max:g} V/rad")
    front_axes(ax, "Effort against robustness of the sampled loop (markers: other designs, same loop)")
    return _save(fig, path)


def front_axes(ax, title):
    """The axes of a front figure: log ||KS||inf against log worst-case ||S||inf, grid, legend, title."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("nominal discrete ||KS||inf  [V/rad]")
    ax.set_ylabel("worst-case discrete ||S||inf over the load box")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=9)


def front_table(section):
    """Markdown lines: the front's points, the lower bounds per case, the other designs."""
    f = section.front
    lb = f.lower_bounds
    L = [f"Front of order {f.order}, {f.spec.describe()} ({len(f.points)} points, monotone: {f.monotone}, "
         f"each certified: {f.certified}).", "",
         "| budget ||KS|| [V/rad] | ||KS||inf | worst ||S||inf | disk margin 1/||S|| | ||T||inf | worst plant |",
         "|---|---|---|---|---|---|"]
    for p in f.points:
        w = p.design.worst_case
        L.append(f"| {p.budget:.0f} | {w.KS_inf:.1f} | {w.S_inf:.4f} | {w.disk_margin:.4f} | {w.T_inf:.4f} | "
                 f"{w.S_plant}{' (carried from the smaller budget)' if p.carried else ''} |")
    if section.requirements is not None:
        rec = recommend_from_front(f, section.requirements)
        r = section.requirements
        head = (f"Requirements: Ts = {r.ts:g} s, {r.describe_delay()} ({r.origin()}), ks_max = {r.ks_max:g} V/rad, min_disk_margin = "
                f"{r.min_disk_margin if r.min_disk_margin is not None else 'none'}, order {r.order}. ")
        if rec.point is not None:
            w = rec.point.design.worst_case
            head += (f"The point for them (the recommendation when every requirement is met): budget "
                     f"{rec.point.budget:.0f} V/rad (||KS||inf {w.KS_inf:.1f}, worst ||S||inf {w.S_inf:.4f}, "
                     f"disk margin {w.disk_margin:.4f}).")
        L += ["", head] + [f"- not met: {p}" for p in rec.problems]
    L += ["", "Lower bounds of the sampled, delayed loop (any controller):", "",
          "| case | ||KS||inf >= 1/|G_s(p_d)| [V/rad] | ||T||inf >= p_d^(d+1) | ||S||inf >= |", "|---|---|---|---|"]
    for (name, k), (_, t) in zip(lb.ks, lb.t):
        L.append(f"| {name} | {k:.1f} | {t:.4f} | {lb.s:g} |")
    L += ["", "Other designs on the same sampled loop:", "",
          "| controller | nominal ||KS||inf | worst ||S||inf | stable on the box |", "|---|---|---|---|"]
    for key, wc in section.others:
        if isinstance(wc, str):
            L.append(f"| {key} | - | - | not assessed: {wc} |")
        elif not wc.stable:
            L.append(f"| {key} | - | - | no: |z| = {wc.spectral_radius:.4f} on {wc.S_plant} |")
        else:
            L.append(f"| {key} | {wc.KS_inf:.1f} | {wc.S_inf:.4f} | yes |")
    return L


def front_json(section):
    """JSON-ready dict of the section: the front, the other designs on it, the requirements (the verdict
    against them is the run's recommendation, :mod:`validate.report.recommend`)."""
    out = section.front.to_dict()
    out["others"] = {key: (wc if isinstance(wc, str) else wc.to_dict()) for key, wc in section.others}
    out["requirements"] = section.requirements.to_dict() if section.requirements is not None else None
    return out
