"""Coprime factorisation over RH-inf and the Youla-Kucera parametrisation (SISO, state space).

For G = [A, B; C, D] choose F and L with A + B F and A + L C Hurwitz.  Then
(Zhou, Doyle & Glover 1996, Thm 5.9)

    M = [A + BF | B; F | 1],            N = [A + BF | B; C + DF | D],
    X_r = [A + LC | -(B + LD); F | 1],  Y_r = [A + LC | -L; F | 0],

are stable, G = N/M, and X_r M - Y_r N = 1.  In the paper's notation
(eqs. (18)-(27)), with negative feedback R = K:

    X = -Y_r,  Y = X_r:   N X + M Y = 1  (Bezout, eq. (23)/(35)),
    K(Q) = (X + M Q)/(Y - N Q),  Q in RH-inf    (eq. (27)),
    S(Q) = 1/(1 + G K) = M (Y - N Q) = T - U Q, T = M Y, U = M N  (eq. (31)).

K(Q) is built without any division (no pole-zero cancellation) as the LFT
u = K(Q) e of the observer-based controller with Q in its loop
(:func:`youla_controller`): state x_hat, innovation eta = e + C x_hat + D u
(e = r - alpha = -y),

    x_hat' = (A + BF + LC + LDF) x_hat + L e + (B + LD) v,   u = F x_hat + v,

v = Q (M/M~) eta with the unit M/M~ = det(sI - A - LC)/det(sI - A - BF)
(zero-pole form), because the observer's innovation carries the left factors
(Zhou's J with Q_Zhou = -Q M/M~).  The poles of M and N (eig(A + BF)) play
the role of the roots of the Hurwitz polynomial C(s) of eqs. (19)-(20); the
default places them at the mirror images of the plant's poles, so that
|M(j omega)| = 1 for a plant whose poles are all unstable (M inner on that
part).

References
----------
K. Zhou, J. C. Doyle, K. Glover, Robust and Optimal Control, Prentice Hall 1996,
Thm 5.9 (coprime factors), Thm 12.8 (all stabilising controllers).
D. C. Youla, H. A. Jabr, J. J. Bongiorno, "Modern Wiener-Hopf design of optimal
controllers, part II", IEEE TAC 21 (1976) 319-338.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from derive.controllers import zpk_to_ss
from derive.errors import AssumptionError

from derive.lti import as_siso

__all__ = ["CoprimeFactors", "coprime_factors", "youla_controller", "mirrored_targets"]


@dataclass(frozen=True)
class CoprimeFactors:
    """G = N/M over RH-inf with the Bezout pair N X + M Y = 1 (all ``control.StateSpace``).

    ``F`` and ``L`` are the state-feedback and observer gains used.
    """

    G: ct.StateSpace
    N: ct.StateSpace
    M: ct.StateSpace
    X: ct.StateSpace
    Y: ct.StateSpace
    F: np.ndarray
    L: np.ndarray


def mirrored_targets(eigs, min_real=None):
    """Stable target poles: the plant poles mirrored into the open LHP, kept distinct.

    Poles on (or within ``min_real`` of) the imaginary axis are moved to
    Re = -min_real (default 1e-2 times the largest pole modulus, at least 1e-3).
    Coinciding targets are separated by 1 % so that pole placement stays well posed.
    """
    eigs = np.asarray(eigs, complex)
    scale = max(1.0, float(np.max(np.abs(eigs)))) if eigs.size else 1.0
    mr = float(min_real) if min_real is not None else max(1e-3, 1e-2 * scale)
    out = []
    for lam in eigs:
        re = -max(abs(lam.real), mr)
        t = complex(re, lam.imag)
        while any(abs(t - o) < 1e-2 * max(1.0, abs(t)) for o in out):
            t = complex(t.real * 1.01 - 1e-3, t.imag)
        out.append(t)
    # keep conjugate pairs exact
    res = []
    for t in out:
        if t.imag > 0:
            res += [t, t.conjugate()]
        elif t.imag == 0:
            res.append(t)
    return np.array(res[:len(out)], complex)


def coprime_factors(G, poles_M=None, poles_observer=None):
    """cf = coprime_factors(G, poles_M=None, poles_observer=None)

    State-space coprime factorisation of a SISO plant with a Bezout pair.

    Parameters
    ----------
    G : control.StateSpace
        SISO plant (stabilisable and detectable).
    poles_M : array_like, optional
        eig(A + B F), the poles of N, M (the roots of C(s) in eq. (19));
        default :func:`mirrored_targets` of the plant poles.
    poles_observer : array_like, optional
        eig(A + L C), the poles of X, Y; default the same targets times 1.5.

    Returns
    -------
    CoprimeFactors
    """
    as_siso(G, "G")
    A, B, C, D = (np.asarray(m, float) for m in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    if n == 0:
        raise AssumptionError("coprime_factors: expected a dynamic plant (n >= 1) but found a static gain")
    eig = np.linalg.eigvals(A)
    tf_ = mirrored_targets(eig) if poles_M is None else np.asarray(poles_M, complex)
    tl_ = 1.5 * tf_ if poles_observer is None else np.asarray(poles_observer, complex)
    for name, t in (("poles_M", tf_), ("poles_observer", tl_)):
        if t.size != n or np.any(t.real >= 0):
            raise AssumptionError(f"coprime_factors: {name}: expected {n} poles in the open LHP but found {t}")
    ctrb = np.linalg.svd(ct.ctrb(A, B), compute_uv=False)
    obsv = np.linalg.svd(ct.obsv(A, C), compute_uv=False)
    if ctrb[-1] < 1e-12 * ctrb[0] or obsv[-1] < 1e-12 * obsv[0]:
        raise AssumptionError("coprime_factors: expected a minimal (controllable and observable) "
                              "realisation; apply control.minreal first")
    F = -np.asarray(ct.place(A, B, tf_), float)
    L = -np.asarray(ct.place(A.T, C.T, tl_), float).T
    AF = A + B @ F
    one = np.ones((1, 1))
    M = ct.ss(AF, B, F, one)
    N = ct.ss(AF, B, C + D @ F, D)
    AL = A + L @ C
    X = ct.ss(AL, L, F, np.zeros((1, 1)))        # -Y_r of Zhou Thm 5.9
    Y = ct.ss(AL, -(B + L @ D), F, one)          # X_r of Zhou Thm 5.9
    return CoprimeFactors(G=G, N=N, M=M, X=X, Y=Y, F=F, L=L)


def youla_controller(cf, Q):
    """K = youla_controller(cf, Q): the stabilising controller K(Q) = (X + MQ)/(Y - NQ).

    Realised as an observer-based controller with Q in its innovation loop
    (see the module docstring); order n + order(Q), no cancellations.  K is in
    the project's convention U = K (r - alpha).
    """
    as_siso(Q, "Q")
    A, B, C, D = (np.asarray(m, float) for m in (cf.G.A, cf.G.B, cf.G.C, cf.G.D))
    F, L = cf.F, cf.L
    # the innovation of the observer is -(M~ e + N~ u) (left factors); the formula needs
    # N u + M e = (M/M~)(M~ e + N~ u), and M/M~ = det(sI - A - LC)/det(sI - A - BF)
    unit = zpk_to_ss(np.linalg.eigvals(A + L @ C), np.linalg.eigvals(A + B @ F), 1.0)
    Q = ct.ss(Q * unit)
    Aq, Bq, Cq, Dq = (np.atleast_2d(np.asarray(m, float)) for m in (Q.A, Q.B, Q.C, Q.D))
    nq = Q.nstates
    # eta = e + C xh + D u, u = F xh + v, v = Cq xq + Dq eta
    # => eta (1 - D Dq) = e + (C + D F) xh + D Cq xq
    den = 1.0 - float(D[0, 0] * Dq[0, 0])
    if abs(den) < 1e-12:
        raise AssumptionError("youla_controller: ill-posed loop, 1 - D Dq = 0")
    CF = C + D @ F
    eta_x = CF / den
    eta_q = (D @ Cq) / den if nq else np.zeros((1, 0))
    eta_e = np.ones((1, 1)) / den
    v_x = Dq @ eta_x
    v_q = (Cq + Dq @ eta_q) if nq else np.zeros((1, 0))
    v_e = Dq @ eta_e
    # xh' = A xh + B u + L (C xh + D u) + L e ... written with eta: xh' = A xh + B u - L (eta - C xh - D u) + ...
    # observer: xh' = A xh + B u + L (C xh + D u - y), y = -e  =>  xh' = (A + LC) xh + (B + LD) u + L e
    ALC = A + L @ C
    BLD = B + L @ D
    u_x = F + v_x
    u_q = v_q
    u_e = v_e
    Ak = np.block([[ALC + BLD @ u_x, BLD @ u_q],
                   [Bq @ eta_x, Aq + Bq @ eta_q]]) if nq else ALC + BLD @ u_x
    Bk = np.vstack([L + BLD @ u_e, Bq @ eta_e]) if nq else L + BLD @ u_e
    Ck = np.hstack([u_x, u_q]) if nq else u_x
    Dk = u_e
    return ct.ss(Ak, Bk, Ck, Dk)
