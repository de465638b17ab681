"""Constraint generation for the SOCP of one convex-concave step (:mod:`synth.fixed.convex`).

The step's SOCP has only npar + 1 <= 8 variables (theta, tau) but one second-order
cone per objective plant and grid frequency (hundreds) and one certificate row per
plant and frequency (thousands); at its optimum only a handful of them are active.
``theta, tau, info = solve_active_set(rows, full_solve)`` solves it by constraint
generation (an exchange method for the discretised semi-infinite program):

1. solve the SOCP on a subset of its rows, the trust region always in it: the cones
   with the largest ratio |v|/|Psi_c| at theta_c and the certificate rows with the
   smallest worst-case margin over the trust-region box (the peaks over frequency of
   each plant first);
2. evaluate every row of the full problem at that solution; if none is violated by
   more than its acceptance tolerance (below), stop: the subset's feasible set
   contains the full one, so a solution of the reduced problem that satisfies every
   row of the full problem is the full problem's optimum, to the solver's accuracy;
3. else add violated rows, the peaks of the violation over frequency first, each
   group the most violated first, and resolve.

If the loop does not close within ``MAX_ROUNDS`` rounds, or a subset outgrows the
largest size, ``full_solve(rows)`` solves the step on every row.

Tolerance.  Clarabel stops when the residuals relative to the problem's size are
below ``tol_feas`` (1e-8); a row whose violation is below ``tol_feas`` times the
size of its own terms at the point (:func:`feasibility_tolerance`) is violated by
no more than rounding at the solver's relative accuracy.  This is stricter than
Clarabel's whole-problem criterion (relative to the norms of every row and of theta
together, which for a high-gain controller would accept violations of 1e-2) and the
full solve's own solutions meet it on nearly every step.

Both the reduced and the full problem are :class:`StepSOCP`: DPP-parametrised cvxpy
problems in the trust-region coordinates d = (theta - center)/radius.  The reduced
ones have fixed sizes (cones and certificate rows in powers of two, ``SIZES``), are
built once per thread and reused for every step and grid; a subset smaller than its
size is padded by repeating its first cone (which changes no optimum) and with
certificate rows 0 d + 1 >= 0 (never active).  The one Clarabel call is
:func:`synth.conic.solve_conic`.

References
----------
J. E. Kelley, "The cutting-plane method for solving convex programs", J. SIAM 8
(1960) 703-712.
R. Hettich, K. O. Kortanek, "Semi-infinite programming: theory, methods, and
applications", SIAM Review 35 (1993) 380-429 (exchange methods).
P. J. Goulart, Y. Chen, "Clarabel: an interior-point solver for conic programs with
quadratic objectives", arXiv:2405.12762, 2024 (termination criteria).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from synth.conic import solve_conic

__all__ = ["solve_active_set", "StepSOCP", "row_violations", "feasibility_tolerance", "ActiveSetInfo",
           "SIZES"]

#: Sizes of the reduced problems (cones, and separately certificate rows).
SIZES = (8, 16, 32, 64, 128)
#: Rounds of constraint generation before the full problem is solved instead.
MAX_ROUNDS = 8

_local = threading.local()


def _tol_feas():
    import clarabel

    return float(clarabel.DefaultSettings().tol_feas)


@dataclass(frozen=True)
class ActiveSetInfo:
    """How a step was solved: ``rounds`` reduced solves, final subset sizes ``cones`` and
    ``certificates``, ``fallback`` True when the full problem was solved instead, and
    ``violation``: the largest row violation of the full problem at the returned point
    in units of that row's acceptance tolerance (<= 1 unless ``fallback``), and
    ``status``: cvxpy's status of the last reduced solve (None after a fallback)."""

    rounds: int
    cones: int
    certificates: int
    fallback: bool
    violation: float
    status: str = None


