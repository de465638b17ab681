"""Limits that every stabilising controller of a SISO plant must respect.

Two results decide the designs of this project before any synthesis runs:

* :func:`parity_interlacing` -- strong stabilisability by the parity
  interlacing property (PIP): a plant is stabilisable by a *stable*
  controller iff between every pair of real zeros in the closed right
  half-plane (the point at infinity included) it has an even number of real
  unstable poles.  More precisely, for any stabilising K = X/Y (coprime over
  RH-inf) the Bezout identity N X + M Y = 1 gives M(z) Y(z) = 1 at each such
  zero z, so Y changes sign between two such zeros exactly as M does: the
  controller must have the same parity of real unstable poles in that
  interval as the plant.
* :func:`performance_limits` -- lower bounds on closed-loop norms that hold
  for every stabilising controller: ||S||inf >= 1 when the plant has a zero
  in the closed RHP (including s = infinity), ||T||inf >= 1 when it has an
  unstable pole, the Blaschke-product bounds for open-RHP zeros and poles,
  and the minimal control effort ||KS||inf >= 1/|G_s(p)| with
  G_s = G * prod (s - p_j)/(s + conj(p_j)) (the plant with its unstable poles
  mirrored).  A zero at s = 0 also forbids integral action: an integrator in
  K would cancel it (an unstable pole-zero cancellation on the axis).

For the flywheel-bike plant W(s) = -0.223 s/(s^3 + 0.1284 s^2 - 47.2 s - 5.589)
(paper eq. (36)) the real closed-RHP zeros are s = 0 and s = infinity with the
single unstable pole p ~ 6.866 between them: every stabilising controller is
unstable, and min ||KS||inf = 1/|G_s(p)| ~ 862 V/rad.

References
----------
D. C. Youla, J. J. Bongiorno, C. N. Lu, "Single-loop feedback stabilization of
linear multivariable dynamical plants", Automatica 10 (1974) 159-173.
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed.,
Wiley 2005, sections 5.9 (limits from RHP zeros/poles) and 5.10 (input usage,
||KS||inf >= 1/|G_s(p)|).
K. Glover, "Robust stabilization of linear multivariable systems: relations to
approximation", Int. J. Control 43 (1986) (minimal effort for one unstable pole).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.lti import as_siso

__all__ = ["ParityInterlacing", "PerformanceLimits", "parity_interlacing", "performance_limits",
           "siso_poles_zeros", "unstable_pole_residues", "minimal_effort_bound", "controller_poles_report"]


def siso_poles_zeros(G, tol=1e-8):
    """poles, zeros, zero_at_infinity = siso_poles_zeros(G)

    Poles and finite zeros of the minimal realisation of a SISO state space,
    with values below ``tol`` times the system's scale snapped to zero (the
    plant's zero at s = 0 is computed as ~1e-14) and imaginary parts below the
    same tolerance dropped.  ``zero_at_infinity`` is True for a strictly proper
    system.
    """
    as_siso(G, "G")
    Gm = ct.minreal(G, verbose=False) if G.nstates else G
    poles = np.linalg.eigvals(Gm.A) if Gm.nstates else np.zeros(0, complex)
    zeros = np.asarray(ct.zeros(Gm), complex) if Gm.nstates else np.zeros(0, complex)
    scale = max(1.0, float(np.max(np.abs(poles))) if poles.size else 1.0)

    def snap(v):
        v = np.array(v, complex)
        re, im = v.real.copy(), v.imag.copy()
        re[np.abs(re) < tol * scale] = 0.0
        im[np.abs(im) < tol * scale] = 0.0
        return re + 1j * im

    D = float(np.asarray(Gm.D)[0, 0])
    dc_scale = float(np.max(np.abs(Gm.C)) * np.max(np.abs(Gm.B))) if Gm.nstates else 0.0
    strictly_proper = abs(D) <= 1e-14 * max(dc_scale, 1e-300) or D == 0.0
    return snap(poles), snap(zeros), bool(strictly_proper)


@dataclass(frozen=True)
class ParityInterlacing:
    """Result of :func:`parity_interlacing`.

    Attributes
    ----------
    real_rhp_zeros : tuple of float
        Real zeros with Re >= 0, ascending; ``math.inf`` stands for the zero at
        infinity of a strictly proper plant.
    real_rhp_poles : tuple of float
        Real poles with Re > 0, ascending (with multiplicity).
    intervals : tuple of (float, float, int)
        For each pair of consecutive real closed-RHP zeros ``(z1, z2)``, the
        number of real unstable plant poles between them.
    strongly_stabilizable : bool
        True iff every interval count is even: a stable stabilising controller
        exists.
    controller_parity : tuple of (float, float, str)
        The parity ("odd" or "even") of the number of real unstable poles that
        EVERY stabilising controller has in each interval.
    every_stabilizing_controller_unstable : bool
        True iff some interval requires an odd number of controller poles.
    """

    real_rhp_zeros: tuple
    real_rhp_poles: tuple
    intervals: tuple
    strongly_stabilizable: bool
    controller_parity: tuple
    every_stabilizing_controller_unstable: bool

    def summary(self):
        """One human-readable sentence."""
        if self.strongly_stabilizable:
            return "strongly stabilisable: a stable stabilising controller exists (parity interlacing holds)"
        bad = [f"({a:g}, {b:g}): {n} real RHP pole(s)" for a, b, n in self.intervals if n % 2]
        return ("not strongly stabilisable: every stabilising controller is unstable "
                "(odd number of real RHP plant poles between real RHP zeros " + "; ".join(bad) + ")")


def parity_interlacing(G, tol=1e-8):
    """pip = parity_interlacing(G)

    Strong stabilisability of a SISO plant by the parity interlacing property.

    Parameters
    ----------
    G : control.StateSpace
        SISO continuous-time plant (any order, stable or unstable).
    tol : float
        Relative tolerance deciding that a zero is real / at s = 0.

    Returns
    -------
    ParityInterlacing

    Notes
    -----
    Real zeros in the closed RHP (Re >= 0, including s = 0 and s = infinity for
    strictly proper plants) split the positive real axis into intervals.  The
    plant is strongly stabilisable iff every interval contains an even number
    of real unstable poles.  Any stabilising controller K has, in each
    interval, a number of real unstable poles with the same parity as the
    plant's (from N X + M Y = 1: sign Y(z) = sign M(z) at every real RHP zero z).

    References
    ----------
    Youla, Bongiorno, Lu, Automatica 10 (1974); Skogestad & Postlethwaite (2005) sec. 5.9.
    """
    poles, zeros, at_inf = siso_poles_zeros(G, tol)
    rz = sorted(float(z.real) for z in zeros if z.imag == 0.0 and z.real >= 0.0)
    if at_inf:
        rz.append(math.inf)
    rp = sorted(float(p.real) for p in poles if p.imag == 0.0 and p.real > 0.0)
    intervals = []
    for a, b in zip(rz[:-1], rz[1:]):
        n = sum(1 for p in rp if a < p < b)
        intervals.append((a, b, n))
    strong = all(n % 2 == 0 for _, _, n in intervals)
    parity = tuple((a, b, "odd" if n % 2 else "even") for a, b, n in intervals)
    return ParityInterlacing(real_rhp_zeros=tuple(rz), real_rhp_poles=tuple(rp),
                             intervals=tuple(intervals), strongly_stabilizable=bool(strong),
                             controller_parity=parity,
                             every_stabilizing_controller_unstable=not strong)


def unstable_pole_residues(G, tol=1e-8):
    """poles, residues = unstable_pole_residues(G)

    Residues of a SISO plant at its simple poles with Re > 0, from left/right
    eigenvectors (r = C v w^H B / (w^H v)), never from polynomial coefficients.
    """
    as_siso(G, "G")
    Gm = ct.minreal(G, verbose=False)
    A, B, C = (np.asarray(m, float) for m in (Gm.A, Gm.B, Gm.C))
    lam, V = np.linalg.eig(A)
    scale = max(1.0, float(np.max(np.abs(lam))) if lam.size else 1.0)
    idx = [i for i in range(lam.size) if lam[i].real > tol * scale]
    res = []
    for i in idx:
        v = V[:, i]
        wl, WL = np.linalg.eig(A.T)
        j = int(np.argmin(np.abs(wl - lam[i])))
        w = WL[:, j]
        den = w @ v
        if abs(den) < 1e-12 * np.linalg.norm(w) * np.linalg.norm(v):
            raise SystemTypeError(f"pole {lam[i]:.6g} is not simple (defective A): residue undefined")
        res.append(complex((C @ v) @ (w @ B) / den))
    return lam[idx], np.array(res, complex)


@dataclass(frozen=True)
class PerformanceLimits:
    """Result of :func:`performance_limits` (bounds valid for EVERY stabilising K).

    Attributes
    ----------
    sensitivity_peak_min : float
        Lower bound on ||S||inf (1 from a closed-RHP zero incl. infinity,
        larger from open-RHP zero/pole pairs).
    sensitivity_reason : str
    complementary_peak_min : float
        Lower bound on ||T||inf.
    complementary_reason : str
    unstable_poles : tuple of complex
    stable_version_at_poles : tuple of complex
        G_s(p_i) for each unstable pole.
    effort_min : float
        Lower bound on ||K S||inf, max_i 1/|G_s(p_i)| (exact minimum for one
        real unstable pole).  In the plant's units (V/rad here).
    sensitivity_at_zero_frequency : float or None
        1.0 when G(0) = 0: S(0) = 1 for every stabilising controller.
    integral_action_possible : bool
    integral_action_reason : str
    """

    sensitivity_peak_min: float
    sensitivity_reason: str
    complementary_peak_min: float
    complementary_reason: str
    unstable_poles: tuple
    stable_version_at_poles: tuple
    effort_min: float
    sensitivity_at_zero_frequency: object
    integral_action_possible: bool
    integral_action_reason: str


def performance_limits(G, tol=1e-8):
    """lim = performance_limits(G)

    Lower bounds on ||S||inf, ||T||inf and ||KS||inf that hold for every
    stabilising controller of the SISO plant ``G``.

    Parameters
    ----------
    G : control.StateSpace
    tol : float
        Relative tolerance for snapping zeros to s = 0 / the real axis.

    Returns
    -------
    PerformanceLimits

    Notes
    -----
    * S = 1 at every zero of G in the closed RHP (including infinity for a
      strictly proper G), so ||S||inf >= 1; for an open-RHP zero z,
      ||S||inf >= prod_j |z + conj(p_j)| / |z - p_j| over unstable poles p_j.
    * T = 1 at every unstable pole, so ||T||inf >= 1; for an unstable pole p,
      ||T||inf >= prod_j |p + conj(z_j)| / |p - z_j| over open-RHP zeros z_j.
      Zeros on the imaginary axis (s = 0 here) give factor 1.
    * KS vanishes at every unstable pole p (internal stability), so KS/B with
      the Blaschke product B = prod (s - p_j)/(s + conj(p_j)) is stable, has
      the same norm on the axis, and equals T/G_s = 1/G_s(p_i) at p_i:
      ||KS||inf >= 1/|G_s(p_i)|.  G_s(p_i) = r_i/(2 Re p_i) *
      prod_{j != i} (p_i - p_j)/(p_i + conj(p_j)) with r_i the residue of G.
    * G(0) = 0 forbids integral action: an integrator in K cancels the zero
      at s = 0 (unstable hidden mode at the origin) and S(0) = 1 anyway.

    References
    ----------
    Skogestad & Postlethwaite (2005), Theorems 5.3-5.5 and eq. (5.60)-(5.61).
    """
    as_siso(G, "G")
    poles, zeros, at_inf = siso_poles_zeros(G, tol)
    up = [p for p in poles if p.real > 0.0]
    zc = [z for z in zeros if z.real >= 0.0]
    zo = [z for z in zc if z.real > 0.0]

    s_min, s_reason = 0.0, "no zero in the closed RHP: no bound beyond ||S|| >= 0"
    if zc or at_inf:
        s_min = 1.0
        where = ["s=%s" % ("0" if z == 0 else f"{z:.4g}") for z in zc] + (["s=inf"] if at_inf else [])
        s_reason = "S = 1 at the closed-RHP zero(s) " + ", ".join(where)
    for z in zo:
        b = float(np.prod([abs(z + np.conj(p)) / abs(z - p) for p in up])) if up else 1.0
        if b > s_min:
            s_min, s_reason = b, f"RHP zero {z:.4g} with unstable poles (Blaschke bound)"

    t_min, t_reason = 0.0, "stable plant: no bound beyond ||T|| >= 0"
    if up:
        t_min = 1.0
        t_reason = "T = 1 at the unstable pole(s) " + ", ".join(f"{p:.4g}" for p in up)
    for p in up:
        b = float(np.prod([abs(p + np.conj(z)) / abs(p - z) for z in zo])) if zo else 1.0
        if b > t_min:
            t_min, t_reason = b, f"unstable pole {p:.4g} with RHP zeros (Blaschke bound)"

    gs_vals = []
    effort = 0.0
    if up:
        pu, res = unstable_pole_residues(G, tol)
        for i, p in enumerate(pu):
            others = [q for j, q in enumerate(pu) if j != i]
            gs = res[i] / (2.0 * p.real) * np.prod([(p - q) / (p + np.conj(q)) for q in others])
            gs_vals.append(complex(gs))
            effort = max(effort, 1.0 / abs(gs))

    has_zero_at_0 = any(z == 0 for z in zeros)
    if has_zero_at_0:
        ia, ia_reason = False, ("G has a zero at s = 0: an integrator in K cancels it (unstable hidden "
                                "mode at the origin), and S(0) = 1 for every stabilising controller")
    else:
        ia, ia_reason = True, "G(0) != 0: integral action is possible"
    return PerformanceLimits(sensitivity_peak_min=float(s_min), sensitivity_reason=s_reason,
                             complementary_peak_min=float(t_min), complementary_reason=t_reason,
                             unstable_poles=tuple(complex(p) for p in up),
                             stable_version_at_poles=tuple(gs_vals), effort_min=float(effort),
                             sensitivity_at_zero_frequency=1.0 if has_zero_at_0 else None,
                             integral_action_possible=ia, integral_action_reason=ia_reason)


def minimal_effort_bound(G, tol=1e-8):
    """b = minimal_effort_bound(G): min ||KS||inf over every stabilising K, for one real unstable pole p.

    The :attr:`PerformanceLimits.effort_min` of :func:`performance_limits`,
    1/|G_s(p)| with G_s = G (s - p)/(s + p); for a plant with exactly one
    real unstable pole the bound is attained (Glover 1986), so it is the
    minimal control effort of the plant.

    Raises
    ------
    InputError
        If G does not have exactly one real unstable pole.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 5.10; Glover (1986).
    """
    lim = performance_limits(G, tol)
    up = lim.unstable_poles
    if len(up) != 1 or up[0].imag != 0.0:
        raise InputError(f"minimal_effort_bound: expected exactly one real unstable pole but found "
                         f"{[complex(p) for p in up]}")
    return lim.effort_min


def controller_poles_report(K):
    """poles, n_real_rhp, n_integrators = controller_poles_report(K): what parity interlacing asks of K.

    The eigenvalues of the controller's A, the number of real ones in the
    open right half-plane, and the number at s = 0 (integrators, which would
    cancel the plant's zero at s = 0); a pole counts as real, or at 0, within
    1e-9 times max(1, spectral radius).

    References
    ----------
    Youla, Bongiorno & Lu (1974); Skogestad & Postlethwaite (2005), section 5.9.
    """
    poles = np.linalg.eigvals(np.asarray(K.A, float)) if K.nstates else np.zeros(0)
    scale = max(1.0, float(np.max(np.abs(poles))) if poles.size else 1.0)
    real = np.abs(poles.imag) <= 1e-9 * scale
    n_rhp = int(np.sum(real & (poles.real > 1e-9 * scale)))
    return poles, n_rhp, int(np.count_nonzero(np.abs(poles) <= 1e-9 * scale))
