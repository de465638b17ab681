"""Proof that the sampled loop is Schur stable for every load of the continuous load box.

The grid certificate (:func:`synth.fixed.sampled.certify_sampled`) closes the loop at the load
cases and at a grid of the box; between its points nothing is proven.  This module proves the
property for every (load mass, h_b) of the box, and bounds the worst-case ||S||inf over the box
from above, by zero exclusion in ball arithmetic (python-flint's arb and acb: every operation
returns a ball that contains the exact result for every input in its argument balls, rounding
included).

The sampled plant in closed form
--------------------------------
The linearised vehicle has G(s) = alpha/U = s N(s) / D(s) with D monic of degree 3 and a zero
at s = 0 for every parameter value (checked symbolically: C adj(-A) B = 0; a constant voltage
leaves the body upright with the flywheel turning steadily).  With the step response
h(t) = sum_i c_i exp(lambda_i t), c_i = N(lambda_i)/D'(lambda_i) the residues of G(s)/s at the
simple roots lambda_i of D, the zero-order hold whose new input lands tau = d Ts + f
(0 <= f < Ts) after the sample instant gives the pulse transfer function

    G_d(z) = z^-(d+1) (z - 1) sum_i w_i / (z - mu_i),   mu_i = exp(lambda_i Ts),
    w_i = c_i exp(lambda_i (Ts - f)),

(the modified z-transform of the delayed ZOH: the pulse response is h(k Ts - tau) -
h(k Ts - tau - Ts); Astrom & Wittenmark 1997, sections 7.2 and 7.5; Franklin, Powell & Workman
1998, section 4.3.3), the same plant as :func:`derive.lti.sampling.zoh_delayed` (tests compare
the two).  The factor z - 1 is exact: the loop's slow modes near z = 1 (the plant's zero at
z = 1, a controller pole just outside the circle) are then not lost in a cancellation of
enclosures.

Zero exclusion
--------------
The closed loop's characteristic polynomial is p = a_G a_K (1 + G_d K_d) (a_G, a_K the
characteristic polynomials of the plant's and the controller's state matrices, delay states
included).  A finite enclosure of F = 1 + G_d K_d over a set of z shows a_G a_K != 0 there
(every division succeeded); 0 outside it shows p != 0 there.  The roots of p depend
continuously on the load (p is monic of fixed degree, its coefficients continuous in the
load), the box is connected, so

    stable at one point of the box  and  p(z) != 0 for |z| = 1 on the whole box
    =>  Schur stable on the whole box.

Branch and bound covers box x [0, pi] (real coefficients: the lower half circle mirrors the
upper one) with pieces (cell, arc); on each piece the coefficients of D and N are enclosed by
their mean-value form intersected with the plain interval evaluation, the roots lambda_i by
Krawczyk's operator (K(X) inside X: a root of every member of the family in X; three disjoint
such discs: all three roots), then F on the arc.  Away from z = 1 the plant's partial fractions
cancel: at high frequencies their sum is hundreds of times smaller than its terms, and its
enclosure over a cell is as many times wider than the sum.  There the plant is also enclosed by
its series in the coefficients of D (the section "the plant's sum as a series" below), which has
no such cancellation, and the narrower enclosure is kept (of the plant and of its derivatives).
Where F moves along a circle |F| = const across a piece, |F| is bounded from below by F's
component along F(x0) (the radial bound), which such a motion does not lower.  A piece whose
F-ball holds 0, or whose ||S|| bound 1/min |F| is above the target, is split in the arc or in
the cell, whichever dimension makes the larger part of the ball's width.  ||S||inf < 1/min|F|
on a piece, so the largest such bound over the cover is an upper bound ``S_upper`` of the worst
case; point evaluations give a rigorous lower bound ``S_lower``.

Stability at one point: the roots of p at the box centre, isolated by arb's polynomial root
finder (:meth:`flint.acb_poly.roots`), all of modulus < 1.  A witness of instability: a point
where one isolated root has modulus > 1.

The controller is the discrete K_d as given (a ``control.StateSpace`` with dt = Ts, its
double-precision matrices taken as exact), or the spec's discretisation of a continuous K
(:func:`synth.fixed.sampled.discrete_controller`, the same call ``export`` makes).

References
----------
K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997, sections 7.2, 7.5.
G. F. Franklin, J. D. Powell, M. Workman, Digital Control of Dynamic Systems, 3rd ed., 1998,
section 4.3.3 (the modified z-transform of a fractional delay).
B. R. Barmish, New Tools for Robustness of Linear Systems, Macmillan, 1994, chapter 7 (the zero
exclusion condition).
F. Johansson, "Arb: efficient arbitrary-precision midpoint-radius interval arithmetic", IEEE
Trans. Computers 66 (2017) 1281-1292.
R. Krawczyk, "Newton-Algorithmen zur Bestimmung von Nullstellen mit Fehlerschranken",
Computing 4 (1969) 187-201; R. E. Moore, R. B. Kearfott, M. J. Cloud, Introduction to Interval
Analysis, SIAM, 2009, section 8.2.
"""

from __future__ import annotations

import contextlib
import functools
import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
from flint import acb, acb_mat, acb_poly, acb_series, arb, arb_mat, ctx

from derive.errors import InputError
from derive.lti.sampling import split_delay

__all__ = ["BoxCertificate", "Witness", "certify_box", "point_spectral_radius", "plant_response",
           "DEFAULT_RTOL", "DEFAULT_MAX_PIECES"]

#: The branch and bound refines the ||S|| bound until S_upper <= S_lower (1 + DEFAULT_RTOL).
DEFAULT_RTOL = 1e-2
#: Budget of pieces (cell x arc) evaluated before the search stops.
DEFAULT_MAX_PIECES = 400_000
# Initial cover: cells per side, arcs of [0, pi].
_INITIAL_CELLS = 4
_INITIAL_ARCS = 64
# A piece is not split below these widths (box fraction, radians): the loop is then undecided there.
_MIN_CELL = 1e-9
_MIN_ARC = 1e-12
# A piece still holding a zero of 1 + L when its cell is this small (box fraction) has its cell's
# corners and centre checked for an unstable root.
_CHECK_CELL = 2.0 ** -7


#: Bits of the ball arithmetic of the point checks (stability at one point, a witness).
POINT_PRECISION = 212


@contextlib.contextmanager
def _precision(bits):
    old = ctx.prec
    ctx.prec = bits
    try:
        yield
    finally:
        ctx.prec = old


# --------------------------------------------------------------------------- records

@dataclass(frozen=True)
class Witness:
    """A point of the box where the sampled loop has a root of modulus > 1 (rigorously isolated)."""

    load_mass_kg: float
    h_b_m: float
    spectral_radius: float

    def as_dict(self):
        return {"load_mass_kg": self.load_mass_kg, "h_b_m": self.h_b_m, "spectral_radius": self.spectral_radius}


