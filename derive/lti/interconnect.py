"""The one builder of the feedback interconnection U = K (r - alpha).

Sign convention (ARCHITECTURE.md): the controller sees the error
e = r - y, u = K e, negative feedback, loop L = G K.  With plant
(A, B, C, D), state x, and controller (A_k, B_k, C_k, D_k), state x_k, the
algebraic loop u = C_k x_k + D_k (r - C x - D u) is solved once with
R = (I + D_k D)^-1, and

    A_cl = [[A - B R D_k C,            B R C_k          ],
            [-B_k (C - D R D_k C),     A_k - B_k D R C_k]],

which for a strictly proper plant (D = 0) is the familiar
[[A - B D_k C, B C_k], [-B_k C, A_k]].  Every eigenvalue of A_cl is a pole
of the interconnection, hidden modes included.  The same matrices serve
continuous and discrete time (x' or x[k+1]).

:func:`closed_loop_matrix` works on plain arrays with any leading batch
dimensions (numpy broadcasting: many plants, many controllers, or both), for
the load-box search and the seeds of the fixed-structure search;
:func:`closed_loop_system` gives the ``control.StateSpace`` from r to
(alpha, e, U), i.e. (T, S, KS).

References
----------
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed.,
Wiley 2005, section 4.7 (internal stability of the feedback loop).
"""

from __future__ import annotations

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.lti.siso import as_siso

__all__ = ["closed_loop_matrix", "closed_loop_system", "closed_loop_poles", "sort_poles"]


_ILL_POSED = "closed loop: I + D_k D is singular (expected a well-posed loop: 1 + D_k D_G != 0)"


def _gains(D, Dk, Ck):
    """R D_k and R C_k with R = (I + D_k D)^-1 (batched); InputError when I + D_k D is singular."""
    den = np.eye(Dk.shape[-2]) + Dk @ D
    if den.shape == (1, 1):   # one loop, SISO: the determinant and the inverse are the entry and 1/entry
        if abs(den[0, 0]) < 1e-12:
            raise InputError(_ILL_POSED)
        R = 1.0 / den
        return R @ Dk, R @ Ck
    if np.any(np.abs(np.linalg.det(den)) < 1e-12):
        raise InputError(_ILL_POSED)
    R = np.linalg.inv(den)
    return R @ Dk, R @ Ck


def closed_loop_matrix(A, B, C, D, Ak, Bk, Ck, Dk):
    """``A_cl = closed_loop_matrix(A, B, C, D, Ak, Bk, Ck, Dk)``: state matrix of U = K (r - y).

    Parameters
    ----------
    A, B, C, D : array_like
        Plant matrices, shapes (..., n, n), (..., n, m), (..., p, n), (..., p, m).
    Ak, Bk, Ck, Dk : array_like
        Controller matrices (input e = r - y, output u), shapes (..., nk, nk),
        (..., nk, p), (..., m, nk), (..., m, p); ``nk`` may be 0 (static gain).

    Returns
    -------
    numpy.ndarray
        Shape (..., n + nk, n + nk), states [x, x_k]; the leading dimensions
        are those of all arguments broadcast together.

    Raises
    ------
    InputError
        If the loop is ill-posed (I + D_k D singular).

    References
    ----------
    Skogestad & Postlethwaite (2005), section 4.7.
    """
    A, B, C, D, Ak, Bk, Ck, Dk = (np.asarray(m, dtype=float) for m in (A, B, C, D, Ak, Bk, Ck, Dk))
    Dr, Cr = _gains(D, Dk, Ck)
    blocks = ((A - B @ Dr @ C, B @ Cr), (-Bk @ (C - D @ Dr @ C), Ak - Bk @ (D @ Cr)))
    if all(b.ndim == 2 for row in blocks for b in row):   # one loop (the load-box searches): no broadcasting
        n = A.shape[0]
        out = np.empty((n + Ak.shape[0],) * 2)
        out[:n, :n], out[:n, n:] = blocks[0]
        out[n:, :n], out[n:, n:] = blocks[1]
        return out
    lead = np.broadcast_shapes(*(b.shape[:-2] for row in blocks for b in row))
    rows = [np.concatenate([np.broadcast_to(b, lead + b.shape[-2:]) for b in row], axis=-1)
            for row in blocks]
    return np.concatenate(rows, axis=-2)


def closed_loop_system(plant, controller):
    """``T_all = closed_loop_system(plant, controller)``: the loop from r to (alpha, e, U).

    Parameters
    ----------
    plant : control.StateSpace
        SISO, U -> alpha.
    controller : control.StateSpace
        SISO, e = r - alpha -> U, same time domain (and sampling time) as the plant.

    Returns
    -------
    control.StateSpace
        One input ``r``, outputs ``["alpha", "e", "U"]`` (transfer functions
        T, S and KS), state matrix :func:`closed_loop_matrix`, states
        [plant, controller]; the plant's ``dt``.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 2.2 (S, T, KS of the one-degree-of-freedom loop).
    """
    A, B, C, D = as_siso(plant, "plant", time="any")
    Ak, Bk, Ck, Dk = as_siso(controller, "controller", time="any")
    if (plant.dt or 0) != (controller.dt or 0):
        raise SystemTypeError(f"controller: expected the plant's time domain (dt = {plant.dt}) "
                              f"but found dt = {controller.dt}")
    Dr, Cr = _gains(D, Dk, Ck)
    Acl = closed_loop_matrix(A, B, C, D, Ak, Bk, Ck, Dk)
    Bcl = np.vstack([B @ Dr, Bk @ (1.0 - D @ Dr)])
    C_alpha = np.hstack([C - D @ Dr @ C, D @ Cr])
    C_u = np.hstack([-Dr @ C, Cr])
    D_alpha = D @ Dr
    Ccl = np.vstack([C_alpha, -C_alpha, C_u])
    Dcl = np.vstack([D_alpha, 1.0 - D_alpha, Dr])
    return ct.ss(Acl, Bcl, Ccl, Dcl, plant.dt if plant.dt is not None else 0,
                 inputs=["r"], outputs=["alpha", "e", "U"])


def sort_poles(poles):
    """``p = sort_poles(poles)``: by real part, then imaginary part, both descending."""
    ev = np.asarray(poles, dtype=complex)
    return ev[np.lexsort((-ev.imag, -ev.real))]


def closed_loop_poles(plant, controller):
    """``poles = closed_loop_poles(plant, controller)``: every eigenvalue of A_cl.

    Sorted by real part (descending), then imaginary part (descending); for a
    discrete-time loop they are the z-plane poles.

    References
    ----------
    Skogestad & Postlethwaite (2005), section 4.7.
    """
    return sort_poles(np.linalg.eigvals(closed_loop_system(plant, controller).A))
