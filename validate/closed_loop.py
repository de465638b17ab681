"""Linear closed-loop analysis of a controller on the vehicle: poles, margins, H-infinity norms.

The interconnection follows the sign convention of ARCHITECTURE.md: the
controller sees the error e = r - alpha, U = K(s) e, loop L = G K.  With plant
state x and controller state x_k (controller realisation (A_k, B_k, C_k, D_k)),

    A_cl = [[A - B D_k C,  B C_k],
            [   -B_k C,     A_k ]],

and *every* eigenvalue of A_cl is reported, including modes that the
transfer functions hide (for example a controller pole at s = 0 cancelled by
the plant's zero at s = 0).  "Stable" is strict: all real parts < 0, with a
pole within a small numerical tolerance of the imaginary axis counted as on
it (not stable).

Norms are computed from the closed-loop state space with inputs r and outputs
(alpha, e, U) by an exact method (:func:`hinf_norm`, the two-step
Hamiltonian-eigenvalue algorithm, cross-checked against SLICOT AB13DD in the
tests), never from a frequency grid:

* S = e/r = 1/(1 + L), T = alpha/r = L/(1 + L), KS = U/r (V/rad);
* symmetric disk margin (Blight et al. 1994; Seiler, Packard & Gahinet 2020,
  skew sigma = 0): alpha_max = 1/||S + (sigma - 1)/2||inf at sigma = 0, i.e.
  alpha_max = 1/||S - 1/2||inf = 2/||S - T||inf.  The loop tolerates any
  simultaneous gain and phase change f in the disk D(alpha) = {(1 + d/2)/(1 -
  d/2) : |d| < alpha}; the disk-based gain margin is
  [(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)] and the phase margin
  +-2 atan(alpha/2).

Classical gain and phase margins are found at the exact crossings of the loop
frequency response (crossings bracketed on a dense frequency grid of the state
space response, then refined with Brent's method), never from polynomials.

All quantities except the poles are only meaningful for a stable closed loop;
for an unstable one the norms are ``inf``, the disk margin is 0 and the
classical margins are ``nan``.  A *marginal* loop (stable apart from
semisimple poles on the imaginary axis, such as the printed R15's hidden pole
at s = 0) is not stable either, but when its axis modes are hidden from the
input-output maps, :class:`IOAnalysis` gives the margins and norms of those
(stable) maps separately, so that the effort of such a controller can still
be compared.

References
----------
P. Seiler, A. Packard, P. Gahinet, "An introduction to disk margins", IEEE
Control Systems Magazine 40(5), 2020.
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed., 2005,
sections 2.4 and 4.10 (internal stability, H-infinity norm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.optimize as so

from derive.errors import InputError, SystemTypeError
from derive.params import ParameterSet, load_parameters
from derive.linearize import linear_plant

__all__ = [
    "ClosedLoopAnalysis",
    "IOAnalysis",
    "check_siso",
    "closed_loop_matrix",
    "interconnection_matrix",
    "closed_loop_system",
    "closed_loop_poles",
    "stability_tolerance",
    "SpectrumClass",
    "classify_spectrum",
    "loop_margins",
    "hinf_norm",
    "analyze_closed_loop",
    "analyze_cases",
]


def check_siso(sys, what="system"):
    """Check that ``sys`` is a continuous-time SISO ``control.StateSpace`` and return (A, B, C, D).

    Raises
    ------
    SystemTypeError
        If it is not a StateSpace, or not SISO.
    InputError
        If it is discrete-time or has non-finite entries.
    """
    if not isinstance(sys, ct.StateSpace):
        raise SystemTypeError(f"{what}: expected a control.StateSpace but found {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise SystemTypeError(f"{what}: expected a SISO system (1 input, 1 output) but found "
                              f"{sys.ninputs} inputs and {sys.noutputs} outputs")
    if sys.dt not in (0, None):
        raise InputError(f"{what}: expected a continuous-time system but found dt = {sys.dt}")
    mats = tuple(np.asarray(m, dtype=float).reshape(s) for m, s in
                 ((sys.A, (sys.nstates, sys.nstates)), (sys.B, (sys.nstates, 1)),
                  (sys.C, (1, sys.nstates)), (sys.D, (1, 1))))
    if not all(np.all(np.isfinite(m)) for m in mats):
        raise InputError(f"{what}: expected finite matrices but found inf or nan entries")
    return mats


def interconnection_matrix(A, B, C, Ak, Bk, Ck, Dk):
    """``A_cl = interconnection_matrix(A, B, C, Ak, Bk, Ck, Dk)``: A_cl from plain arrays (strictly proper plant).

    [[A - B D_k C, B C_k], [-B_k C, A_k]] (sign convention of ARCHITECTURE.md);
    for hot loops that already hold the matrices (e.g. the load-box search).
    """
    if Ak.shape[0] == 0:
        return A - B @ Dk @ C
    return np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])


def closed_loop_matrix(plant, controller):
    """``A_cl = closed_loop_matrix(plant, controller)``: the interconnection's state matrix.

    Parameters
    ----------
    plant, controller : control.StateSpace
        SISO, continuous-time; plant U -> alpha, controller e -> U.

    Returns
    -------
    numpy.ndarray
        (n + n_k) x (n + n_k), states [x, x_k].
    """
    return closed_loop_system(plant, controller).A


def closed_loop_system(plant, controller):
    """``T_all = closed_loop_system(plant, controller)``: the closed loop from r to (alpha, e, U).

    Returns a ``control.StateSpace`` with one input r and outputs
    ``["alpha", "e", "U"]`` (so its transfer functions are T, S and KS), whose
    state matrix is the full interconnection ``A_cl`` (module docstring).
    """
    A, B, C, D = check_siso(plant, "plant")
    Ak, Bk, Ck, Dk = check_siso(controller, "controller")
    if abs(D[0, 0]) > 0:
        raise SystemTypeError(f"plant: expected a strictly proper plant (D = 0) but found D = {D[0, 0]!r}")
    nk = Ak.shape[0]
    Acl = interconnection_matrix(A, B, C, Ak, Bk, Ck, Dk)
    Bcl = np.vstack([B @ Dk, Bk]) if nk else B @ Dk
    C_alpha = np.hstack([C, np.zeros((1, nk))])
    C_u = np.hstack([-Dk @ C, Ck]) if nk else -Dk @ C
    Ccl = np.vstack([C_alpha, -C_alpha, C_u])
    Dcl = np.array([[0.0], [1.0], [Dk[0, 0]]])
    return ct.ss(Acl, Bcl, Ccl, Dcl, inputs=["r"], outputs=["alpha", "e", "U"])


def stability_tolerance(A):
    """Real parts with magnitude below this count as on the imaginary axis (not stable).

    ``1e-9 * max(1, ||A_bal||_1)`` for the diagonally balanced matrix A_bal
    (scipy.linalg.matrix_balance): the backward-error size of the computed
    eigenvalues of a well-conditioned pole.
    """
    Ab = sla.matrix_balance(np.asarray(A, float), permute=False)[0] if np.size(A) else A
    return 1e-9 * max(1.0, float(np.linalg.norm(Ab, 1))) if np.size(A) else 1e-9


def closed_loop_poles(plant, controller):
    """``poles = closed_loop_poles(plant, controller)``: all eigenvalues of A_cl, sorted by real part (descending)."""
    A = closed_loop_matrix(plant, controller)
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((-ev.imag, -ev.real))]


def _freqresp(sys, w):
    """Complex frequency response of a SISO StateSpace at frequencies ``w`` (rad/s).

    C (jw I - A)^-1 B + D by one batched LU solve over all frequencies (the
    same arithmetic as a loop of solves, without a Python call per frequency).
    """
    w = np.atleast_1d(np.asarray(w, float))
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, complex(D[0, 0]))
    M = 1j * w[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (w.size, n, 1)))
    return (C @ X)[:, 0, 0] + D[0, 0]


def _loop(plant, controller):
    return ct.series(controller, plant)


def _crossings(f, w):
    """Roots of the real function f on the grid ``w`` (sign changes, refined by brentq)."""
    vals = f(w)
    roots = []
    for i in np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0):
        try:
            roots.append(so.brentq(lambda x: float(f(np.array([x]))[0]), w[i], w[i + 1], xtol=1e-14, rtol=1e-13))
        except ValueError:  # pragma: no cover - sign change vanished on refinement
            pass
    roots += [w[i] for i in np.flatnonzero(vals == 0)]
    return np.array(sorted(roots))


def _grid(plant, controller, num=6000):
    ev = np.concatenate([np.linalg.eigvals(plant.A), np.linalg.eigvals(controller.A)
                         if controller.nstates else np.zeros(0)])
    mags = np.abs(ev[np.abs(ev) > 0])
    lo = min(1e-4, mags.min() / 100) if mags.size else 1e-4
    hi = max(1e4, mags.max() * 100) if mags.size else 1e4
    return np.logspace(math.log10(lo), math.log10(hi), num)


@dataclass(frozen=True)
class LoopMargins:
    """Classical margins of a loop L = G K (nominally stable closed loop assumed).

    Attributes
    ----------
    gain_margin_db : float
        The destabilising gain factor nearest to 1 in dB (negative: lowering the
        gain destabilises, as it must for this open-loop unstable plant).
    gain_margin_low, gain_margin_high : float
        The gain factor range (k_low, k_high) around 1 where the phase
        crossovers allow stability (0 and inf when there is none on that side).
    phase_margin_deg : float
        The phase change at a gain crossover nearest to 0 (signed, degrees).
    phase_crossover_rad_s, gain_crossover_rad_s : tuple of float
    """

    gain_margin_db: float
    gain_margin_low: float
    gain_margin_high: float
    phase_margin_deg: float
    phase_crossover_rad_s: tuple
    gain_crossover_rad_s: tuple


def loop_margins(plant, controller):
    """``m = loop_margins(plant, controller)``: classical gain and phase margins of L = G K.

    A gain factor k destabilises when 1 + k L(jw) = 0, i.e. at a phase
    crossover (Im L = 0, Re L < 0) with k = -1/L(jw); the margins are the
    nearest such k below and above 1.  Phase margins are 180 deg + arg L at
    every |L(jw)| = 1 crossing, wrapped to (-180, 180].  Crossings are
    bracketed on a log grid spanning two decades beyond every pole of G and K
    and refined with Brent's method on the state-space frequency response.

    Returns
    -------
    LoopMargins
    """
    check_siso(plant, "plant")
    check_siso(controller, "controller")
    L = _loop(plant, controller)
    w = _grid(plant, controller)
    im = lambda x: _freqresp(L, x).imag  # noqa: E731
    mag = lambda x: np.abs(_freqresp(L, x)) - 1.0  # noqa: E731
    k_low, k_high = 0.0, math.inf
    wpc = []
    for wc in _crossings(im, w):
        Lw = _freqresp(L, [wc])[0]
        if not np.isfinite(Lw) or Lw.real >= 0 or abs(Lw) > 1e12:
            continue
        wpc.append(float(wc))
        k = -1.0 / Lw.real
        if k < 1:
            k_low = max(k_low, k)
        elif k > 1:
            k_high = min(k_high, k)
    cand = [k for k in (k_low, k_high) if 0 < k < math.inf]
    gm_db = min((20 * math.log10(k) for k in cand), key=abs) if cand else math.inf
    wgc = [float(x) for x in _crossings(mag, w)]
    pms = []
    for wc in wgc:
        ph = math.degrees(np.angle(_freqresp(L, [wc])[0]))
        pms.append((ph + 180.0 + 180.0) % 360.0 - 180.0)
    pm = min(pms, key=abs) if pms else math.inf
    return LoopMargins(gm_db, k_low, k_high, pm, tuple(wpc), tuple(wgc))


@dataclass(frozen=True)
class IOAnalysis:
    """Input-output margins and H-inf norms (see :attr:`ClosedLoopAnalysis.io`).

    ``axis_residues`` are |C_i B| of the axis modes for the maps (T, S, KS):
    the residue of the pole on the axis that the map would show (0 when the
    mode is hidden from it).  A map whose residue is not negligible has an
    infinite norm, e.g. the printed R15's KS: its axis mode (a constant
    flywheel speed held by U = T_e delta_dot) shows in U.
    """

    gain_margin_db: float
    phase_margin_deg: float
    disk_margin: float
    S_inf: float
    T_inf: float
    KS_inf: float
    axis_residues: tuple

    def as_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _io_analysis(sys, plant, controller, tol):
    """Norms of the input-output maps of ``sys`` with its axis modes split off (None if S or T sees them).

    Real Schur form with the off-axis (stable) eigenvalues first, decoupled by
    a Sylvester equation; the axis part of output i has the residue
    r_i = |C_ax,i B_ax|.  It is hidden from output i when r_i <= 1e-9 *
    rho * max(1, ||stable part_i||inf), rho the spectral radius of A_cl (the
    axis term r_i/|w| is then below that norm for every |w| >= 1e-9 rho);
    otherwise that map has a pole on the axis and an infinite norm.
    """
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    T, Z, k = sla.schur(A, output="real", sort=lambda re, im: re < -tol)
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    X = sla.solve_sylvester(T11, -T22, -T12)
    Bt, Ct = Z.T @ B, C @ Z
    B1, B2 = Bt[:k] - X @ Bt[k:], Bt[k:]
    C1, C2 = Ct[:, :k], Ct[:, :k] @ X + Ct[:, k:]
    residues = np.abs(C2 @ B2).max(axis=1)
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    red = ct.ss(T11, B1, C1, D)
    norms = [_hinf(red[i, 0]) for i in range(3)]
    hidden = [residues[i] <= 1e-9 * rho * max(1.0, norms[i]) for i in range(3)]
    if not (hidden[0] and hidden[1]):
        return None
    smt = _hinf(ct.ss(T11, B1, C1[1:2] - C1[0:1], D[1:2] - D[0:1]))
    m = loop_margins(plant, controller)
    return IOAnalysis(m.gain_margin_db, m.phase_margin_deg, 2.0 / smt if smt > 0 else math.inf,
                      norms[1], norms[0], norms[2] if hidden[2] else math.inf,
                      tuple(float(r) for r in residues))


@dataclass(frozen=True)
class ClosedLoopAnalysis:
    """Linear analysis of one controller on one plant (see the module docstring).

    Attributes
    ----------
    case : str
        Load case (plant) name.
    poles : tuple of complex
        Every eigenvalue of A_cl (plant + controller states), real part descending.
    max_real_pole : float
    stable : bool
        max_real_pole < -tolerance (strict; a pole at s = 0 is not stable).
    tolerance : float
        See :func:`stability_tolerance`.
    gain_margin_db, gain_margin_low, gain_margin_high, phase_margin_deg : float
        Classical margins (:func:`loop_margins`), ``nan`` when unstable.
    disk_margin : float
        Symmetric disk margin alpha_max = 2/||S - T||inf (0 when unstable).
    S_inf, T_inf, KS_inf : float
        H-infinity norms (KS in V/rad), ``inf`` when unstable.
    axis_poles : int
        Number of poles with |Re| <= tolerance (on the imaginary axis).
    max_real_pole_off_axis : float
        Largest real part among the other poles (-inf if none).
    marginal : bool
        Not stable, but only because of axis poles that are semisimple
        (geometric = algebraic multiplicity, so their modes stay bounded) while
        every other pole is in the open left half-plane, e.g. the printed R15
        with its hidden pole at s = 0.
    io : IOAnalysis or None
        For a marginal loop whose axis modes are hidden (uncontrollable or
        unobservable from r to (alpha, e, U)): margins and norms of the
        input-output maps, which are then stable transfer functions; the
        strict fields above stay nan / inf.  For a stable loop, the same
        values as above; None otherwise.
    """

    case: str
    poles: tuple
    max_real_pole: float
    stable: bool
    tolerance: float
    gain_margin_db: float
    gain_margin_low: float
    gain_margin_high: float
    phase_margin_deg: float
    disk_margin: float
    S_inf: float
    T_inf: float
    KS_inf: float
    axis_poles: int = 0
    max_real_pole_off_axis: float = -math.inf
    marginal: bool = False
    io: object = None

    @property
    def disk_gain_margin(self):
        """Disk-based gain range ((2 - a)/(2 + a), (2 + a)/(2 - a)) for a = disk_margin."""
        a = self.disk_margin
        if a >= 2:
            return (0.0, math.inf)
        return ((2 - a) / (2 + a), (2 + a) / (2 - a))

    @property
    def disk_phase_margin_deg(self):
        """Disk-based phase margin 2 atan(a/2) in degrees."""
        return math.degrees(2 * math.atan(self.disk_margin / 2))

    def as_dict(self):
        """The JSON fields of ``flywheel-bike validate`` for this case."""
        return {
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "max_real_pole": self.max_real_pole, "stable": self.stable,
            "gain_margin_db": self.gain_margin_db, "gain_margin_low": self.gain_margin_low,
            "gain_margin_high": self.gain_margin_high, "phase_margin_deg": self.phase_margin_deg,
            "disk_margin": self.disk_margin, "S_inf": self.S_inf, "T_inf": self.T_inf,
            "KS_inf": self.KS_inf, "axis_poles": self.axis_poles,
            "max_real_pole_off_axis": self.max_real_pole_off_axis, "marginal": self.marginal,
            "io": None if self.io is None else self.io.as_dict(),
        }


@dataclass(frozen=True)
class SpectrumClass:
    """Stability class of a continuous-time state matrix (see :func:`classify_spectrum`)."""

    poles: np.ndarray
    max_real: float
    stable: bool
    tolerance: float
    axis_poles: int
    max_real_off_axis: float
    marginal: bool


def classify_spectrum(A):
    """``sc = classify_spectrum(A_cl)``: strict stability, axis poles and marginality of every eigenvalue.

    The predicate of :class:`ClosedLoopAnalysis`: stable when every real
    part is below ``-stability_tolerance(A)``; *marginal* when not stable,
    the poles within the tolerance of the axis are semisimple and every
    other pole is in the open left half-plane.  No norms, so it is cheap
    enough for many parameter sets.
    """
    A = np.asarray(A, float)
    poles = np.linalg.eigvals(A)
    poles = poles[np.lexsort((-poles.imag, -poles.real))]
    tol = stability_tolerance(A)
    mrp = float(np.max(poles.real))
    stable = bool(mrp < -tol)
    on_axis = np.abs(poles.real) <= tol
    n_axis = int(np.count_nonzero(on_axis))
    off = poles.real[~on_axis]
    mrp_off = float(np.max(off)) if off.size else -math.inf
    marginal = bool(not stable and n_axis and mrp_off < 0 and _semisimple(A, poles[on_axis], tol))
    return SpectrumClass(poles, mrp, stable, tol, n_axis, mrp_off, marginal)


def _semisimple(A, axis_poles, tol):
    """Whether the eigenvalues ``axis_poles`` of A (clustered within tol) are semisimple.

    For each cluster centre lambda with algebraic multiplicity m, the
    nullity of (A - lambda I), from the singular values below a relative
    1e-8, must be m.
    """
    A = np.asarray(A, float)
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    remaining = list(axis_poles)
    while remaining:
        lam = remaining[0]
        cluster = [p for p in remaining if abs(p - lam) <= 1e3 * tol]
        remaining = [p for p in remaining if abs(p - lam) > 1e3 * tol]
        centre = complex(np.mean(cluster))
        centre = complex(0.0, centre.imag)
        sv = np.linalg.svd(A - centre * np.eye(A.shape[0]), compute_uv=False)
        if int(np.count_nonzero(sv <= 1e-8 * scale)) < len(cluster):
            return False
    return True


def _siso_response(A, B, C, D, w):
    n = A.shape[0]
    out = np.empty(len(w), dtype=complex)
    for i, wi in enumerate(w):
        out[i] = (C @ np.linalg.solve(1j * wi * np.eye(n) - A, B))[0, 0] + D[0, 0] if n else D[0, 0]
    return out


def hinf_norm(sys, rtol=1e-9):
    """``gamma, w_peak = hinf_norm(sys, rtol=1e-9)``: H-infinity norm of a stable SISO system.

    The two-step Hamiltonian algorithm of Boyd-Balakrishnan and
    Bruinsma-Steinbuch: from a lower bound gamma_lb (|D|, |G(0)| and |G(jw)| at
    the pole magnitudes), the Hamiltonian of level (1 + 2 rtol) gamma_lb is
    formed; its imaginary-axis eigenvalues j w_i mark where |G(jw)| crosses
    that level; |G| at the midpoints of consecutive crossings raises
    gamma_lb; without crossings ||G||inf lies in [gamma_lb, (1 + 2 rtol)
    gamma_lb].  The state space is diagonally balanced first
    (scipy.linalg.matrix_balance).  Written here because SLICOT AB13DD via
    ``control.linfnorm`` at its default tolerance 1e-10 was found to return
    a wrong value (1.0 instead of 1.61, confirmed on a frequency grid) on a
    random 6th-order sensitivity function.

    Returns
    -------
    gamma : float
    w_peak : float
        A frequency (rad/s) where |G(j w_peak)| = gamma_lb (inf for the D term).

    References
    ----------
    S. Boyd, V. Balakrishnan, "A regularity result for the singular values of
    a transfer matrix and a quadratically convergent algorithm for computing
    its L-infinity norm", Systems & Control Letters 15, 1990.
    N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the
    H-infinity-norm of a transfer function matrix", Systems & Control
    Letters 14, 1990.
    """
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    d = abs(D[0, 0]) if D.size else 0.0
    if n == 0:
        return d, math.inf
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return math.inf, 0.0
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    A, B, C = (A * sc[None, :]) / sc[:, None], B / sc[:, None], C * sc[None, :]   # T^-1 A T, T = diag(sc)
    ev = np.linalg.eigvals(A)
    cand = np.unique(np.concatenate([[0.0], np.abs(ev), np.abs(ev.imag)]))
    vals = np.abs(_siso_response(A, B, C, D, cand))
    k = int(np.argmax(vals))
    g_lb, w_pk = float(vals[k]), float(cand[k])
    if d > g_lb:
        g_lb, w_pk = d, math.inf
    if g_lb == 0.0:
        return 0.0, 0.0
    for _ in range(100):
        g = (1 + 2 * rtol) * g_lb
        R = g * g - d * d
        Ri = 1.0 / R
        # Hamiltonian of level g, off-diagonal blocks scaled symmetrically (same spectrum as the
        # textbook form [[A + B R^-1 D C, B R^-1 B'], [-C'(1 + D R^-1 D)C, -(.)']], R = g^2 - D^2)
        Ah = A + (Ri * D[0, 0]) * (B @ C)
        H = np.block([[Ah, g * Ri * (B @ B.T)], [-(g * Ri) * (C.T @ C), -Ah.T]])
        lam = np.linalg.eigvals(H)
        scale = max(1.0, float(np.max(np.abs(lam))))
        # Inclusive test for imaginary-axis eigenvalues: rounding moves them off the axis by far more
        # than 1e-8 * scale near sharp peaks (seen: a resonance of 969 missed at 1e-8); a false
        # positive only adds a midpoint to evaluate, which can never overestimate the norm.
        w = np.sort(np.abs(lam[(np.abs(lam.real) < 1e-5 * scale) & (lam.imag >= 0)].imag))
        if w.size == 0:
            return g_lb, w_pk
        mids = np.concatenate([[0.5 * w[0]], 0.5 * (w[:-1] + w[1:]), [2.0 * w[-1] + 1.0]]) if w.size > 1 else \
            np.array([0.5 * w[0], w[0], 2.0 * w[0] + 1.0])
        vals = np.abs(_siso_response(A, B, C, D, mids))
        k = int(np.argmax(vals))
        if vals[k] <= g_lb * (1 + rtol):
            return g_lb, w_pk
        g_lb, w_pk = float(vals[k]), float(mids[k])
    return g_lb, w_pk


def _hinf(sys):
    return float(hinf_norm(sys)[0])


def analyze_closed_loop(plant, controller, case="plant"):
    """``res = analyze_closed_loop(plant, controller, case="nominal")``.

    Parameters
    ----------
    plant : control.StateSpace
        U (V) -> alpha (rad), strictly proper.
    controller : control.StateSpace
        e = r - alpha (rad) -> U (V).
    case : str

    Returns
    -------
    ClosedLoopAnalysis
    """
    sys = closed_loop_system(plant, controller)
    sc = classify_spectrum(sys.A)
    poles, tol, mrp, stable, n_axis, mrp_off = sc.poles, sc.tolerance, sc.max_real, sc.stable, sc.axis_poles, \
        sc.max_real_off_axis
    nan, inf = math.nan, math.inf
    if not stable:
        marginal = sc.marginal
        io = _io_analysis(sys, plant, controller, tol) if marginal else None
        return ClosedLoopAnalysis(case, tuple(complex(p) for p in poles), mrp, False, tol,
                                  nan, nan, nan, nan, 0.0, inf, inf, inf, n_axis, mrp_off, marginal, io)
    T = sys[0, 0]
    S = sys[1, 0]
    KS = sys[2, 0]
    S_minus_T = ct.ss(sys.A, sys.B, sys.C[1:2, :] - sys.C[0:1, :], sys.D[1:2, :] - sys.D[0:1, :])
    m = loop_margins(plant, controller)
    smt = _hinf(S_minus_T)
    dm = 2.0 / smt if smt > 0 else inf
    s_inf, t_inf, ks_inf = _hinf(S), _hinf(T), _hinf(KS)
    io = IOAnalysis(m.gain_margin_db, m.phase_margin_deg, dm, s_inf, t_inf, ks_inf, (0.0, 0.0, 0.0))
    return ClosedLoopAnalysis(
        case, tuple(complex(p) for p in poles), mrp, True, tol,
        m.gain_margin_db, m.gain_margin_low, m.gain_margin_high, m.phase_margin_deg,
        dm, s_inf, t_inf, ks_inf, n_axis, mrp_off, False, io)


def analyze_cases(controller, params=None):
    """``results = analyze_cases(controller, params=None)``: :func:`analyze_closed_loop` on every load case.

    Parameters
    ----------
    controller : control.StateSpace
    params : ParameterSet, optional
        The paper's parameters (:func:`derive.load_parameters`) by default.

    Returns
    -------
    tuple of ClosedLoopAnalysis
        In the order of ``params.cases`` (nominal first).
    """
    if params is None:
        params = load_parameters()
    if not isinstance(params, ParameterSet):
        raise SystemTypeError(f"params: expected a ParameterSet but found {type(params).__name__}")
    return tuple(analyze_closed_loop(linear_plant(c.parameters, c.name).ss, controller, c.name)
                 for c in params.cases)