@dataclass(frozen=True)
class BoxCertificate:
    """Result of :func:`certify_box`.

    ``proven``: Schur stable for every point of the box (zero exclusion completed, one stable point);
    ``witness``: an unstable point (:class:`Witness`) or None; ``S_upper``: an upper bound of
    ||S||inf over the whole box (inf when not proven); ``S_lower``: the largest ||S|| found at
    points (a lower bound of the worst case; nan when unstable); ``cells``: parameter cells of the
    final cover; ``pieces``: its (cell, arc) pieces; ``evaluations``: pieces evaluated;
    ``reason``: why it is not proven ('' when proven); ``seconds``: run time.
    """

    proven: bool
    witness: Witness | None
    S_upper: float
    S_lower: float
    cells: int
    pieces: int
    evaluations: int
    reason: str
    seconds: float
    box: object
    ts: float
    compute_delay: float

    def as_dict(self):
        return {"proven": self.proven, "witness": None if self.witness is None else self.witness.as_dict(),
                "S_upper": self.S_upper, "S_lower": self.S_lower, "cells": self.cells, "pieces": self.pieces,
                "evaluations": self.evaluations, "reason": self.reason, "seconds": self.seconds,
                "box": self.box.as_dict(), "ts": self.ts, "compute_delay": self.compute_delay}

    def text(self):
        b = self.box
        where = (f"(load {b.load_mass[0]:g}-{b.load_mass[1]:g} kg, h_b {b.h_b[0]:g}-{b.h_b[1]:g} m, "
                 f"{b.inertia_rule})")
        loop = f"Ts = {self.ts:g} s, computation delay {self.compute_delay * 1e3:g} ms"
        if self.proven:
            return (f"Box proof ({loop}): proven Schur stable for every load of the continuous load box {where}; "
                    f"worst-case ||S||inf <= {self.S_upper:.4g} over the box (largest found at a point "
                    f"{self.S_lower:.4g}); {self.cells} cells, {self.pieces} pieces, {self.seconds:.1f} s")
        w = self.witness
        found = ("" if w is None else f"; unstable at load {w.load_mass_kg:.6g} kg, h_b {w.h_b_m:.6g} m "
                 f"(spectral radius {w.spectral_radius:.6f})")
        return f"Box proof ({loop}): not proven over the continuous load box {where}: {self.reason}{found}"


# --------------------------------------------------------------------------- the plant in closed form

@dataclass(frozen=True)
class _Model:
    """Coefficients of monic D(s) (s^2, s, 1) and of N(s) (descending) as arb functions of
    (load mass, h_b, other parameters), with their derivatives in load mass and h_b."""

    other: tuple          # names of the parameters taken from the nominal vehicle, in argument order
    value: object
    d_mass: object
    d_height: object
    n_den: int            # number of coefficients of D below the leading 1


def _model_expressions(inertia):
    """(other names, coefficients, their d/d load mass, their d/d h_b, deg D, arguments): sympy."""
    import sympy as sp

    from derive.linearize import linearization

    lin = linearization()
    sym = {str(x): x for x in lin.params}
    s = sp.Symbol("s")
    A, B, C = lin.A, lin.B, lin.C
    if sp.simplify((C * A.adjugate() * B)[0]) != 0:
        raise InputError("box proof: expected the linearised plant to have its zero at s = 0 for every "
                         "parameter value (C adj(-A) B = 0) but found it depends on the parameters")
    M = s * sp.eye(A.shape[0]) - A
    den = sp.Poly(M.det(method="berkowitz"), s)
    num = sp.Poly((C * M.adjugate() * B)[0], s)
    lead = den.LC()
    mass = sp.Symbol("load_mass")
    sub = {sym["m_b"]: sym["m_b"] + mass}
    if inertia == "point_mass":
        sub[sym["I_b"]] = (sym["m_b"] + mass) * sym["h_b"] ** 2
    coefs = [c / lead for c in den.all_coeffs()[1:]] + [c / lead for c in num.all_coeffs()[:-1]]
    coefs = [sp.cancel(sp.sympify(c).subs(sub, simultaneous=True)) for c in coefs]
    others = tuple(n for n in sym if n != "h_b" and not (inertia == "point_mass" and n == "I_b"))
    args = (mass, sym["h_b"]) + tuple(sym[n] for n in others)
    return (others, tuple(coefs), tuple(sp.diff(c, mass) for c in coefs), tuple(sp.diff(c, sym["h_b"]) for c in coefs),
            den.degree(), args)


@functools.lru_cache(maxsize=None)
def _model(inertia):
    """The coefficient functions of the inertia rule; their symbolic derivation (about 0.8 s of sympy) is
    kept in the cache directory (:func:`derive.cache.cached_derivation`, under a hash of this
    module, the linearisation's modules and the sympy and Python versions)."""
    import platform
    from pathlib import Path

    import sympy as sp

    import derive.linearize
    import derive.mechanics
    from derive.cache import cached_derivation

    parts = tuple(Path(m.__file__).read_bytes() for m in (derive.mechanics, derive.linearize)) + (
        Path(__file__).read_bytes(), sp.__version__, platform.python_version(), inertia)
    others, coefs, d_mass, d_height, n_den, args = cached_derivation(
        "box_proof_model", parts, lambda: _model_expressions(inertia), tuple)
    mods = [{"mpf": arb}, "mpmath"]

    def compile_(exprs):
        return sp.lambdify(list(args), list(exprs), modules=mods, cse=True)

    return _Model(others, compile_(coefs), compile_(d_mass), compile_(d_height), n_den)


def _interval(lo, hi):
    return arb(lo) if lo == hi else arb(lo).union(arb(hi))


def _coefficients(model, other, M, H):
    """Enclosures of the coefficients over the cell M x H: mean-value form intersected with the plain one."""
    mm, hm = arb(M.mid()), arb(H.mid())
    at_mid = model.value(mm, hm, *other)
    plain = model.value(M, H, *other)
    if M.rad() == 0 and H.rad() == 0:
        return at_mid
    gm = model.d_mass(M, H, *other)
    gh = model.d_height(M, H, *other)
    out = []
    for v0, vp, a, b in zip(at_mid, plain, gm, gh):
        mv = v0 + arb(a) * (M - mm) + arb(b) * (H - hm)
        try:
            out.append(mv.intersection(vp))
        except ValueError:          # disjoint: impossible for two enclosures of one range
            out.append(mv)
    return out


def _horner(coefs, x):
    out = coefs[0] * 1
    for c in coefs[1:]:
        out = out * x + c
    return out


def _krawczyk(coefs, dcoefs, x0):
    """A disc holding a root of every polynomial of the ball family (K(X) within X), or None."""
    dm = complex(sum(float(c.mid()) * x0 ** (len(dcoefs) - 1 - k) for k, c in enumerate(dcoefs)))
    if dm == 0 or not math.isfinite(abs(dm)):
        return None
    y = acb(1 / dm)
    X0 = acb(x0.real, x0.imag)
    px = _horner(coefs, X0)
    base = X0 - y * px
    r = max(4 * abs(1 / dm) * float(px.rad()), 1e-13 * max(1.0, abs(x0)))
    for _ in range(12):
        X = acb(arb(x0.real, r), arb(x0.imag, r))
        KX = base + (1 - y * _horner(dcoefs, X)) * (X - X0)
        if KX.is_finite() and X.contains(KX):
            return KX
        r *= 4
    return None


class _Plant:
    """The sampled plant's poles mu_i and weights w_i over one cell (or at one point)."""

    __slots__ = ("terms", "ok")

    def __init__(self, terms):
        self.terms = terms
        self.ok = terms is not None


