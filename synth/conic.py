"""The one call of the conic solver (cvxpy + Clarabel) for the convex programs of synth.

``status = solve_conic(problem)`` solves a ``cvxpy.Problem`` with Clarabel and
returns cvxpy's status.  cvxpy announces a solution of status
``optimal_inaccurate`` with a ``UserWarning`` ("Solution may be
inaccurate"); nothing in that note is for the user to act on, because no
solution of a conic program is trusted as it comes: the fixed-structure
search accepts a step only after re-evaluating it exactly, and the LMI
controller is certified afterwards (closed-loop poles, exact H-inf norm).
So the note is not shown; the status is returned, and the callers record it.
Solver failures (``cvxpy.error.SolverError``) propagate.

References
----------
S. Diamond, S. Boyd, "CVXPY: a Python-embedded modeling language for convex
optimization", JMLR 17 (2016) 1-5.
P. J. Goulart, Y. Chen, "Clarabel: an interior-point solver for conic
programs with quadratic objectives", arXiv:2405.12762, 2024.
"""

from __future__ import annotations

import warnings

__all__ = ["solve_conic", "INACCURATE_NOTE"]

#: The beginning of cvxpy's warning for a solution of status ``optimal_inaccurate``.
INACCURATE_NOTE = "Solution may be inaccurate"


def solve_conic(problem):
    """``status = solve_conic(problem)``: ``problem.solve(solver=CLARABEL)``, cvxpy's inaccurate-solution
    note handled (module docstring); returns ``problem.status``."""
    import cvxpy as cp

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=INACCURATE_NOTE, category=UserWarning)
        problem.solve(solver=cp.CLARABEL)
    return problem.status
