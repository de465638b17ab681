"""Certification of a controller on a set of plants, independent of any optimiser.

Everything here works on state space and exact norms: the closed-loop matrix of
the interconnection (plant states + controller states), its eigenvalues, the
weighted mixed-sensitivity closed loop [W_S S; W_KS KS; W_T T] as a state
space, and its H-infinity norm by the Hamiltonian method of
``control.linfnorm`` (SLICOT AB13DD), plus classical margins of the loop G K.

References
----------
N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the H-infinity norm
of a transfer function matrix", Systems & Control Letters 14 (1990) 287-293.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from synth.fixed.core import closed_loop_matrix

__all__ = ["PlantCertificate", "weighted_closed_loop", "certify_plant", "hinf_norm",
           "minimal_effort_bound", "controller_poles_report"]


def _weight_ss(W):
    if W is None:
        return ct.ss([], [], [], [[0.0]])
    if isinstance(W, (int, float, np.floating, np.integer)):
        return ct.ss([], [], [], [[float(W)]])
    return ct.ss(W)


def _loop_signals(G, K):
    """Closed loop w -> [e; u; alpha] of U = K e, e = w - alpha (one realisation, plant + controller states)."""
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    Ak, Bk, Ck, Dk = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    r = 1.0 / (1.0 + float(Dk[0, 0] * D[0, 0]))
    # u = r (C_k x_k - D_k C x + D_k w);  y = C x + D u;  e = w - y
    Ux, Uk, Uw = -r * Dk @ C, r * Ck, r * Dk
    Yx, Yk, Yw = C + D @ Ux, D @ Uk, D @ Uw
    Ex, Ek, Ew = -Yx, -Yk, 1.0 - Yw
    Acl = closed_loop_matrix(G, K)
    Bcl = np.vstack([B @ Uw, Bk @ Ew])
    Ccl = np.vstack([np.hstack([Ex, Ek]), np.hstack([Ux, Uk]), np.hstack([Yx, Yk])])
    Dcl = np.vstack([Ew, Uw, Yw])
    return ct.ss(Acl, Bcl, Ccl, Dcl)


def weighted_closed_loop(G, K, weights):
    """T = weighted_closed_loop(G, K, weights): w -> [W_S S w, W_KS K S w, W_T T w].

    ``weights`` provides ``W_S``, ``W_KS``, ``W_T`` (SISO systems, numbers or None).
    """
    M = _loop_signals(G, K)
    Wd = ct.append(_weight_ss(weights.W_S), _weight_ss(weights.W_KS), _weight_ss(weights.W_T))
    return ct.series(M, Wd)


def _sigma_max(sys, w):
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    out = np.empty(np.size(w))
    for i, wi in enumerate(np.atleast_1d(w)):
        H = D + C @ np.linalg.solve(1j * wi * np.eye(n) - A, B)
        out[i] = np.linalg.norm(H, 2)
    return out


def hinf_norm(sys, tol=1e-8):
    """gamma, w_peak = hinf_norm(sys): H-infinity norm of a stable system, and where it peaks.

    SLICOT AB13DD (``control.linfnorm``, Hamiltonian bisection) cross-checked
    against the largest singular value on a grid placed around every pole
    (moduli and imaginary parts, 0 and infinity via D): AB13DD has been seen
    to miss a peak at tight tolerances (synth.weights notes one case), so when
    the grid sees more, that peak is refined by a bounded scalar search and the
    larger value is returned.  ``w_peak`` is inf when the supremum is the
    high-frequency limit ||D||.
    """
    if not sys.nstates:
        return float(np.linalg.norm(np.asarray(sys.D), 2)), np.inf
    g_ab, f_ab = (float(v) for v in ct.linfnorm(sys, tol=tol))
    ev = np.linalg.eigvals(np.asarray(sys.A, float))
    marks = np.unique(np.concatenate([np.abs(ev), np.abs(ev.imag)]))
    marks = marks[marks > 0]
    lo = (float(np.min(marks)) if marks.size else 1.0) * 1e-3
    hi = (float(np.max(marks)) if marks.size else 1.0) * 1e3
    w = np.unique(np.concatenate([[0.0], np.logspace(np.log10(lo), np.log10(hi), 400), marks,
                                  marks * 0.99, marks * 1.01]))
    sig = _sigma_max(sys, w)
    g_inf = float(np.linalg.norm(np.asarray(sys.D), 2))
    k = int(np.argmax(sig))
    g_grid, f_grid = float(sig[k]), float(w[k])
    if g_inf > g_grid:
        g_grid, f_grid = g_inf, np.inf
    if g_grid <= g_ab * (1 + 1e-6):
        return g_ab, f_ab
    if np.isfinite(f_grid):
        from scipy.optimize import minimize_scalar
        a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
        r = minimize_scalar(lambda x: -float(_sigma_max(sys, x)[0]), bounds=(a, b), method="bounded",
                            options={"xatol": 1e-10 * max(b, 1e-300)})
        if -r.fun > g_grid:
            g_grid, f_grid = float(-r.fun), float(r.x)
    return g_grid, f_grid


@dataclass(frozen=True)
class PlantCertificate:
    """Certification of one loop: stability, exact gamma, KS norm, margins."""

    name: str
    role: str
    stable: bool
    spectral_abscissa: float
    gamma: float              # exact ||[W_S S; W_KS KS; W_T T]||inf (inf if unstable)
    gamma_frequency: float
    ks_norm: float            # exact ||K S||inf [V/rad]
    gain_margin: tuple        # (lower, upper) factors of the loop gain keeping stability
    phase_margin_deg: float
    s_norm: float
    t_norm: float


def _margins(G, K):
    """Gain-margin interval and phase margin of L = G K.

    The open loop is unstable, so the gain margin is an interval: the real
    factors k on K for which the loop stays stable, [gm_low, gm_high] with
    gm_low < 1 < gm_high, found by bisection on the closed-loop eigenvalues
    (exact; assumes one stable interval around k = 1).  The phase margin is
    read from the |L(j w)| = 1 crossings (``control.stability_margins``).
    """
    def stable(k):
        Kk = ct.ss(K.A, K.B, k * K.C, k * K.D)
        return np.max(np.linalg.eigvals(closed_loop_matrix(G, Kk)).real) < 0

    def bisect(st, un):
        for _ in range(40):
            mid = np.sqrt(st * un)
            if stable(mid):
                st = mid
            else:
                un = mid
        return st

    if not stable(1.0):
        return (np.nan, np.nan), np.nan
    up = 2.0
    while stable(up) and up < 1e6:
        up *= 2
    gm_hi = np.inf if up >= 1e6 else bisect(up / 2, up)
    lo = 0.5
    while stable(lo) and lo > 1e-6:
        lo /= 2
    gm_lo = 0.0 if lo <= 1e-6 else bisect(lo * 2, lo)
    try:
        pm = float(ct.stability_margins(ct.series(K, G))[1])
    except Exception:  # noqa: BLE001 - no crossover: margin undefined
        pm = np.nan
    return (float(gm_lo), float(gm_hi)), pm


def certify_plant(name, G, K, weights, role="objective", with_margins=True):
    """cert = certify_plant(name, G, K, weights): exact certificate of one loop."""
    Acl = closed_loop_matrix(G, K)
    sa = float(np.max(np.linalg.eigvals(Acl).real))
    stable = sa < 0
    if not stable:
        return PlantCertificate(name, role, False, sa, np.inf, np.nan, np.inf, (np.nan, np.nan),
                                np.nan, np.inf, np.inf)
    T = weighted_closed_loop(G, K, weights)
    g, f = hinf_norm(T)
    M = _loop_signals(G, K)
    s_n = hinf_norm(M[0, 0])[0]
    ks = hinf_norm(M[1, 0])[0]
    t_n = hinf_norm(M[2, 0])[0]
    gm, pm = _margins(G, K) if with_margins else ((np.nan, np.nan), np.nan)
    return PlantCertificate(name, role, True, sa, g, f, ks, gm, pm, s_n, t_n)


def minimal_effort_bound(G):
    """b = minimal_effort_bound(G): 1/|G_s(p)| with G_s = G (s - p)/(s + p), p the unstable pole.

    For a SISO plant with exactly one real unstable pole p every stabilising
    controller has ||KS||inf >= 1/|G_s(p)| (Skogestad & Postlethwaite, 2nd ed., sec. 5.10);
    G_s(p) is the residue of G at p divided by 2p, computed here from the
    eigen-decomposition (no polynomials).
    """
    ev, V = np.linalg.eig(np.asarray(G.A, float))
    unstable = [i for i, e in enumerate(ev) if e.real > 0]
    if len(unstable) != 1 or abs(ev[unstable[0]].imag) > 1e-9:
        from derive.errors import InputError
        raise InputError(f"minimal_effort_bound: expected exactly one real unstable pole but found "
                         f"{[complex(ev[i]) for i in unstable]}")
    i = unstable[0]
    p = ev[i].real
    Wl = np.linalg.inv(V)
    residue = (np.asarray(G.C) @ V[:, i]).item() * (Wl[i, :] @ np.asarray(G.B)).item()
    return float(2 * p / abs(residue))


def controller_poles_report(K):
    """(poles, n_real_rhp, has_integrator) of a controller state space."""
    poles = np.linalg.eigvals(np.asarray(K.A, float)) if K.nstates else np.zeros(0)
    scale = max(1.0, float(np.max(np.abs(poles))) if poles.size else 1.0)
    real = np.abs(poles.imag) <= 1e-9 * scale
    n_rhp = int(np.sum(real & (poles.real > 1e-9 * scale)))
    has_int = bool(np.any(np.abs(poles) <= 1e-9 * scale))
    return poles, n_rhp, has_int
