"""Riccati (Glover-Doyle) H-inf synthesis through SLICOT, with assumptions checked by name.

python-control's ``hinfsyn`` calls SLICOT ``SB10AD`` with its own gamma
iteration starting at 1e100 and returns that routine's gamma estimate,
which is not checked against the controller it returns.  Measured with
python-control 0.10.2 on this project's plant (bench/bench_synth.py): with
the default weights it reports 1.0237 for a controller whose closed-loop
norm is 1.0280; with ``tilt_scale=0.005`` it reports 1.2599 for a
controller achieving 3.23; without the drift term of W_KS
(``drift_gain=1.0001``) it reports 1.0178 for a controller whose closed loop
is UNSTABLE (its admissibility tests pass on ill-conditioned Riccati
solutions).  When no controller exists its iteration can take minutes.
This module instead:

1. checks the four standard assumptions by their names before anything runs
   (:func:`check_assumptions`):
   (A1) (A, B2) stabilisable and (C2, A) detectable;
   (A2) D12 full column rank, D21 full row rank;
   (A3) P12 = [A - sI, B2; C1, D12] has no zero on the imaginary axis;
   (A4) P21 = [A - sI, B1; C2, D21] has no zero on the imaginary axis;
   raising :class:`AssumptionError` that names the failing one;
2. prescales the plant (:mod:`synth.scaling`);
3. bisects on gamma with SLICOT ``SB10FD`` (the sub-optimal central
   controller at a fixed gamma), accepting a level only if the controller
   returned is verified: the closed loop stable (:func:`derive.lti.is_stable`) and
   the closed-loop H-inf norm (:func:`derive.lti.hinf_norm`) <= gamma.  The upper end is found
   by doubling up to ``gamma_max``, so an infeasible problem fails after
   ~20 cheap solves with :class:`InfeasibleError`.

About the plant's zero at s = 0: it is a zero of P22 = -G, which no
assumption concerns.  It would become a zero of P12 on the imaginary axis if
every entry of P12 = [-W_S G; W_KS; W_T G] vanished at s = 0, i.e. if W_KS(0)
were 0; the weights of :mod:`synth.weights` keep W_KS biproper with no
imaginary-axis zero, so (A2)-(A3) hold.  (A4) holds because D21 = 1 and the
zeros of P21 are the poles of the plant and the weights, none on the axis.

References
----------
K. Glover, J. C. Doyle, "State-space formulae for all stabilizing controllers
that satisfy an H-inf norm bound...", Systems & Control Letters 11 (1988).
K. Zhou, J. C. Doyle, K. Glover, Robust and Optimal Control (1996), ch. 16-17.
SLICOT routines SB10FD, SB10AD.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import control as ct
import numpy as np

from derive.errors import AssumptionError, InfeasibleError, SystemTypeError

from .scaling import prescale, unscale_controller
from derive.errors import InputError
from derive.lti import hinf_norm, is_stable

from .weights import lower_lft_matrix

__all__ = ["RiccatiSolution", "check_assumptions", "hinfsyn_riccati", "invariant_zeros",
           "synthesize_riccati"]


@dataclass(frozen=True)
class RiccatiSolution:
    """Output of :func:`hinfsyn_riccati`.

    Attributes
    ----------
    K : control.StateSpace
        Central controller at ``gamma`` (u = K y).
    gamma : float
        Level of the returned controller, backoff * gamma_opt.
    gamma_opt : float
        Smallest level at which a verified controller was found.
    gamma_lower : float
        Largest level found infeasible (the optimum lies in [gamma_lower, gamma_opt]).
    closed_loop_norm : float
        ||F_l(P, K)||inf of the returned controller.
    iterations : int
    solve_time : float
    rcond : tuple
        SLICOT reciprocal condition estimates at ``gamma``.
    """

    K: ct.StateSpace
    gamma: float
    gamma_opt: float
    gamma_lower: float
    closed_loop_norm: float
    iterations: int
    solve_time: float
    rcond: tuple


def invariant_zeros(A, B, C, D):
    """z = invariant_zeros(A, B, C, D): invariant zeros of the (possibly non-square) pencil (SLICOT AB08ND)."""
    sys = ct.ss(A, B, C, D)
    return np.asarray(ct.zeros(sys), complex)


def _uncontrollable_unstable(A, B, tol):
    bad = []
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol * max(1.0, abs(lam)):
            M = np.hstack([A - lam * np.eye(A.shape[0]), B])
            s = np.linalg.svd(M, compute_uv=False)
            if s[-1] <= tol * max(1.0, s[0]):
                bad.append(lam)
    return bad


def check_assumptions(P, nmeas=1, ncon=1, tol=1e-9):
    """check_assumptions(P, nmeas, ncon)

    Check (A1)-(A4) of the Riccati H-inf solution (see the module docstring);
    raise :class:`AssumptionError` naming the first that fails.
    """
    if not isinstance(P, ct.StateSpace):
        raise SystemTypeError(f"expected a control.StateSpace generalised plant but found {type(P).__name__}")
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if not (0 < ncon < m and 0 < nmeas < p):
        raise AssumptionError(f"expected 0 < ncon < {m} and 0 < nmeas < {p} but found ncon={ncon}, nmeas={nmeas}")
    m1, p1 = m - ncon, p - nmeas
    B1, B2, C1, C2 = B[:, :m1], B[:, m1:], C[:p1], C[p1:]
    D12, D21 = D[:p1, m1:], D[p1:, :m1]
    bad = _uncontrollable_unstable(A, B2, 1e-8)
    if bad:
        raise AssumptionError(f"(A1) (A, B2) is not stabilisable: mode(s) {', '.join(f'{z:.4g}' for z in bad)} "
                              f"in the closed RHP are uncontrollable from u")
    bad = _uncontrollable_unstable(A.T, C2.T, 1e-8)
    if bad:
        raise AssumptionError(f"(A1) (C2, A) is not detectable: mode(s) {', '.join(f'{z:.4g}' for z in bad)} "
                              f"in the closed RHP are unobservable from y")
    s12 = np.linalg.svd(D12, compute_uv=False)
    if s12.size < ncon or s12[-1] <= tol * max(1.0, np.max(np.abs(D))):
        raise AssumptionError(f"(A2) D12 must have full column rank {ncon} but its singular values are "
                              f"{np.array2string(s12, precision=3)} (is the effort weight W_KS strictly proper?)")
    s21 = np.linalg.svd(D21, compute_uv=False)
    if s21.size < nmeas or s21[-1] <= tol * max(1.0, np.max(np.abs(D))):
        raise AssumptionError(f"(A2) D21 must have full row rank {nmeas} but its singular values are "
                              f"{np.array2string(s21, precision=3)} (no direct noise on the measurement)")
    scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 1.0)
    for name, zs in (("(A3) P12 = [A - sI, B2; C1, D12]", invariant_zeros(A, B2, C1, D12)),
                     ("(A4) P21 = [A - sI, B1; C2, D21]", invariant_zeros(A, B1, C2, D21))):
        on_axis = [z for z in zs if abs(z.real) <= 1e-7 * scale]
        if on_axis:
            raise AssumptionError(f"{name} has zero(s) on the imaginary axis at s = "
                                  f"{', '.join(_fmt_axis(z, scale) for z in on_axis)}; expected none (a weight "
                                  f"with a zero there, e.g. W_KS(0) = 0 together with G(0) = 0?)")


def _fmt_axis(z, scale):
    im = 0.0 if abs(z.imag) <= 1e-7 * scale else z.imag
    return "0" if im == 0.0 else f"{im:+.4g}j"


def _attempt(sp, P, nmeas, ncon, gamma):
    """Controller at level gamma, verified on the ORIGINAL plant; None if not admissible."""
    import slycot

    Ps = sp.P
    n, m, p = Ps.nstates, Ps.ninputs, Ps.noutputs
    try:
        Ak, Bk, Ck, Dk, rcond = slycot.sb10fd(n, m, p, ncon, nmeas, gamma, Ps.A, Ps.B, Ps.C, Ps.D)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        return None
    K = unscale_controller(ct.ss(Ak, Bk, Ck, Dk), sp)
    if not np.all(np.isfinite(np.asarray(K.A))):
        return None
    try:
        Acl = lower_lft_matrix(P, K, nmeas, ncon)
    except InputError:
        return None
    if not is_stable(Acl):
        return None
    cl = P.lft(K, nu=ncon, ny=nmeas)
    norm = hinf_norm(cl)[0]
    if not norm <= gamma * (1 + 1e-6):
        return None
    return K, norm, tuple(float(v) for v in rcond)


def hinfsyn_riccati(P, nmeas=1, ncon=1, gamma_max=1e6, rtol=1e-4, backoff=1.005, check=True):
    """sol = hinfsyn_riccati(P, nmeas=1, ncon=1)

    H-inf synthesis by Riccati equations (SLICOT SB10FD) with a verified
    gamma bisection.

    Parameters
    ----------
    P : control.StateSpace
        Generalised plant, inputs [w, u], outputs [z, y].
    nmeas, ncon : int
    gamma_max : float
        Give up above this level (:class:`InfeasibleError`).
    rtol : float
        Relative width of the final bracket [gamma_lower, gamma_opt].
    backoff : float
        The returned controller is the central one at backoff * gamma_opt
        (default 1.005): at the bracket's upper end gamma_opt the central
        controller has a pole near -5e5 on the default problem, at 1.005
        gamma_opt its fastest pole is ~-2.2e3 (conditioning).
    check : bool
        Check (A1)-(A4) first (:func:`check_assumptions`).

    Returns
    -------
    RiccatiSolution
    """
    if check:
        check_assumptions(P, nmeas, ncon)
    t0 = time.perf_counter()
    sp = prescale(P, nmeas, ncon)
    it = 0
    g = 1.0
    best = _attempt(sp, P, nmeas, ncon, g)
    it += 1
    if best is None:
        lo = g
        while best is None:
            g *= 2.0
            if g > gamma_max:
                raise InfeasibleError(f"Riccati H-inf synthesis: no verified stabilising controller with "
                                      f"gamma <= {gamma_max:g} (assumptions (A1)-(A4) hold; the weights "
                                      f"ask for more than any controller achieves)")
            best = _attempt(sp, P, nmeas, ncon, g)
            it += 1
            if best is None:
                lo = g
        hi = g
    else:
        hi = g
        lo = g / 2.0
        while True:
            trial = _attempt(sp, P, nmeas, ncon, lo)
            it += 1
            if trial is None or lo < 1e-8:
                break
            hi, best = lo, trial
            lo /= 2.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        trial = _attempt(sp, P, nmeas, ncon, mid)
        it += 1
        if trial is None:
            lo = mid
        else:
            hi, best = mid, trial
    level = hi
    if backoff != 1.0:
        if not backoff > 1.0:
            raise AssumptionError(f"backoff: expected a factor >= 1 but found {backoff!r}")
        trial = _attempt(sp, P, nmeas, ncon, backoff * hi)
        it += 1
        if trial is not None:
            best, level = trial, backoff * hi
    K, norm, rcond = best
    return RiccatiSolution(K=K, gamma=float(level), gamma_opt=float(hi), gamma_lower=float(lo),
                           closed_loop_norm=float(norm), iterations=it,
                           solve_time=time.perf_counter() - t0, rcond=rcond)


def synthesize_riccati(G, weights, plant_name="plant", backoff=1.005, gamma_max=1e6):
    """res = synthesize_riccati(G, weights)

    The Riccati route on the mixed-sensitivity problem of
    :func:`synth.weights.generalized_plant`; returns a certified
    :class:`synth.result.SynthesisResult`.
    """
    from .result import certify
    from .weights import generalized_plant

    P = generalized_plant(G, weights)
    sol = hinfsyn_riccati(P, 1, 1, gamma_max=gamma_max, backoff=backoff)
    kp = np.linalg.eigvals(sol.K.A) if sol.K.nstates else np.zeros(0)
    details = (("backoff", sol.gamma / sol.gamma_opt), ("gamma_lower", sol.gamma_lower),
               ("iterations", sol.iterations), ("solve_time", sol.solve_time),
               ("rcond", list(sol.rcond)),
               ("fastest_controller_pole", float(np.min(kp.real)) if kp.size else None),
               ("solver", "SLICOT SB10FD, verified gamma bisection"))
    return certify("riccati", G, sol.K, weights, gamma=sol.gamma, gamma_opt=sol.gamma_opt,
                   plant_name=plant_name, details=details)