def _isolated_roots(den, dden):
    """Disjoint Krawczyk discs (acb), one root of every member of the ball family D each, or None."""
    roots = []
    for x0 in np.roots([float(x.mid()) for x in den]):
        X = _krawczyk(den, dden, complex(x0))
        if X is None:
            return None
        roots.append(X)
    for i in range(len(roots)):
        for j in range(i):
            if roots[i].overlaps(roots[j]):
                return None
    return roots


# --------------------------------------------------------------------------- the plant's sum as a series
#
# With N constant (b: the plant's relative degree is two, G(s) = b s / D(s)), the sum of the pulse
# transfer function is, exactly,
#
#     S(z) = sum_i w_i / (z - mu_i) = b sum_i phi(lambda_i) / D'(lambda_i) = b phi[lambda_1, lambda_2, lambda_3],
#     phi(lambda) = exp(lambda (Ts - f)) / (z - exp(lambda Ts)),
#
# the second divided difference of phi at the roots of D.  Expanded about a fixed real c0,
# phi(c0 + y) = sum_j phi_j y^j, the divided difference of y^j at the shifted roots y_i = lambda_i - c0
# is h_(j-2)(y_1, y_2, y_3), the complete homogeneous symmetric polynomial, whose recurrence has the
# coefficients of Q(y) = D(c0 + y) = y^3 + q2 y^2 + q1 y + q0: h_k = -q2 h_(k-1) - q1 h_(k-2) - q0 h_(k-3).
# So S = b sum_(j >= 2) phi_j h_(j-2): no root and no difference of nearly equal terms.  The sum over
# the roots cancels (sum_i c_i = sum_i c_i lambda_i = 0 for the step response's residues c_i), and
# its enclosure over a cell is wider than S by that cancellation (several hundred times at high
# frequencies); the series' is not.  The tail after J terms is bounded by Cauchy's estimate
# |phi_j| <= M rho^-j (M >= |phi| on the disc |y| <= rho, inside the region where phi is
# analytic: the nearest zero of z - exp(lambda Ts) lies at distance >= theta / Ts from the real
# axis; that the ball evaluation of phi on a square holding the disc is finite checks it) and
# |h_k| <= C(k + 2, 2) r^k (r >= every |y_i|):
#
#     |sum_(j > J) phi_j h_(j-2)| <= M rho^-2 sum_(k > J - 2) C(k + 2, 2) x^k,  x = r / rho < 1,
#
# where the terms t_k = C(k + 2, 2) x^k of that sum fall by at least the ratio q = x (K + 3) / (K + 1)
# from k = K = J - 1 on, so that the sum is at most t_K / (1 - q) when q < 1.  The derivatives of S
# are series of the same kind: dS/dz with psi = d phi / dz = -phi / (z - exp(lambda Ts)) (its own
# Cauchy bound M'), and dS/dx for x = load mass, h_b with (db/dx) sum phi_j h_(j-2) + b sum phi_j
# dh_(j-2)/dx, dh_k/dx from the recurrence differentiated and, for the tail,
# |dh_k/dx| <= k C(k + 2, 2) r^(k-1) L (L >= every |d lambda_i / dx|).
# (de Boor, "Divided differences", Surveys in Approximation Theory 1 (2005), 46-69: the divided
# difference of monomials; Henrici, Applied and Computational Complex Analysis I, 1974, section
# 2.2: Cauchy's estimate.)

#: Taylor coefficients phi_0 .. phi_J of the series.
_SERIES_TERMS = 64
#: The disc of Cauchy's estimate has radius rho = min(_SERIES_RADIUS theta_lo / Ts, _SERIES_REACH r0)
#: (r0: the largest |lambda_i - c0| at the box centre), and |phi| is bounded on the square around it
#: (corners at rho sqrt 2 < theta_lo / Ts from c0, inside the region where phi is analytic); a disc
#: much wider than the roots' would only loosen M (the ratio r / rho of about 1/3 makes the tail
#: after _SERIES_TERMS terms negligible).
_SERIES_RADIUS = 0.6
_SERIES_REACH = 3.0


def _tail(M, rho, x, factor, k, first):
    """Upper bound (arb) of M rho^-2 factor sum_(i >= k) t_i with t_i = w(i) x^i, where the ratio
    t_(i+1) / t_i = x (i + 3) / (i + 1) (``first`` false, w(i) = C(i + 2, 2)) or x (i + 3) / i
    (``first`` true, w(i) = i C(i + 2, 2)) falls with i, so the sum is at most t_k / (1 - ratio at
    k); None when that ratio is not below 1."""
    q = x * (k + 3) / (k if first else k + 1)
    if not q < 1:
        return None
    w = (k + 2) * (k + 1) // 2 * (k if first else 1)
    t = (M / (rho * rho) * factor * arb(w) * x ** k / (1 - q)).upper()
    return t if t.is_finite() else None


def _disc(v, r):
    """The ball v plus a square of half-width r (it holds the disc of radius r)."""
    return v + acb(arb(0, r), arb(0, r))


@dataclass(frozen=True)
class _SeriesCell:
    """The cell's part of the plant's series: N = b, the columns h_0 .. h_(J-2) and their
    derivatives in load mass and h_b, r >= every |lambda_i - c0| and L >= every |d lambda_i / dx|."""

    b: object
    db: tuple
    h: object
    dh: tuple
    r: object
    L: tuple


def _series_cell(den, num, dden_x, dnum_x, c0, roots):
    """:class:`_SeriesCell` of the cell (module section above) from the coefficients of D and N and
    their derivatives in load mass and h_b (``dden_x``, ``dnum_x``: one list per parameter, D's
    without its leading 1) and the isolated roots of D over it (:func:`_isolated_roots`), or None
    when N is not a constant."""
    if len(num) != 1 or len(den) != 4:
        return None
    n = len(den) - 1
    dden = [arb(n - k) * den[k] for k in range(n)]
    c = arb(c0)
    r = max((lam - c).abs_upper() for lam in roots)
    L = []
    for g in dden_x:                      # d lambda / dx = -(dD/dx)(lambda) / D'(lambda)
        slopes = [(_horner(list(g), lam) / _horner(dden, lam)).abs_upper() for lam in roots]
        L.append(max(slopes))
    a2, a1, a0 = den[1], den[2], den[3]
    q2 = a2 + 3 * c
    q1 = (3 * c + 2 * a2) * c + a1
    q0 = ((c + a2) * c + a1) * c + a0
    h = [arb(1), -q2]
    h.append(-q2 * h[1] - q1)
    while len(h) < _SERIES_TERMS - 1:
        h.append(-q2 * h[-1] - q1 * h[-2] - q0 * h[-3])
    dh = []
    for e2, e1, e0 in dden_x:
        d2, d1, d0 = e2, 2 * c * e2 + e1, (c * e2 + e1) * c + e0
        g = [arb(0), -d2]
        g.append(-d2 * h[1] - q2 * g[1] - d1)
        for k in range(3, len(h)):
            g.append(-d2 * h[k - 1] - q2 * g[k - 1] - d1 * h[k - 2] - q1 * g[k - 2]
                     - d0 * h[k - 3] - q0 * g[k - 3])
        dh.append(acb_mat([[acb(v)] for v in g]))
    return _SeriesCell(num[0], tuple(d[0] for d in dnum_x), acb_mat([[acb(v)] for v in h]), tuple(dh), r,
                       tuple(L))


