"""Balanced truncation of normalised left coprime factors: ``sys_r, res = ncfmr(sys, order)``.

Direct method (Meyer 1990; McFarlane & Glover 1990; MATLAB's ``ncfmr``).
With ``R = I + D D^T``, ``S = I + D^T D`` and ``Z >= 0`` the stabilising
solution of the filter Riccati equation

    (A - B S^-1 D^T C) Z + Z (A - B S^-1 D^T C)^T - Z C^T R^-1 C Z + B S^-1 B^T = 0,

``H = -(B D^T + Z C^T) R^-1`` gives the normalised left coprime factors
``G = M~^-1 N~``,

    [N~  M~] = (A + H C,  [B + H D,  H],  R^-1/2 C,  R^-1/2 [D,  I]),

stable, with ``N~ N~* + M~ M~* = I`` on the imaginary axis.  Their Hankel
singular values sigma_i < 1; square-root balanced truncation of
``[N~ M~]`` to ``order`` states gives ``[N~_r M~_r]`` and
``G_r = M~_r^-1 N~_r``, realised directly (no inversion of a transfer
function):  ``(A_r - B2_r R^1/2 C_r, B1_r - B2_r D, R^1/2 C_r, D)``.

Bound:  ``||[N~ - N~_r,  M~ - M~_r]||_inf <= 2 sum_{i > order} sigma_i``.

The number that bound must be compared with is a coprime-factor stability
margin.  For the controller K itself, ``res.stability_margin`` is
``b_max = sqrt(1 - sigma_1^2)`` (the largest normalised-coprime-factor
margin any compensator of K could have, Glover & McFarlane 1989).  For the
closed loop that matters, :func:`generalized_stability_margin` computes
``b(P, K)``: if ``2 sum sigma_i < b(P, K)`` the reduced controller is
guaranteed to stabilise P (a perturbation of K's normalised coprime factors
smaller than b(P, K) keeps the loop stable).  Unstable poles are not
preserved in number (the method is direct); imaginary-axis poles need no
special treatment (the coprime factors are stable anyway).

References
----------
D. G. Meyer, "Fractional balanced reduction: model reduction via fractional
representation", IEEE TAC 35 (1990) 1341-1345.  D. McFarlane, K. Glover,
Robust Controller Design Using Normalized Coprime Factor Plant Descriptions,
LNCIS 138, Springer 1990.  K. Glover, D. McFarlane, "Robust stabilization of
normalized coprime factor plant descriptions with H-infinity-bounded
uncertainty", IEEE TAC 34 (1989) 821-830.  G. Vinnicombe, Uncertainty and
Feedback, Imperial College Press 2001 (b(P, K)).
"""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg

from derive.errors import AssumptionError
from derive.lti import as_siso, closed_loop_matrix, hinf_norm, is_stable
from ._common import check_order, unstable_poles
from .balanced import ctrb_factor, obsv_factor, sqrt_balanced_truncation
from .result import ReductionResult
from .stabsep import default_eps

__all__ = ["ncfmr", "left_coprime_factors", "truncated_coprime_factors",
           "generalized_stability_margin"]


