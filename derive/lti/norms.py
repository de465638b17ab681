"""The one H-infinity norm, with every guard the project has found necessary.

:func:`hinf_norm` returns (gamma, omega): gamma = sup_omega sigma_max(G(j omega))
and a frequency omega where it is attained (``|G(j omega)| = gamma`` up to
rounding).  The computation, in this order:

1. stability: a system that is not stable by :func:`derive.lti.stability.is_stable`
   (a pole with Re >= -tolerance, or |z| >= 1 - tolerance in discrete time, hidden
   or not) gives (inf, 0.0): a pole within rounding of the axis is on it;
2. diagonal balancing of A (``scipy.linalg.matrix_balance``);
3. the two-step Hamiltonian algorithm (Boyd-Balakrishnan, Bruinsma-Steinbuch):
   from a lower bound gamma_lb (|D| and the gain at 0 and at the pole
   magnitudes) the Hamiltonian of level (1 + 2 rtol) gamma_lb is formed; its
   imaginary-axis eigenvalues j w_i mark where the gain crosses that level;
   the gain at the midpoints of consecutive crossings raises gamma_lb; without
   crossings the norm lies in [gamma_lb, (1 + 2 rtol) gamma_lb].  The
   imaginary-axis test is *inclusive* (|Re| < 1e-5 of the spectral radius):
   rounding moves axis eigenvalues off the axis by far more than 1e-8 near
   sharp peaks (an exclusive test at 1e-8 was seen to return 964.7 for a
   resonance of 968.9); a false positive only adds a midpoint to evaluate,
   which can never overestimate the norm;
4. two independent cross-checks of that bracket: SLICOT AB13DD
   (``control.linfnorm``, tol 1e-10; at that tolerance it was seen to return
   1.0 for a sensitivity function whose peak is 1.61, so its value is only
   believed where this module re-evaluates the gain at its frequency) and the
   gain on a frequency grid placed around every pole (moduli and imaginary
   parts, three decades beyond them, and at 0.99 and 1.01 times each),
   refined around its largest value by batched grids that narrow to the
   peak (:func:`_zoom_peak`).  If either sees a gain above
   (1 + 2 rtol) gamma_lb the Hamiltonian missed a peak: the Hamiltonian is
   restarted from that level, and the largest gain seen is returned.

Discrete-time systems are mapped to continuous time by the bilinear transform
z = (1 + s)/(1 - s), which maps the unit circle onto the imaginary axis and
keeps the norm: G_c(j nu) = G_d(e^{j theta}) with theta = 2 atan(nu); the
returned omega is theta/dt.

References
----------
S. Boyd, V. Balakrishnan, "A regularity result for the singular values of a
transfer matrix and a quadratically convergent algorithm for computing its
L-infinity norm", Systems & Control Letters 15 (1990) 1-7.
N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the H-infinity-norm
of a transfer function matrix", Systems & Control Letters 14 (1990) 287-293.
K. Zhou, J. C. Doyle, K. Glover, Robust and Optimal Control, Prentice Hall
1996, sections 4.4 (Hamiltonian test) and 21.1 (bilinear transform).
P. Benner, V. Sima, M. Voigt, SLICOT routine AB13DD (L-infinity norm).
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.optimize as so

from derive.errors import InputError, SystemTypeError
from derive.lti.freqresp import evalfr, response_gain
from derive.lti.stability import is_stable

__all__ = ["hinf_norm", "bilinear_to_continuous", "peak_frequency"]


def _check(sys):
    if not isinstance(sys, ct.StateSpace):
        raise SystemTypeError(f"system: expected a control.StateSpace but found {type(sys).__name__}")
    mats = tuple(np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n, (p, m) = sys.nstates, (sys.noutputs, sys.ninputs)
    mats = tuple(M.reshape(s) for M, s in zip(mats, ((n, n), (n, m), (p, n), (p, m))))
    if not all(np.all(np.isfinite(M)) for M in mats):
        raise InputError("system: expected finite matrices but found inf or nan entries")
    return mats


def bilinear_to_continuous(A, B, C, D):
    """``Ac, Bc, Cc, Dc = bilinear_to_continuous(A, B, C, D)``: G_c(s) = G_d((1 + s)/(1 - s)).

    Requires I + A invertible (no pole at z = -1; true for a stable system).

    References
    ----------
    Zhou, Doyle & Glover (1996), section 21.1.
    """
    n = A.shape[0]
    E = np.linalg.inv(np.eye(n) + A)
    r2 = math.sqrt(2.0)
    return E @ (A - np.eye(n)), r2 * (E @ B), r2 * (C @ E), D - C @ E @ B


def _gain(A, B, C, D, w):
    return response_gain(evalfr((A, B, C, D), 1j * np.asarray(w, dtype=float)), D.shape == (1, 1))


def _d_norm(D):
    return float(abs(D[0, 0])) if D.shape == (1, 1) else float(np.linalg.norm(D, 2)) if D.size else 0.0


def _hamiltonian(A, B, C, D, rtol, g_lb, w_pk):
    """Raise the lower bound (g_lb at w_pk) until the level (1 + 2 rtol) g_lb has no axis crossing.

    Returns None when the Hamiltonian cannot be formed in floating point (R = g^2 - ||D||^2
    not positive, or an entry overflows), which leaves the cross-checks to decide.
    """
    p, m = D.shape
    d = _d_norm(D)
    for _ in range(100):
        g = (1 + 2 * rtol) * g_lb
        if not g * g - d * d > 0:
            return None
        if p == 1 and m == 1:
            # off-diagonal blocks scaled symmetrically (same spectrum as the textbook form
            # [[A + B R^-1 D C, B R^-1 B'], [-C'(1 + D R^-1 D)C, -(.)']], R = g^2 - D^2)
            Ri = 1.0 / (g * g - d * d)
            Ah = A + (Ri * D[0, 0]) * (B @ C)
            H = np.block([[Ah, g * Ri * (B @ B.T)], [-(g * Ri) * (C.T @ C), -Ah.T]])
        else:
            Ri = np.linalg.inv(g * g * np.eye(m) - D.T @ D)
            Ah = A + B @ Ri @ D.T @ C
            Q = C.T @ (np.eye(p) + D @ Ri @ D.T) @ C
            H = np.block([[Ah, g * (B @ Ri @ B.T)], [-Q / g, -Ah.T]])
        if not np.all(np.isfinite(H)):
            return None
        lam = np.linalg.eigvals(H)
        scale = max(1.0, float(np.max(np.abs(lam))))
        w = np.sort(np.abs(lam[(np.abs(lam.real) < 1e-5 * scale) & (lam.imag >= 0)].imag))
        if w.size == 0:
            return g_lb, w_pk
        mids = np.concatenate([[0.5 * w[0]], 0.5 * (w[:-1] + w[1:]), [2.0 * w[-1] + 1.0]]) if w.size > 1 else \
            np.array([0.5 * w[0], w[0], 2.0 * w[0] + 1.0])
        vals = _gain(A, B, C, D, mids)
        k = int(np.argmax(vals))
        if vals[k] <= g_lb * (1 + rtol):
            return g_lb, w_pk
        g_lb, w_pk = float(vals[k]), float(mids[k])
    return g_lb, w_pk


def _cross_checks(sys_c, A, B, C, D):
    """The largest gain seen by AB13DD's frequency and by a pole-placed grid: (gain, omega)."""
    best = (-math.inf, 0.0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, f_ab = ct.linfnorm(sys_c, tol=1e-10)
        f_ab = float(f_ab)
        v = _d_norm(D) if not math.isfinite(f_ab) else float(_gain(A, B, C, D, [f_ab])[0])
        best = max(best, (v, f_ab))
    except Exception:  # noqa: BLE001 - AB13DD failing is one more reason for the other checks
        pass
    ev = np.linalg.eigvals(A)
    marks = np.unique(np.concatenate([np.abs(ev), np.abs(ev.imag)]))
    marks = marks[marks > 0]
    lo = (float(np.min(marks)) if marks.size else 1.0) * 1e-3
    hi = (float(np.max(marks)) if marks.size else 1.0) * 1e3
    w = np.unique(np.concatenate([[0.0], np.logspace(np.log10(lo), np.log10(hi), 400), marks,
                                  marks * 0.99, marks * 1.01]))
    sig = _gain(A, B, C, D, w)
    k = int(np.argmax(sig))
    best = max(best, (float(sig[k]), float(w[k])))
    a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    if b > a:
        best = max(best, _zoom_peak(A, B, C, D, a, b))
    return best


#: Points per round of :func:`_zoom_peak`: each round narrows the bracket by (n - 1) / 2 = 16.
ZOOM_POINTS = 33


def _zoom_peak(A, B, C, D, a, b, xtol=1e-10):
    """(gain, omega): the largest gain on [a, b], found by evaluating ZOOM_POINTS equally spaced
    frequencies at a time (one batched response) and narrowing to the two intervals around the
    best, until the bracket is below ``xtol * b``.  Converges to the maximum of a gain unimodal
    on [a, b] (the bracket always holds it), as golden-section search does, in about 8 batched
    evaluations instead of some 40 single ones."""
    best = (-math.inf, 0.0)
    lo, hi = float(a), float(b)
    for _ in range(40):
        w = np.linspace(lo, hi, ZOOM_POINTS)
        g = _gain(A, B, C, D, w)
        k = int(np.argmax(g))
        best = max(best, (float(g[k]), float(w[k])))
        lo, hi = float(w[max(k - 1, 0)]), float(w[min(k + 1, w.size - 1)])
        if hi - lo <= xtol * b:
            break
    return best


def _hinf_continuous(sys_c, A, B, C, D, rtol, scaled=False, cross_check=True):
    n = A.shape[0]
    d = _d_norm(D)
    if n == 0:
        return d, math.inf
    if not scaled and not is_stable(A):
        return math.inf, 0.0
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    A, B, C = (A * sc[None, :]) / sc[:, None], B / sc[:, None], C * sc[None, :]   # T^-1 A T, T = diag(sc)
    ev = np.linalg.eigvals(A)
    cand = np.unique(np.concatenate([[0.0], np.abs(ev), np.abs(ev.imag)]))
    vals = _gain(A, B, C, D, cand)
    k = int(np.argmax(vals))
    g_lb, w_pk = float(vals[k]), float(cand[k])
    if d > g_lb:
        g_lb, w_pk = d, math.inf
    if g_lb == 0.0:
        return 0.0, 0.0
    if not math.isfinite(g_lb):
        return math.inf, w_pk
    if not 1e-100 < g_lb < 1e100 and not scaled:   # gamma^2 would under- or overflow: scale G by 1/g_lb,
        nb, nc = float(np.linalg.norm(B)), float(np.linalg.norm(C))   # shared by B and C as evenly as their norms allow
        beta = math.sqrt(nb / nc) * math.sqrt(g_lb) if nb > 0 and nc > 0 else 1.0
        Bs, Cs, Ds = B / beta, C / (g_lb / beta), D / g_lb
        g, w = _hinf_continuous(ct.ss(A, Bs, Cs, Ds), A, Bs, Cs, Ds, rtol, scaled=True, cross_check=cross_check)
        return g * g_lb, w
    with np.errstate(over="ignore", invalid="ignore"):
        found = _hamiltonian(A, B, C, D, rtol, g_lb, w_pk)
    if not cross_check and found is not None:
        return found
    v, f = _cross_checks(sys_c, A, B, C, D)
    if found is None:                             # no Hamiltonian in floating point: the largest gain seen
        return (v, f) if v > g_lb else (g_lb, w_pk)
    g_lb, w_pk = found
    if v > (1 + 2 * rtol) * g_lb:                 # the Hamiltonian missed a peak: restart from it
        with np.errstate(over="ignore", invalid="ignore"):
            found = _hamiltonian(A, B, C, D, rtol, v, f)
        g_lb, w_pk = found if found is not None else (v, f)
    return g_lb, w_pk


def hinf_norm(sys, rtol=1e-9, cross_check=True):
    """``gamma, omega = hinf_norm(sys, rtol=1e-9)``: H-infinity norm and a frequency where it is attained.

    Parameters
    ----------
    sys : control.StateSpace
        Any number of inputs and outputs; continuous or discrete time.
    rtol : float
        Relative accuracy: the norm lies in [gamma, (1 + 2 rtol) gamma].
    cross_check : bool
        False skips step 4 of the module docstring (AB13DD and the pole-placed grid) when the
        Hamiltonian iteration has converged: some 60 % of the time of a call (1.3 ms instead of
        3.2 ms for the S of a sampled order-2 loop), at the risk that a sharp peak the Hamiltonian's
        axis test missed goes unseen.  Only for a caller that uses
        the result to place frequency points (a design's grid refinement) and decides with the
        default; never for a verdict.

    Returns
    -------
    gamma : float
        ``inf`` if the system is not stable (:func:`derive.lti.stability.is_stable`).
    omega : float
        Frequency in rad/s where sigma_max(G(j omega)) = gamma; ``inf`` when
        the supremum is the high-frequency limit ||D|| (the Nyquist frequency
        pi/dt in discrete time); 0.0 for an unstable system.

    References
    ----------
    Boyd & Balakrishnan (1990); Bruinsma & Steinbuch (1990); Zhou, Doyle &
    Glover (1996), sections 4.4 and 21.1 (module docstring).
    """
    A, B, C, D = _check(sys)
    if not (isinstance(rtol, (int, float)) and 0 < rtol < 1):
        raise InputError(f"rtol: expected a number in (0, 1) but found {rtol!r}")
    if sys.isctime():
        return _hinf_continuous(sys, A, B, C, D, rtol, cross_check=bool(cross_check))
    if not is_stable(A, sys.dt):
        return math.inf, 0.0
    dt = 1.0 if sys.dt is True else float(sys.dt)
    mats = bilinear_to_continuous(A, B, C, D) if A.shape[0] else (A, B, C, D)
    g, nu = _hinf_continuous(ct.ss(*mats), *mats, rtol, cross_check=bool(cross_check))
    return g, (math.pi if math.isinf(nu) else 2.0 * math.atan(nu)) / dt


def _level_crossings(A, B, C, D, g):
    """Frequencies >= 0 where sigma_max(G(j w)) crosses the level g (SISO or MIMO), sorted."""
    p, m = D.shape
    Ri = np.linalg.inv(g * g * np.eye(m) - D.T @ D)
    Ah = A + B @ Ri @ D.T @ C
    Q = C.T @ (np.eye(p) + D @ Ri @ D.T) @ C
    H = np.block([[Ah, g * (B @ Ri @ B.T)], [-Q / g, -Ah.T]])
    lam = np.linalg.eigvals(H)
    scale = max(1.0, float(np.max(np.abs(lam))))
    return np.sort(np.abs(lam[(np.abs(lam.real) < 1e-5 * scale) & (lam.imag >= 0)].imag))


def peak_frequency(sys, gamma, tie_rtol):
    """``omega, n_peaks = peak_frequency(sys, gamma, tie_rtol)``: the tie rule for where a norm is attained.

    A minimax design equalises its peaks, so the frequency at which ``gamma`` (the
    H-infinity norm of ``sys``, from :func:`hinf_norm`) is attained may lie on either of
    two peaks whose heights differ by less than the design's own accuracy; which one a
    computation finds is decided by rounding.  The rule: every peak whose height is within
    ``tie_rtol`` of ``gamma`` ties, and the *lowest* of their frequencies is reported, with
    the number of tied peaks.  The peaks above the level ``(1 - tie_rtol) gamma`` are the
    intervals between the level's crossings (imaginary-axis eigenvalues of the Hamiltonian
    of that level, Zhou, Doyle & Glover 1996, section 4.4); the peak of the lowest interval
    is located by a bounded scalar search.  Discrete time through the bilinear map, as in
    :func:`hinf_norm`.

    Returns ``(inf, 1)`` when the supremum is the high-frequency limit and no finite
    peak ties with it, ``(nan, 0)`` for an infinite gamma.
    """
    A, B, C, D = _check(sys)
    if not math.isfinite(gamma) or gamma <= 0:
        return math.nan, 0
    dt = None
    if not sys.isctime():
        dt = 1.0 if sys.dt is True else float(sys.dt)
        if A.shape[0]:
            A, B, C, D = bilinear_to_continuous(A, B, C, D)
    if A.shape[0] == 0:
        return math.inf, 1
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    A, B, C = (A * sc[None, :]) / sc[:, None], B / sc[:, None], C * sc[None, :]
    level = (1.0 - tie_rtol) * gamma
    if not level > _d_norm(D):
        return (math.inf if dt is None else math.pi / dt), 1
    with np.errstate(over="ignore", invalid="ignore"):
        w = _level_crossings(A, B, C, D, level)
    above0 = float(_gain(A, B, C, D, [0.0])[0]) >= level
    edges = np.concatenate([[0.0], w]) if above0 else w
    if edges.size < 2:
        edges = np.concatenate([edges, [edges[-1] * 2.0 + 1.0]]) if edges.size else np.array([0.0, 1.0])
    lo, hi = float(edges[0]), float(edges[1])
    n_peaks = max(1, (edges.size + 1) // 2)
    if hi > lo:
        r = so.minimize_scalar(lambda x: -float(_gain(A, B, C, D, [x])[0]), bounds=(lo, hi), method="bounded",
                               options={"xatol": 1e-10 * max(hi, 1.0)})
        nu = float(r.x)
    else:
        nu = lo
    if dt is None:
        return nu, n_peaks
    return 2.0 * math.atan(nu) / dt, n_peaks