def _series_arc(z, theta_lo, ts, t_after, c0, reach):
    """(rho, M, phi, M', psi) of the arc whose lowest angle is ``theta_lo`` (module section above):
    the rows phi_2 .. phi_J and psi_2 .. psi_J of phi and of psi = d phi / dz = -exp(lambda (Ts -
    f)) / (z - exp(lambda Ts))^2, M and M' bounds of |phi| and |psi| on the disc of radius rho (at
    most ``reach``); None when the disc is empty or they are not bounded on it."""
    rho = min(_SERIES_RADIUS * theta_lo / ts, reach)
    if not rho > 0:
        return None
    ts_, ta = arb(ts), arb(t_after)
    old = ctx.cap
    ctx.cap = _SERIES_TERMS + 1
    try:
        y = acb_series([acb(c0), 1])
        num, den = (y * ta).exp(), z - (y * ts_).exp()
        phi = num / den
        psi = -phi / den
        rows = [[s_[j] for j in range(2, _SERIES_TERMS + 1)] for s_ in (phi, psi)]
    finally:
        ctx.cap = old
    square = acb(arb(c0, rho), arb(0, rho))
    den = z - (square * ts_).exp()
    bound = (square * ta).exp() / den
    bound_psi = -bound / den
    if not (bound.is_finite() and bound_psi.is_finite() and all(v.is_finite() for row in rows for v in row)):
        return None
    return arb(rho), bound.abs_upper(), acb_mat([rows[0]]), bound_psi.abs_upper(), acb_mat([rows[1]])


def _series_value(cell, arc_data):
    """(S, T): enclosures of the plant's sum S = b T over the piece (module section above), or None
    when the series does not converge there (r >= rho)."""
    rho, M, phi, _, _ = arc_data
    t = _tail(M, rho, cell.r / rho, arb(1), _SERIES_TERMS - 1, False)
    if t is None:
        return None
    T = _disc((phi * cell.h)[0, 0], t)
    return cell.b * T, T


def _series_derivatives(cell, arc_data, T):
    """Enclosures of dS/dz, dS/d(load mass), dS/dh_b over the piece (module section above; T from
    :func:`_series_value`), or None when the series does not converge there."""
    rho, M, phi, Mp, psi = arc_data
    x = cell.r / rho
    k = _SERIES_TERMS - 1
    t = _tail(Mp, rho, x, arb(1), k, False)
    if t is None:
        return None
    out = [cell.b * _disc((psi * cell.h)[0, 0], t)]
    for db, dh, L in zip(cell.db, cell.dh, cell.L):
        t = _tail(M, rho, x, L / cell.r, k, True)
        if t is None:
            return None
        out.append(db * T + cell.b * _disc((phi * dh)[0, 0], t))
    return tuple(out)


def _plant_terms(model, other, M, H, ts, f, grads=False, coefs=None, derivs=None, roots=None):
    """(mu_i, w_i) acb enclosures over the cell, or None when the roots of D are not isolated; with
    ``grads`` also their derivatives in load mass and h_b, ((dmu_i/dm, dw_i/dm), (dmu_i/dh, dw_i/dh)).
    ``coefs``, ``derivs``, ``roots``: the cell's coefficients (:func:`_coefficients`), their
    derivatives in load mass and h_b and the isolated roots of D (:func:`_isolated_roots`), when
    already computed."""
    c = _coefficients(model, other, M, H) if coefs is None else coefs
    n = model.n_den
    den = [arb(1)] + list(c[:n])
    num = list(c[n:])
    dden = [arb(n - k) * den[k] for k in range(n)]
    if roots is None:
        roots = _isolated_roots(den, dden)
    if roots is None:
        return None
    t_after = arb(ts) - arb(f)
    if grads:
        gm, gh = derivs if derivs is not None else (model.d_mass(M, H, *other), model.d_height(M, H, *other))
        gd = [([arb(0)] + list(g[:n]), list(g[n:])) for g in (gm, gh)]
        ddden = [arb((n - k) * (n - k - 1)) * den[k] for k in range(n - 1)]
        dnum = [arb(len(num) - 1 - k) * num[k] for k in range(len(num) - 1)] or [arb(0)]
    out = []
    for lam in roots:
        dp = _horner(dden, lam)
        if not dp.is_finite() or dp.contains(0):
            return None
        nl = _horner(num, lam)
        res = nl / dp
        mu, e = (lam * arb(ts)).exp(), (lam * t_after).exp()
        w = res * e
        if not grads:
            out.append((mu, w))
            continue
        parts = []
        for gden, gnum in gd:
            dl = -_horner(gden, lam) / dp
            gdden = [arb(n - k) * gden[k] for k in range(n)]
            dres = ((_horner(gnum, lam) + _horner(dnum, lam) * dl) / dp
                    - nl * (_horner(gdden, lam) + _horner(ddden, lam) * dl) / (dp * dp))
            parts.append((arb(ts) * mu * dl, (dres + res * t_after * dl) * e))
        out.append((mu, w, tuple(parts)))
    return tuple(out)


def plant_response(parameters, z, ts, tau):
    """``G_d(z)`` of the sampled plant with delay tau at one parameter set (complex float): the
    closed form of this module's docstring, for comparison with :func:`derive.lti.sampling.zoh_delayed`."""
    d, f = split_delay(tau, ts)
    model = _model("nominal")
    other = [arb(getattr(parameters, n)) for n in model.other]
    # the "nominal" rule evaluates the model at load 0: the parameters as they are
    terms = _plant_terms(model, other, arb(0.0), arb(parameters.h_b), ts, f)
    zz = acb(z.real, z.imag)
    g = _plant_value(terms, zz, d)
    return complex(float(g.real.mid()), float(g.imag.mid()))


def _plant_value(terms, z, d):
    s = 0
    for mu, w in terms:
        s = s + w / (z - mu)
    return (z - 1) * s / z ** (d + 1)


# --------------------------------------------------------------------------- the controller

