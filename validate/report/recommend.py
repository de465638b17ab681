"""The controller the run recommends for the board, and why.

``rec = recommend(report, requirements=None)`` picks one controller of a
:class:`validate.report.pipeline.RunReport` by a rule that a reader can
re-apply from the report's numbers:

1. Candidates are the pipeline's own controllers (RH∞ designs, their
   reductions, the fixed-structure designs; not a publication's printed
   ones).
2. A candidate must be strictly stable on every load case of the parameter
   file (every pole of the full interconnection, Re < 0) and over the whole
   load box (:func:`validate.robustness.robust_stability_box`: every sample
   and the worst case found), and its sampled loop at the sampling time Ts
   (Tustin controller, zero-order-hold plant, optional computation delay,
   :func:`validate.deploy.sampled_closed_loop`) must be stable on every load
   case.
3. Among those, the lowest order wins; ties go to the largest worst-case
   disk margin over the load cases, then to the name.

Ts and the computation delay come from ``requirements`` (any object or
mapping with ``ts`` and ``delay``, in s); without it Ts is the ``ts`` of the
parameter file's ``[requirements]`` table (10 ms, the Arduino loop of
``flywheel-bike export``, by default) and the delay 0.  ``requirements`` is the hook
for richer rules (e.g. a Pareto front of effort against robustness): a rule
that reads more fields of it replaces step 3, steps 1-2 stay.

References
----------
P. Seiler, A. Packard, P. Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 2020 (the disk margin of step 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from derive.controllers import controller_to_dict

from validate.deploy import DEFAULT_TS, discretize, sampled_closed_loop

__all__ = ["Candidate", "Recommendation", "recommend", "RULE", "OWN_ORIGINS"]

#: Origins of the controllers the rule may recommend (the pipeline's own designs).
OWN_ORIGINS = ("synthesis", "reduced", "fixed")
#: The rule in one sentence (for report.md and results.json).
RULE = ("lowest order among the pipeline's own controllers that are strictly stable on every load case "
        "and over the load box and whose sampled loop (Tustin, ZOH plant) is stable on every load case; "
        "ties go to the largest worst-case disk margin")


@dataclass(frozen=True)
class Candidate:
    """One controller as the rule sees it."""

    key: str
    order: int
    stable_all: bool
    box_robust: bool
    sampled_stable: bool | None     # None when not checked (not stable on the cases and the box)
    sampled_radius: float           # largest |z| of the sampled loop over the load cases (nan if not checked)
    worst_disk_margin: float

    @property
    def eligible(self):
        return bool(self.stable_all and self.box_robust and self.sampled_stable)

    def as_dict(self):
        return dict(self.__dict__, eligible=self.eligible)


@dataclass(frozen=True)
class Recommendation:
    """Result of :func:`recommend`.

    ``name`` is None when no candidate passes the rule; then ``why`` says
    which test each one failed first.
    """

    name: str | None
    why: str
    rule: str
    ts: float
    compute_delay: float
    verdict: object                 # ControllerVerdict of the recommended controller, or None
    sampled: object                 # validate.deploy.SampledLoopCheck at ts, or None
    candidates: tuple               # Candidate, in report order
    requirements: object = None     # validate.report.front.FrontRecommendation (the sampled loop's front
                                    # against the file's [requirements]), None without a front

    @property
    def controller(self):
        """The recommended controller in the controller-file format (a dict), or None."""
        if self.verdict is None:
            return None
        return controller_to_dict(self.verdict.controller.ss, name=self.name,
                                  metadata={"why": self.why, "ts": self.ts})

    def margins(self):
        """Per load case: (case, disk margin, gain margin low, high, phase margin deg, KS_inf)."""
        return tuple((c.case, c.disk_margin, c.gain_margin_low, c.gain_margin_high, c.phase_margin_deg, c.KS_inf)
                     for c in self.verdict.cases) if self.verdict is not None else ()

    def as_dict(self):
        return {
            "name": self.name, "why": self.why, "rule": self.rule, "ts": self.ts,
            "compute_delay": self.compute_delay, "controller": self.controller,
            "margins": {c: {"disk_margin": dm, "gain_margin_low": lo, "gain_margin_high": hi,
                            "phase_margin_deg": pm, "KS_inf": ks} for c, dm, lo, hi, pm, ks in self.margins()},
            "load_box": self.verdict.box.as_dict() if self.verdict is not None else None,
            "sampled": ({c.name: {"spectral_radius": c.spectral_radius, "discrete_stable": c.discrete_stable}
                         for c in self.sampled.cases} if self.sampled is not None else None),
            "candidates": [c.as_dict() for c in self.candidates],
        }


def _field(requirements, name, default):
    if requirements is None:
        return default
    value = requirements.get(name) if isinstance(requirements, dict) else getattr(requirements, name, None)
    return default if value is None else float(value)


def recommend(report, requirements=None):
    """``rec = recommend(report, requirements=None)``: the controller to take to the board.

    Parameters
    ----------
    report : validate.report.pipeline.RunReport
    requirements : object or dict, optional
        ``ts`` (s, sampling time) and ``delay`` (s, computation delay) are read;
        defaults 10 ms and 0.

    Returns
    -------
    Recommendation
    """
    ps = report.parameter_set
    if requirements is None:
        # the file's [requirements] sampling time; its delay (in samples) belongs to the front's design
        file_ts = getattr(getattr(ps, "requirements", None), "ts", None)
        requirements = {"ts": file_ts} if file_ts is not None else None
    ts = _field(requirements, "ts", DEFAULT_TS)
    delay = _field(requirements, "delay", 0.0)
    candidates, checks = [], {}
    for v in report.verdicts:
        if v.controller.origin not in OWN_ORIGINS:
            continue
        box_ok = bool(v.box.robustly_stable)
        sampled_ok, radius = None, math.nan
        if v.stable_all and box_ok:
            chk = sampled_closed_loop(discretize(v.controller.ss, ts, "tustin", name=v.controller.key), ps, delay)
            checks[v.controller.key] = chk
            sampled_ok = all(c.discrete_stable for c in chk.cases)
            radius = max(c.spectral_radius for c in chk.cases)
        candidates.append(Candidate(v.controller.key, v.controller.order, v.stable_all, box_ok, sampled_ok,
                                    radius, v.worst_disk_margin))
    eligible = [c for c in candidates if c.eligible]
    front_verdict = _front_verdict(report)

    def failure(c):
        return ("unstable on some load case" if not c.stable_all else
                "not robustly stable over the load box" if not c.box_robust else
                f"sampled loop unstable at Ts = {ts:g} s (|z| = {c.sampled_radius:.6g})")

    if not eligible:
        return Recommendation(None, "no controller passes the rule: "
                              + "; ".join(f"{c.key}: {failure(c)}" for c in candidates), RULE, ts, delay,
                              None, None, tuple(candidates), front_verdict)
    best = min(eligible, key=lambda c: (c.order, -c.worst_disk_margin, c.key))
    same = [c for c in eligible if c.order == best.order and c is not best]
    lower = [c for c in candidates if c.order < best.order]
    why = (f"{best.key} (order {best.order}) is strictly stable on every load case and over the load box, "
           f"its sampled loop at Ts = {ts:g} s is stable on every load case (largest |z| "
           f"{best.sampled_radius:.6g}), and its worst-case disk margin is {best.worst_disk_margin:.3g}")
    if same:
        why += " (best of order " + str(best.order) + ": " + ", ".join(
            f"{c.key} {c.worst_disk_margin:.3g}" for c in same) + ")"
    if lower:
        why += "; the lower-order ones fail: " + ", ".join(f"{c.key} ({failure(c)})" for c in lower)
    verdict = report.verdict(best.key)
    return Recommendation(best.key, why, RULE, ts, delay, verdict, checks[best.key], tuple(candidates),
                          front_verdict)


def _front_verdict(report):
    """The sampled loop's Pareto front against the requirements it was traced for
    (:func:`validate.report.front.recommend_from_front`), None when the run has no front."""
    section = getattr(report, "front", None)
    if section is None:
        return None
    from validate.report.front import recommend_from_front
    return recommend_from_front(section.front, section.requirements)
