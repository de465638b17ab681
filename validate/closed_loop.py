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
(alpha, e, U) by an exact method (:func:`derive.lti.hinf_norm`, the two-step
Hamiltonian-eigenvalue algorithm cross-checked against SLICOT AB13DD and a
pole-placed grid), never from a frequency grid alone; the interconnection,
margins and stability predicate are those of :mod:`derive.lti`:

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

from derive.errors import SystemTypeError
from derive.lti import (classify_poles, closed_loop_system, disk_gain_margin, disk_margin_closed_loop,
                        disk_phase_margin_deg, hinf_norm, loop_margins)
from derive.lti import stability_tolerance  # noqa: F401 - imported from here by validate.deploy
from derive.params import ParameterSet, load_parameters
from derive.linearize import linear_plant

__all__ = [
    "ClosedLoopAnalysis",
    "IOAnalysis",
    "analyze_closed_loop",
    "analyze_cases",
]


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
    norms = [hinf_norm(red[i, 0])[0] for i in range(3)]
    hidden = [residues[i] <= 1e-9 * rho * max(1.0, norms[i]) for i in range(3)]
    if not (hidden[0] and hidden[1]):
        return None
    m = loop_margins(plant, controller)
    return IOAnalysis(m.gain_margin_db, m.phase_margin_deg, disk_margin_closed_loop(red),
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
        See :func:`derive.lti.stability_tolerance`.
    gain_margin_db, gain_margin_low, gain_margin_high, phase_margin_deg : float
        Classical margins (:func:`derive.lti.loop_margins`), ``nan`` when unstable.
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
        return disk_gain_margin(self.disk_margin)

    @property
    def disk_phase_margin_deg(self):
        """Disk-based phase margin 2 atan(a/2) in degrees."""
        return disk_phase_margin_deg(self.disk_margin)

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
    st = classify_poles(sys.A)
    nan, inf = math.nan, math.inf
    if not st.stable:
        io = _io_analysis(sys, plant, controller, st.tolerance) if st.marginal else None
        return ClosedLoopAnalysis(case, st.poles, st.abscissa, False, st.tolerance,
                                  nan, nan, nan, nan, 0.0, inf, inf, inf, st.boundary_poles,
                                  st.abscissa_off_boundary, st.marginal, io)
    m = loop_margins(plant, controller)
    dm = disk_margin_closed_loop(sys)
    t_inf, s_inf, ks_inf = (hinf_norm(sys[i, 0])[0] for i in range(3))
    io = IOAnalysis(m.gain_margin_db, m.phase_margin_deg, dm, s_inf, t_inf, ks_inf, (0.0, 0.0, 0.0))
    return ClosedLoopAnalysis(
        case, st.poles, st.abscissa, True, st.tolerance,
        m.gain_margin_db, m.gain_margin_low, m.gain_margin_high, m.phase_margin_deg,
        dm, s_inf, t_inf, ks_inf, st.boundary_poles, st.abscissa_off_boundary, False, io)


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