def _sqrtm_spd(R):
    w, V = np.linalg.eigh(R)
    return (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T


def left_coprime_factors(sys):
    """``F, Z = left_coprime_factors(sys)``: F = [N~ M~] (2 inputs), stable; Z the Riccati solution."""
    as_siso(sys, "ncfmr")
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    p, m = D.shape
    R = np.eye(p) + D @ D.T
    S = np.eye(m) + D.T @ D
    Si = np.linalg.inv(S)
    Az = A - B @ Si @ D.T @ C
    try:
        Z = scipy.linalg.solve_continuous_are(Az.T, C.T, B @ Si @ B.T, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AssumptionError(
            f"ncfmr: the filter Riccati equation has no stabilising solution ({exc}); "
            f"expected (A, B) stabilisable and (C, A) detectable") from None
    H = -(B @ D.T + Z @ C.T) @ np.linalg.inv(R)
    _, Rmh = _sqrtm_spd(R)
    F = ct.ss(A + H @ C, np.hstack([B + H @ D, H]), Rmh @ C, Rmh @ np.hstack([D, np.eye(p)]))
    return F, Z


def truncated_coprime_factors(sys, order):
    """``F, F_r, sigma = truncated_coprime_factors(sys, order)``: [N~ M~], its truncation, HSVs."""
    F, _ = left_coprime_factors(sys)
    Lc, Lo = ctrb_factor(F.A, F.B), obsv_factor(F.A, F.C)
    Fr, sigma = sqrt_balanced_truncation(F, order, Lc, Lo, who="ncfmr")
    return F, Fr, sigma


def ncfmr(sys, order):
    """``sys_r, res = ncfmr(sys, order)``: see the module docstring.

    Parameters
    ----------
    sys : control.StateSpace
        SISO, continuous time; may be unstable, with imaginary-axis poles.
    order : int
        ``0 <= order < sys.nstates``.
    """
    sys, order = check_order(sys, order, "ncfmr")
    F, Fr, sigma = truncated_coprime_factors(sys, order)
    D = np.asarray(sys.D, dtype=float)
    R = np.eye(D.shape[0]) + D @ D.T
    Rh, _ = _sqrtm_spd(R)
    m = D.shape[1]
    B1, B2 = Fr.B[:, :m], Fr.B[:, m:]
    Cr = Fr.C
    sys_r = ct.ss(Fr.A - B2 @ Rh @ Cr, B1 - B2 @ D, Rh @ Cr, D)
    eps = default_eps(sys.A)
    margin = float(np.sqrt(max(0.0, 1.0 - sigma[0] ** 2))) if len(sigma) else 1.0
    res = ReductionResult(
        method="ncfmr", order=sys_r.nstates, input_order=sys.nstates,
        singular_values=tuple(float(s) for s in sigma),
        error_bound=2.0 * float(np.sum(sigma[order:])),
        bound_kind="||[N - N_r, M - M_r]||_inf of the normalised left coprime factors; "
                   "2 * sum of the truncated Hankel singular values of [N M]; compare with "
                   "b(P, K) (generalized_stability_margin) to guarantee closed-loop stability",
        unstable_poles_kept=unstable_poles(sys_r, eps),
        unstable_poles_input=unstable_poles(sys, eps), eps=eps,
        stability_margin=margin,
        notes=f"b_max = sqrt(1 - sigma_1^2) = {margin:.4g} for the input's coprime factors")
    return sys_r, res


def generalized_stability_margin(plant, controller):
    """``b = generalized_stability_margin(P, K)``: b(P, K) for u = K (r - y), y = P u.

    ``b = 1 / || [P; I] (I + K P)^-1 [K, I] ||_inf`` if the loop is internally
    stable (:func:`derive.lti.is_stable` of the full interconnection,
    :func:`derive.lti.closed_loop_matrix`), else 0 (R15 with the nominal plant
    has a pole at 0: the plant's zero at 0 meets R15's double pole at 0, so
    b(P, R15) = 0).  H-infinity norm by :func:`derive.lti.hinf_norm`.
    """
    P, K = plant, controller
    as_siso(P, "generalized_stability_margin")
    as_siso(K, "generalized_stability_margin")
    Ap, Bp, Cp, Dp = (np.asarray(x, dtype=float) for x in (P.A, P.B, P.C, P.D))
    Ak, Bk, Ck, Dk = (np.asarray(x, dtype=float) for x in (K.A, K.B, K.C, K.D))
    if abs(float(Dp[0, 0] * Dk[0, 0]) + 1.0) < 1e-12:
        return 0.0
    # inputs: w1 (added to u, the "K" column), w2 (added to y, the "I" column)
    # y = P (u + w1) ; u = K(-(y + w2)) ... built as a generic interconnection
    # closed loop of  e = -(y + w2),  u = K e + w1,  y = P u;  outputs [y; u]
    n1, n2 = Ap.shape[0], Ak.shape[0]
    E = 1.0 / (1.0 + float(Dp[0, 0] * Dk[0, 0]))
    # solve algebraic loop: u = Dk e + Ck xk + w1, e = -(Cp xp + Dp u + w2)
    # u = E (Ck xk - Dk Cp xp - Dk w2 + w1)
    Ux = np.hstack([-E * Dk @ Cp, E * Ck])
    Uw = np.hstack([E * np.eye(1), -E * Dk])
    Yx = np.hstack([Cp, np.zeros((1, n2))]) + Dp @ Ux
    Yw = Dp @ Uw
    Ew = -Yw - np.hstack([np.zeros((1, 1)), np.eye(1)])
    Acl = closed_loop_matrix(Ap, Bp, Cp, Dp, Ak, Bk, Ck, Dk)
    Bcl = np.vstack([Bp @ Uw, Bk @ Ew])
    Ccl = np.vstack([Yx, Ux])
    Dcl = np.vstack([Yw, Uw])
    if not is_stable(Acl):
        return 0.0
    return 1.0 / hinf_norm(ct.ss(Acl, Bcl, Ccl, Dcl))[0]
