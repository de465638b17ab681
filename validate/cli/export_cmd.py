"""``flywheel-bike export``: a controller as C99 for the Arduino, with its sampled-data checks.

    flywheel-bike export --controller SPEC [--ts 0.01] [--method tustin|zoh]
                         [--prewarp W] [--anti-windup none|conditioning|observer]
                         [--u-max V] [--params FILE] [--out DIR]
                         [--compute-delay S] [--simulate SECONDS] [--pil]
                         [--allow-unstable] [--json]

Steps: load the controller (``derive.controllers.load_controller``), sample it
(:func:`validate.deploy.discretize`), close the discrete loop with the ZOH
plant of every load case (:func:`validate.deploy.sampled_closed_loop`; an
unstable loop is an error unless ``--allow-unstable``), realise it as float32
second-order sections and re-check the poles after rounding
(:func:`validate.deploy.check_float32`; a material change is always an
error), then write ``flywheel_bike_controller.h`` and ``.c``
(:func:`validate.deploy.codegen.write_c`).  Nothing is written unless every check
passes.  Warnings (collapsing margins) go to stderr.

With ``--pil`` (processor in the loop, :mod:`validate.deploy.pil`; needs avr-gcc,
avr-size and simavr) the realisation is first compiled for the ATmega328P
and run in simavr on the tilt sequence of the sampled closed loop; the
sampled-data checks then use ``--compute-delay`` plus the measured
worst-case step time as the computation delay.

JSON (``--json``; only JSON on stdout): ``controller``, ``spec``, ``ts``,
``method``, ``prewarp``, ``compute_delay``, ``anti_windup``, ``u_max``, ``files`` (paths written),
``section_layout`` and ``sections`` (one row per second-order section,
``[a11, a12, a21, a22, b1, b2, c1, c2, d]``, the float32 values),
``antiwindup_gain``, ``controller_poles`` (discrete, ``[re, im]``),
``closed_loop`` (per load case: continuous and discrete poles, spectral
radius, stability flags, 1/||S||inf continuous and discrete), ``float32``
(largest relative pole shift, spectral radius per case before/after
rounding, problems), ``warnings`` and, with ``--simulate``, ``simulation``
(per load case, continuous and sampled: upright, max_abs_alpha and
final_abs_alpha in rad, saturated_fraction, max_abs_delta_dot in rad/s);
with ``--pil``, ``pil`` (:meth:`validate.deploy.pil.PILResult.as_dict`, plus
``compute_delay_given`` and ``compute_delay_measured`` in s).
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from derive.errors import InputError
from derive.io import dumps_json
from derive.params import load_parameters

from validate.deploy import codegen
from validate import deploy
from validate.deploy import pil as _pil

__all__ = ["register", "export_controller", "load_controller_spec"]


def load_controller_spec(spec):
    """``name, K = load_controller_spec(spec)``: a controller spec as a state space (continuous, or
    discrete with the file's ``"dt"``, exported as it is)."""
    return deploy.as_controller(spec, allow_discrete=True)


def register(subparsers):
    """Add the ``export`` subcommand to the ``flywheel-bike`` parser."""
    p = subparsers.add_parser(
        "export", help="generate C99 code of a controller for the Arduino (10 ms loop)",
        description="Discretise a controller, check the sampled closed loop on every load case and "
                    "the float32 rounding, and write flywheel_bike_controller.h/.c.")
    p.add_argument("--controller", required=True, metavar="SPEC",
                   help="controller JSON file or paper:NAME (e.g. paper:ncfmr2)")
    p.add_argument("--ts", default=str(deploy.DEFAULT_TS), metavar="SECONDS",
                   help="sampling time in s (default 0.01, the paper's Arduino loop)")
    p.add_argument("--method", default="tustin", metavar="METHOD",
                   help="discretisation: tustin (default) or zoh")
    p.add_argument("--prewarp", default=None, metavar="RAD_PER_S",
                   help="Tustin prewarping frequency in rad/s (e.g. near the crossover)")
    p.add_argument("--anti-windup", default="conditioning", dest="anti_windup", metavar="SCHEME",
                   help="none, conditioning (default; Hanus, L = B/D) or observer")
    p.add_argument("--u-max", default=None, dest="u_max", metavar="VOLTS",
                   help="output saturation in V (default: U_max of the parameter file, 15 V)")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML); the paper's values by default")
    p.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    p.add_argument("--allow-unstable", action="store_true",
                   help="write the code even if a discrete closed loop is unstable (with a warning)")
    p.add_argument("--compute-delay", default="0", dest="compute_delay", metavar="SECONDS",
                   help="time from the sample instant to the new PWM duty (sensor read + computation), "
                        "0 <= delay < Ts; default 0")
    p.add_argument("--simulate", default=None, metavar="SECONDS",
                   help="also run the nonlinear vehicle from a 2 deg tilt for this long, continuous and "
                        "sampled (10 ms, sensor noise and quantisation) side by side")
    p.add_argument("--pil", action="store_true",
                   help="processor in the loop: compile for the ATmega328P, replay the sampled closed loop in "
                        "simavr, compare with the host float32 emulation, measure cycles per step and avr-size; "
                        "the measured step time is added to --compute-delay (needs avr-gcc and simavr)")
    p.add_argument("--json", action="store_true", help="print only JSON on stdout")
    p.set_defaults(func=_run)


