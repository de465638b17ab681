"""Many load cases: design on a representative few, certify on every one.

A parameter file may list hundreds of load cases (a sweep of loads and CoG
heights).  The fixed-structure search's cost grows with the number of design
plants (one SOCP constraint block and one frequency response per plant and
grid point), while its certificate (every pole of the full interconnection,
the exact H-inf norm per case) is cheap.  So:

1. :func:`representative_cases`: all cases when there are at most
   :data:`DESIGN_CASES`; otherwise the nominal case and the cases that spread
   farthest over the parameters that vary between cases (farthest-point
   order: the extreme loads and heights first), :data:`DESIGN_CASES` in all.
   The load box's samples stay in the design as stability constraints.
2. :func:`fixed_search_all_cases`: an active set (cutting planes).  Design on
   the subset, certify on every case; every case that the design does not
   stabilise, or whose exact γ exceeds the worst γ over the subset by more
   than ``tol``, is a binding case missed: the worst few are added and the
   search is repeated from the last controller.  When no case is missed, the
   design's worst case over the subset *is* its worst case over all cases, so
   it is the minimax over all cases that the search reaches (the subset's
   minimax is a lower bound of the full one).  Certificates always cover
   every case, whatever the number of rounds.

References
----------
J. E. Kelley, "The cutting-plane method for solving convex programs",
J. SIAM 8 (1960) 703-712 (constraints added where the current point violates them).
T. F. Gonzalez, "Clustering to minimize the maximum intercluster distance",
Theor. Comput. Sci. 38 (1985) 293-306 (farthest-point order).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from derive.errors import InputError
from derive.params import PARAMETER_NAMES

__all__ = ["DESIGN_CASES", "representative_cases", "fixed_search_all_cases"]

#: Largest number of load cases (nominal included) the fixed-structure search designs on at once.
DESIGN_CASES = 8


def representative_cases(parameter_set, count=DESIGN_CASES):
    """``names = representative_cases(ps, count=8)``: the cases to design on (nominal first).

    All cases when there are at most ``count``; otherwise the nominal case and,
    in farthest-point order, the cases farthest (max-min Euclidean distance) from
    those already chosen, each parameter scaled to the range it spans over the
    cases (file order breaks ties).
    """
    cases = parameter_set.cases
    if len(cases) <= count:
        return tuple(c.name for c in cases)
    X = np.array([[float(getattr(c.parameters, n)) for n in PARAMETER_NAMES] for c in cases])
    span = X.max(axis=0) - X.min(axis=0)
    keep = span > 0
    Z = (X[:, keep] - X[0, keep]) / span[keep]
    chosen = [0]
    dist = np.linalg.norm(Z - Z[0], axis=1)
    while len(chosen) < count:
        k = int(np.argmax(dist))          # first of the ties
        if dist[k] <= 0:
            break
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(Z - Z[k], axis=1))
    return tuple(cases[k].name for k in chosen)


def _missed(result, design, case_names, tol):
    """Cases outside ``design`` that the result does not stabilise or whose γ exceeds the design's worst."""
    gam = dict(result.plant_gammas)
    stable = dict(result.stable_on_plants)
    worst = max(gam[n] for n in design)
    out = [n for n in case_names if n not in design and (not stable[n] or gam[n] > worst * (1 + tol))]
    return sorted(out, key=lambda n: (stable[n], -gam[n], case_names.index(n)))


def fixed_search_all_cases(parameter_set, order=2, weights=None, seed=0, count=DESIGN_CASES, add=4, rounds=4,
                           tol=1e-3, progress=None, **options):
    """``res = fixed_search_all_cases(ps, order=2)``: the fixed-structure search for any number of load cases.

    Parameters
    ----------
    parameter_set : derive.params.ParameterSet
    order, weights, seed, options
        As :func:`synth.fixed.fixed_structure_search`.
    count : int
        Design cases of the first round (:func:`representative_cases`).
    add : int
        Missed cases added per round (the worst first).
    rounds : int
        Most design rounds; the last result is returned (certified on every case) if
        cases are still missed then.
    tol : float
        Relative excess of a case's γ over the design's worst case that counts as missed.
    progress : callable(str), optional

    Returns
    -------
    synth.fixed.FixedStructureResult
        Certified on every case; ``detail("design_cases")`` names the cases designed on
        and ``detail("missed_cases")`` those still missed (empty when the active set closed).
    """
    from synth.fixed import fixed_structure_search

    if not (isinstance(count, int) and count >= 1 and isinstance(add, int) and add >= 1
            and isinstance(rounds, int) and rounds >= 1):
        raise InputError(f"count, add, rounds: expected integers >= 1 but found {count!r}, {add!r}, {rounds!r}")
    names = [c.name for c in parameter_set.cases]
    design = list(representative_cases(parameter_set, count))
    if len(design) == len(names):
        return fixed_structure_search(parameter_set, order=order, weights=weights, seed=seed, **options)
    previous, missed = None, []
    for r in range(rounds):
        try:
            res = fixed_structure_search(parameter_set, order=order, weights=weights, seed=seed,
                                         design_cases=design, seed_controller=previous, **options)
        except InputError:
            if previous is None:
                raise
            # the last controller does not stabilise the added cases: start afresh
            res = fixed_structure_search(parameter_set, order=order, weights=weights, seed=seed,
                                         design_cases=design, **options)
        missed = _missed(res, design, names, tol)
        if progress:
            progress(f"fixed order {order}: designed on {len(design)} of {len(names)} load cases, "
                     f"{len(missed)} missed")
        if not missed or r == rounds - 1:
            break
        design += missed[:add]
        previous = res.controller
    return dataclasses.replace(res, details=res.details + (("design_cases", tuple(design)),
                                                           ("missed_cases", tuple(missed))))
