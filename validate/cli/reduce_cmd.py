"""``flywheel-bike reduce``: reduce a controller file or a paper controller.

``flywheel-bike reduce --controller SPEC --method {balancmr,bstmr,ncfmr,zhou,zilouchian}
--order N [--out FILE] [--json]``.  SPEC is a controller file (format: see
:mod:`derive.controllers`) or ``paper:NAME``.  By default a human-readable
table; with ``--json`` only JSON on stdout:
``{"method", "order", "input_order", "source", "singular_values", "error_bound",
"bound_kind", "unstable_poles_kept", "unstable_poles_input", "eps",
"regularisation", "stability_margin", "notes", "controller": {controller file},
"out"}`` (poles as [re, im] pairs; a NaN bound as the string "nan").
``--out FILE`` writes the reduced controller atomically in the shared format.
Bad input raises :mod:`derive.errors` exceptions (exit status 2).
"""

from __future__ import annotations

import numpy as np

from derive.controllers import controller_to_dict, save_controller
from derive.formatting import complex_number, polynomial
from derive.io import check_output_path, dumps_json

from reduce.api import METHODS, run_reduce

from validate.cli.options import add_command, add_controller, add_json

__all__ = ["register"]


def register(subparsers):
    """Add the ``reduce`` subcommand."""
    p = add_command(subparsers, "reduce", _run, help="reduce the order of a (possibly unstable) controller",
                    description="Reduce a SISO controller with balancmr, bstmr, ncfmr, zhou or zilouchian.")
    add_controller(p)
    p.add_argument("--method", required=True, metavar="METHOD",
                   help="one of " + ", ".join(METHODS))
    p.add_argument("--order", required=True, metavar="N", help="order of the result")
    p.add_argument("--eps", metavar="EPS", type=float, default=None,
                   help="stability boundary: poles with Re >= -EPS count as unstable "
                        "(default 1e-6 * max(1, spectral radius))")
    p.add_argument("--imaginary-axis", metavar="MODE", default=None,
                   help="zhou only: 'keep' (default) or 'shift' for imaginary-axis poles")
    p.add_argument("--alpha", metavar="A", type=float, default=None,
                   help="zhou --imaginary-axis shift: the shift (> 0)")
    p.add_argument("--beta", metavar="B", type=float, default=None,
                   help="bstmr only: regularisation of a strictly proper stable part")
    p.add_argument("--out", metavar="FILE", help="write the reduced controller here (JSON)")
    add_json(p)


def _fmt_poles(poles):
    return ", ".join(complex_number(p, ".6g") for p in poles) if poles else "none"


def _run(args):
    if args.out:
        check_output_path(args.out, "file")  # before any computation
    K, Kr, res = run_reduce(args.controller, args.method, args.order, eps=args.eps,
                            imaginary_axis=args.imaginary_axis, alpha=args.alpha, beta=args.beta)
    meta = {"method": res.method, "order": res.order, "reduced_from": K.source,
            "input_order": res.input_order, "error_bound": res.error_bound,
            "bound_kind": res.bound_kind,
            "singular_values": list(res.singular_values)}
    name = f"{K.name}_{res.method}{res.order}"
    data = controller_to_dict(Kr, metadata=meta, name=name)
    if args.out:
        save_controller(args.out, Kr, metadata=meta, name=name)
    if args.json:
        out = res.as_dict()
        out["source"] = K.source
        out["controller"] = data
        out["out"] = args.out
        print(dumps_json(out))
        return 0
    rows = [
        ("controller", f"{K.source} (order {res.input_order})"),
        ("method", res.method),
        ("order", str(res.order)),
        ("error bound", "none" if not np.isfinite(res.error_bound) else f"{res.error_bound:.6g}"),
        ("bound on", res.bound_kind),
        ("unstable poles (input)", _fmt_poles(res.unstable_poles_input)),
        ("unstable poles kept", _fmt_poles(res.unstable_poles_kept)),
        ("stability boundary", f"Re >= -{res.eps:.3g} counts unstable"),
    ]
    if res.regularisation:
        rows.append(("regularisation beta", f"{res.regularisation:.6g}"))
    if np.isfinite(res.stability_margin):
        rows.append(("NCF margin b_max", f"{res.stability_margin:.6g}"))
    rows.append(("notes", res.notes))
    rows.append(("reduced num", polynomial(data["num"], ".6g", leading_plus=True)))
    rows.append(("reduced den", polynomial(data["den"], ".6g", leading_plus=True)))
    if args.out:
        rows.append(("written to", args.out))
    width = max(len(r[0]) for r in rows)
    for key, val in rows:
        print(f"{key:<{width}}  {val}")
    print("singular values:")
    for i, s in enumerate(res.singular_values, 1):
        mark = "kept" if i <= res.order - (res.input_order - len(res.singular_values)) else "truncated"
        print(f"  {i:>3}  {s:.6g}  {mark}")
    return 0
