"""Stability margins of the loop L = G K: classical gain and phase margins, disk margins.

Classical margins (:func:`loop_margins`) are found at the exact crossings of
the loop frequency response L(j w) (state-space evaluation,
:func:`derive.lti.freqresp.freqresp`): crossings are bracketed on a log grid
spanning two decades beyond every pole of G and K and refined with Brent's
method, never computed from polynomials.  A gain factor k destabilises when
1 + k L(j w) = 0, i.e. at a phase crossover (Im L = 0, Re L < 0) with
k = -1/L(j w); the gain margin is the range (k_low, k_high) of the nearest
such factors below and above 1 (for an open-loop unstable plant lowering the
gain destabilises too, so k_low > 0).  This assumes a nominally stable loop
and that stability changes only where a closed-loop pole crosses the axis at
a finite nonzero frequency: a real pole crossing at s = 0 (L(0) < 0 and
finite, k = -1/L(0)) is not searched for (for the vehicle, G(0) = 0).

Disk margins (:func:`disk_margin`) are exact: for the skew sigma, the loop
tolerates every simultaneous gain and phase change f in
D(alpha, sigma) = {(1 + (1 - sigma) d/2)/(1 - (1 + sigma) d/2) : |d| < alpha}
with alpha_max = 1/||S + (sigma - 1)/2||inf (H-infinity norm of the
closed-loop state space, :func:`derive.lti.norms.hinf_norm`, not a frequency
grid).  python-control's ``disk_margins`` computes the same quantity on a
user-given frequency grid and so can only return an upper bound of
alpha_max; it is the independent check in the tests.

References
----------
J. D. Blight, R. L. Dailey, D. Gangsaas, "Practical control law design for
aircraft using multivariable techniques", Int. J. Control 59 (1994) 93-137.
P. Seiler, A. Packard, P. Gahinet, "An introduction to disk margins", IEEE
Control Systems Magazine 40(5) (2020) 78-95.
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed., 2005,
section 2.4 (gain and phase margins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.optimize as so

from derive.checks import is_finite_real
from derive.errors import InputError
from derive.lti.freqresp import freqresp
from derive.lti.interconnect import closed_loop_system
from derive.lti.norms import hinf_norm
from derive.lti.siso import as_siso

__all__ = ["LoopMargins", "loop_margins", "disk_margin", "disk_margin_closed_loop", "disk_gain_margin",
           "disk_phase_margin_deg"]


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
        gain destabilises, as it must for an open-loop unstable plant).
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

    Parameters
    ----------
    plant, controller : control.StateSpace
        SISO, continuous time; plant U -> alpha, controller e -> U.

    Returns
    -------
    LoopMargins
        Phase margins are 180 deg + arg L at every |L(j w)| = 1 crossing,
        wrapped to (-180, 180]; see the module docstring for the gain margins.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 2.4.
    """
    as_siso(plant, "plant")
    as_siso(controller, "controller")
    L = ct.series(controller, plant)
    w = _grid(plant, controller)
    im = lambda x: freqresp(L, x).imag  # noqa: E731
    mag = lambda x: np.abs(freqresp(L, x)) - 1.0  # noqa: E731
    k_low, k_high = 0.0, math.inf
    wpc = []
    for wc in _crossings(im, w):
        Lw = freqresp(L, [wc])[0]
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
        ph = math.degrees(np.angle(freqresp(L, [wc])[0]))
        pms.append((ph + 180.0 + 180.0) % 360.0 - 180.0)
    pm = min(pms, key=abs) if pms else math.inf
    return LoopMargins(gm_db, k_low, k_high, pm, tuple(wpc), tuple(wgc))


