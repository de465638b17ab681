"""Helpers shared by the reduction methods (order checks, parallel sum, poles)."""

from __future__ import annotations

import numbers

import control as ct
import numpy as np

from derive.errors import ReductionError
from derive.lti import as_siso

__all__ = ["check_order", "parallel", "unstable_poles", "empty_ss"]


def check_order(sys, order, who):
    """Validated SISO ``sys`` and integer ``order`` with 0 <= order < n."""
    as_siso(sys, who)
    if isinstance(order, bool) or not isinstance(order, numbers.Integral):
        if isinstance(order, float) and order.is_integer():
            order = int(order)
        else:
            raise ReductionError(f"{who}: order: expected an integer but found {order!r}")
    order = int(order)
    n = sys.nstates
    if order < 0:
        raise ReductionError(f"{who}: order: expected an integer >= 0 but found {order}")
    if order >= n:
        raise ReductionError(
            f"{who}: order {order} is not below the input's order {n} (expected 0 <= order < {n}); "
            f"nothing to reduce")
    return sys, order


def empty_ss(D):
    D = np.atleast_2d(np.asarray(D, dtype=float))
    return ct.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)


def parallel(g1, g2):
    """State-space sum g1 + g2 (block-diagonal A, no minimal-realisation step)."""
    A1, B1, C1, D1 = (np.asarray(m, dtype=float) for m in (g1.A, g1.B, g1.C, g1.D))
    A2, B2, C2, D2 = (np.asarray(m, dtype=float) for m in (g2.A, g2.B, g2.C, g2.D))
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [np.zeros((n2, n1)), A2]])
    if n1 + n2 == 0:
        return empty_ss(D1 + D2)
    return ct.ss(A, np.vstack([B1, B2]), np.hstack([C1, C2]), D1 + D2)


def unstable_poles(sys, eps):
    """Poles of ``sys`` with Re >= -eps, sorted by real part, as a tuple of complex."""
    if sys.nstates == 0:
        return ()
    p = np.linalg.eigvals(np.asarray(sys.A, dtype=float))
    p = p[p.real >= -eps]
    return tuple(complex(z) for z in p[np.argsort(p.real, kind="stable")])
