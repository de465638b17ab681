"""Tustin's bilinear map s = c (z - 1)/(z + 1): its constant, the images of the roots and of a realisation.

c = 2/Ts, or c = w0/tan(w0 Ts/2) when prewarped at w0 (the sampled response then equals the
continuous one at w0 exactly).  A root s maps to z = (c + s)/(c - s); the n - m zeros of a
proper K(s) at infinity map to z = -1.  Mapping the continuous roots is exact, where
recomputing the zeros of the discrete matrices scatters a k-fold zero at -1 by about
eps^(1/k).

References
----------
K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997, section 8.2.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.lti.norms import bilinear_to_continuous

__all__ = ["tustin_constant", "tustin_roots", "tustin_matrices", "tustin_preimage"]


def tustin_constant(ts, prewarp=None):
    """``c = tustin_constant(ts, prewarp=None)``: 2/Ts, or w0/tan(w0 Ts/2) prewarped at w0 (rad/s)."""
    return 2.0 / ts if prewarp is None else prewarp / math.tan(prewarp * ts / 2.0)


def tustin_roots(zeros, poles, ts, prewarp=None):
    """``zd, pd = tustin_roots(zeros, poles, ts)``: the Tustin images of a proper K(s)'s roots.

    z = (c + s)/(c - s) for every root, and len(poles) - len(zeros) further zeros at z = -1.
    """
    c = tustin_constant(ts, prewarp)
    zeros, poles = np.asarray(zeros), np.asarray(poles)  # real roots stay real: same rounding as the formula
    zd = (c + zeros) / (c - zeros)
    pd = (c + poles) / (c - poles)
    return np.concatenate([zd, -np.ones(len(poles) - len(zeros))]), pd


def tustin_matrices(A, B, C, D, ts):
    """``Ad, Bd, Cd, Dd = tustin_matrices(A, B, C, D, ts)``: the Tustin image (c = 2/Ts) of (A, B, C, D).

    The formulas of :func:`scipy.signal.cont2discrete` (``method='bilinear'``, the generalised
    bilinear transform with alpha = 1/2, which :func:`control.sample_system` calls): with
    M = I - A Ts/2, A_d = M^-1 (I + A Ts/2), B_d = M^-1 B Ts, C_d = C M^-1, D_d = D + C B_d / 2,
    each solve of M by LU with partial pivoting (:func:`numpy.linalg.solve`).  For the optimisers,
    which map a small controller some 10^5 times a run: cont2discrete validates its input on every
    call and solves through :func:`scipy.linalg.solve`, which also estimates the condition number,
    about 200 us for a 2-state controller against 40 us here.  Each matrix agrees with
    cont2discrete's within 2 cond(M) 2^(n-1) 3n u relative (u the unit roundoff: both solve the
    same systems by LU with partial pivoting, backward stable with growth at most 2^(n-1); the
    tests check this bound).  A prewarped map is this one applied to A/k, B/k
    (:func:`tustin_constant`).  An exactly singular M (a pole at s = 2/Ts, which has no image)
    raises ``numpy.linalg.LinAlgError``; a nearly singular one gives huge entries: the caller
    decides (the sampled design rejects both).
    """
    A, B, C, D = (np.asarray(M, float) for M in (A, B, C, D))
    eye = np.eye(A.shape[0])
    h = 0.5 * ts
    M = eye - h * A
    Bd = np.linalg.solve(M, ts * B)
    return np.linalg.solve(M, eye + h * A), Bd, np.linalg.solve(M.T, C.T).T, D + 0.5 * (C @ Bd)


def tustin_preimage(Kd):
    """``K = tustin_preimage(Kd)``: the continuous K(s) whose Tustin image at Kd.dt is Kd.

    Inverse of the bilinear map of :func:`control.sample_system` (``method='tustin'``,
    no prewarp): :func:`derive.lti.bilinear_to_continuous` (z = (1 + sigma)/(1 - sigma))
    with sigma = s Ts/2.  Needs no pole of K_d at z = -1.  Checked against
    ``control.sample_system`` in the tests.
    """
    if not isinstance(Kd, ct.StateSpace) or Kd.isctime():
        raise SystemTypeError("tustin_preimage: expected a discrete control.StateSpace")
    ts = float(Kd.dt)
    Ad, Bd, Cd, Dd = (np.asarray(m, float) for m in (Kd.A, Kd.B, Kd.C, Kd.D))
    n = Ad.shape[0]
    if n == 0:
        return ct.ss([], [], [], Dd)
    if np.linalg.cond(Ad + np.eye(n)) > 1e12:
        raise InputError("tustin_preimage: the discrete controller has a pole at z = -1 (no Tustin preimage)")
    # G_c(sigma) = K_d((1 + sigma)/(1 - sigma)); Tustin's z = (1 + s Ts/2)/(1 - s Ts/2): sigma = s Ts/2
    A, B, C, D = bilinear_to_continuous(Ad, Bd, Cd, Dd)
    c = tustin_constant(ts)
    return ct.ss(c * A, c * B, C, D)