def disk_margin_closed_loop(sys, skew=0.0):
    """``alpha = disk_margin_closed_loop(sys, skew=0.0)``: the disk margin from the closed loop's T and S rows.

    ``sys`` has the input r and the outputs alpha (row 0, T) and e (row 1,
    S), as :func:`derive.lti.interconnect.closed_loop_system`.
    alpha_max = 1/||S + (skew - 1)/2||inf = 1/||(1 + skew)/2 S - (1 - skew)/2 T||inf
    (S + T = 1); for skew = 0, 2/||S - T||inf.  0 when the loop is not
    stable (infinite norm), inf when the norm is 0.

    References
    ----------
    Seiler, Packard & Gahinet (2020), section "Disk margins".
    """
    if not is_finite_real(skew):
        raise InputError(f"skew: expected a finite number but found {skew!r}")
    C, D = np.asarray(sys.C, float), np.asarray(sys.D, float)
    if skew == 0.0:
        Cs, Ds, scale = C[1:2, :] - C[0:1, :], D[1:2, :] - D[0:1, :], 2.0
    else:
        a, b = (1.0 + skew) / 2.0, (1.0 - skew) / 2.0
        Cs, Ds, scale = a * C[1:2, :] - b * C[0:1, :], a * D[1:2, :] - b * D[0:1, :], 1.0
    g = hinf_norm(ct.ss(sys.A, sys.B, Cs, Ds, sys.dt))[0]
    if math.isinf(g):
        return 0.0
    return scale / g if g > 0 else math.inf


def disk_margin(plant, controller, skew=0.0):
    """``alpha = disk_margin(plant, controller, skew=0.0)``: exact disk margin of L = G K.

    :func:`disk_margin_closed_loop` of :func:`derive.lti.interconnect.closed_loop_system`.

    References
    ----------
    Seiler, Packard & Gahinet (2020), section "Disk margins".
    """
    return disk_margin_closed_loop(closed_loop_system(plant, controller), skew)


def disk_gain_margin(alpha, skew=0.0):
    """``(low, high) = disk_gain_margin(alpha, skew=0.0)``: where the disk D(alpha, skew) meets the real axis.

    low = (1 - (1 - skew) alpha/2)/(1 + (1 + skew) alpha/2) and
    high = (1 + (1 - skew) alpha/2)/(1 - (1 + skew) alpha/2) (inf once the
    disk reaches it); for skew = 0, ((2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)).

    References
    ----------
    Seiler, Packard & Gahinet (2020), section "Disk margins".
    """
    if skew == 0.0:
        return (0.0, math.inf) if alpha >= 2 else ((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha))
    b, c = (1.0 - skew) * alpha / 2.0, (1.0 + skew) * alpha / 2.0
    low = max((1.0 - b) / (1.0 + c), 0.0)
    return (low, (1.0 + b) / (1.0 - c) if c < 1.0 else math.inf)


def disk_phase_margin_deg(alpha, skew=0.0):
    """``pm = disk_phase_margin_deg(alpha, skew=0.0)``: the largest phase change inside the disk, degrees.

    2 atan(alpha/2) for skew = 0; in general arccos((1 + l h)/(l + h)) where
    the disk's boundary, a circle symmetric about the real axis, meets it at
    l = (1 - (1 - skew) alpha/2)/(1 + (1 + skew) alpha/2) and
    h = (1 + (1 - skew) alpha/2)/(1 - (1 + skew) alpha/2) (h < 0 when the
    "disk" is the outside of that circle); arccos(l) when the boundary is a line.

    References
    ----------
    Seiler, Packard & Gahinet (2020), section "Disk margins".
    """
    if skew == 0.0:
        return math.degrees(2 * math.atan(alpha / 2))
    b, c = (1.0 - skew) * alpha / 2.0, (1.0 + skew) * alpha / 2.0
    low = (1.0 - b) / (1.0 + c)
    if c == 1.0:                            # the boundary is the line Re f = low
        cos_theta = low
    else:                                   # the circle through low and (1 + b)/(1 - c), < 0 when c > 1
        high = (1.0 + b) / (1.0 - c)
        cos_theta = (1.0 + low * high) / (low + high)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_theta))))
