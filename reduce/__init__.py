"""reduce: order reduction of (unstable) SISO controllers.

``sys_r, res = reduce(sys, order, method=...)`` with methods ``balancmr``,
``bstmr`` (indirect: stable part reduced, unstable part kept), ``ncfmr``,
``zhou`` and ``zilouchian`` (direct).  ``res`` is a frozen
:class:`ReductionResult`.  :func:`reduce.paper_tables.compare_with_paper`
compares our results with Tables 2-4 of Vu & Nguyen (2021).
"""

from .result import ReductionResult
from .stabsep import StableSplit, stabsep
from .balancmr import balancmr
from .bstmr import bstmr
from .ncfmr import generalized_stability_margin, left_coprime_factors, ncfmr
from .zhou import frequency_domain_gramians, zhou
from .zilouchian import zilouchian
from .api import METHODS, reduce, run_reduce

__all__ = ["ReductionResult", "StableSplit", "stabsep", "balancmr", "bstmr", "ncfmr",
           "generalized_stability_margin", "left_coprime_factors", "zhou",
           "frequency_domain_gramians", "zilouchian", "METHODS", "reduce", "run_reduce"]
