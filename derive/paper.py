"""The paper's printed plant transfer functions, eqs. (36)–(40), and the check against them.

For every case the transfer function derived from the parameters that the
text states is compared coefficient by coefficient with the printed one
(the paper prints 4 significant digits, so a coefficient "reproduces" when
its relative error is at most 0.5 %).  Where a case does not reproduce,
:func:`fit_printed_case` looks for parameter values that do:

* the transfer function depends on m_b, h_b and I_b only through
  D = E − I_f = m_b h_b² + m_f h_f² + I_b and F = m_b h_b + m_f h_f, so only
  these two combinations are identifiable from a printed transfer function;
  the fit reports them, and the point-mass reading (I_b = m_b h_b², as in
  Table 1) with the implied load mass and CoG height;
* a second fit keeps the stated load mass and fits the CoG height only;
* a third keeps the stated mass and height and fits I_b only.

References
----------
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, eqs. (36)–(40),
section 3.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct

from .errors import InputError
from .loadbox import box_parameters
from .params import ParameterSet
from .reference import COEFFICIENT_TOLERANCE, PlantComparison, PlantFit, Reference, compare_with_reference, fit_reference

__all__ = ["PRINTED_PLANTS", "PrintedPlant", "printed_plant", "PlantFit", "PlantComparison", "compare_with_paper",
           "fit_printed_case", "COEFFICIENT_TOLERANCE"]

# COEFFICIENT_TOLERANCE (derive.reference): a printed coefficient reproduces when its relative
# error is at most 0.5 % (half a unit in the 4th significant digit is <= 0.05 %).


@dataclass(frozen=True)
class PrintedPlant:
    """A transfer function as printed: b1 s / (s³ + a2 s² + a1 s + a0)."""

    case: str
    source: str
    num: tuple
    den: tuple
    load_mass: float   # kg, as stated in the text (0 for the nominal vehicle)
    h_b: float         # m, as stated in the text

    @property
    def ss(self):
        """The printed transfer function as a (3rd-order) ``control.StateSpace``."""
        return ct.ss(ct.tf(list(self.num), list(self.den)))


def printed_plant(case):
    """The :class:`PrintedPlant` of ``case`` (``nominal``, ``case1`` … ``case4``)."""
    for p in PRINTED_PLANTS:
        if p.case == case:
            return p
    raise InputError(f"expected one of {[p.case for p in PRINTED_PLANTS]} but found {case!r}")


PRINTED_PLANTS = (
    PrintedPlant("nominal", "eq. (36), Table 1", (-0.223, 0.0), (1.0, 0.1284, -47.2, -5.589), 0.0, 0.105),
    PrintedPlant("case1", "eq. (37), Case 1", (-0.1527, 0.0), (1.0, 0.1253, -40.72, -4.821), 1.8, 0.13),
    PrintedPlant("case2", "eq. (38), Case 2", (-0.3735, 0.0), (1.0, 0.1352, -61.37, -7.352), 2.9, 0.16),
    PrintedPlant("case3", "eq. (39), Case 3", (-0.3573, 0.0), (1.0, 0.1345, -63.44, -7.511), 5.0, 0.05),
    PrintedPlant("case4", "eq. (40), Case 4", (-0.1774, 0.0), (1.0, 0.1264, -64.72, -7.663), 10.0, 0.12),
)


def _reference(printed):
    return Reference(tuple(printed.num), tuple(printed.den), printed.source)


def fit_printed_case(printed, nominal):
    """Fit the parameters that reproduce a printed plant (:func:`derive.reference.fit_reference`).

    ``fit = fit_printed_case(printed, nominal)``: the stated load is added to
    the nominal m_b at the stated CoG height, I_b = m_b h_b^2 (Table 1's rule).

    Returns
    -------
    PlantFit
    """
    stated = box_parameters(nominal, printed.load_mass, printed.h_b, inertia="point_mass")
    return fit_reference(_reference(printed), stated, nominal)


def compare_with_paper(parameter_set: ParameterSet, fit=True):
    """Compare each case of a parameter set with the printed eqs. (36)-(40).

    ``comparisons = compare_with_paper(load_parameters())``

    Cases are matched by name (``nominal``, ``case1`` ... ``case4``); cases
    the paper does not print are skipped.  A parameter file carries these
    plants itself as ``reference`` (``derive/data/paper.toml``); this function
    checks a parameter set against the paper whatever its file says.

    Returns
    -------
    tuple of PlantComparison
    """
    names = set(parameter_set.names)
    return tuple(compare_with_reference(p.case, parameter_set.case(p.case).parameters, _reference(p),
                                        parameter_set.nominal, fit=fit)
                 for p in PRINTED_PLANTS if p.case in names)