def _number(text, what):
    try:
        return float(text)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number but found {text!r}") from None


def _pairs(z):
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(z).reshape(-1)]


def export_controller(spec, ts=deploy.DEFAULT_TS, method="tustin", prewarp=None, anti_windup="conditioning",
                      u_max=None, params=None, out=".", allow_unstable=False, write=True, simulate=None,
                      compute_delay=0.0, pil=False):
    """``report, caught = export_controller("paper:ncfmr2", ts=0.01)``: the whole export, checked.

    Returns the JSON-ready report (a dict, the ``--json`` schema) and the
    list of warning texts.  Raises the first failed check's error before
    anything is written.
    """
    ts = deploy.check_ts(ts)
    simulation = None
    if simulate is not None:
        simulate = _number(simulate, "--simulate (s)")
        if not np.isfinite(simulate) or simulate <= 0:
            raise InputError(f"--simulate must be a positive number of seconds but found {simulate!r}")
    if method not in deploy.METHODS:
        raise InputError(f"unknown discretisation method {method!r}; expected one of {list(deploy.METHODS)}")
    if anti_windup not in deploy.ANTI_WINDUP:
        raise InputError(f"unknown anti-windup scheme {anti_windup!r}; expected one of "
                         f"{list(deploy.ANTI_WINDUP)}")
    params = params if params is not None else load_parameters()
    u_max = params.nominal.U_max if u_max is None else u_max
    if not np.isfinite(u_max) or u_max <= 0:
        raise InputError(f"U_max must be positive and finite (V) but found {u_max!r}")
    tools = _pil.find_toolchain() if pil else None  # a missing tool fails before any work
    name, K = load_controller_spec(spec) if isinstance(spec, str) else deploy.as_controller(spec)
    dc = deploy.discretize(K, ts, method, prewarp=prewarp, name=name, allow_discrete=isinstance(spec, str))
    pil_result, given_delay = None, compute_delay
    if pil:
        pil_result, compute_delay = _processor_in_the_loop(dc, params, u_max, anti_windup, compute_delay, tools)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", deploy.SamplingWarning)
        check = deploy.require_sampled_stability(deploy.sampled_closed_loop(dc, params, compute_delay),
                                                 allow_unstable)
    real = deploy.sos_realization(dc, u_max=u_max, anti_windup=anti_windup) if pil_result is None else pil_result[1]
    f32 = deploy.check_float32(real, params, compute_delay=compute_delay)
    if simulate is not None:
        from derive.io import progress
        progress(f"simulating every load case for {simulate:g} s (continuous and sampled) ...")
        simulation = deploy.upright_table(real, params, t_final=simulate, compute_delay=check.compute_delay)
    files = []
    if write:
        code = codegen.generate_c(real, source_text=f"source: {spec if isinstance(spec, str) else name}")
        files = [str(p) for p in codegen.write_c(code, out)]
    report = {
        "controller": name,
        "spec": spec if isinstance(spec, str) else name,
        "ts": ts, "method": method, "prewarp": dc.prewarp, "compute_delay": check.compute_delay,
        "anti_windup": anti_windup,
        "u_max": real.u_max, "files": files,
        "section_layout": list(deploy.SECTION_LAYOUT),
        "sections": real.sections.tolist(),
        "antiwindup_gain": real.L.tolist(),
        "antiwindup_saturated_poles": _pairs(np.linalg.eigvals(real.antiwindup_matrix())),
        "controller_poles": _pairs(real.poles()),
        "closed_loop": [{
            "case": c.name,
            "continuous_poles": _pairs(c.continuous_poles), "discrete_poles": _pairs(c.discrete_poles),
            "continuous_stable": c.continuous_stable, "discrete_stable": c.discrete_stable,
            "continuous_max_real": c.continuous_max_real, "spectral_radius": c.spectral_radius,
            "continuous_stability_margin": c.continuous_stability_margin,
            "discrete_stability_margin": c.discrete_stability_margin,
        } for c in check.cases],
        "float32": {
            "max_relative_pole_shift": f32.max_relative_shift,
            "spectral_radius": [{"case": n, "float64": a, "float32": b} for n, a, b in f32.cases],
            "realization_error": f32.realization_error,
            "problems": list(f32.problems), "ok": f32.ok,
        },
        "warnings": [str(w.message) for w in caught],
    }
    if pil_result is not None:
        report["pil"] = {**pil_result[0].as_dict(), "compute_delay_given": float(given_delay),
                         "compute_delay_measured": pil_result[0].step_time_worst}
        report["_pil_text"] = pil_result[0].text()
    if simulation is not None:
        report["simulation"] = {
            "t_final": simulate, "alpha0_deg": 2.0,
            "sensor": {"noise_std_rad": deploy.SensorModel().noise_std, "quantum_rad": deploy.SensorModel().quantum,
                       "pwm_levels": deploy.SensorModel().pwm_levels},
            "cases": [{"case": name_, **{kind: _run_dict(run) for kind, run in (("continuous", c), ("sampled", s))}}
                      for name_, c, s in simulation],
        }
        report["_simulation_rows"] = simulation
    return report, report["warnings"]


