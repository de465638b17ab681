"""The one conversion of a SISO state space to zeros, poles and gain (no polynomials).

Poles are the eigenvalues of A; zeros the invariant zeros (SLICOT AB08ND via
``control.zeros``); the gain k of G(s) = k prod(s - z_i)/prod(s - p_i) is
matched to the state-space response at three points off the real axis and
outside every root (radius 2 (1 + max |root|)), keeping the one whose k is the
most nearly real.  Roots known more exactly (a sampled controller's Tustin
images of the continuous ones) can be given, and then only the gain is matched.
With ``minimal_tol`` a minimal realisation
(``control.minreal``) is taken first, so that cancelling pole-zero pairs are
dropped.

References
----------
A. Emami-Naeini, P. Van Dooren, "Computation of zeros of linear multivariable
systems", Automatica 18 (1982) 415-430 (the algorithm of AB08ND).
"""

from __future__ import annotations

import control as ct
import numpy as np

from derive.errors import InputError
from derive.lti.freqresp import evalfr
from derive.lti.siso import as_siso

__all__ = ["ss_zpk"]


def ss_zpk(sys, minimal_tol=None, what="ss_zpk", zeros=None, poles=None):
    """``zeros, poles, gain = ss_zpk(sys, minimal_tol=None)`` of a SISO state space.

    Continuous or discrete time: the factorisation is of the rational function
    itself (in s, or in z for a discrete system), so the same algebra applies.

    Parameters
    ----------
    sys : control.StateSpace
    minimal_tol : float, optional
        Tolerance of ``control.minreal``, applied first when given.
    what : str
        Name of the system in error messages.
    zeros, poles : array_like of complex, optional
        The roots when they are known more exactly than ``sys`` computes them
        (both or neither): only the gain is matched to ``sys``.  A sampled
        controller's Tustin zeros and poles are the exact images of the
        continuous ones, z = (c + s)/(c - s), with the zeros at infinity at
        z = -1; computed from the discrete matrices, a k-fold zero at -1
        scatters by about eps^(1/k).

    Returns
    -------
    zeros, poles : numpy.ndarray of complex
    gain : float

    References
    ----------
    Emami-Naeini & Van Dooren (1982).
    """
    as_siso(sys, what, time="any")
    if (zeros is None) != (poles is None):
        raise InputError(f"{what}: expected both zeros and poles or neither but found only "
                         f"{'zeros' if poles is None else 'poles'}")
    if zeros is not None:
        zeros, poles = np.asarray(zeros), np.asarray(poles)
        return zeros, poles, (_gain(sys, zeros, poles) if sys.nstates else float(sys.D[0, 0]))
    if minimal_tol is not None and sys.nstates:
        sys = ct.minreal(sys, tol=minimal_tol, verbose=False)
    poles = np.linalg.eigvals(sys.A) if sys.nstates else np.zeros(0, dtype=complex)
    if sys.nstates == 0:
        return np.zeros(0, dtype=complex), poles, float(sys.D[0, 0])
    zeros = np.atleast_1d(np.asarray(ct.zeros(sys), dtype=complex))
    zeros = zeros[np.isfinite(zeros)]
    return zeros, poles, _gain(sys, zeros, poles)


def _gain(sys, zeros, poles):
    """k of sys = k prod(s - z_i)/prod(s - p_i), matched to the response off the real axis."""
    radius = 1.0 + max(np.max(np.abs(poles)), np.max(np.abs(zeros)) if len(zeros) else 0.0)
    best = None
    for angle in (0.37, 0.61, 0.83):  # points off the real axis, outside every root
        s0 = 2.0 * radius * np.exp(1j * np.pi * angle)
        g = evalfr(sys, s0)[0]
        k = g * np.prod(s0 - poles) / np.prod(s0 - zeros)
        if best is None or abs(k.imag) / max(abs(k), 1e-300) < abs(best.imag) / max(abs(best), 1e-300):
            best = k
    return float(best.real)