def row_violations(rows, theta, tau):
    """soc, cert, box = row_violations(rows, theta, tau): violation of every row (> 0: violated).

    soc_r = ||V_r theta + v_r|| - (tau + L_r theta + l_r),
    cert_q = delta - (S_q theta + s_q),  box_j = |theta_j - center_j| - radius_j.
    """
    X = rows.V @ theta + rows.v
    soc = np.linalg.norm(X, axis=1) - (tau + rows.L @ theta + rows.l)
    cert = rows.delta - (rows.S @ theta + rows.s)
    box = np.abs(theta - rows.center) - rows.radius
    return soc, cert, box


def feasibility_tolerance(rows, theta, tau, tol_feas=None):
    """eps_soc, eps_cert = feasibility_tolerance(rows, theta, tau): per-row acceptance tolerances.

    ``tol_feas`` times the size of the row's terms at the point: for a cone
    1 + ||V_r theta|| + ||v_r|| + |tau| + |L_r theta| + |l_r|, for a certificate row
    1 + |S_q theta| + |s_q| (module docstring).
    """
    tol_feas = _tol_feas() if tol_feas is None else tol_feas
    eps_soc = tol_feas * (1.0 + np.linalg.norm(rows.V @ theta, axis=1) + np.linalg.norm(rows.v, axis=1)
                          + abs(tau) + np.abs(rows.L @ theta) + np.abs(rows.l))
    eps_cert = tol_feas * (1.0 + np.abs(rows.S @ theta) + np.abs(rows.s))
    return eps_soc, eps_cert


class StepSOCP:
    """The step's SOCP on ``r`` cones and ``q`` certificate rows (DPP, compiled on first solve).

    ``theta, tau = StepSOCP(npar, r, q).solve(rows, cones, certs)`` solves it on the
    cones ``cones`` and certificate rows ``certs`` of ``rows`` (at most r and q of them;
    the rest padded, module docstring) and the trust region.  Written in the
    trust-region coordinates d = (theta - center)/radius, |d| <= 1: the same problem,
    with every variable of order one whatever the scale of theta (the coefficients of
    a high-gain controller reach 1e6 in the scaled variable of :mod:`synth.fixed.core`,
    and Clarabel's residuals are relative to ||x||).
    """

    def __init__(self, npar, r, q):
        import cvxpy as cp

        self.r, self.q = r, q
        self.d, self.tau = cp.Variable(npar), cp.Variable()
        self.pV, self.pv = cp.Parameter((6 * r, npar)), cp.Parameter(6 * r)
        self.pL, self.pl = cp.Parameter((r, npar)), cp.Parameter(r)
        self.pS, self.ps = cp.Parameter((q, npar)), cp.Parameter(q)
        X = cp.reshape(self.pV @ self.d + self.pv, (r, 6), order="C")
        cons = [cp.SOC(self.tau + self.pL @ self.d + self.pl, X, axis=1),
                self.pS @ self.d + self.ps >= 0,
                cp.abs(self.d) <= 1.0]
        self.problem = cp.Problem(cp.Minimize(self.tau), cons)

    def solve(self, rows, cones, certs):
        import cvxpy as cp

        if not 1 <= len(cones) <= self.r or len(certs) > self.q:
            raise ValueError(f"StepSOCP: expected 1 to {self.r} cones and at most {self.q} certificate rows "
                             f"but found {len(cones)} and {len(certs)}")
        ic = np.concatenate([cones, np.full(self.r - len(cones), cones[0])]).astype(int)
        c, rad = rows.center, rows.radius
        npar = c.size
        S = np.zeros((self.q, npar))
        s = np.ones(self.q)
        S[: len(certs)] = rows.S[certs] * rad
        s[: len(certs)] = rows.S[certs] @ c + rows.s[certs] - rows.delta
        V = rows.V[ic]
        self.pV.value = (V * rad).reshape(6 * self.r, npar)
        self.pv.value = (V @ c + rows.v[ic]).reshape(-1)
        self.pL.value, self.pl.value = rows.L[ic] * rad, rows.L[ic] @ c + rows.l[ic]
        self.pS.value, self.ps.value = S, s
        try:
            solve_conic(self.problem)
        except cp.error.SolverError:
            return None, np.inf
        if self.d.value is None or self.problem.status not in ("optimal", "optimal_inaccurate"):
            return None, np.inf
        return c + rad * np.array(self.d.value), float(self.tau.value)


