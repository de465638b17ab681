"""One controller on every load case, linear and nonlinear: what ``flywheel-bike validate`` reports.

``rep = validate_controller(K, load_parameters(), name="R15")`` returns a frozen
:class:`ValidationReport`.  For each load case of the parameter set: every pole of the
interconnection, stability, margins, H-infinity norms (:func:`validate.closed_loop.analyze_closed_loop`)
beside the limits of performance that hold for every stabilising controller
(:func:`synth.analysis.performance_limits`), the recoverable tilt of the saturated nonlinear
loop and the physical limit (:func:`validate.recoverable.recovery_cases`); then robust
stability over the continuous load box (:func:`validate.robustness.robust_stability_box`).

``ValidationReport.as_dict()`` is the JSON schema of ``flywheel-bike validate --json``
(non-finite numbers as the strings "inf", "-inf", "nan")::

    {"controller": NAME, "source": SPEC, "order": n_k, "parameters": FILE,
     "sampled": bool, "Ts": s, "compute_delay": s,
     "cases": {CASE: {"poles": [[re, im], ...], "max_real_pole", "stable", "marginal",
                      "axis_poles", "max_real_pole_off_axis", "io": null or {"gain_margin_db",
                      "phase_margin_deg", "disk_margin", "S_inf", "T_inf", "KS_inf", "hidden_residue"},
                      "gain_margin_db", "gain_margin_low", "gain_margin_high",
                      "phase_margin_deg", "disk_margin", "S_inf", "T_inf", "KS_inf",
                      "S_inf_min", "T_inf_min", "KS_inf_min",
                      "recoverable_tilt_deg", "recoverable_first_failure_deg", "linear_gate",
                      "physical_limit_deg", "recoverable_fraction"}},
     "box": {... BoxResult.as_dict() ...}}
"""

from __future__ import annotations

from dataclasses import dataclass

from derive.linearize import linear_plant
from derive.errors import InputError
from derive.loadbox import load_box_of
from derive.params import load_parameters

from derive.lti import as_siso

from validate.closed_loop import ClosedLoopAnalysis, analyze_closed_loop
from validate.recoverable import RecoveryCase, recovery_cases
from validate.robustness import BoxResult, robust_stability_box

__all__ = ["ValidationCase", "ValidationReport", "validate_controller"]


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
        recov = recovery_cases(controller, ps, sampled=sampled, Ts=Ts, t_sim=t_sim, progress=say, limits=limits,
                               compute_delay=compute_delay)
    else:
        recov = (None,) * len(linear)
    cases = tuple(ValidationCase(lin.case, lin, lim.sensitivity_peak_min, lim.complementary_peak_min,
                                 lim.effort_min, rec)
                  for (lin, lim), rec in zip(linear, recov))
    return ValidationReport(name, source, int(controller.nstates), ps.source, bool(sampled), float(Ts), cases, box,
                            float(compute_delay))
