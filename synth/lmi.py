"""Full-order H-inf synthesis by LMIs (Scherer's change of variables), cvxpy + clarabel.

For a generalised plant P = [A, B1, B2; C1, D11, D12; C2, D21, D22] with
D22 = 0 and u = K y, a controller K of the plant's order with
||F_l(P, K)||inf < gamma exists iff there are symmetric X, Y and matrices
Ah, Bh, Ch, Dh with (bounded real lemma after the congruence of
Scherer, Gahinet & Chilali 1997)

    [[A Y + Y A' + B2 Ch + (B2 Ch)',              *,  *,  *],
     [Ah + (A + B2 Dh C2)',  X A + A' X + Bh C2 + (Bh C2)',  *,  *],
     [(B1 + B2 Dh D21)',     (X B1 + Bh D21)',    -gamma I,  *],
     [C1 Y + D12 Ch,         C1 + D12 Dh C2,     D11 + D12 Dh D21, -gamma I]] < 0,
    [[Y, I], [I, X]] > 0.

gamma is minimised directly (it enters linearly).  The controller is
recovered from U V' = I - X Y with U = I - X Y, V = I:

    D_K = Dh,  C_K = Ch - D_K C2 Y,  B_K = U^-1 (Bh - X B2 D_K),
    A_K = U^-1 (Ah - X (A + B2 D_K C2) Y - U B_K C2 Y - X B2 C_K).

Conditioning: at gamma_opt the matrix I - X Y is (nearly) singular and the
reconstructed controller has huge poles (default problem, nominal plant:
cond(I - X Y) = 9e11, a controller pole at -7.4e7 rad/s).  Therefore the LMI is solved a
second time at gamma = ``backoff`` * gamma_opt (default 1.02) with the
coupling strengthened to [[Y, rho I], [rho I, X]] >= 0, rho = ``coupling``
(1.01; i.e. X >= rho^2 Y^-1, so I - X Y has its eigenvalues <= 1 - rho^2,
bounded away from 0) and the objective trace(X) + trace(Y) (bounded norms)
plus 1e-4 times the sum of squares of every variable (``REGULARISATION``): the
trace alone leaves Ah, Bh, Ch, Dh free on a face of the feasible set, and which
point of it an interior-point solver returns is decided by rounding (the own
vehicle's controller responses differed by 6.6 % between two BLAS kernels; with
the strictly convex term, whose minimiser is unique, by 5.6e-4, what remains of
gamma_opt's own 6e-5 spread).  Any feasible point gives a controller with
||F_l(P, K)||inf < gamma, so the term costs no guarantee.
U = I - X Y, V = I is then a well-conditioned factorisation (default
problem: cond 2e5, fastest controller pole -2.3e5 rad/s, closed-loop norm
0.45 % below the level).  If the second SDP fails, rho is moved towards 1
(rho <- 1 + (rho - 1)/4, at most 4 tries; the value used is reported).  The plant is
first prescaled (:mod:`synth.scaling`: state balancing, D12/D21
normalisation) and the controller mapped back.

The reconstruction level.  The first SDP's optimum is an interior-point result on an
ill-conditioned problem: Clarabel ends it ``optimal`` at values that differ by 1.7e-4 between two
BLAS kernels (own vehicle: 0.771011 and 0.771139), and the reconstruction's solution moves about
100 times as fast as its level (the controller's poles by 1.4 % between those two levels).  A level
set from the first SDP is therefore rounding's, and so is the controller.  :func:`synthesize_lmi`
sets it from the verified Riccati optimum instead (``reference``: :func:`synth.riccati.hinfsyn_riccati`,
a bisection whose levels are the same on every machine), gamma = ``backoff`` * reference, when that
leaves at least half the backoff's room above the first SDP's own optimum; the first SDP's gamma_opt
is still reported and compared with the Riccati one (the cross-check).

References
----------
C. Scherer, P. Gahinet, M. Chilali, "Multiobjective output-feedback control
via LMI optimization", IEEE TAC 42 (1997) 896-911.
P. Gahinet, P. Apkarian, "A linear matrix inequality approach to H-inf
control", Int. J. Robust Nonlinear Control 4 (1994) 421-448.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import control as ct
import numpy as np

from derive.errors import AssumptionError, InfeasibleError, SystemTypeError

from .conic import solve_conic
from .scaling import prescale, unscale_controller

__all__ = ["hinfsyn_lmi", "LmiSolution", "synthesize_lmi"]


@dataclass(frozen=True)
class LmiSolution:
    """Output of :func:`hinfsyn_lmi`.

    Attributes
    ----------
    K : control.StateSpace
        Controller (u = K y) reconstructed at ``gamma``.
    gamma : float
        Level the controller was reconstructed at (backoff * gamma_opt).
    gamma_opt : float
        Minimal gamma of the first SDP.
    backoff : float
    coupling : float
    condition_number : float
        cond(I - X Y) of the reconstruction.
    solve_time : float
        seconds spent in the two SDPs.
    solver_status : tuple of str
        cvxpy's status of the two SDPs (``optimal`` or ``optimal_inaccurate``;
        the controller is certified afterwards either way, :mod:`synth.conic`).
    level_source : str
        What ``gamma`` is ``backoff`` times: ``"reference"`` (the verified optimum passed in)
        or ``"sdp"`` (the first SDP's gamma_opt).
    """

    K: ct.StateSpace
    gamma: float
    gamma_opt: float
    backoff: float
    coupling: float
    condition_number: float
    solve_time: float
    solver_status: tuple = ()
    level_source: str = "sdp"


def _blocks(P, nmeas, ncon):
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if not (0 < ncon < m and 0 < nmeas < p):
        raise AssumptionError(f"expected 0 < ncon < {m} inputs and 0 < nmeas < {p} outputs but found "
                              f"ncon={ncon}, nmeas={nmeas}")
    m1, p1 = m - ncon, p - nmeas
    return (A, B[:, :m1], B[:, m1:], C[:p1], C[p1:], D[:p1, :m1], D[:p1, m1:], D[p1:, :m1], D[p1:, m1:])


#: Weight of the strictly convex term of the reconstruction SDP (see the module docstring).
REGULARISATION = 1e-4


def _solve(blocks, gamma=None, coupling=1.0, eps=1e-7, regularisation=REGULARISATION):
    import cvxpy as cp
    A, B1, B2, C1, C2, D11, D12, D21, _ = blocks
    n, m1, p1 = A.shape[0], B1.shape[1], C1.shape[0]
    ncon, nmeas = B2.shape[1], C2.shape[0]
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, n), symmetric=True)
    Ah = cp.Variable((n, n))
    Bh = cp.Variable((n, nmeas))
    Ch = cp.Variable((ncon, n))
    Dh = cp.Variable((ncon, nmeas))
    g = cp.Variable() if gamma is None else gamma
    I_n = np.eye(n)
    m11 = A @ Y + B2 @ Ch
    m11 = m11 + m11.T
    m21 = Ah + (A + B2 @ Dh @ C2).T
    m22 = X @ A + Bh @ C2
    m22 = m22 + m22.T
    m31 = (B1 + B2 @ Dh @ D21).T
    m32 = (X @ B1 + Bh @ D21).T
    m41 = C1 @ Y + D12 @ Ch
    m42 = C1 + D12 @ Dh @ C2
    m43 = D11 + D12 @ Dh @ D21
    big = cp.bmat([[m11, m21.T, m31.T, m41.T],
                   [m21, m22, m32.T, m42.T],
                   [m31, m32, -g * np.eye(m1), m43.T],
                   [m41, m42, m43, -g * np.eye(p1)]])
    N = big.shape[0]
    big_s = (big + big.T) / 2
    cpl = cp.bmat([[Y, coupling * I_n], [coupling * I_n, X]])
    cons = [big_s << -eps * np.eye(N), (cpl + cpl.T) / 2 >> eps * np.eye(2 * n)]
    if gamma is None:
        obj = cp.Minimize(g)
    else:
        # trace(X) + trace(Y) bounds the norms; the strictly convex term makes the minimiser
        # unique (the controller variables Ah, Bh, Ch, Dh do not enter the trace)
        obj = cp.Minimize(cp.trace(X) + cp.trace(Y) + regularisation * (
            cp.sum_squares(X) + cp.sum_squares(Y) + cp.sum_squares(Ah) + cp.sum_squares(Bh)
            + cp.sum_squares(Ch) + cp.sum_squares(Dh)))
    prob = cp.Problem(obj, cons)
    try:
        status = solve_conic(prob)
    except cp.error.SolverError as exc:
        raise InfeasibleError(f"LMI H-inf synthesis: clarabel failed ({exc})") from None
    if prob.status not in ("optimal", "optimal_inaccurate"):
        level = "minimal gamma" if gamma is None else f"gamma = {gamma:.6g}"
        raise InfeasibleError(f"LMI H-inf synthesis: no solution at {level} (solver status {prob.status})")
    gv = float(g.value) if gamma is None else float(gamma)
    return gv, X.value, Y.value, Ah.value, Bh.value, Ch.value, Dh.value, status


def _reconstruct(blocks, X, Y, Ah, Bh, Ch, Dh):
    """K from the change of variables with U V' = I - X Y, U = I - X Y, V = I."""
    A, B1, B2, C1, C2, D11, D12, D21, _ = blocks
    n = A.shape[0]
    X, Y = (X + X.T) / 2, (Y + Y.T) / 2
    U = np.eye(n) - X @ Y
    cond = float(np.linalg.cond(U))
    Dk = Dh
    Ck = Ch - Dk @ C2 @ Y
    Bk = np.linalg.solve(U, Bh - X @ B2 @ Dk)
    Ak = np.linalg.solve(U, Ah - X @ B2 @ Ck - U @ Bk @ C2 @ Y - X @ (A + B2 @ Dk @ C2) @ Y)
    return ct.ss(Ak, Bk, Ck, Dk), cond


def hinfsyn_lmi(P, nmeas=1, ncon=1, backoff=1.02, coupling=1.01, reference=None):
    """sol = hinfsyn_lmi(P, nmeas=1, ncon=1, reference=None)

    Full-order H-inf controller of the generalised plant ``P`` by LMIs.

    Parameters
    ----------
    P : control.StateSpace
        Generalised plant, inputs [w, u], outputs [z, y]; D22 must be 0.
    nmeas, ncon : int
        Number of measurements y (last outputs) and controls u (last inputs).
    backoff : float
        Reconstruction level gamma = backoff * gamma_opt (> 1).
    coupling : float
        rho >= 1 in [[Y, rho I], [rho I, X]] >= 0 for the reconstruction.
    reference : float, optional
        A verified optimal level (e.g. the Riccati bisection's); the controller is reconstructed
        at ``backoff * reference`` when that is at least ``1 + (backoff - 1)/2`` times the first
        SDP's optimum (and its SDPs succeed), else at ``backoff * gamma_opt`` (module docstring).

    Returns
    -------
    LmiSolution

    Raises
    ------
    AssumptionError
        D22 != 0 or bad partition sizes.
    InfeasibleError
        The SDP has no solution.
    """
    if not isinstance(P, ct.StateSpace):
        raise SystemTypeError(f"expected a control.StateSpace generalised plant but found {type(P).__name__}")
    if not backoff > 1.0:
        raise AssumptionError(f"backoff: expected a factor > 1 but found {backoff!r}")
    if not coupling >= 1.0:
        raise AssumptionError(f"coupling: expected rho >= 1 but found {coupling!r}")
    blocks = _blocks(P, nmeas, ncon)
    if np.max(np.abs(blocks[-1])) > 0:
        raise AssumptionError(f"LMI synthesis needs D22 = 0 (strictly proper P22) but found "
                              f"max|D22| = {np.max(np.abs(blocks[-1])):.3g}")
    sp = prescale(P, nmeas, ncon)
    bb = _blocks(sp.P, nmeas, ncon)
    t0 = time.perf_counter()
    first = _solve(bb)
    g_opt = first[0]
    levels = [("sdp", backoff * g_opt)]
    # the reference level is used where it leaves the reconstruction at least half the backoff's room
    # above the SDP's own optimum; should its SDPs still fail, the SDP's level is tried
    if reference is not None and math.isfinite(reference) and \
            backoff * reference >= g_opt * (1.0 + 0.5 * (backoff - 1.0)):
        levels.insert(0, ("reference", backoff * float(reference)))
    last = None
    for source, level in levels:
        rho = coupling
        for _ in range(4):
            try:
                sol = _solve(bb, gamma=level, coupling=rho)
                break
            except InfeasibleError as exc:
                last = exc
                rho = 1.0 + (rho - 1.0) / 4.0
        else:
            continue
        break
    else:
        raise last
    t1 = time.perf_counter()
    Kb, cond = _reconstruct(bb, *sol[1:7])
    K = unscale_controller(Kb, sp)
    return LmiSolution(K=K, gamma=float(level), gamma_opt=float(g_opt), backoff=float(backoff),
                       coupling=float(rho), condition_number=cond, solve_time=t1 - t0,
                       solver_status=(first[7], sol[7]), level_source=source)


def synthesize_lmi(G, weights, plant_name="plant", backoff=1.02, coupling=1.01):
    """res = synthesize_lmi(G, weights)

    The LMI route on the mixed-sensitivity problem of
    :func:`synth.weights.generalized_plant`; returns a certified
    :class:`synth.result.SynthesisResult` (gamma: the level the controller was built for,
    backoff times the Riccati route's verified optimum where that route applies and lies
    above the SDP's optimum, else backoff * gamma_opt (module docstring); gamma_opt: the
    first SDP's; gamma_checked recomputed).
    """
    from .result import certify
    from .riccati import hinfsyn_riccati
    from .weights import generalized_plant

    P = generalized_plant(G, weights)
    try:
        reference = hinfsyn_riccati(P, 1, 1).gamma_opt
    except (AssumptionError, InfeasibleError):
        reference = None
    sol = hinfsyn_lmi(P, 1, 1, backoff=backoff, coupling=coupling, reference=reference)
    kp = np.linalg.eigvals(sol.K.A) if sol.K.nstates else np.zeros(0)
    details = (("backoff", sol.backoff), ("coupling", sol.coupling),
               ("level_source", "riccati verified optimum" if sol.level_source == "reference" else
                "first SDP's optimum"),
               ("condition_number", sol.condition_number), ("solve_time", sol.solve_time),
               ("fastest_controller_pole", float(np.min(kp.real)) if kp.size else None),
               ("solver", "cvxpy/clarabel, Scherer change of variables"),
               ("solver_status", ", ".join(sol.solver_status)))
    return certify("lmi", G, sol.K, weights, gamma=sol.gamma, gamma_opt=sol.gamma_opt,
                   plant_name=plant_name, details=details)
