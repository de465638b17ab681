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

Keeping the digits of the small sigma_i.  The Riccati equation of Q is ill conditioned when the
stable part is regularised (R = beta^2 small makes C^T R^-1 C large): the Schur solution of
``scipy.linalg.solve_continuous_are`` has a backward residual of 1e-15 yet moves sigma_6 = 7.6e-4
of the own vehicle's RH-inf controller by 5e-4 relative for a 1e-12 change of the controller, and
a factor of Q from its eigendecomposition loses what is left (1.5e-3 between two BLAS kernels).
Therefore (as SLICOT's AB09HY does) Q is refined by Newton (Kleinman) steps, each a Lyapunov
solve, and its factor is not taken from Q: Q is the observability Gramian of (A, C_Q),
``C_Q = R^{-1/2} (C - B_W^T Q)``, so Hammarling's method (SLICOT SB03OD, :func:`obsv_factor`)
computes ``Lo`` with ``Q = Lo Lo^T`` directly, semidefinite by construction.  The same sigma_6
then agrees to 6e-6 between kernels and inputs, and sigma_7 = 5.5e-12 to 2e-5.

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
D. L. Kleinman, "On an iterative technique for Riccati equation computations", IEEE TAC 13
(1968) 114-115.  S. J. Hammarling, "Numerical solution of the stable, non-negative definite
Lyapunov equation", IMA J. Numer. Anal. 2 (1982) 303-323.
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
from .balanced import ctrb_factor, obsv_factor, sqrt_balanced_truncation
from .balancmr import stable_part_reduction
from .result import ReductionResult

__all__ = ["bstmr", "stochastic_gramians", "phase_output", "riccati_residual", "relative_error_bound"]

#: At most this many Newton steps refine the Riccati solution (each stops the refinement when it
#: does not lower the residual; quadratic convergence from the Schur solution needs one or two).
NEWTON_STEPS = 3


def relative_error_bound(sigma_truncated):
    """``bound = relative_error_bound(sigma)``: prod (1 + s)/(1 - s) - 1."""
    s = np.asarray(sigma_truncated, dtype=float)
    if np.any(s >= 1.0):
        return float("inf")
    return float(np.prod((1.0 + s) / (1.0 - s)) - 1.0)


def stochastic_gramians(gs, beta=0.0):
    """``Lc, P, Q = stochastic_gramians(gs, beta=0.0)`` of a stable SISO ``gs`` (see module doc;
    Q refined by Newton steps)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (gs.A, gs.B, gs.C, gs.D))
    R = _phase_R(D, beta)
    if np.linalg.cond(R) > 1e12 or R[0, 0] <= 0:
        raise AssumptionError("bstmr: D D^T + beta^2 must be nonsingular (expected |D| > 0 or beta > 0)")
    Lc = ctrb_factor(A, B)
    P = Lc @ Lc.T
    Ri = np.linalg.inv(R)
    BW = _phase_BW(P, B, C, D)
    AW = A - BW @ Ri @ C
    try:
        X = scipy.linalg.solve_continuous_are(AW, BW, -C.T @ Ri @ C, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AssumptionError(
            f"bstmr: the phase-matrix Riccati equation has no stabilising solution ({exc}); "
            f"G_s(jw) G_s(-jw) + beta^2 must be > 0 on the imaginary axis") from None
    X = _newton_refine(AW, BW @ Ri @ BW.T, C.T @ Ri @ C, 0.5 * (X + X.T))
    Q = -0.5 * (X + X.T)
    return Lc, P, Q


def riccati_residual(A, S, W, X):
    """Backward residual of ``A^T X + X A - X S X - W = 0``: ``||F||_F`` relative to the sum of the
    terms' norms (what rounding each term to eps makes of F)."""
    F = A.T @ X + X @ A - X @ S @ X - W
    scale = np.linalg.norm(W) + 2 * np.linalg.norm(A) * np.linalg.norm(X) + np.linalg.norm(X @ S @ X)
    return F, float(np.linalg.norm(F) / max(scale, np.finfo(float).tiny))


def _newton_refine(A, S, W, X):
    """Newton (Kleinman) steps on ``A^T X + X A - X S X - W = 0`` from X: each solves the Lyapunov
    equation of the closed loop ``A - S X`` for the correction; a step that does not lower the
    residual (or whose closed loop is not stable: the stabilising solution's is) is not taken."""
    F, r = riccati_residual(A, S, W, X)
    for _ in range(NEWTON_STEPS):
        Ak = A - S @ X
        if not np.max(np.linalg.eigvals(Ak).real) < 0:
            break
        try:
            D = scipy.linalg.solve_continuous_lyapunov(Ak.T, -F)
        except (np.linalg.LinAlgError, ValueError):
            break
        Xn = X + 0.5 * (D + D.T)
        Fn, rn = riccati_residual(A, S, W, Xn)
        if not rn < r:
            break
        X, F, r = Xn, Fn, rn
    return X


def phase_output(gs, beta, P, Q):
    """``C_Q = phase_output(gs, beta, P, Q)``: Q is the observability Gramian of (A, C_Q).

    The Riccati equation of Q is ``A^T Q + Q A + C_Q^T C_Q = 0`` with
    ``C_Q = R^{-1/2} (C - B_W^T Q)``, ``R = D D^T + beta^2``, ``B_W = P C^T + B D^T``.
    """
    B, C, D = (np.asarray(m, dtype=float) for m in (gs.B, gs.C, gs.D))
    return np.linalg.solve(np.linalg.cholesky(_phase_R(D, beta)), C - _phase_BW(P, B, C, D).T @ Q)


def _phase_R(D, beta):
    """R = D D^T + beta^2 I of the phase matrix."""
    return D @ D.T + beta ** 2 * np.eye(D.shape[0])


def _phase_BW(P, B, C, D):
    """B_W = P C^T + B D^T of the phase matrix."""
    return P @ C.T + B @ D.T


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
        Lo = obsv_factor(np.asarray(gs.A, dtype=float), phase_output(gs, b, P, Q))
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
