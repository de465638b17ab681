"""The vehicle's models as one plain record: every load case and its reference transfer functions.

``data = derive_report(load_parameters())`` is the data that ``flywheel-bike derive --json``
prints and the ``derive`` section of the run report: per load case the transfer-function
coefficients, the state-space matrices and the poles of the linear plant
(:func:`derive.linearize.linear_plant`), and the comparison of the derived coefficients with
the reference transfer functions the parameter file gives (:func:`derive.reference.compare_references`;
the paper's eqs. (36)-(40) for the shipped file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from derive.linearize import PRINTED_B_ERRATA, linear_plant, tf_coefficients
from derive.reference import COEFFICIENT_TOLERANCE, compare_references

__all__ = ["derive_report"]


def derive_report(parameter_set):
    """The data of ``flywheel-bike derive`` as a plain dict (JSON schema of the CLI).

    ``reference_comparison`` holds one entry per case that carries a
    ``reference`` in the parameter file (:func:`derive.reference.compare_references`);
    ``printed_eq13_errata`` is present when the file describes the paper's vehicle.
    """
    cases = {}
    for case in parameter_set.cases:
        plant = linear_plant(case.parameters, case.name)
        num, den = tf_coefficients(plant.ss)
        poles = np.linalg.eigvals(plant.ss.A)
        poles = poles[np.lexsort((poles.imag, -poles.real))]
        cases[case.name] = {
            "description": case.description,
            "num": num.tolist(), "den": den.tolist(),
            "A": np.asarray(plant.ss.A).tolist(), "B": np.asarray(plant.ss.B).tolist(),
            "C": np.asarray(plant.ss.C).tolist(), "D": np.asarray(plant.ss.D).tolist(),
            "poles": [[float(p.real), float(p.imag)] for p in poles],
        }
    comparison = []
    for c in compare_references(parameter_set):
        entry = {
            "case": c.case, "source": c.source, "reference_num": list(c.reference_num),
            "reference_den": list(c.reference_den), "derived_num": list(c.derived_num),
            "derived_den": list(c.derived_den), "coefficients": list(c.coefficients),
            "relative_errors": list(c.relative_errors),
            "max_relative_error": c.max_relative_error, "tolerance": COEFFICIENT_TOLERANCE,
            "reproduces": c.reproduces,
        }
        if c.fit is not None:
            entry["fit"] = {k: getattr(c.fit, k) for k in c.fit.__dataclass_fields__}
        comparison.append(entry)
    out = {"parameters": Path(parameter_set.source).name, "cases": cases, "reference_comparison": comparison}
    if parameter_set.preset == "vu-nguyen-2021":
        out["printed_eq13_errata"] = list(PRINTED_B_ERRATA)
    return out