class _Controller:
    """K_d(z) = D + sum_j r_j / (z - zeta_j) in balls, from exact double matrices; and its polynomials."""

    def __init__(self, Kd):
        A, B, C, D = (np.atleast_2d(np.asarray(X, float)) for X in (Kd.A, Kd.B, Kd.C, Kd.D))
        self.n = A.shape[0] if A.size else 0
        self.D = arb(float(D[0, 0]))
        if self.n == 0:
            self.a = acb_poly([1])
            self.b = acb_poly([self.D])
            self.poles, self.res = (), ()
            return
        Am = arb_mat(A.tolist())
        Bm, Cm = arb_mat(B.tolist()), arb_mat(C.tolist())
        ca = Am.charpoly()
        cb = (Am - Bm * Cm).charpoly()
        a = acb_poly([acb(x) for x in ca.coeffs()])
        q = acb_poly([acb(x) for x in (cb - ca).coeffs()])    # C adj(zI - A) B
        self.a = a
        self.b = a * acb(self.D) + q
        try:
            poles = a.roots()
        except ValueError:
            poles = None
        if poles is not None:
            da = a.derivative()
            self.poles = tuple(poles)
            self.res = tuple(q(p) / da(p) for p in poles)
            if any(not (r.is_finite()) for r in self.res):
                self.poles = None
        else:
            self.poles = None
        self._mats = (arb_mat(A.tolist()), Bm, Cm)

    def derivative(self, z):
        """K_d'(z) (nan when the poles were not isolated)."""
        if self.n == 0:
            return acb(0)
        if self.poles is None:
            return acb("nan")
        out = acb(0)
        for p, r in zip(self.poles, self.res):
            out = out - r / ((z - p) * (z - p))
        return out

    def __call__(self, z):
        if self.n == 0:
            return acb(self.D)
        if self.poles is not None:
            out = acb(self.D)
            for p, r in zip(self.poles, self.res):
                out = out + r / (z - p)
            return out
        A, B, C = self._mats
        M = acb_mat(A) * (-1)
        for i in range(self.n):
            M[i, i] = M[i, i] + z
        try:
            x = M.solve(acb_mat(B))
        except ZeroDivisionError:
            return acb("nan")
        return acb(self.D) + (acb_mat(C) * x)[0, 0]


# --------------------------------------------------------------------------- points

def _point_terms(model, other, m, h, ts, f):
    return _plant_terms(model, other, arb(m), arb(h), ts, f)


def _closed_loop_roots(terms, controller, d):
    """Isolated roots of z^(d+1-q) p(z) at one point (acb list), or None when not isolated."""
    zpoly = acb_poly([0, 1])
    aG = zpoly ** (d + 1)
    for mu, _ in terms:
        aG = aG * acb_poly([-mu, 1])
    bG = acb_poly([0])
    for i, (_, w) in enumerate(terms):
        t = acb_poly([w])
        for j, (mu, _) in enumerate(terms):
            if j != i:
                t = t * acb_poly([-mu, 1])
        bG = bG + t
    bG = bG * acb_poly([-1, 1])
    p = aG * controller.a + bG * controller.b
    try:
        return p.roots()
    except ValueError:
        old = ctx.prec
        try:
            ctx.prec = 4 * old
            return p.roots()
        except ValueError:
            return None
        finally:
            ctx.prec = old


def point_spectral_radius(terms, controller, d):
    """``(lo, hi)``: rigorous bounds of the largest root modulus of the loop at one point, or None."""
    roots = _closed_loop_roots(terms, controller, d)
    if roots is None:
        return None
    lo = max(float(r.abs_lower()) for r in roots)
    hi = max(float(r.abs_upper()) for r in roots)
    return math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)


# --------------------------------------------------------------------------- branch and bound

