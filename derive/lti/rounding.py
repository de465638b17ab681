"""Decisions on computed numbers: one policy, with the tolerance taken from an error bound.

A computed number carries the rounding error of the computation that produced it, and the
last bits of that error differ between machines (BLAS kernels, instruction sets, thread
counts).  A decision read off the bare sign of such a number (positive or not, inside the unit
circle or not, within a budget or not) can then differ between machines.  Every decision of the
framework on a computed number therefore compares it with a bound on that error, derived from
the computation, and has three outcomes: the property *holds* (beyond the bound), *fails*
(beyond the bound on the other side), or is *undecided at rounding level* (within it), and
each caller documents what it does with the third.

The bounds used (each function says which applies):

* eigenvalues of a product of two symmetric matrices P Q (the Lyapunov "Gramians" of an
  unstable system): ``n eps ||P||_2 ||Q||_2``, the size of the rounding error of forming and
  factoring the product (Golub & Van Loan 2013, sections 2.7 and 7.3): not ``max |lambda|``,
  which can be many orders smaller than ``||P|| ||Q||``;
* poles against the stability boundary: :func:`derive.lti.stability.stability_tolerance`
  (the backward error of the eigenvalue computation of the balanced matrix);
* a value computed by a solver against a bound: the solver's own relative tolerance;
* two computed values compared for a tie: the relative tolerance the caller states.

References
----------
G. H. Golub, C. F. Van Loan, Matrix Computations, 4th ed., 2013, sections 2.7 (rounding in
matrix products), 7.3 (backward error of computed eigenvalues).
N. J. Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., SIAM 2002, section 3.5.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EPS", "DESIGN_RTOL", "HOLDS", "FAILS", "UNDECIDED", "product_eig_bound", "sign_beyond",
           "decide_at_most", "rounding_text", "ties", "first_tied_max"]

#: Unit roundoff of IEEE double precision (numpy's ``finfo(float).eps``).
EPS = float(np.finfo(float).eps)

#: Relative accuracy of a designed controller's figures (an optimiser's output: its solver
#: tolerance amplified by a flat optimum): two such figures within it tie, and a tie is broken by
#: a rule that does not read their last bits (the first in a stated order).
DESIGN_RTOL = 1e-3

HOLDS = "holds"
FAILS = "fails"
UNDECIDED = "undecided at rounding level"


def product_eig_bound(P, Q):
    """``b = product_eig_bound(P, Q)``: ``n eps ||P||_2 ||Q||_2``, the rounding level of eig(P Q).

    An eigenvalue of the computed P Q with ``|lambda| <= b`` is zero at rounding level: its
    sign and its imaginary part are not determined by the data.

    References
    ----------
    Golub & Van Loan (2013), sections 2.7 and 7.3.
    """
    P, Q = np.asarray(P, float), np.asarray(Q, float)
    n = P.shape[0]
    if n == 0:
        return 0.0
    return n * EPS * float(np.linalg.norm(P, 2)) * float(np.linalg.norm(Q, 2))


def sign_beyond(value, bound):
    """``s = sign_beyond(value, bound)``: +1 or -1 when ``|value| > bound``, else 0 (undecided)."""
    value = float(value)
    if abs(value) <= bound:
        return 0
    return 1 if value > 0 else -1


def decide_at_most(value, limit, rtol):
    """Whether a computed ``value <= limit``, with ``rtol`` the relative accuracy of ``value``.

    Returns :data:`HOLDS` for ``value <= limit (1 - rtol)``, :data:`FAILS` for
    ``value > limit (1 + rtol)`` and :data:`UNDECIDED` between.  A caller that must decide
    (a budget a design is held to) treats UNDECIDED as met when the rtol is the tolerance its
    solver was run with, and says so.
    """
    value, limit = float(value), float(limit)
    if not math.isfinite(value):
        return FAILS
    slack = rtol * abs(limit)
    if value <= limit - slack:
        return HOLDS
    if value > limit + slack:
        return FAILS
    return UNDECIDED


def rounding_text(value, bound, spec=".3g"):
    """``text = rounding_text(value, bound)``: the number, or ``0 (|x| <= b)`` at rounding level.

    A number whose size is within its rounding bound is printed as zero with the bound, never
    with the sign that rounding chose, so that the text is the same on every machine.
    """
    value = float(value)
    if math.isfinite(value) and abs(value) <= bound:
        return f"0 (|x| <= {bound:.0e})"
    return format(value, spec)


def ties(a, b, rtol):
    """Whether two computed values tie: ``|a - b| <= rtol max(|a|, |b|)`` (both finite), or both inf."""
    a, b = float(a), float(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def first_tied_max(values, rtol=DESIGN_RTOL):
    """``i = first_tied_max(values)``: index of the first value, in the given order, that ties with the
    largest (:func:`ties` at ``rtol``): the tie rule for naming where a maximum is attained, e.g. the
    plant whose norm is the worst case when a design has equalised several."""
    values = [float(v) for v in values]
    top = max(values)
    return next(i for i, v in enumerate(values) if v == top or ties(v, top, rtol))
