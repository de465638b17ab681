"""Common entry point: ``sys_r, res = reduce(sys, order, method="balancmr", **options)``.

:func:`run_reduce` does the same from a controller spec (file or ``paper:NAME``) with the
input checks of ``flywheel-bike reduce``.
"""

from __future__ import annotations

import numpy as np

from derive.controllers import Controller, load_controller
from derive.errors import ReductionError, collect_errors

from .balancmr import balancmr
from .bstmr import bstmr
from .ncfmr import ncfmr
from .zhou import zhou
from .zilouchian import zilouchian

__all__ = ["METHODS", "reduce", "run_reduce"]

#: name -> function(sys, order, **options) -> (StateSpace, ReductionResult)
METHODS = {
    "balancmr": balancmr,
    "bstmr": bstmr,
    "ncfmr": ncfmr,
    "zhou": zhou,
    "zilouchian": zilouchian,
}


def reduce(sys, order, method="balancmr", **options):
    """``sys_r, res = reduce(sys, order, method="balancmr", **options)``.

    Parameters
    ----------
    sys : control.StateSpace or derive.controllers.Controller
        SISO, continuous time; may be unstable.
    order : int
        Order of the result (exactly; never silently changed).
    method : {"balancmr", "bstmr", "ncfmr", "zhou", "zilouchian"}
    **options
        Passed to the method (``eps``, ``beta``, ``imaginary_axis``, ``alpha``).

    Returns
    -------
    sys_r : control.StateSpace
    res : ReductionResult
    """
    if isinstance(sys, Controller):
        sys = sys.ss
    if method not in METHODS:
        raise ReductionError(
            f"unknown reduction method {method!r}; expected one of {', '.join(METHODS)}")
    try:
        sys_r, res = METHODS[method](sys, order, **options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            raise ReductionError(
                f"{method}: option not accepted by this method ({exc}); options: eps (all but "
                f"ncfmr), beta (bstmr), imaginary_axis and alpha (zhou)") from None
        raise
    if sys_r.nstates != res.order or res.order != order:  # pragma: no cover - internal invariant
        raise RuntimeError(f"{method}: produced order {sys_r.nstates} for order {order}")
    return sys_r, res


def run_reduce(spec, method, order, **options):
    """``K, K_r, res = run_reduce(spec, method, order, **options)`` with all input checks.

    ``options`` (``eps``, ``imaginary_axis``, ``alpha``, ``beta``) that are None are
    dropped; the others go to the method, which rejects those it does not take.
    """
    def check_arguments():
        if method not in METHODS:
            raise ReductionError(
                f"--method: unknown reduction method {method!r}; expected one of {', '.join(METHODS)}")
        try:
            n = int(str(order), 10)
        except ValueError:
            raise ReductionError(f"--order: expected an integer but found {order!r}") from None
        for key, val in options.items():
            if isinstance(val, float) and not np.isfinite(val):
                raise ReductionError(f"--{key.replace('_', '-')}: expected a finite number but found {val}")
        return n

    options = {k: v for k, v in options.items() if v is not None}
    n, K = collect_errors(check_arguments, lambda: load_controller(spec))  # every problem at once
    Kr, res = reduce(K.ss, n, method=method, **options)
    return K, Kr, res