def _relative(rows, theta, tau):
    """Largest row violation of the full problem relative to its acceptance tolerance."""
    soc, cert, _ = row_violations(rows, theta, tau)
    eps_soc, eps_cert = feasibility_tolerance(rows, theta, tau)
    return float(max(np.max(soc / eps_soc), np.max(cert / eps_cert)))


def _reduced(npar, r, q):
    cache = getattr(_local, "problems", None)
    if cache is None:
        cache = _local.problems = {}
    key = (npar, r, q)
    if key not in cache:
        cache[key] = StepSOCP(npar, r, q)
    return cache[key]


def _size(k):
    return next((s for s in SIZES if s >= k), None)


def _local_maxima(value, n_freq):
    """Mask of the rows whose value is a local maximum over frequency within their plant."""
    v = value.reshape(-1, n_freq)
    left = np.concatenate([np.full((v.shape[0], 1), -np.inf), v[:, :-1]], axis=1)
    right = np.concatenate([v[:, 1:], np.full((v.shape[0], 1), -np.inf)], axis=1)
    return ((v >= left) & (v >= right)).reshape(-1)


def _most_violated(viol, n_freq, taken, count):
    """Up to ``count`` rows with viol > 1 not yet taken: the local maxima over frequency
    first (one per peak of the violation), each group the most violated first."""
    cand = np.flatnonzero(viol > 1.0)
    cand = cand[~np.isin(cand, taken)]
    peak = _local_maxima(viol, n_freq)[cand]
    key = np.lexsort((-viol[cand], ~peak))
    return cand[key][:count].tolist()


def solve_active_set(rows, full_solve, first=16, add=16, max_rounds=MAX_ROUNDS):
    """theta, tau, info = solve_active_set(rows, full_solve): one step's SOCP by constraint generation.

    Parameters
    ----------
    rows : synth.fixed.convex.StepRows
        The full problem.
    full_solve : callable(rows) -> (theta, tau)
        The step on every row (used when the loop does not close).
    first, add : int
        Cones (and certificate rows) in the first subset, and rows of each kind added per round.
    max_rounds : int

    Returns
    -------
    theta, tau : ndarray or None, float
        As ``full_solve`` (None, inf when the solver fails).
    info : ActiveSetInfo
    """
    c = rows.center
    npar = c.size
    K = rows.n_freq
    ratio = np.linalg.norm(rows.V @ c + rows.v, axis=1) - (rows.L @ c + rows.l)
    cones = np.lexsort((-ratio, ~_local_maxima(ratio, K)))[:first].tolist()
    worst = rows.S @ c + rows.s - rows.delta - np.abs(rows.S) @ rows.radius
    order = np.lexsort((worst, ~_local_maxima(-worst, K)))[:first]
    certs = order[worst[order] < 0].tolist()
    for k in range(1, max_rounds + 1):
        r, q = _size(len(cones)), _size(max(len(certs), 1))
        if r is None or q is None:
            break
        p = _reduced(npar, r, q)
        theta, tau = p.solve(rows, cones, certs)
        if theta is None:
            break
        soc, cert, _ = row_violations(rows, theta, tau)
        eps_soc, eps_cert = feasibility_tolerance(rows, theta, tau)
        new_cones = _most_violated(soc / eps_soc, K, cones, add)
        new_certs = _most_violated(cert / eps_cert, K, certs, add)
        if not new_cones and not new_certs:
            return theta, tau, ActiveSetInfo(k, len(cones), len(certs), False,
                                             _relative(rows, theta, tau), p.problem.status)
        cones += new_cones
        certs += new_certs
    theta, tau = full_solve(rows)
    viol = np.inf if theta is None else _relative(rows, theta, tau)
    return theta, tau, ActiveSetInfo(k, len(cones), len(certs), True, viol)
