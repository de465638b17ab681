"""``flywheel-bike synth``: H-inf synthesis by the Youla, LMI or Riccati route.

    flywheel-bike synth --method {youla,lmi,riccati} [--params FILE] [--case NAME]
                        [--out FILE] [--json]

The plant is the load case ``--case`` (default ``nominal``) of the parameter
set; the weights come from the whole parameter set
(:func:`synth.weights.default_weights`: W_T covers every load case).
``--out`` writes the controller file (:func:`derive.controllers.save_controller`,
atomic); ``--json`` prints only JSON on stdout:

    {"method", "case", "gamma", "gamma_checked", "gamma_opt", "order",
     "closed_loop_stable", "spectral_abscissa", "norms": {"S", "KS", "T"},
     "limits": {...}, "parity_interlacing": {...}, "details": {...},
     "controller": <controller file dict>}

``gamma`` is what the method reports for its own objective (the
mixed-sensitivity gamma for lmi/riccati, the sensitivity level ||W S|| for
youla), ``gamma_checked`` the same quantity recomputed from the closed loop.

Other routes plug in with :func:`register_method` (name, handler(args) -> int,
add_arguments(parser)); :data:`METHOD_PROVIDERS` lists modules whose
``register_synth_method()`` returns such a triple (the fixed-structure search).
"""

from __future__ import annotations

import importlib
import sys

import numpy as np

from derive.controllers import save_controller
from derive.errors import InputError
from derive.io import check_output_path, dumps_json, progress
from derive.linearize import linear_plant
from derive.params import load_parameters

from synth.api import METHODS, synthesize
from synth.report import synth_report
from synth.weights import default_weights

from validate.cli.options import add_command, add_json, add_params

__all__ = ["register", "register_method", "METHOD_PROVIDERS"]

#: extra routes: name -> (handler(args) -> int, add_arguments(parser) or None)
_EXTRA_METHODS = {}

#: (module, function) pairs returning (name, add_arguments, handler); missing modules are skipped.
METHOD_PROVIDERS = [("validate.cli.synth_fixed", "register_synth_method")]


def register_method(name, handler, add_arguments=None):
    """register_method("fixed", handler, add_arguments): add a ``--method`` choice.

    ``handler(args) -> int`` runs the whole command for that method (argument
    parsing is shared: ``--params``, ``--case``, ``--out``, ``--json``);
    ``add_arguments(parser)`` may add method-specific options.
    """
    if name in METHODS:
        raise InputError(f"synthesis method {name!r} is built in and cannot be replaced")
    _EXTRA_METHODS[name] = (handler, add_arguments)


def _load_providers():
    for module_name, func_name in METHOD_PROVIDERS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue
            raise
        fn = getattr(module, func_name, None)
        if fn is None:
            continue
        name, add_arguments, handler = fn()
        if name not in _EXTRA_METHODS and name not in METHODS:
            register_method(name, handler, add_arguments)


def register(subparsers):
    """Add the ``synth`` subcommand."""
    _load_providers()
    p = add_command(subparsers, "synth", _run, help="H-inf controller synthesis (Youla/Nevanlinna-Pick, LMI, Riccati)",
                    description="Design an H-inf controller for one load case and re-check it independently.")
    p.add_argument("--method", required=True, choices=list(METHODS) + sorted(_EXTRA_METHODS),
                   help="synthesis route")
    add_params(p)
    p.add_argument("--case", default="nominal", metavar="NAME", help="load case (default: nominal)")
    p.add_argument("--out", metavar="FILE", help="write the controller file (JSON) here")
    add_json(p)
    seen = set()
    for name, (_, add_arguments) in sorted(_EXTRA_METHODS.items()):
        if add_arguments is not None and add_arguments not in seen:
            seen.add(add_arguments)
            add_arguments(p)


def _human(rep):
    lines = [f"synth --method {rep['method']}  (case {rep['case']})",
             f"  gamma (method)      {rep['gamma']:.6g}",
             f"  gamma (re-checked)  {rep['gamma_checked']:.6g}",
             f"  gamma_opt           {rep['gamma_opt'] if rep['gamma_opt'] is None else format(rep['gamma_opt'], '.6g')}",
             f"  controller order    {rep['order']}",
             f"  closed loop stable  {rep['closed_loop_stable']}  (spectral abscissa "
             f"{rep['spectral_abscissa']:.4g} 1/s, all {len(rep['closed_loop_poles'])} poles)"]
    if rep["norms"]:
        n, lim = rep["norms"], rep["limits"]
        lines += ["  closed-loop norms   value       limit (every stabilising K)",
                  f"    ||S||inf          {n['S']:<11.4g} >= {lim['sensitivity_peak_min']:.4g}",
                  f"    ||T||inf          {n['T']:<11.4g} >= {lim['complementary_peak_min']:.4g}",
                  f"    ||KS||inf [V/rad] {n['KS']:<11.4g} >= {lim['effort_min']:.4g}"]
    K = rep["controller"]
    lines.append("  controller poles    " + ", ".join(
        f"{p:.4g}" for p in sorted(np.linalg.eigvals(np.array(K['A'])).real)) if K["A"] else "  static gain")
    return "\n".join(lines)


def _run(args):
    if args.out:
        check_output_path(args.out, "file")  # before any computation
    if args.method in _EXTRA_METHODS:
        handler, _ = _EXTRA_METHODS[args.method]
        return handler(args)
    ps = load_parameters(args.params)
    case = ps.case(args.case)
    G = linear_plant(case.parameters, case.name).ss
    weights = default_weights(ps)
    progress(f"synth: {args.method} on case {case.name} ...")
    res = synthesize(args.method, G, weights, plant_name=case.name)
    rep = synth_report(res, G, case.name)
    if args.out:
        save_controller(args.out, res.controller, metadata=rep["controller"]["metadata"],
                        name=rep["controller"].get("name"))
    if args.json:
        sys.stdout.write(dumps_json(rep) + "\n")
    else:
        sys.stdout.write(_human(rep) + "\n")
    return 0
