"""Gramian factors and square-root balanced truncation (the shared core).

``sys_r, hsv = sqrt_balanced_truncation(sys, k, Lc, Lo)`` truncates ``sys``
to order ``k`` given factors of its two Gramians, ``P = Lc Lc^T`` and
``Q = Lo Lo^T`` (Tombs & Postlethwaite 1987; Laub et al. 1987):
``Lo^T Lc = U S V^T``, ``T_l = S1^(-1/2) U1^T Lo^T``,
``T_r = Lc V1 S1^(-1/2)``, ``(A_r, B_r, C_r) = (T_l A T_r, T_l B, C T_r)``.
The Hankel singular values are ``S``.  Nothing here needs P or Q to be
Lyapunov Gramians: bstmr, ncfmr, zhou and zilouchian pass their own.

References
----------
M. S. Tombs, I. Postlethwaite, "Truncated balanced realization of a stable
non-minimal state-space system", Int. J. Control 46 (1987) 1319-1330.
S. J. Hammarling, "Numerical solution of the stable, non-negative definite
Lyapunov equation", IMA J. Numer. Anal. 2 (1982) 303-323 (SLICOT SB03OD).
"""

from __future__ import annotations

import control as ct
import numpy as np
import slycot

from derive.errors import ReductionError

__all__ = ["ctrb_factor", "obsv_factor", "sqrt_balanced_truncation",
           "hankel_singular_values"]


def _check_stable(A, who):
    """Raise unless every computed eigenvalue of A has Re < 0: the precondition of SLICOT's
    Lyapunov solver (SB03OD), not the closed-loop stability verdict of :func:`derive.lti.is_stable`,
    whose boundary tolerance grows with ||A|| and would refuse the badly scaled but stable
    coprime factors of a high-order RH-inf controller (a pole at -0.18 with ||A|| ~ 1e8)."""
    ev = np.linalg.eigvals(np.asarray(A, float))
    if ev.size and not np.max(ev.real) < 0:
        raise ReductionError(f"{who}: expected a stable A (all Re < 0) but found a pole at "
                             f"{ev[np.argmax(ev.real)]:.6g}")


def _square_factor(M, n):
    """An n x n array whose first rows F satisfy F^T F = M^T M (M is k x n).

    The SLICOT wrapper fixes the right-hand-side array to n x n; for k > n the
    QR factor R of M replaces M (same M^T M).
    """
    k = M.shape[0]
    out = np.zeros((n, n))
    if k <= n:
        out[:k, :] = M
    else:
        out[:, :] = np.linalg.qr(M, mode="r")
    return out


def ctrb_factor(A, B):
    """``Lc = ctrb_factor(A, B)``: P = Lc Lc^T solves A P + P A^T + B B^T = 0 (A stable).

    The dual of :func:`obsv_factor`: the observability factor of (A^T, B^T).
    """
    return _gramian_factor(np.asarray(A, dtype=float).T, np.asarray(B, dtype=float).T, "controllability Gramian")


def obsv_factor(A, C):
    """``Lo = obsv_factor(A, C)``: Q = Lo Lo^T solves A^T Q + Q A + C^T C = 0 (A stable)."""
    return _gramian_factor(A, C, "observability Gramian")


def _gramian_factor(A, C, who):
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    p, n = C.shape
    if n == 0:
        return np.zeros((0, 0))
    _check_stable(A, who)
    # SB03OD with trans='N' solves A^T X + X A = -C^T C, X = U^T U (C stored in an n x n array)
    Cw = _square_factor(C, n)
    U, scale, _ = slycot.sb03od(n, p if p <= n else n, A.copy(), np.zeros((n, n)), Cw, "C", trans="N")
    return np.triu(U[:n, :n]).T / scale


def hankel_singular_values(Lc, Lo):
    """``hsv = hankel_singular_values(Lc, Lo)``: singular values of Lo^T Lc (descending)."""
    if Lc.size == 0:
        return np.zeros(0)
    return np.linalg.svd(Lo.T @ Lc, compute_uv=False)


def sqrt_balanced_truncation(sys, k, Lc, Lo, who="balanced truncation"):
    """``sys_r, hsv = sqrt_balanced_truncation(sys, k, Lc, Lo)`` (see module docstring)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0 or k == 0:
        hsv = hankel_singular_values(Lc, Lo) if n else np.zeros(0)
        return ct.ss(np.zeros((0, 0)), np.zeros((0, B.shape[1])), np.zeros((C.shape[0], 0)), D), hsv
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    if s[k - 1] <= np.finfo(float).eps * max(s[0], np.finfo(float).tiny):
        raise ReductionError(
            f"{who}: order {k} asked for but only {int(np.sum(s > np.finfo(float).eps * s[0]))} "
            f"Hankel singular values are nonzero (the system has a non-minimal part of order "
            f"{n - int(np.sum(s > np.finfo(float).eps * s[0]))})")
    s1 = s[:k] ** -0.5
    Tl = s1[:, None] * (U[:, :k].T @ Lo.T)
    Tr = (Lc @ Vt[:k].T) * s1[None, :]
    return ct.ss(Tl @ A @ Tr, Tl @ B, C @ Tr, D), s
