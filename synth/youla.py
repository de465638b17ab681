"""The paper's RH-inf design (section 3.1, eqs. (14)-(35)): Youla parametrisation + Nevanlinna-Pick.

Steps (``res = synthesize_youla(G)``):

1. Coprime factors over RH-inf, G = N/M, and a Bezout pair N X + M Y = 1
   (:func:`synth.coprime.coprime_factors`, state space; the poles of N, M are
   the roots of the Hurwitz C(s) of eqs. (19)-(20)).
2. All stabilising controllers K = (X + M Q)/(Y - N Q), Q in RH-inf (eq. (27)),
   and the weighted sensitivity W S = W (T - U Q), T = M Y, U = M N (eq. (31)).
3. Model matching min ||W (T - U Q)||inf (eq. (32)) as interpolation: F = W S
   must satisfy F(p_i) = 0 at the unstable poles (zeros of M), F(z_j) = W(z_j)
   at the open-RHP zeros of G (zeros of N, where M Y = 1), and the boundary
   values F(0) = W(0) (zero of G at s = 0) and F(inf) = W(inf) (G strictly
   proper).  The interior data go to Nevanlinna-Pick (Pick matrix optimum,
   Schur recursion, :mod:`synth.nevanlinna_pick`), at a level
   gamma = (1 + level_margin) max(gamma_Pick, |W(0)|, |W(inf)|); the boundary
   values fix the free Schur parameter at s = 0 and s = inf.  The paper's
   eq. (33)-(34) is the one-point special case; the recursion handles any
   number of points.
4. Q = (T - F/W)/U in zero-pole form: the closed-RHP zeros of U (p, 0) are
   zeros of T - F/W by construction and are cancelled exactly (pairs within
   a relative 1e-6; an unmatched one is an :class:`InfeasibleError`).  At
   s = inf, U has the plant's relative degree r while T - F/W vanishes only to
   first order, so Q is improper by r - 1: it is multiplied by the roll-off
   J(s) = 1/(tau s + 1)^(r-1), tau decreased until the closed-loop
   ||W S||inf is within ``rolloff_tol`` of ||F||inf.  Any stable Q gives an
   internally stable loop (Youla), so the rounding in these steps can cost
   optimality, never stability.
5. K = K(Q J) as an observer-based controller with Q J in its loop (no
   cancellation, order 2n + order(Q J)); the modes that cancel are then
   removed in zero-pole form (pairs within 1e-5) and the reduced controller
   is kept only if its response equals K's within 1e-4 and the loop stays
   stable.

Boundary behaviour for this plant: S(0) = 1 and S(inf) = 1 for every
stabilising controller, so the plain sensitivity problem of eq. (30)
(W = 1, the default) has inf ||S||inf = 1, approached but not attained: the
design reaches (1 + level_margin)(1 + rolloff_tol) at most.

References
----------
D. T. Vu, T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, section 3.1.
J. C. Doyle, B. A. Francis, A. R. Tannenbaum, Feedback Control Theory (1992), ch. 5, 6, 9.
"""

from __future__ import annotations

import math
import time

import control as ct
import numpy as np

from derive.controllers import zpk_to_ss
from derive.errors import AssumptionError, InfeasibleError, SystemTypeError

from derive.lti import as_siso, closed_loop_poles, closed_loop_system, hinf_norm, is_stable, ss_zpk

from .analysis import controller_poles_report, siso_poles_zeros
from .coprime import coprime_factors, youla_controller
from .nevanlinna_pick import interpolant
from .result import certify
from .weights import MixedSensitivityWeights

__all__ = ["synthesize_youla", "interpolation_data", "compare_with_paper", "PaperComparison"]


def _snap(roots, rtol=1e-6):
    """Roots with imaginary parts below rtol*|root| made real (split defective pairs)."""
    out = []
    for r in roots:
        r = complex(r)
        out.append(complex(r.real, 0.0) if abs(r.imag) <= rtol * max(1.0, abs(r)) else r)
    return out


def _cancel(zeros, poles, rtol=1e-6):
    zeros, poles = list(zeros), list(poles)
    out_z = []
    for z in zeros:
        j = min(range(len(poles)), key=lambda i: abs(poles[i] - z), default=None)
        if j is not None and abs(poles[j] - z) <= rtol * max(1.0, abs(z)):
            poles.pop(j)
        else:
            out_z.append(z)
    return out_z, poles


