"""Balanced stochastic truncation of the stable part: ``sys_r, res = bstmr(sys, order)``.

Indirect scheme as :mod:`reduce.balancmr` (unstable part kept exactly), with
the stable part ``G_s = (A, B, C, D)`` reduced by balanced stochastic
truncation (Desai & Pal 1984; Green 1988; Safonov & Chiang 1988):

- ``P``: controllability Gramian, ``A P + P A^T + B B^T = 0``;
- ``B_W = P C^T + B D^T``, ``R = D D^T`` (scalar here);
- ``Q``: stabilising solution of
  ``Q A + A^T Q + (C - B_W^T Q)^T R^{-1} (C - B_W^T Q) = 0``
  (the observability Gramian of the phase matrix), solved as the CARE
  ``A_W^T X + X A_W - X B_W R^{-1} B_W^T X - C^T R^{-1} C = 0``,
  ``A_W = A - B_W R^{-1} C``, ``Q = -X`` (``scipy.linalg.solve_continuous_are``);
- the stochastic singular values ``sigma_i = sqrt(lambda_i(P Q))`` lie in
  [0, 1); square-root balanced truncation keeps the ``order - n_u`` largest.

Relative error bound (Green 1988), on the stable part:

    ||G_s^{-1} (G_s - G_s,r)||_inf <= prod_{i > k} (1 + sigma_i)/(1 - sigma_i) - 1.

Regularisation: the method needs ``R = D D^T > 0``.  When the stable part is
strictly proper (or ``|D| <= 1e-12 ||G_s||_inf``) it reduces
``[G_s, beta]`` instead, i.e. ``R = D^2 + beta^2`` with
``beta = 1e-3 ||G_s||_inf`` unless given; the bound then holds for the
regularised, non-square system, and ``res.regularisation`` says so.  The
paper's R15 has D = -45291 and needs no regularisation.

References
----------
U. B. Desai, D. Pal, "A transformation approach to stochastic model
reduction", IEEE TAC 29 (1984) 1097-1100.  M. Green, "A relative error bound
for balanced stochastic truncation", IEEE TAC 33 (1988) 961-965.
M. G. Safonov, R. Y. Chiang, "Model reduction for robust control: a Schur
relative error method", Int. J. Adapt. Control Signal Process. 2 (1988).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from derive.errors import AssumptionError, ReductionError
from derive.lti import hinf_norm
from ._common import unstable_poles
from .balanced import ctrb_factor, psd_factor, sqrt_balanced_truncation
from .balancmr import stable_part_reduction
from .result import ReductionResult

__all__ = ["bstmr", "stochastic_gramians", "relative_error_bound"]


def relative_error_bound(sigma_truncated):
    """``bound = relative_error_bound(sigma)``: prod (1 + s)/(1 - s) - 1."""
    s = np.asarray(sigma_truncated, dtype=float)
    if np.any(s >= 1.0):
        return float("inf")
    return float(np.prod((1.0 + s) / (1.0 - s)) - 1.0)


def stochastic_gramians(gs, beta=0.0):
    """``P, Q = stochastic_gramians(gs, beta=0.0)`` of a stable SISO ``gs`` (see module doc)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (gs.A, gs.B, gs.C, gs.D))
    R = D @ D.T + beta ** 2 * np.eye(D.shape[0])
    if np.linalg.cond(R) > 1e12 or R[0, 0] <= 0:
        raise AssumptionError("bstmr: D D^T + beta^2 must be nonsingular (expected |D| > 0 or beta > 0)")
    Lc = ctrb_factor(A, B)
    P = Lc @ Lc.T
    Ri = np.linalg.inv(R)
    BW = P @ C.T + B @ D.T
    AW = A - BW @ Ri @ C
    try:
        X = scipy.linalg.solve_continuous_are(AW, BW, -C.T @ Ri @ C, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AssumptionError(
            f"bstmr: the phase-matrix Riccati equation has no stabilising solution ({exc}); "
            f"G_s(jw) G_s(-jw) + beta^2 must be > 0 on the imaginary axis") from None
    Q = -0.5 * (X + X.T)
    return Lc, P, Q


def _peak(g):
    return max(hinf_norm(g)[0], abs(float(g.D[0, 0])), np.finfo(float).tiny)


def bstmr(sys, order, eps=None, beta=None):
    """``sys_r, res = bstmr(sys, order, eps=None, beta=None)``: see the module docstring.

    Parameters
    ----------
    sys : control.StateSpace
        SISO, continuous time; may be unstable (unstable part kept).
    order : int
        ``n_unstable <= order < sys.nstates``.
    eps : float, optional
        Stability boundary of :func:`reduce.stabsep.stabsep`.
    beta : float, optional
        Regularisation (>= 0); default 0 if the stable part has D != 0, else
        1e-3 ||G_s||_inf.
    """
    if beta is not None and (not np.isfinite(beta) or beta < 0):
        raise ReductionError(f"bstmr: beta: expected a finite number >= 0 but found {beta!r}")
    used = {}

    def reduce_stable(gs, k):
        d = abs(float(gs.D[0, 0]))
        b = beta
        if b is None:
            b = 0.0
            if gs.nstates and d <= 1e-12 * _peak(gs):
                b = 1e-3 * _peak(gs)
        used["beta"] = float(b)
        if gs.nstates == 0:
            return gs, np.zeros(0), 0.0, {}
        Lc, P, Q = stochastic_gramians(gs, b)
        Lo = psd_factor(Q, "bstmr: phase-matrix observability Gramian Q")
        gs_r, sigma = sqrt_balanced_truncation(gs, k, Lc, Lo, who="bstmr")
        return gs_r, sigma, relative_error_bound(sigma[k:]), {}

    sys, sys_r, split, sigma, bound, _ = stable_part_reduction(sys, order, "bstmr", eps,
                                                               reduce_stable)
    b = used["beta"]
    kind = ("||G_s^-1 (G_s - G_s,r)||_inf (relative error of the stable part; "
            "prod (1+sigma_i)/(1-sigma_i) - 1 over the truncated stochastic singular values)")
    if b > 0:
        kind = ("relative error of the regularised stable part [G_s, beta] (beta = "
                f"{b:.3g}); prod (1+sigma_i)/(1-sigma_i) - 1 over the truncated values")
    res = ReductionResult(
        method="bstmr", order=sys_r.nstates, input_order=sys.nstates,
        singular_values=tuple(float(s) for s in sigma), error_bound=bound, bound_kind=kind,
        unstable_poles_kept=unstable_poles(sys_r, split.eps),
        unstable_poles_input=unstable_poles(sys, split.eps), eps=split.eps, regularisation=b,
        notes=f"{split.n_unstable} unstable poles kept exactly; stable part "
              f"{split.stable.nstates} -> {order - split.n_unstable}")
    return sys_r, res