def _processor_in_the_loop(dc, params, u_max, anti_windup, compute_delay, tools):
    """``(result, real), delay = ...``: :func:`validate.deploy.pil.processor_in_the_loop`; delay = given + measured."""
    from derive.io import progress
    real = deploy.sos_realization(dc, u_max=u_max, anti_windup=anti_windup)
    progress(f"processor in the loop: {real.name} on the simulated {_pil.MCU} (avr-gcc, simavr) ...")
    res = _pil.processor_in_the_loop(real, params, compute_delay=compute_delay, tools=tools)
    total = float(compute_delay) + res.step_time_worst
    if total >= dc.ts:
        raise _pil.PILError(f"--compute-delay {compute_delay:g} s plus the measured worst step "
                            f"{res.step_time_worst:.6g} s = {total:.6g} s is not below Ts = {dc.ts:g} s")
    return (res, real), total


def _run_dict(run):
    return {"upright": run.upright, "max_abs_alpha": run.max_abs_alpha, "final_abs_alpha": run.final_abs_alpha,
            "saturated_fraction": run.saturated_fraction, "max_abs_delta_dot": run.max_abs_delta_dot}


def _human(report):
    out = [f"Controller {report['controller']}: Ts = {report['ts']:g} s, {report['method']}"
           + ("" if report["prewarp"] is None else f" (prewarp {report['prewarp']:g} rad/s)")
           + (f", compute delay {report['compute_delay']:g} s" if report["compute_delay"] else "")
           + f", |U| <= {report['u_max']:g} V, anti-windup {report['anti_windup']}"]
    out.append("Discrete closed loop with the ZOH plant (all poles of plant + controller):")
    out.append(f"  {'case':<10}{'cont. max Re':>14}{'disc. |z|max':>14}{'stable':>8}"
               f"{'1/|S|inf cont':>15}{'1/|S|inf disc':>15}")
    for c in report["closed_loop"]:
        out.append(f"  {c['case']:<10}{c['continuous_max_real']:>+14.5g}{c['spectral_radius']:>14.7g}"
                   f"{'yes' if c['discrete_stable'] else 'NO':>8}{c['continuous_stability_margin']:>15.3g}"
                   f"{c['discrete_stability_margin']:>15.3g}")
    f = report["float32"]
    out.append(f"Float32 sections: {len(report['sections'])}; largest relative pole shift after rounding "
               f"{f['max_relative_pole_shift']:.3g}; spectral radius after rounding: "
               + ", ".join(f"{r['case']} {r['float32']:.7g}" for r in f["spectral_radius"]))
    out.append("Controller poles (z): " + ", ".join(f"{re:.7g}{im:+.3g}j" for re, im in report["controller_poles"]))
    if "_simulation_rows" in report:
        out.append(f"Nonlinear vehicle, 2 deg initial tilt, {report['simulation']['t_final']:g} s "
                   f"(continuous: no noise, no anti-windup; sampled: the exported code):")
        out.append(deploy.format_upright_table(report["_simulation_rows"]))
    if "_pil_text" in report:
        p = report["pil"]
        out.append(report["_pil_text"])
        out.append(f"  sampled checks above use compute delay {report['compute_delay']:.6g} s = "
                   f"{p['compute_delay_given']:g} s given + {p['compute_delay_measured']:.6g} s measured")
    for path in report["files"]:
        out.append(f"wrote {path}")
    return "\n".join(out)


def _run(args):
    ts = _number(args.ts, "--ts (sampling time in s)")
    prewarp = None if args.prewarp is None else _number(args.prewarp, "--prewarp (rad/s)")
    u_max = None if args.u_max is None else _number(args.u_max, "--u-max (V)")
    delay = _number(args.compute_delay, "--compute-delay (s)")
    params = load_parameters(args.params) if args.params else None
    report, warns = export_controller(args.controller, ts=ts, method=args.method, prewarp=prewarp,
                                      anti_windup=args.anti_windup, u_max=u_max, params=params,
                                      out=args.out, allow_unstable=args.allow_unstable,
                                      simulate=args.simulate, compute_delay=delay, pil=args.pil)
    for w in warns:
        print(f"flywheel-bike export: warning: {w}", file=sys.stderr)
    human = _human(report)
    report.pop("_simulation_rows", None)
    report.pop("_pil_text", None)
    print(dumps_json(report) if args.json else human)
    return 0