def _minimal_controller(G, K, rtol=1e-2, check_rtol=1e-2):
    """K_min, err = _minimal_controller(G, K)

    Remove the modes of the Youla controller that cancel (pole-zero pairs within
    ``rtol``, in zero-pole form), rebuild with :func:`derive.controllers.zpk_to_ss`,
    and keep the result only if its frequency response matches K within
    ``check_rtol`` on 10^-3..10^4 rad/s and the loop is still stable.
    """
    z, p, k = ss_zpk(K, minimal_tol=1e-10, what="K")
    z, p = _snap(z), _snap(p)
    z2, p2 = _cancel(z, p, rtol)
    if len(z2) > len(p2):
        return K, 0.0
    try:
        Km = zpk_to_ss(np.array(z2, complex), np.array(p2, complex), float(np.real(k)))
    except Exception:  # noqa: BLE001 - unpaired roots after cancellation: keep K
        return K, 0.0
    w = np.logspace(-3, 4, 200)
    a = K.frequency_response(w).complex.ravel()
    b = Km.frequency_response(w).complex.ravel()
    err = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)))
    if err <= check_rtol and is_stable(closed_loop_system(G, Km).A):
        return Km, err
    return K, 0.0


def interpolation_data(G, W):
    """points, values, boundary, rel_degree = interpolation_data(G, W)

    Interior points (real unstable poles -> 0, real open-RHP zeros -> W(z)),
    boundary values {0: W(0)} (if G(0) = 0) and {inf: W(inf)} (strictly proper
    G), and the relative degree.  Raises :class:`AssumptionError` for data the
    route does not handle (complex RHP poles/zeros, multiple ones, zeros on
    the imaginary axis other than a simple one at s = 0).
    """
    poles, zeros, at_inf = siso_poles_zeros(G)
    pts, vals = [], []
    for p in poles:
        if p.real > 0:
            if p.imag != 0:
                raise AssumptionError(f"Youla route: complex unstable pole {p:.4g} not supported "
                                      f"(real RHP poles and zeros only)")
            pts.append(float(p.real))
            vals.append(0.0)
    n_zero_at_0 = 0
    for z in zeros:
        if z.real > 0:
            if z.imag != 0:
                raise AssumptionError(f"Youla route: complex RHP zero {z:.4g} not supported")
            pts.append(float(z.real))
            vals.append(float(np.real(complex(W(z.real)))))
        elif z.real == 0:
            if z.imag != 0:
                raise AssumptionError(f"Youla route: zero on the imaginary axis at {z:.4g} not supported "
                                      f"(only s = 0)")
            n_zero_at_0 += 1
    if n_zero_at_0 > 1:
        raise AssumptionError(f"Youla route: expected at most a simple zero at s = 0 but found "
                              f"multiplicity {n_zero_at_0}")
    if len(set(np.round(pts, 9))) != len(pts):
        raise AssumptionError("Youla route: repeated RHP poles/zeros are not supported")
    boundary = {}
    if n_zero_at_0:
        boundary[0] = float(np.real(complex(W(0.0))))
    rel = 0
    if at_inf:
        boundary[math.inf] = float(np.asarray(W.D)[0, 0])
        rel = len(poles) - len(zeros)
    return pts, vals, boundary, rel


