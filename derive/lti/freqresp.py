"""The one evaluation of a state-space transfer function C (s I - A)^-1 B + D.

:func:`evalfr` evaluates it at arbitrary complex points s, batched over the
points and over any leading dimensions of the matrices (many plants at
once); :func:`freqresp` at s = j omega (continuous time) or
z = exp(j omega dt) (discrete time).  Never from polynomial coefficients.

Two methods:

``"solve"`` (default)
    one LU solve of (s I - A) X = B per point, stacked (numpy's batched
    ``linalg.solve``): backward stable for any A; a point exactly at a pole
    gives ``nan``.
``"eig"``
    one eigen-decomposition A = V diag(lambda) V^-1, then
    sum_i (C v_i)(V^-1 B)_i / (s - lambda_i): O(n) per point, for hot loops on
    small systems with well-separated poles (the 3-state plants and weights
    of the fixed-structure search).  It assumes A diagonalisable and well
    conditioned V; it is only accepted for a single system.

References
----------
G. H. Golub, C. F. Van Loan, Matrix Computations, 4th ed., 2013, section 3.4
(LU with partial pivoting) and section 7.1 (eigen-decomposition).
A. J. Laub, "Efficient multivariable frequency response computations",
IEEE TAC 26 (1981) 407-408.
"""

from __future__ import annotations

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError

__all__ = ["evalfr", "freqresp", "frequency_points", "response_gain", "sigma_max", "FREQRESP_METHODS"]

#: Accepted values of ``method``.
FREQRESP_METHODS = ("solve", "eig")


def _matrices(sys):
    if isinstance(sys, ct.StateSpace):
        return tuple(np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if isinstance(sys, (tuple, list)) and len(sys) == 4:
        return tuple(np.asarray(m) for m in sys)
    raise SystemTypeError(f"sys: expected a control.StateSpace or a tuple (A, B, C, D) but found "
                          f"{type(sys).__name__}")


def evalfr(sys, s, method="solve"):
    """``H = evalfr(sys, s, method="solve")``: C (s I - A)^-1 B + D at the complex points s.

    Parameters
    ----------
    sys : control.StateSpace or tuple (A, B, C, D)
        Matrices of shapes (..., n, n), (..., n, m), (..., p, n), (..., p, m);
        leading dimensions are broadcast (a batch of systems).
    s : array_like of complex
        Points, shape (N,) (a scalar is taken as one point).
    method : {"solve", "eig"}
        See the module docstring.

    Returns
    -------
    numpy.ndarray of complex
        Shape (..., N) for a SISO system (p = m = 1), else (..., N, p, m).

    References
    ----------
    Golub & Van Loan (2013), sections 3.4 and 7.1.
    """
    if method not in FREQRESP_METHODS:
        raise InputError(f"method: expected one of {FREQRESP_METHODS} but found {method!r}")
    A, B, C, D = _matrices(sys)
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n, (p, m) = A.shape[-1], D.shape[-2:]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2], C.shape[:-2], D.shape[:-2])
    if n == 0:
        H = np.broadcast_to(D[..., None, :, :].astype(complex), lead + (s.size, p, m)).copy()
    elif method == "eig":
        if lead or p != 1 or m != 1:
            raise InputError("method 'eig': expected a single SISO system")
        ev, V = np.linalg.eig(A)
        cv = (C @ V).ravel()
        bi = np.linalg.solve(V, B).ravel()
        return float(D[0, 0]) + (cv * bi) @ (1.0 / (s[None, :] - ev[:, None]))
    else:
        M = s[:, None, None] * np.eye(n) - A[..., None, :, :]
        rhs = np.broadcast_to(B[..., None, :, :].astype(complex), M.shape[:-1] + (m,))
        try:
            X = np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError:      # a point exactly at a pole: solve point by point
            X = np.full(M.shape[:-1] + (m,), np.nan, dtype=complex)
            for idx in np.ndindex(M.shape[:-2]):
                try:
                    X[idx] = np.linalg.solve(M[idx], rhs[idx])
                except np.linalg.LinAlgError:
                    pass
        H = C[..., None, :, :] @ X + D[..., None, :, :]
    return H[..., 0, 0] if p == 1 and m == 1 else H


def frequency_points(omega, dt=0):
    """``s = frequency_points(omega, dt=0)``: j omega (dt = 0 or None) or exp(j omega dt) (dt > 0; True is 1).

    References
    ----------
    K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997,
    section 2.7 (the frequency response of a sampled system, z = e^{j omega h}).
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    if dt in (0, None, False):
        return 1j * omega
    return np.exp(1j * omega * (1.0 if dt is True else float(dt)))


def freqresp(sys, omega, method="solve", dt=None):
    """``H = freqresp(sys, omega, method="solve")``: the frequency response at omega (rad/s).

    Parameters
    ----------
    sys : control.StateSpace or tuple (A, B, C, D)
        See :func:`evalfr`; a StateSpace's own ``dt`` decides the time domain.
    omega : array_like of float
        Frequencies in rad/s.
    method : {"solve", "eig"}
    dt : float, optional
        Sampling time for a tuple of matrices (0, the default, for continuous time).

    Returns
    -------
    numpy.ndarray of complex
        As :func:`evalfr`, at s = j omega or z = exp(j omega dt).

    References
    ----------
    Astrom & Wittenmark (1997), section 2.7.
    """
    if dt is None:
        dt = sys.dt if isinstance(sys, ct.StateSpace) else 0
    return evalfr(sys, frequency_points(omega, dt), method)


def response_gain(H, siso):
    """``g = response_gain(H, siso)``: largest singular value of each response of :func:`evalfr`.

    |H| for SISO responses (shape (..., N)); the Euclidean norm of the column
    or row for one input or one output; the spectral norm otherwise.
    """
    H = np.asarray(H)
    if siso:                               # (..., N), squeezed by evalfr
        return np.abs(H)
    if 1 in H.shape[-2:]:
        return np.sqrt(np.sum(np.abs(H) ** 2, axis=(-2, -1)))
    return np.linalg.norm(H, 2, axis=(-2, -1))


def sigma_max(sys, omega, method="solve"):
    """``g = sigma_max(sys, omega)``: the largest singular value of the frequency response at omega.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 3.3 (singular values of a transfer matrix).
    """
    D = np.asarray(sys.D if isinstance(sys, ct.StateSpace) else sys[3])
    return response_gain(freqresp(sys, omega, method), D.shape[-2:] == (1, 1))
