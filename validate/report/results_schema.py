"""The layout of ``results.json``: one definition, checked when the file is written and printed in the docs.

``results.json`` is strict JSON (non-finite numbers as ``"inf"``, ``"-inf"``, ``"nan"``) with no
timings and no directories in file names, so two runs give the same file and it can be moved.
:data:`RESULTS_FIELDS` lists its keys: :func:`validate.report.writer.results_dict` checks every
document against it (:func:`check_results`) before ``run`` writes it, and the documentation's
reference table is generated from it, so the two cannot drift apart.

A :class:`Field` of type ``"object"`` with sub-fields must have exactly those keys (the optional
ones may be missing); a ``"map"`` is an object keyed by load case, controller or reduction, each
value checked against the sub-fields; a ``"list"`` with sub-fields has objects as elements, each
checked.  A field without sub-fields is not looked into: its description names the document it
holds (the ``validate --json`` or ``derive --json`` document, a controller file).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RESULTS_SCHEMA", "Field", "RESULTS_FIELDS", "check_results", "ResultsSchemaError"]

#: Version of the layout of results.json.
RESULTS_SCHEMA = "flywheel-bike.results/3"


@dataclass(frozen=True)
class Field:
    """One key of ``results.json``: name, JSON type, meaning, sub-fields (see the module docstring)."""

    name: str
    type: str
    description: str
    fields: tuple = ()
    optional: bool = False
    nullable: bool = False


class ResultsSchemaError(AssertionError):
    """A ``results.json`` document that does not match :data:`RESULTS_FIELDS` (a bug of the writer)."""


def _f(name, type_, description, *fields, optional=False, nullable=False):
    return Field(name, type_, description, tuple(fields), optional, nullable)


_WORST_CASE = (
    _f("S_inf", "number", "worst-case discrete ||S||inf over the load box"),
    _f("T_inf", "number", "worst-case ||T||inf"),
    _f("KS_inf", "number", "nominal discrete ||KS||inf (V/rad)"),
    _f("disk_margin", "number", "1/||S||inf: the disk margin of skew +1"),
    _f("disk_margin_control", "number", "disk margin at the control input"),
    _f("balanced_disk_margin", "number", "balanced (skew 0) disk margin"),
    _f("S_plant", "string", "the plant of the box where ||S||inf is attained"),
    _f("S_frequency", "number", "frequency of the ||S||inf peak (rad/s)"),
    _f("T_plant", "string", "the plant where ||T||inf is attained"),
    _f("spectral_radius", "number", "largest |z| of the sampled loop over the box"),
    _f("stable", "boolean", "strictly stable (|z| < 1) on every load case and over the box"),
    _f("points", "integer", "plants of the box grid checked"),
    _f("box_grid", "list", "the grid's size per box dimension"),
)

_FRONT_VERDICT = (
    _f("met", "boolean", "every requirement met by the front's point"),
    _f("problems", "list", "each requirement that failed, by how much"),
    _f("budget", "number", "the ||KS||inf budget of the chosen point (V/rad)", nullable=True),
    _f("requirements", "object", "the [requirements] table in force (ts, delay, ks_max, min_disk_margin, order)"),
)

_RECOMMENDED = (
    _f("name", "string", "the recommended controller's key; null when no controller passes the rule",
       nullable=True),
    _f("source", "string", "'front' (the sampled loop's front point) or 'rule' (the rule among the continuous "
                           "designs)"),
    _f("why", "string", "why this controller (or which requirement failed and by how much)"),
    _f("rule", "string", "the rule among the continuous designs, in words"),
    _f("ts", "number", "sampling time (s)"),
    _f("controller", "object", "the controller file (discrete with dt for the front's point)", nullable=True),
    _f("front", "object", "the front's verdict against the requirements; null without a front", *_FRONT_VERDICT,
       nullable=True),
    # source "front"
    _f("delay_samples", "number", "source 'front': the computation delay in samples of Ts (whole for "
                                  "[requirements] delay, a fraction for compute_delay)", optional=True),
    _f("delay_origin", "string", "source 'front': where the delay came from", optional=True, nullable=True),
    _f("worst_case", "object", "source 'front': the certificate over the load box", *_WORST_CASE, optional=True),
    _f("recovery", "map", "source 'front': per load case, the recoverable tilt of the saturated nonlinear loop "
                          "with the delay",
       _f("recovered_deg", "number", "recoverable tilt (deg)"),
       _f("first_failure_deg", "number", "smallest initial tilt found not to recover (deg)", nullable=True),
       _f("linear_gate", "number|string", "tilt below which the linear tail decides (deg), or 'stable'",
          nullable=True),
       _f("physical_limit_deg", "number", "physical limit without delay: any |U| <= U_max from t = 0 (deg)"),
       _f("delayed_physical_limit_deg", "number", "physical limit with the delay: U = 0 for the first samples"),
       _f("fraction", "number", "recovered_deg / physical_limit_deg"),
       _f("delayed_fraction", "number", "recovered_deg / delayed_physical_limit_deg"),
       _f("limit_ratio", "number", "delayed_physical_limit_deg / physical_limit_deg"),
       _f("delay_ceiling", "number", "the first-order ceiling exp(-p Ts) per sample of delay"),
       optional=True),
    _f("compute_delay", "number", "computation delay designed for (source 'front') or checked (source 'rule'), "
                                  "in s", optional=True),
    # source "rule"
    _f("margins", "map", "source 'rule': per load case",
       _f("disk_margin", "number", "disk margin"), _f("gain_margin_low", "number", "lower gain margin"),
       _f("gain_margin_high", "number", "upper gain margin"), _f("phase_margin_deg", "number", "phase margin (deg)"),
       _f("KS_inf", "number", "||KS||inf (V/rad)"), optional=True),
    _f("load_box", "object", "source 'rule': the load-box check, as in controllers/*/box", optional=True,
       nullable=True),
    _f("candidates", "list", "source 'rule': every controller the rule considered",
       _f("key", "string", "controller key"), _f("order", "integer", "order"),
       _f("stable_all", "boolean", "stable on every load case"),
       _f("box_robust", "boolean", "stable over the load box"),
       _f("sampled_stable", "boolean", "sampled loop stable (null: not checked)", nullable=True),
       _f("sampled_radius", "number", "largest |z| of the sampled loop"),
       _f("worst_disk_margin", "number", "smallest disk margin over the load cases"),
       _f("eligible", "boolean", "passes the rule"), optional=True),
)
# "sampled" differs by source: per load case spectral_radius, S_inf, T_inf, KS_inf (front) or
# spectral_radius, discrete_stable (rule); listed once, its entries not looked into
_RECOMMENDED = _RECOMMENDED[:8] + (
    _f("sampled", "map", "per load case: spectral_radius, S_inf, T_inf, KS_inf (source 'front'), or "
                         "spectral_radius, discrete_stable (source 'rule')", nullable=True),) + _RECOMMENDED[8:]

_CONTROLLER_ENTRY = (
    _f("controller", "object", "the controller file"),
    _f("source", "string", "where it came from"),
    _f("order", "integer", "order"),
    _f("parameters", "string", "the parameter file's name"),
    _f("sampled", "boolean", "nonlinear checks with the Tustin-sampled controller"),
    _f("Ts", "number", "sampling time of those checks (s)"),
    _f("compute_delay", "number", "computation delay of those checks (s)"),
    _f("cases", "map", "per load case: the validate --json case (poles, margins, norms beside their lower "
                       "bounds, recoverable tilt and physical limit; null where not computed)"),
    _f("box", "object", "robust stability over the load box (samples, stable fraction, worst plant)"),
    _f("origin", "string", "'paper', 'synthesis', 'reduction' or 'fixed'"),
    _f("note", "string", "how it was obtained"),
    _f("real_rhp_poles", "integer", "real poles of the controller in the right half-plane"),
    _f("stable_all", "boolean", "stable on every load case"),
    _f("stable_all_reference", "boolean", "stable on every reference plant of the file", nullable=True),
    _f("worst_max_real_pole", "number", "largest real part of a closed-loop pole over the load cases"),
    _f("gammas", "map", "per load case: the weighted H-inf objective"),
    _f("worst_gamma", "number", "largest of gammas"),
    _f("min_recoverable_fraction", "number", "smallest recoverable fraction of the physical limit", nullable=True),
    _f("reference_plants", "map", "per load case with a reference: the checks on the reference plant"),
)

#: Every key of results.json, in the order it is written.
RESULTS_FIELDS = (
    _f("schema", "string", f"the layout's version, {RESULTS_SCHEMA!r}"),
    _f("parameters", "string", "the parameter file's name (no directory)"),
    _f("preset", "string", "the file's preset ('vu-nguyen-2021') or null", nullable=True),
    _f("recommended", "object", "the run's one recommendation", *_RECOMMENDED),
    _f("load_box", "object", "the load box every design is made for and checked on",
       _f("load_mass_kg", "list", "[lo, hi] mass added to the body (kg)"),
       _f("h_b_m", "list", "[lo, hi] centre-of-gravity height (m)"),
       _f("inertia", "string", "how I_b follows the load"),
       _f("inertia_rule", "string", "the inertia rule in words"),
       _f("origin", "string", "'file' ([load_box]) or 'default' (the smallest box holding every case)"),
       nullable=True),
    _f("derive", "object", "the flywheel-bike derive --json document (cases, reference_comparison)"),
    _f("parity_interlacing", "object", "the parity interlacing property of the nominal plant",
       _f("every_stabilizing_controller_unstable", "boolean", "every stabilising controller is unstable"),
       _f("controller_parity", "list", "the parity of the real unstable poles a stabilising controller needs")),
    _f("performance_limits", "map", "per load case: lower bounds any controller meets",
       _f("S_inf_min", "number", "smallest ||S||inf"), _f("T_inf_min", "number", "smallest ||T||inf"),
       _f("KS_inf_min", "number", "smallest ||KS||inf (V/rad)"),
       _f("integral_action_possible", "boolean", "whether a controller can have integral action")),
    _f("weights", "object", "the mixed-sensitivity weights (knobs, u_max, W_S, W_KS, W_T)"),
    _f("synthesis", "list", "the RH-inf designs on the nominal plant",
       _f("method", "string", "youla, lmi or riccati"), _f("order", "integer", "order"),
       _f("gamma", "number", "achieved gamma"), _f("gamma_checked", "number", "gamma recomputed independently"),
       _f("gamma_opt", "number", "optimal gamma of the method", nullable=True),
       _f("closed_loop_stable", "boolean", "closed loop stable on the nominal plant")),
    _f("fixed_structure", "list", "the fixed-structure designs for every load case and the box at once",
       _f("order", "integer", "order"), _f("structure", "string", "the controller structure"),
       _f("approach", "string", "how it was found"), _f("worst_case_gamma", "number", "worst-case gamma"),
       _f("worst_case_plant", "string", "where it is attained: the first load case, in file order, within "
                                         "1e-3 of it (the tie rule)"),
       _f("plant_gammas", "map", "per load case: gamma"), _f("certified", "boolean", "certificate holds"),
       _f("load_box_stable", "boolean", "stable over the load box"),
       _f("ks_norm_nominal", "number", "nominal ||KS||inf (V/rad)"),
       _f("minimal_effort_bound", "number", "the effort lower bound (V/rad)")),
    _f("plant_optima", "map", "per load case: the optimal gamma of that plant alone"),
    _f("fixed_targets_order2", "list", "the order-2 design targets: target, bar, measured, met",
       _f("target", "string", "what"), _f("bar", "string", "the bar"), _f("measured", "string", "measured"),
       _f("met", "boolean", "met")),
    _f("high_order_controller", "string", "the key of the RH-inf design the reductions start from",
       nullable=True),
    _f("reductions", "map", "per reduction key: the reduction record (singular values, error bound, ...)"),
    _f("reduction_failures", "map", "per reduction key: why the method's assumptions fail"),
    _f("physical_limits_deg", "map", "per load case: the largest tilt any |U| <= U_max recovers from (deg)"),
    _f("controllers", "map", "per controller key (synth:lmi, reduced:ncfmr3, fixed:2, paper:NAME): the "
                             "validate --json document and more", *_CONTROLLER_ENTRY),
    _f("pareto_front", "object", "the sampled loop's front of the requirements' order",
       _f("spec", "object", "the sampled loop (Ts, delay, discretisation)"),
       _f("order", "integer", "controller order"), _f("structure", "string", "controller structure"),
       _f("monotone", "boolean", "the front is monotone"), _f("certified", "boolean", "every point certified"),
       _f("lower_bounds", "object", "lower bounds of the sampled, delayed loop (any controller)"),
       _f("points", "list", "the front's points",
          _f("budget", "number", "||KS||inf budget (V/rad)"),
          _f("carried", "boolean", "carried from the smaller budget"),
          _f("certified", "boolean", "certificate holds"),
          _f("worst_case", "object", "the certificate over the load box", *_WORST_CASE)),
       _f("others", "map", "per controller key: its worst case on the same loop, or why it was not assessed"),
       _f("requirements", "object", "the [requirements] in force", nullable=True),
       nullable=True),
    _f("computation_delay", "object", "the delay the sampled loop was designed for and where it came from",
       _f("tau", "number", "the delay (s)"), _f("origin", "string", "where it came from"),
       _f("measured", "object", "with compute_delay = 'measured': the timing on the simulated chip (tau, "
                                "sensor_read, step_time_worst, cycles_worst, cycles_mean, f_cpu, mcu, order, "
                                "controller)", nullable=True),
       _f("recommended_on_chip", "object", "with compute_delay = 'measured': the recommended controller's own "
                                           "timing (designed, measured, within)", nullable=True),
       nullable=True),
    _f("sampling_time", "object", "with [requirements] ts = 'choose': the front at each candidate Ts",
       _f("rule", "string", "how the sampling time is chosen"),
       _f("chosen_ts", "number", "the chosen sampling time (s)", nullable=True),
       _f("met", "boolean", "the chosen point meets every requirement"),
       _f("options", "list", "one per candidate sampling time",
          _f("ts", "number", "sampling time (s)"), _f("compute_delay", "number", "delay (s)"),
          _f("fits", "boolean", "the delay is below Ts"), _f("met", "boolean", "the point meets the requirements"),
          _f("problems", "list", "each requirement that failed"),
          _f("worst_case", "object", "the point's certificate", *_WORST_CASE, nullable=True),
          _f("budget", "number", "the point's budget (V/rad)", nullable=True)),
       nullable=True),
    _f("box_proof", "object", "with run --prove: the proof over the continuous load box of the recommended "
                              "point (proven, witness, S_upper, S_lower, cells, pieces, evaluations, reason, box, "
                              "ts, compute_delay)", nullable=True),
    _f("paper", "object", "only with the paper's preset: the publication's comparisons",
       _f("reference", "string", "the publication"),
       _f("claims", "list", "the claims ledger",
          _f("number", "integer", "claim number"), _f("claim", "string", "the claim"),
          _f("source", "string", "where the paper makes it"), _f("verdict", "string", "our verdict"),
          _f("evidence", "string", "the evidence")),
       _f("tables", "list", "Tables 2-4 comparisons"),
       _f("printed_eq13_errata", "list", "the errata of the printed eq. (13)", nullable=True),
       _f("deployment_10ms", "map", "per controller: the sampled loop at 10 ms and float32 checks"),
       optional=True),
)

_TYPES = {"string": str, "number": (int, float, str), "integer": int, "boolean": bool, "object": dict,
          "map": dict, "list": list}


def _check(value, field, path, out):
    if value is None:
        if not field.nullable:
            out.append(f"{path}: null, expected {field.type}")
        return
    if field.type == "number" and isinstance(value, str) and value not in ("inf", "-inf", "nan"):
        out.append(f"{path}: expected a number but found the string {value!r}")
        return
    types = field.type.split("|")
    if not any(isinstance(value, _TYPES[t]) and not (t in ("integer", "number") and isinstance(value, bool))
               for t in types):
        out.append(f"{path}: expected {field.type} but found {type(value).__name__}")
        return
    if not field.fields:
        return
    if field.type == "object":
        _check_object(value, field.fields, path, out)
    elif field.type == "map":
        for key, item in value.items():
            if not isinstance(item, dict):
                out.append(f"{path}/{key}: expected an object but found {type(item).__name__}")
            else:
                _check_object(item, field.fields, f"{path}/{key}", out)
    elif field.type == "list":
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                out.append(f"{path}/{i}: expected an object but found {type(item).__name__}")
            else:
                _check_object(item, field.fields, f"{path}/{i}", out)


def _check_object(obj, fields, path, out):
    known = {f.name: f for f in fields}
    for key in obj:
        if key not in known:
            out.append(f"{path}/{key}: not in the schema; expected one of {', '.join(known)}".lstrip("/"))
    for f in fields:
        where = f"{path}/{f.name}".lstrip("/")
        if f.name not in obj:
            if not f.optional:
                out.append(f"{where}: missing")
            continue
        _check(obj[f.name], f, where, out)


def check_results(doc):
    """``problems = check_results(doc)``: every place where ``doc`` departs from :data:`RESULTS_FIELDS`.

    Parameters
    ----------
    doc : dict
        A ``results.json`` document (as :func:`validate.report.writer.results_dict` builds it, or as
        read back with ``json.load``).

    Returns
    -------
    list of str
        Empty when the document matches; each problem names its key path.
    """
    out = []
    if not isinstance(doc, dict):
        return [f"expected an object at top level but found {type(doc).__name__}"]
    _check_object(doc, RESULTS_FIELDS, "", out)
    if doc.get("schema") != RESULTS_SCHEMA:
        out.append(f"schema: expected {RESULTS_SCHEMA!r} but found {doc.get('schema')!r}")
    return out