class _Problem:
    def __init__(self, parameter_set, box, Kd, ts, tau):
        self.box = box
        self.ts = float(ts)
        self.tau = float(tau)
        self.d, self.f = split_delay(tau, ts)
        self.model = _model(box.inertia)
        nominal = parameter_set.nominal
        self.other = [arb(getattr(nominal, n)) for n in self.model.other]
        self.K = _Controller(Kd)
        self._Kd, self._nominal, self._K_hi, self._other_hi = Kd, nominal, None, None
        self._cells = {}
        self._points = {}
        self._arcs = {}
        self._arc_series = {}
        self.plant_evals = 0
        # the expansion point of the plant's series: the mean of the roots of D at the box centre
        (m_lo, m_hi), (h_lo, h_hi) = box.bounds
        centre = self.model.value(arb(0.5 * (m_lo + m_hi)), arb(0.5 * (h_lo + h_hi)), *self.other)
        self.c0 = -float(centre[0].mid()) / 3.0
        roots = np.roots([1.0] + [float(c.mid()) for c in centre[:self.model.n_den]])
        # to 3 digits: the disc does not depend on the last bits of a computed root (rigour does not
        # depend on it at all: the cell's own root discs bound the series)
        self.series_reach = float(f"{_SERIES_REACH * float(np.max(np.abs(roots - self.c0))):.3g}")

    def point_terms(self, m, h):
        key = (m, h)
        hit = self._points.get(key)
        if hit is None:
            hit = _point_terms(self.model, self.other, m, h, self.ts, self.f)
            if len(self._points) > 200_000:
                self._points.clear()
            self._points[key] = hit
        return hit

    def cell(self, key):
        """The plant over the cell: terms with gradients, terms at its centre, the cell's offsets from
        its centre, the cell's part of the plant's series (:func:`_series_cell`, or None); not
        ``ok`` when the roots were not isolated."""
        hit = self._cells.get(key)
        if hit is None:
            (m0, m1), (h0, h1) = key
            self.plant_evals += 1
            M, H = _interval(m0, m1), _interval(h0, h1)
            mm, hm = 0.5 * (m0 + m1), 0.5 * (h0 + h1)
            n = self.model.n_den
            coefs = _coefficients(self.model, self.other, M, H)
            derivs = (self.model.d_mass(M, H, *self.other), self.model.d_height(M, H, *self.other))
            den = [arb(1)] + list(coefs[:n])
            roots = _isolated_roots(den, [arb(n - k) * den[k] for k in range(n)])
            over = None if roots is None else _plant_terms(self.model, self.other, M, H, self.ts, self.f, grads=True,
                                                           coefs=coefs, derivs=derivs, roots=roots)
            centre = self.point_terms(mm, hm)
            if over is None or centre is None:
                hit = _Plant(None)
            else:
                series = _series_cell(den, list(coefs[n:]), [list(g[:n]) for g in derivs],
                                      [list(g[n:]) for g in derivs], self.c0, roots)
                flat = tuple((mu, w, p[0][0], p[0][1], p[1][0], p[1][1]) for mu, w, p in over)
                hit = _Plant((flat, centre, M - arb(mm), H - arb(hm), series))
            if len(self._cells) > 200_000:
                self._cells.clear()
            self._cells[key] = hit
        return hit

    def arc(self, a, b):
        """(z, K_d, K_d', (z - 1) z^-(d+1), its derivative, i z, theta - centre) over the arc."""
        key = (a, b)
        hit = self._arcs.get(key)
        if hit is None:
            th = self.theta(a, b)
            z = acb(0, th).exp()
            d = self.d
            zi = 1 / z
            zd = zi ** (d + 1)
            hit = (z, self.K(z), self.K.derivative(z), (z - 1) * zd, zd - (d + 1) * (z - 1) * zd * zi,
                   acb(0, 1) * z, th - arb(0.5 * (a + b)))
            if len(self._arcs) > 200_000:
                self._arcs.clear()
            self._arcs[key] = hit
        return hit

    def arc_series(self, a, b):
        """The arc's part of the plant's series (:func:`_series_arc`), or None."""
        key = (a, b)
        if key not in self._arc_series:
            z = self.arc(a, b)[0]
            hit = (_series_arc(z, a, self.ts, self.ts - self.f, self.c0, self.series_reach)
                   if a > 0 else None)
            if len(self._arc_series) > 200_000:
                self._arc_series.clear()
            self._arc_series[key] = hit
        return self._arc_series[key]

    @staticmethod
    def theta(a, b):
        th = _interval(a, b)
        return th.union(arb.pi()) if b >= math.pi else th

    def point_F(self, m, h, th):
        """1 + G_d K_d at one point (acb ball) or None."""
        terms = self.point_terms(m, h)
        if terms is None:
            return None
        return self.point_F_terms(terms, th)

    def point_F_terms(self, terms, th):
        z, kz, _, pz, _, _, _ = self.arc(th, th)
        S = 0
        for mu, w in terms:
            S = S + w / (z - mu)
        val = 1 + kz * pz * S
        return val if val.is_finite() else None

    def F(self, cell, a, b, enough=math.inf):
        """``(lower, parts, F0)``: a lower bound (arb, exact) of |1 + G_d K_d| over the piece (None when
        none was found), the widths its load mass, h_b and arc contribute to that bound (None when
        it is the plain evaluation's), and 1 + G_d K_d at the centre (:meth:`point_F`;
        :data:`_NOT_EVALUATED` when the piece's plant or controller was not enclosed).

        F(x) lies in F(x0) + sum_j (x_j - x0_j) G_j, G_j the ball of dF/dx_j over the piece (the
        mean-value theorem: the integral of the gradient along the segment stays in the convex
        ball of its values).  The plain evaluation is an enclosure too, and the narrower of the
        two gives |F| >= its abs_lower.  The plant's sum comes from the sum over the roots or,
        where it is narrower, from the series (:func:`_series_value`).  When that bound of
        ||S|| = 1/|F| is above ``enough`` (the piece would be split), the derivatives of the sum
        come from the series too where narrower (:func:`_series_derivatives`), and the radial
        bound (:func:`_radial_lower`) is tried: where |F| is smallest along a direction, dF/dx_j
        is tangential to the circle |F| = const, and its first-order part does not lower |F|."""
        plant = self.cell(cell)
        if not plant.ok:
            return None, None, _NOT_EVALUATED
        over, centre, dm, dh, series = plant.terms
        z, kz, dk, pz, dpz, iz, dt = self.arc(a, b)
        if not (kz.is_finite() and dk.is_finite()):
            return None, None, _NOT_EVALUATED
        F0 = self.point_F_terms(centre, 0.5 * (a + b))
        S = dS = g0 = g1 = 0
        for mu, w, dmu0, dw0, dmu1, dw1 in over:
            r = 1 / (z - mu)
            wr = w * r
            wrr = wr * r
            S = S + wr
            dS = dS - wrr
            g0 = g0 + dw0 * r + dmu0 * wrr
            g1 = g1 + dw1 * r + dmu1 * wrr
        arc_series = self.arc_series(a, b) if series is not None else None
        value = _series_value(series, arc_series) if arc_series is not None else None
        if value is not None and value[0].is_finite() and _radius(value[0]) < _radius(S):
            S = value[0]
        offsets = (dm, dh, dt)

        def bound(S, dS, g0, g1, radial):
            G = pz * S
            kp = kz * pz
            grads = (kp * g0, kp * g1, iz * (dk * G + kz * (dpz * S + pz * dS)))
            terms = tuple(g * o for g, o in zip(grads, offsets))
            plain = 1 + kz * G
            if F0 is None:
                return (plain.abs_lower() if plain.is_finite() else None), None
            mv = F0 + terms[0] + terms[1] + terms[2]
            if not mv.is_finite():
                return (plain.abs_lower() if plain.is_finite() else None), None
            parts = (float(terms[0].abs_upper()), float(terms[1].abs_upper()), float(terms[2].abs_upper()))
            best = mv if (not plain.is_finite() or _width(mv) <= _width(plain)) else plain
            lower = best.abs_lower()
            if radial:
                found = _radial_lower(F0, grads, offsets)
                if found is not None and found[0] > lower:
                    lower, parts = found
            return lower, parts

        lower, parts = bound(S, dS, g0, g1, False)
        if _s_bound(lower) <= enough or F0 is None:
            return lower, parts, F0
        derivs = _series_derivatives(series, arc_series, value[1]) if value is not None else None
        if derivs is not None:
            dS, g0, g1 = (new if new.is_finite() and _radius(new) < _radius(old) else old
                          for new, old in zip(derivs, (dS, g0, g1)))
        tight, tight_parts = bound(S, dS, g0, g1, True)
        if tight is not None and (lower is None or tight > lower):
            lower, parts = tight, tight_parts
        return lower, parts, F0

    def point_radius(self, m, h):
        """Rigorous bounds of the spectral radius at one point: the loop's roots isolated from
        enclosures computed at POINT_PRECISION bits (the roots near z = 1 cluster; at 53 bits their
        discs would be some 1e-4 wide)."""
        with _precision(POINT_PRECISION):
            if self._K_hi is None:
                self._K_hi = _Controller(self._Kd)
                self._other_hi = [arb(getattr(self._nominal, n)) for n in self.model.other]
            terms = _point_terms(self.model, self._other_hi, m, h, self.ts, self.f)
            if terms is None:
                return None
            return point_spectral_radius(terms, self._K_hi, self.d)


#: :meth:`_Problem.F`'s value at the piece's centre when it did not evaluate it.
_NOT_EVALUATED = object()


def _radial_lower(F0, grads, offsets):
    """``(lower, parts)``: |F| >= lower on the piece from the component of F along F(x0), or None.

    With u = conj(F(x0)) (the ball's midpoint), for every x of the piece
    Re(u F(x)) >= Re(u F0) - sum_j max |x_j - x0_j| max |Re(u G_j)|, and |F(x)| >= Re(u F(x)) / |u|:
    the parts of the gradients orthogonal to F(x0) drop out.  Every step is a ball operation, and
    the bound is the lower end of the resulting ball (rigorous).  ``parts`` are the terms of the
    sum (relative to |u|), the widths each dimension contributes."""
    c = complex(float(F0.real.mid()), float(F0.imag.mid()))
    if c == 0 or not math.isfinite(abs(c)):
        return None
    u = acb(c.real, -c.imag)
    val = (u * F0).real
    terms = [(u * g).real.abs_upper() * o.abs_upper() for g, o in zip(grads, offsets)]
    for t in terms:
        val = val - t
    lo = val.lower()
    if not lo > 0:
        return None
    return (lo / abs(u).upper()).lower(), tuple(float(t) / abs(c) for t in terms)


def _s_bound(lower):
    """Upper bound of 1/|F| from a lower bound (arb) of |F| (inf when it is None or not positive)."""
    if lower is None or not lower > 0:
        return math.inf
    return math.nextafter(float((1 / lower).upper()), math.inf)


def _s_point(F):
    """Lower bound of 1/|F| at a point."""
    if F is None:
        return math.nan
    hi = F.abs_upper()
    if not hi.is_finite() or not hi > 0:
        return math.nan
    return math.nextafter(float((1 / hi).lower()), -math.inf)


def _radius(v):
    """The half-widths of a complex ball, real plus imaginary."""
    return float(v.real.rad()) + float(v.imag.rad())


def _width(F):
    if F is None:
        return math.inf
    return float(F.abs_upper()) - float(F.abs_lower())