def synthesize_youla(G, weights=None, sensitivity_weight=None, level_margin=0.01, rolloff_tol=0.005,
                     corner=None, plant_name="plant", max_rolloff_steps=12):
    """res = synthesize_youla(G, weights=None, sensitivity_weight=None)

    The paper's design: minimise the (weighted) sensitivity ||W S||inf over all
    stabilising controllers by Youla parametrisation and Nevanlinna-Pick.

    Parameters
    ----------
    G : control.StateSpace
        SISO plant.
    weights : MixedSensitivityWeights, optional
        If given, the mixed-sensitivity gamma of the result is reported in
        ``details["mixed_gamma"]`` (the Youla route does not optimise it).
    sensitivity_weight : control.StateSpace or "W_S", optional
        W (stable, biproper, minimum phase).  Default 1: the plain sensitivity
        of eq. (30).  ``"W_S"`` takes ``weights.W_S``.
    level_margin : float
        gamma = (1 + level_margin) * the optimum (the optimum itself gives a
        singular, degree-dropping interpolant).
    rolloff_tol : float
        Allowed relative increase of ||W S|| by the roll-off J.
    corner : float, optional
        Corner a of the free Schur parameter (default: half the largest interior
        point, or 1; for the plain-sensitivity problem the controller's unstable
        pole sits at s = a).

    Returns
    -------
    SynthesisResult
        ``gamma`` = ||F||inf of the designed interpolant (the design's
        sensitivity level), ``gamma_checked`` = ||W S||inf of the actual
        closed loop, ``gamma_opt`` = the level bound max(Pick, boundary).
    """
    t0 = time.perf_counter()
    as_siso(G, "G")
    G = ct.minreal(G, verbose=False)
    if sensitivity_weight is None:
        W = ct.ss([], [], [], [[1.0]])
        wname = "1 (plain sensitivity, eq. (30))"
    elif isinstance(sensitivity_weight, str) and sensitivity_weight == "W_S":
        if not isinstance(weights, MixedSensitivityWeights):
            raise SystemTypeError("sensitivity_weight='W_S' needs MixedSensitivityWeights in weights")
        W = weights.W_S
        wname = "W_S"
    else:
        W = sensitivity_weight
        as_siso(W, "sensitivity_weight")
        wname = "user"
    Dw = float(np.asarray(W.D)[0, 0])
    if Dw == 0.0:
        raise AssumptionError("Youla route: the sensitivity weight must be biproper (W(inf) != 0)")
    if W.nstates:
        if np.max(np.linalg.eigvals(W.A).real) >= 0:
            raise AssumptionError("Youla route: the sensitivity weight must be stable")
        wz = np.asarray(ct.zeros(W), complex)
        if wz.size and np.max(wz.real) >= 0:
            raise AssumptionError("Youla route: the sensitivity weight must be minimum phase")
    pts, vals, boundary, rel = interpolation_data(G, W)
    a = float(corner) if corner is not None else (0.5 * max(pts) if pts else 1.0)
    from .nevanlinna_pick import optimal_level
    g_pick = optimal_level(pts, vals) if pts else 0.0
    g_bound = max([g_pick] + [abs(v) for v in boundary.values()])
    if not g_bound > 0:
        raise InfeasibleError("Youla route: the interpolation data give level 0 (nothing to design)")
    level = (1.0 + level_margin) * g_bound
    npsol = interpolant(pts, vals, level, boundary=boundary, corner=a)
    F = npsol.F
    f_norm = hinf_norm(F)[0]
    cf = coprime_factors(G)
    Winv = ct.ss(W.A - W.B @ W.C / Dw, W.B / Dw, -W.C / Dw, [[1.0 / Dw]]) if W.nstates else \
        ct.ss([], [], [], [[1.0 / Dw]])
    S_design = F * Winv
    R = cf.M * cf.Y - S_design
    U = cf.M * cf.N
    r_norm = hinf_norm(R)[0]
    if r_norm <= 1e-10 * max(1.0, hinf_norm(cf.M * cf.Y)[0], f_norm):
        # T - F/W vanishes identically (e.g. a stable plant whose Bezout pair is K0 = 0 and F = W):
        # Q = 0, and its zeros would be rounding noise
        qz, qp, kq = [], [], 0.0
    else:
        zr, pr, kr = ss_zpk(R, minimal_tol=1e-9, what="R")
        zu, pu, ku = ss_zpk(U, minimal_tol=1e-9, what="U")
        zr, pr, zu, pu = _snap(zr), _snap(pr), _snap(zu), _snap(pu)
        # Q = R/U: zeros zr + pu, poles pr + zu, then cancel pairs
        qz, qp = _cancel(zr + pu, pr + zu)
        kq = kr / ku
    bad = [p for p in qp if p.real >= -1e-9 * max(1.0, abs(p))]
    if bad:
        raise InfeasibleError(f"Youla route: Q has closed-RHP pole(s) {', '.join(f'{p:.4g}' for p in bad)} "
                              f"after cancellation: the interpolation conditions were not met to 1e-6")
    excess = len(qz) - len(qp)
    kq = float(np.real(kq))
    scale = max([1.0] + [abs(x) for x in qz + qp + list(np.linalg.eigvals(G.A))])
    tau = 1.0 / (100.0 * scale)
    best = None
    steps = 0
    while True:
        jp = [-1.0 / tau] * max(excess, 0)
        Qj = zpk_to_ss(np.array(qz, complex), np.array(qp + jp, complex), kq * (1.0 / tau) ** len(jp))
        K = youla_controller(cf, Qj)
        ws = hinf_norm(W * closed_loop_system(G, K)[1, 0])[0]
        best = (K, Qj, tau, ws)
        steps += 1
        if ws <= f_norm * (1 + rolloff_tol) or steps >= max_rolloff_steps or excess <= 0:
            break
        tau /= 3.0
    K, Qj, tau, ws = best
    order_full = K.nstates
    K, cancel_err = _minimal_controller(G, K)
    elapsed = time.perf_counter() - t0

    def objective(Gp, Kp):
        return W * closed_loop_system(Gp, Kp)[1, 0]

    details = [("sensitivity_weight", wname), ("interior_points", list(pts)),
               ("interior_values", list(vals)), ("boundary", {str(k): v for k, v in boundary.items()}),
               ("pick_level", g_pick), ("design_level", level), ("interpolant_order", F.nstates),
               ("free_parameter_corner", a), ("rolloff_tau", tau), ("rolloff_order", max(excess, 0)),
               ("Q_order", Qj.nstates), ("order_before_minreal", order_full),
               ("minreal_response_error", cancel_err), ("solve_time", elapsed)]
    res = certify("youla", G, K, None, gamma=f_norm, gamma_opt=g_bound, plant_name=plant_name,
                  details=tuple(details), objective=objective)
    if isinstance(weights, MixedSensitivityWeights) and res.closed_loop_stable:
        from .weights import weighted_objective
        mixed = hinf_norm(weighted_objective(G, K, weights))[0]
        res = certify("youla", G, K, None, gamma=f_norm, gamma_opt=g_bound, plant_name=plant_name,
                      details=tuple(details + [("mixed_gamma", mixed)]), objective=objective,
                      weights_record=weights)
    return res


