"""``flywheel-bike derive``: equations of motion, linear models, comparison with the paper."""

from __future__ import annotations

import sys

import sympy as sp

from derive.formatting import complex_number, polynomial
from derive.io import dumps_json, progress
from derive.linearize import linearization
from derive.mechanics import equations_of_motion
from derive.params import load_parameters
from derive.reference import named_coefficients
from derive.summary import derive_report

from validate.cli.options import add_command, add_json, add_params

__all__ = ["register"]


def register(subparsers):
    p = add_command(subparsers, "derive", _run,
                    help="derive the equations of motion and the linear models of every load case",
                    description="Derive the Lagrange equations, linearise them, and compare each load case with "
                                "the reference transfer function the parameter file gives for it.")
    add_params(p)
    add_json(p)


def _human(report, eom, lin):
    out = []
    paper = "printed_eq13_errata" in report
    out.append("Equations of motion (Lagrange, q = (alpha, delta)), each = 0:")
    labels = ("alpha [eq. (7)]", "delta [eq. (10)]") if paper else ("alpha", "delta")
    for label, eq in zip(labels, eom.lagrange_equations):
        out.append(f"  {label}: {sp.sstr(eq)}")
    out.append("Linearisation at the upright equilibrium, x = [alpha, alpha_dot, delta_dot]"
               + (" [eqs. (12)-(13)]:" if paper else ":"))
    out.append(f"  A = {sp.sstr(lin.A)}")
    out.append(f"  B = {sp.sstr(lin.B)}")
    if paper:
        out.append("  Printed eq. (13) differs from the derivation:")
        for e in report["printed_eq13_errata"]:
            out.append(f"    {e}")
    out.append("")
    for name, c in report["cases"].items():
        poles = ", ".join(complex_number(complex(re, im)) for re, im in c["poles"])
        out.append(f"{name}: {c['description']}")
        out.append(f"  W(s) = ({polynomial(c['num'])}) / ({polynomial(c['den'])})")
        out.append(f"  poles: {poles}")
    if not report["reference_comparison"]:
        out.append("No load case of the parameter file carries a reference transfer function "
                   "(reference = { num, den, source }); nothing to compare.")
        return "\n".join(out)
    out.append("")
    out.append("Against the reference transfer functions of the parameter file (monic denominators; "
               "compared coefficients in brackets):")
    out.append(f"  {'case':8s} {'source':18s} {'reference':>38s} {'derived':>42s} {'max rel err':>11s}  verdict")
    for c in report["reference_comparison"]:
        pr = named_coefficients(c["reference_num"], c["reference_den"], c["coefficients"])
        de = named_coefficients(c["derived_num"], c["derived_den"], c["coefficients"])
        verdict = "reproduces" if c["reproduces"] else "DOES NOT reproduce"
        out.append(f"  {c['case']:8s} {c['source']:18s} {' '.join(f'{v:9.4g}' for v in pr):>38s} "
                   f"{' '.join(f'{v:10.4g}' for v in de):>42s} {c['max_relative_error']:11.2%}  {verdict}"
                   f"  [{' '.join(c['coefficients'])}]")
        if "fit" in c:
            f = c["fit"]
            out.append(f"      identifiable: E-I_f = {f['D']:.4g} (stated {f['stated_D']:.4g}) kg m^2, "
                       f"F = {f['F']:.4g} (stated {f['stated_F']:.4g}) kg m")
            out.append(f"      point-mass fit: load {f['point_mass_load']:.3g} kg at h_b = {f['point_mass_h_b']:.4g} m "
                       f"(residual {f['point_mass_residual']:.2%})")
            out.append(f"      stated load, h_b fitted: h_b = {f['height_only_h_b']:.4g} m "
                       f"(residual {f['height_only_residual']:.2%})")
            out.append(f"      stated load and h_b, I_b fitted: I_b = {f['inertia_only_I_b']:.4g} kg m^2 "
                       f"(residual {f['inertia_only_residual']:.2%})")
    return "\n".join(out)


def _run(args):
    parameter_set = load_parameters(args.params)
    progress("deriving the equations of motion (sympy) ...")
    eom = equations_of_motion()
    lin = linearization()
    report = derive_report(parameter_set)
    if args.json:
        sys.stdout.write(dumps_json(report) + "\n")
    else:
        sys.stdout.write(_human(report, eom, lin) + "\n")
    return 0