def certify_box(K, parameter_set, spec, box=None, rtol=DEFAULT_RTOL, max_pieces=DEFAULT_MAX_PIECES,
                time_limit=None, seeds=(), progress=None, probe_points=True):
    """``cert = certify_box(K, ps, spec)``: prove the sampled loop Schur stable over the whole load box.

    Parameters
    ----------
    K : control.StateSpace
        The controller U = K (r - alpha): discrete with dt = ``spec.ts`` (taken as it is), or
        continuous (discretised by :func:`synth.fixed.sampled.discrete_controller`).
    parameter_set : ParameterSet
        The vehicle; its load box (:func:`derive.loadbox.load_box_of`) unless ``box`` is given.
    spec : SampledSpec
        Sampling time and computation delay (:func:`synth.fixed.sampled.sampled_spec`).
    box : LoadBox, optional
        Another box (same nominal vehicle).
    rtol : float
        The ||S|| bound is refined until S_upper <= S_lower (1 + rtol) (or the budget ends).
    max_pieces, time_limit : int, float or None
        Budget of the branch and bound: pieces evaluated, and seconds (None: no time limit, the
        default, so that the verdict does not depend on the machine's speed).
    seeds : sequence of (load_mass, h_b) or (load_mass, h_b, theta)
        Points to try first as witnesses and for S_lower (e.g. the grid certificate's worst point
        and the angle theta = omega Ts of its ||S|| peak).
    progress : callable, optional
        Called with a message now and then.
    probe_points : bool
        Check the seeds, the box centre and its corners for an unstable root before the branch
        and bound (False: only the branch and bound looks for a witness, and stability is still
        checked at the centre).

    Returns
    -------
    BoxCertificate

    References
    ----------
    Module docstring.
    """
    from derive.loadbox import load_box_of
    from derive.lti import as_siso
    from synth.fixed.sampled import discrete_controller

    t0 = time.perf_counter()
    box = load_box_of(parameter_set) if box is None else box
    as_siso(K, "controller", time="discrete" if K.dt else "continuous")
    Kd = discrete_controller(K, spec)
    prob = _Problem(parameter_set, box, Kd, spec.ts, spec.tau)
    say = progress or (lambda msg: None)
    (m_lo, m_hi), (h_lo, h_hi) = box.bounds

    def done(proven, witness, s_up, s_lo, cover, evals, reason):
        cells = len({c for c, _ in cover}) if cover else 0
        return BoxCertificate(bool(proven), witness, float(s_up), float(s_lo), cells, len(cover), evals, reason,
                              time.perf_counter() - t0, box, spec.ts, spec.tau)

    # 1. points: the seeds, the box centre and corners; an unstable one is a witness
    peaks = [tuple(map(float, p)) for p in seeds if len(p) == 3]
    points = [tuple(map(float, p[:2])) for p in seeds] + [(0.5 * (m_lo + m_hi), 0.5 * (h_lo + h_hi)), (m_lo, h_lo), (m_lo, h_hi),
                            (m_hi, h_lo), (m_hi, h_hi)]
    centre = points[len(seeds)]
    for m, h in (points if probe_points else ()):
        w = _witness_at(prob, m, h)
        if w is not None:
            return done(False, w, math.inf, math.nan, (), 0, "unstable at a point of the box")
    rc = prob.point_radius(*centre)
    if rc is not None and rc[0] > 1.0:
        return done(False, Witness(centre[0], centre[1], 0.5 * (rc[0] + rc[1])), math.inf, math.nan, (), 0,
                    "unstable at the box centre")
    if rc is None or not rc[1] < 1.0:
        return done(False, None, math.inf, math.nan, (), 0,
                    "stability at the box centre not decided by the isolated roots"
                    if rc is None else "not stable at the box centre")

    # 2. the cover
    s_lower = 0.0
    arcs0 = np.linspace(0.0, math.pi, _INITIAL_ARCS + 1)
    ms = np.linspace(m_lo, m_hi, _INITIAL_CELLS + 1) if m_hi > m_lo else np.array([m_lo, m_lo])
    hs = np.linspace(h_lo, h_hi, _INITIAL_CELLS + 1) if h_hi > h_lo else np.array([h_lo, h_lo])
    ms[-1], hs[-1] = m_hi, h_hi
    arcs0[-1] = math.pi
    span_m, span_h = max(m_hi - m_lo, 1e-300), max(h_hi - h_lo, 1e-300)
    heap = []
    count = [0]

    def push(cell, a, b):
        # a piece whose bound is below the stopping level now is never split (that level only
        # rises): its cheap bound is enough
        lower, parts, F0 = prob.F(cell, a, b, enough=s_lower * (1 + rtol))
        count[0] += 1
        ub = _s_bound(lower)
        heapq.heappush(heap, (-ub, count[0], cell, a, b, parts, F0))
        return ub

    def point_value(m, h, th, F=_NOT_EVALUATED):
        """1 + G_d K_d at the point (``F`` when it was evaluated already); S_lower takes its 1/|F|."""
        nonlocal s_lower
        if F is _NOT_EVALUATED:
            F = prob.point_F(m, h, th)
        v = _s_point(F)
        if math.isfinite(v) and v > s_lower:
            s_lower = v
        return F

    cells = [((float(ms[i]), float(ms[i + 1])), (float(hs[j]), float(hs[j + 1])))
             for i in range(len(ms) - 1) for j in range(len(hs) - 1)]
    for cell in _enclosed_cells(prob, cells, span_m, span_h):
        for k in range(len(arcs0) - 1):
            push(cell, float(arcs0[k]), float(arcs0[k + 1]))
    for m, h in points:
        for th in arcs0:
            point_value(m, h, float(th))
    for m, h, th in peaks:
        for k in np.linspace(-1e-3, 1e-3, 9):
            point_value(m, h, min(max(th * (1 + k), 0.0), math.pi))
    last_note = time.perf_counter()
    checked = set()
    while True:
        neg, _, cell, a, b, parts, F0 = heap[0]
        ub = -neg
        if math.isfinite(ub) and ub <= s_lower * (1 + rtol):
            break
        if count[0] >= max_pieces or (time_limit is not None and time.perf_counter() - t0 > time_limit):
            break
        heapq.heappop(heap)
        (m0, m1), (h0, h1) = cell
        mm, hm, tm = 0.5 * (m0 + m1), 0.5 * (h0 + h1), 0.5 * (a + b)
        Fp = point_value(mm, hm, tm, F0)      # the piece's centre, evaluated when it was pushed
        small = max((m1 - m0) / span_m, (h1 - h0) / span_h) <= _CHECK_CELL
        if not math.isfinite(ub) and (Fp is None or Fp.contains(0) or small) and cell not in checked:
            # a root may cross the circle in this cell: an unstable point lies next to it
            checked.add(cell)
            w = _witness_search(prob, cell, full=Fp is None or Fp.contains(0))
            if w is not None:
                return done(False, w, math.inf, math.nan, (), count[0], "unstable inside the box")
        cell_small = (m1 - m0) / span_m < _MIN_CELL and (h1 - h0) / span_h < _MIN_CELL
        arc_small = b - a < _MIN_ARC
        if cell_small and arc_small:
            heapq.heappush(heap, (neg, 0, cell, a, b, parts, F0))
            w = _witness_search(prob, cell)
            return done(False, w, math.inf, math.nan, (), count[0],
                        "a closed-loop root on the unit circle could not be excluded at the resolution limit")
        # split the dimension that makes the largest part of the ball's width (the longer side of
        # the cell when the cell's plant was not enclosed)
        if parts is None:
            parts = (math.inf, math.inf, 0.0) if not arc_small else (math.inf, math.inf, -1.0)
            if prob.cell(cell).ok:
                parts = (0.0, 0.0, 1.0)
        pm, ph, pt = parts
        if cell_small:
            pm = ph = -1.0
        if arc_small:
            pt = -1.0
        if pt >= max(pm, ph):
            push(cell, a, tm)
            push(cell, tm, b)
        else:
            for c in _halves(cell, (pm >= ph) if math.isfinite(pm + ph)
                             else (m1 - m0) / span_m >= (h1 - h0) / span_h):
                push(c, a, b)
        if progress is not None and time.perf_counter() - last_note > 10:
            last_note = time.perf_counter()
            say(f"box proof: {count[0]} pieces, ||S|| bound {-heap[0][0]:.4g}, found {s_lower:.4g}")
    cover = [(c, (a, b)) for _, _, c, a, b, _, _ in heap]
    top = -heap[0][0]
    if not math.isfinite(top):
        w = _witness_search(prob, heap[0][2])
        reason = ("budget exhausted before a closed-loop root on the unit circle was excluded everywhere "
                  f"({count[0]} pieces evaluated)")
        return done(False, w, math.inf, math.nan if w else s_lower, (), count[0],
                    "unstable inside the box" if w else reason)
    return done(True, None, top, s_lower, cover, count[0], "")


