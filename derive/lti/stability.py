"""The one stability predicate: every pole of the full interconnection, strictly inside.

ARCHITECTURE.md: a loop is *stable* when every eigenvalue of its state matrix
(plant and controller states, hidden modes included) has real part < 0 in
continuous time, or modulus < 1 in discrete time; strictly, so a pole at
s = 0 (z = 1) is not stable.  Rounding moves a pole on the boundary by about
the backward error of the eigenvalue computation, so a pole within
:func:`stability_tolerance` of the boundary counts as *on* it.

A loop that is not stable is *marginal* when its only boundary poles are
semisimple (geometric = algebraic multiplicity, so those modes stay bounded)
and every other pole is strictly inside, e.g. the printed R15 on the nominal
plant with its hidden pole at s = 0.  Everything else is unstable.

References
----------
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed., 2005,
section 4.7 (internal stability).
G. H. Golub, C. F. Van Loan, Matrix Computations, 4th ed., 2013, section 7.3
(backward error of computed eigenvalues).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from derive.lti.interconnect import sort_poles

_gebal = sla.get_lapack_funcs("gebal", dtype=np.float64)

__all__ = ["Stability", "stability_tolerance", "classify_poles", "is_stable", "abscissa_off_axis"]


def stability_tolerance(A):
    """``tol = stability_tolerance(A)``: distance to the boundary below which a pole counts as on it.

    ``1e-9 * max(1, ||A_bal||_1)`` for the diagonally balanced matrix A_bal
    (``scipy.linalg.matrix_balance``): the backward-error size of the computed
    eigenvalues of a well-conditioned pole.

    References
    ----------
    Golub & Van Loan (2013), section 7.3.
    """
    A = np.asarray(A, float)
    if not A.size:
        return 1e-9
    if A.ndim == 2 and np.isfinite(A).all():
        # LAPACK's xGEBAL (job 'S'), as scipy.linalg.matrix_balance(A, permute=False) calls it,
        # without that wrapper's checks and batching: the same balanced matrix, a third of the cost
        Ab = _gebal(A, scale=1, permute=0)[0]
    else:
        Ab = sla.matrix_balance(A, permute=False)[0]
    return 1e-9 * max(1.0, float(np.linalg.norm(Ab, 1)))


def _semisimple(A, boundary_poles, tol, discrete):
    """Whether the eigenvalues ``boundary_poles`` of A (clustered within 1e3 tol) are semisimple.

    For each cluster centre lambda (projected onto the boundary) with
    algebraic multiplicity m, the nullity of (A - lambda I), from the singular
    values below a relative 1e-8, must be m.
    """
    A = np.asarray(A, float)
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    remaining = list(boundary_poles)
    while remaining:
        lam = remaining[0]
        cluster = [p for p in remaining if abs(p - lam) <= 1e3 * tol]
        remaining = [p for p in remaining if abs(p - lam) > 1e3 * tol]
        centre = complex(np.mean(cluster))
        centre = centre / abs(centre) if discrete else complex(0.0, centre.imag)
        sv = np.linalg.svd(A - centre * np.eye(A.shape[0]), compute_uv=False)
        if int(np.count_nonzero(sv <= 1e-8 * scale)) < len(cluster):
            return False
    return True


@dataclass(frozen=True)
class Stability:
    """Result of :func:`classify_poles`.

    Attributes
    ----------
    poles : tuple of complex
        Every eigenvalue, real part descending (then imaginary part).
    tolerance : float
        :func:`stability_tolerance` of the matrix.
    abscissa : float
        Largest real part (continuous) or modulus (discrete) of the poles.
    stable : bool
        abscissa < -tolerance (continuous) or < 1 - tolerance (discrete).
    boundary_poles : int
        Poles within the tolerance of the imaginary axis (unit circle).
    abscissa_off_boundary : float
        The abscissa of the other poles (-inf, or 0 in discrete time, if none).
    marginal : bool
        Not stable, but only because of semisimple boundary poles.
    """

    poles: tuple
    tolerance: float
    abscissa: float
    stable: bool
    boundary_poles: int
    abscissa_off_boundary: float
    marginal: bool


def classify_poles(A, dt=0, poles=None):
    """``st = classify_poles(A, dt=0)``: stable / marginal / unstable from every eigenvalue of A.

    Parameters
    ----------
    A : array_like
        The full interconnection's state matrix (square; may be empty).
    dt : float or bool
        0 or None for continuous time, else discrete time (the value is not used).
    poles : array_like, optional
        The eigenvalues of A, when already computed.

    Returns
    -------
    Stability

    References
    ----------
    Skogestad & Postlethwaite (2005), section 4.7.
    """
    A = np.asarray(A, float)
    discrete = dt not in (0, None, False)
    ev = sort_poles(np.linalg.eigvals(A) if poles is None else poles)
    tol = stability_tolerance(A)
    if discrete:
        mag = np.abs(ev)
        top = float(np.max(mag)) if mag.size else 0.0
        on = np.abs(mag - 1.0) <= tol
        off = mag[~on]
        top_off = float(np.max(off)) if off.size else 0.0
        stable = bool(top < 1.0 - tol)
        inside_off = top_off < 1.0
    else:
        top = float(np.max(ev.real)) if ev.size else -math.inf
        on = np.abs(ev.real) <= tol
        top_off = _top_off_axis(ev.real, on)
        stable = bool(top < -tol)
        inside_off = top_off < 0
    n_on = int(np.count_nonzero(on))
    marginal = bool(not stable and n_on and inside_off and _semisimple(A, ev[on], tol, discrete))
    return Stability(tuple(complex(p) for p in ev), tol, top, stable, n_on, top_off, marginal)


def _top_off_axis(re, on):
    off = re[~on]
    return float(np.max(off)) if off.size else -math.inf


def abscissa_off_axis(A):
    """``a = abscissa_off_axis(A)``: :attr:`Stability.abscissa_off_boundary` of :func:`classify_poles`
    (continuous time) alone: the largest real part of the eigenvalues beyond the tolerance of the
    imaginary axis, -inf if none; the same eigenvalues and tolerance, without the rest of the
    classification (the order of the poles, the semisimplicity of those on the axis).  For a search
    that evaluates it thousands of times (the load-box search).
    """
    A = np.asarray(A, float)
    re = np.linalg.eigvals(A).real
    return _top_off_axis(re, np.abs(re) <= stability_tolerance(A))


def is_stable(A, dt=0):
    """``ok = is_stable(A, dt=0)``: :attr:`Stability.stable` of :func:`classify_poles`.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 4.7.
    """
    return classify_poles(A, dt).stable