from dataclasses import dataclass as _dataclass


@_dataclass(frozen=True)
class PaperComparison:
    """A design beside a controller printed in the paper, on the same plant.

    Peaks of the paper controller's loop are maxima on a frequency grid
    10^-4..10^4 rad/s (2000 points), because that loop need not be
    asymptotically stable (then its H-inf norms are undefined); the design's
    are H-inf norms.
    """

    paper_name: str
    paper_order: int
    design_order: int
    paper_integrators: int
    paper_real_rhp_poles: int
    paper_closed_loop_abscissa: float
    design_closed_loop_abscissa: float
    paper_sensitivity_peak: float
    design_sensitivity_peak: float
    paper_effort_peak: float
    design_effort_peak: float


def compare_with_paper(G, res, name="R15"):
    """cmp = compare_with_paper(G, res, name="R15")

    Order, closed-loop spectral abscissa, ||S|| and ||KS|| of a
    :class:`SynthesisResult` beside the paper's printed controller ``name``
    (:func:`derive.controllers.paper_controller`), e.g. R(s) of eqs. (41)-(42).
    """
    from derive.controllers import paper_controller

    Kp = paper_controller(name).ss
    _, n_rhp, n_int = controller_poles_report(Kp)
    w = np.logspace(-4, 4, 2000)
    g = G.frequency_response(w).complex.ravel()
    k = Kp.frequency_response(w).complex.ravel()
    S = 1.0 / (1.0 + g * k)
    K = res.controller
    cl = closed_loop_system(G, K)
    return PaperComparison(
        paper_name=name, paper_order=int(Kp.nstates), design_order=int(res.order),
        paper_integrators=n_int, paper_real_rhp_poles=n_rhp,
        paper_closed_loop_abscissa=float(np.max(closed_loop_poles(G, Kp).real)),
        design_closed_loop_abscissa=float(res.spectral_abscissa),
        paper_sensitivity_peak=float(np.max(np.abs(S))),
        design_sensitivity_peak=hinf_norm(cl[1, 0])[0],
        paper_effort_peak=float(np.max(np.abs(k * S))),
        design_effort_peak=hinf_norm(cl[2, 0])[0])