def _enclosed_cells(prob, cells, span_m, span_h):
    """The cells, each split (its longer side relative to the box halved, as the branch and bound
    splits a cell whose plant is not enclosed) until the plant over it is enclosed
    (:meth:`_Problem.cell`), down to :data:`_CHECK_CELL` of the box: the initial cover's pieces
    start from cells whose plant is enclosed, instead of each of their arcs splitting the cell."""
    out = []
    todo = list(reversed(cells))
    while todo:
        cell = todo.pop()
        (m0, m1), (h0, h1) = cell
        if prob.cell(cell).ok or max((m1 - m0) / span_m, (h1 - h0) / span_h) <= _CHECK_CELL:
            out.append(cell)
            continue
        todo.extend(reversed(_halves(cell, (m1 - m0) / span_m >= (h1 - h0) / span_h)))
    return out


def _halves(cell, in_mass):
    """The two halves of the cell, split in load mass (``in_mass``) or in h_b."""
    (m0, m1), (h0, h1) = cell
    if in_mass:
        mm = 0.5 * (m0 + m1)
        return ((m0, mm), (h0, h1)), ((mm, m1), (h0, h1))
    hm = 0.5 * (h0 + h1)
    return ((m0, m1), (h0, hm)), ((m0, m1), (hm, h1))


def _witness_at(prob, m, h):
    r = prob.point_radius(m, h)
    if r is not None and r[0] > 1.0:
        return Witness(float(m), float(h), float(0.5 * (r[0] + r[1])))
    return None


def _float_radius(prob, m, h):
    """Largest |z| of the loop's roots at (m, h), in floating point (a search aid, not a proof)."""
    terms = _point_terms(prob.model, prob.other, float(m), float(h), prob.ts, prob.f)
    if terms is None:
        return math.inf
    roots = _closed_loop_roots(terms, prob.K, prob.d)
    if roots is None:
        return math.inf
    return max(float(r.abs_upper()) for r in roots)


def _witness_search(prob, cell, full=True, n=5):
    """An unstable point in or near the cell: its corners and centre, then (``full``) a small grid of
    the cell and a bounded search for the largest spectral radius around it."""
    import scipy.optimize
    (m0, m1), (h0, h1) = cell
    (bm0, bm1), (bh0, bh1) = prob.box.bounds
    quick = [(0.5 * (m0 + m1), 0.5 * (h0 + h1)), (m0, h0), (m0, h1), (m1, h0), (m1, h1)]
    for m, h in quick:
        w = _witness_at(prob, m, h)
        if w is not None:
            return w
    if not full:
        return None
    best = None
    for m in np.linspace(m0, m1, n):
        for h in np.linspace(h0, h1, n):
            w = _witness_at(prob, float(m), float(h))
            if w is not None:
                return w
            r = _float_radius(prob, m, h)
            if best is None or r > best[0]:
                best = (r, float(m), float(h))
    # widen to a neighbourhood of the cell and maximise the spectral radius
    dm, dh = max(m1 - m0, 1e-6 * (bm1 - bm0)), max(h1 - h0, 1e-6 * (bh1 - bh0))
    lo = (max(bm0, m0 - dm), max(bh0, h0 - dh))
    hi = (min(bm1, m1 + dm), min(bh1, h1 + dh))
    res = scipy.optimize.minimize(lambda v: -_float_radius(prob, *v), [best[1], best[2]], method="Powell",
                                  bounds=list(zip(lo, hi)), options={"maxfev": 60, "xtol": 1e-9})
    m, h = (float(min(max(v, l), u)) for v, l, u in zip(res.x, lo, hi))
    return _witness_at(prob, m, h)


# --------------------------------------------------------------------------- grid first, then the proof

def prove_sampled_loop(K, parameter_set, spec, box=None, progress=None, **options):
    """``grid, cert = prove_sampled_loop(K, ps, spec)``: the grid certificate, then the proof over the box.

    The grid (:func:`synth.fixed.sampled.certify_sampled`: the load cases, a dense grid of the
    box and a local search) is the fast first pass; its worst point and the frequency of its
    ||S|| peak (or, when it found an unstable loop, that point) seed :func:`certify_box`, which
    checks an unstable point with isolated roots and returns it as the witness.

    Returns
    -------
    (WorstCase, BoxCertificate)
    """
    import dataclasses

    from derive.loadbox import case_coordinates, load_box_of
    from synth.fixed.sampled import SampledContext, certify_sampled, discrete_controller

    if box is not None:
        parameter_set = dataclasses.replace(parameter_set, load_box=box)
    box = load_box_of(parameter_set)
    say = progress or (lambda msg: None)
    say("box proof: the grid certificate (load cases, box grid, local search)")
    # the context's controller structure is for designs; the certificate does not read it
    ctx = SampledContext(parameter_set, spec, order=1)
    Kd = discrete_controller(K, spec)
    wc, _ = certify_sampled(Kd, ctx, margins=False)
    p = ctx.named.get(wc.S_plant)
    if p is not None and p.point:
        point = p.point
    else:
        case = next(c for c in parameter_set.cases if c.name == wc.S_plant)
        point = case_coordinates(parameter_set.nominal, case.parameters)
    seeds = [tuple(point) + ((wc.S_frequency * spec.ts,) if math.isfinite(wc.S_frequency) else ())]
    if not box.contains(*point):        # a load case outside a box given here
        seeds = []
    say("box proof: branch and bound over the continuous box")
    return wc, certify_box(Kd, parameter_set, spec, box=box, seeds=seeds, progress=progress, **options)
