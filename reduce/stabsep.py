"""Additive stable/unstable decomposition: ``split = stabsep(sys, eps=None)``.

``G = G_s + G_u`` with ``G_s`` holding every pole with Re < -eps (and the
feedthrough D) and ``G_u`` (strictly proper) every pole with Re >= -eps.
Poles on the imaginary axis therefore count as UNSTABLE (the printed R15 has
a double pole at exactly s = 0).  The default boundary is
``eps = 1e-6 * max(1, spectral radius of A)``: it absorbs the O(sqrt(u ||A||))
spread that rounding gives a double pole at 0 in a general realisation,
while every stable pole of the paper's controllers has Re <= -0.118.

Method: ordered real Schur form (``scipy.linalg.schur``, stable block first),
then the Sylvester equation ``A11 X - X A22 + A12 = 0``
(``scipy.linalg.solve_sylvester``) block-diagonalises A.  Also used for the
"separate the imaginary-axis modes" step of :mod:`reduce.zhou`, with
``split_imaginary_axis``.

References
----------
K. Zhou, J. C. Doyle, K. Glover, Robust and Optimal Control, Prentice Hall
1996 (additive stable/antistable decomposition by block diagonalisation).
G. H. Golub, C. F. Van Loan, Matrix Computations, 4th ed., 2013, section 7.6
(ordered Schur form, Sylvester equation).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg

from derive.lti import as_siso
from derive.errors import ReductionError

__all__ = ["StableSplit", "stabsep", "default_eps", "check_eps", "split_by"]


@dataclass(frozen=True, eq=False)
class StableSplit:
    """``stable + unstable`` equals the input (``stable`` carries D)."""

    stable: ct.StateSpace
    unstable: ct.StateSpace
    eps: float
    sylvester_residual: float

    @property
    def n_unstable(self):
        return int(self.unstable.nstates)


def default_eps(A):
    """``eps = default_eps(A)``: 1e-6 * max(1, spectral radius of A)."""
    A = np.asarray(A, dtype=float)
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    return 1e-6 * max(1.0, rho)


def check_eps(eps, A, who):
    """``eps`` validated (finite, >= 0), or :func:`default_eps` of ``A`` when None."""
    if eps is None:
        return default_eps(A)
    try:
        eps = float(eps)
    except (TypeError, ValueError):
        raise ReductionError(f"{who}: eps: expected a finite number >= 0 but found {eps!r}") from None
    if not np.isfinite(eps) or eps < 0:
        raise ReductionError(f"{who}: eps: expected a finite number >= 0 but found {eps!r}")
    return eps


def split_by(sys, first, who="stabsep", return_transform=False):
    """Block-diagonalise ``sys`` into poles selected by ``first(re, im)`` and the rest.

    Returns ``(sys_first, sys_rest, residual)``; ``sys_first`` carries D.
    With ``return_transform=True`` also ``T``: the original state is
    ``x = T [z_first; z_rest]``.
    """
    A = np.asarray(sys.A, dtype=float)
    B = np.asarray(sys.B, dtype=float)
    C = np.asarray(sys.C, dtype=float)
    D = np.asarray(sys.D, dtype=float)
    n = A.shape[0]
    if n == 0:
        out = (sys, ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1))), 0.0)
        return out + (np.zeros((0, 0)),) if return_transform else out
    T, Z, k = scipy.linalg.schur(A, output="real", sort=lambda re, im: bool(first(re, im)))
    Bt, Ct = Z.T @ B, C @ Z
    A11, A12, A22 = T[:k, :k], T[:k, k:], T[k:, k:]
    if 0 < k < n:
        X = scipy.linalg.solve_sylvester(A11, -A22, -A12)
        res = np.linalg.norm(A11 @ X - X @ A22 + A12) / max(1.0, np.linalg.norm(A12))
    else:
        X = np.zeros((k, n - k))
        res = 0.0
    # x = [[I, X],[0, I]] z  ->  A_new = diag(A11, A22)
    B1 = Bt[:k] - X @ Bt[k:]
    B2 = Bt[k:]
    C1 = Ct[:, :k]
    C2 = Ct[:, :k] @ X + Ct[:, k:]
    g1 = ct.ss(A11, B1, C1, D)
    g2 = ct.ss(A22, B2, C2, np.zeros_like(D))
    if return_transform:
        T = Z @ np.block([[np.eye(k), X], [np.zeros((n - k, k)), np.eye(n - k)]])
        return g1, g2, float(res), T
    return g1, g2, float(res)


def stabsep(sys, eps=None):
    """``split = stabsep(sys, eps=None)``: stable part (Re < -eps) + unstable part.

    Parameters
    ----------
    sys : control.StateSpace
        SISO, continuous time.
    eps : float, optional
        Stability boundary (>= 0); poles with Re >= -eps are unstable.
        Default :func:`default_eps`.

    Returns
    -------
    StableSplit
        ``stable`` (with D) and ``unstable`` (D = 0), ``eps`` used and the
        relative residual of the Sylvester equation.
    """
    as_siso(sys, "stabsep")
    eps = check_eps(eps, sys.A, "stabsep")
    gs, gu, res = split_by(sys, lambda re, im: re < -eps)
    return StableSplit(stable=gs, unstable=gu, eps=eps, sylvester_residual=res)
