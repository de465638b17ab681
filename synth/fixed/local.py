"""Approach (b): local nonsmooth polishing of the worst-case H-infinity objective.

The worst case over plants i and grid frequencies w_k of

    f_ik(theta) = |[W_S S_i, W_KS K S_i, W_T T_i](j w_k)|_2
                = sqrt(|W_S y|^2 + (|W_KS|^2 + |W_T G_i|^2) |x|^2) / |y + G_i x|

is a max of smooth functions; it is minimised in epigraph form

    minimise t  subject to  t >= log f_ik(theta)           (objective plants, every k)
                            -abscissa_i(theta)/w0 >= eps    (every design plant)

with SLSQP (analytic gradients of log f_ik; finite differences for the
closed-loop spectral abscissa).  Between rounds the grid is refined at the
exact peak frequencies of every plant (Hamiltonian method), so the grid
maximum converges to the true H-infinity norm.

References
----------
P. Apkarian, D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51 (2006) 71-86.
J. V. Burke, D. Henrion, A. S. Lewis, M. L. Overton, "HIFOO - a MATLAB package for
fixed-order controller design and H-infinity optimization", IFAC ROCOND 2006.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from synth.fixed.core import responses
from synth.fixed.seeds import closed_loop_abscissas

__all__ = ["log_objective_and_gradient", "polish", "controller_pole_radius", "STABILITY_MARGIN"]

#: The stability margin every fixed-structure design keeps on every design plant (the load cases and
#: the load-box samples): closed-loop spectral abscissa <= -STABILITY_MARGIN * w0, w0 the nominal
#: plant's unstable pole.  A loop designed to the bare boundary (abscissa -> 0-) has a pole that
#: rounding can put on either side of it, and a norm that is then finite on one machine and
#: infinite on another; 1e-4 w0 is five orders of magnitude above the eigenvalues' backward error
#: (:func:`derive.lti.stability_tolerance`, 1e-9 ||A||).  Where the optimum lies on the boundary it
#: has a price: the order-1 designs' worst case rises from 74.24 to 74.81 (own vehicle) and from
#: 189.41 to 192.70 (the paper's file), the loops that reached the lower values having a load-box
#: corner at abscissa -2e-6.
STABILITY_MARGIN = 1e-4


def log_objective_and_gradient(theta, struct, fd, rows):
    """(log f, d log f/d theta) on the objective rows ``rows`` (indices into the plant axis).

    Returns arrays of shape (r*k,) and (r*k, n_params).
    """
    x, y = responses(theta, struct, fd)
    G = fd.G[rows]                                     # (r, k)
    WS2 = np.abs(fd.WS) ** 2
    c = np.abs(fd.WKS)[None, :] ** 2 + np.abs(fd.WT[None, :] * G) ** 2
    num = WS2[None, :] * np.abs(y) ** 2 + c * np.abs(x) ** 2
    d = y[None, :] + G * x[None, :]
    den = np.abs(d) ** 2
    n, m = struct.order, struct.num_degree
    pw = np.array([fd.zhat ** j for j in range(max(n, m + 1))])     # (J, k)
    ga = []
    for j in range(n):
        dnum = 2 * WS2[None, :] * np.real(np.conj(y) * pw[j])[None, :]
        dden = 2 * np.real(np.conj(d) * pw[j][None, :])
        ga.append(0.5 * (dnum / num - dden / den))
    for j in range(m + 1):
        dnum = 2 * c * np.real(np.conj(x) * pw[j])[None, :]
        dden = 2 * np.real(np.conj(d) * G * pw[j][None, :])
        ga.append(0.5 * (dnum / num - dden / den))
    f = 0.5 * (np.log(num) - np.log(den))
    J = np.stack(ga, axis=-1)                           # (r, k, p)
    return f.ravel(), J.reshape(-1, J.shape[-1])


def controller_pole_radius(theta, struct):
    """Largest |pole| of the controller in scaled units (eigenvalues of the companion matrix)."""
    a, _ = struct.split(theta)
    n = struct.order
    A = np.zeros((n, n))
    A[:, 0] = -a[::-1]
    if n > 1:
        A[:-1, 1:] = np.eye(n - 1)
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def polish(theta0, struct, w0, plants, fd, eps=STABILITY_MARGIN, maxiter=200, band=np.log(1e3)):
    """theta, history = polish(theta0, struct, w0, plants, fd): SLSQP on the epigraph form.

    Iterates whose controller has a pole beyond a tenth of the grid's top
    frequency are not accepted (the grid could not see their effect).
    ``band``: rows whose log f is more than ``band`` below the current maximum at
    the start are left out (they cannot become active within one round; the
    caller re-runs rounds on refined grids).  Returns the best stabilising
    iterate and the history of grid objective values.
    """
    rows = np.flatnonzero(fd.objective_mask)
    pole_bound = 0.1 * float(np.max(np.abs(fd.zhat)))     # controller poles stay well inside the grid
    theta0 = np.asarray(theta0, float)
    scale = np.abs(theta0) + 1e-2 * max(1.0, float(np.max(np.abs(theta0))))
    f0, _ = log_objective_and_gradient(theta0, struct, fd, rows)
    keep = np.flatnonzero(f0 >= f0.max() - band)
    npar = struct.n_params
    history = []

    def obj(z):
        return z[-1]

    def obj_grad(z):
        g = np.zeros_like(z)
        g[-1] = 1.0
        return g

    def th_of(z):
        return z[:npar] * scale

    def con_perf(z):
        f, _ = log_objective_and_gradient(th_of(z), struct, fd, rows)
        return z[-1] - f[keep]

    def con_perf_jac(z):
        _, J = log_objective_and_gradient(th_of(z), struct, fd, rows)
        return np.hstack([-J[keep] * scale[None, :], np.ones((keep.size, 1))])

    def con_stab(z):
        return -closed_loop_abscissas(th_of(z), struct, w0, plants) - eps

    def con_stab_jac(z):
        th = th_of(z)
        base = closed_loop_abscissas(th, struct, w0, plants)
        Jm = np.zeros((base.size, z.size))
        for j in range(npar):
            h = 1e-7 * scale[j]
            tp = th.copy()
            tp[j] += h
            Jm[:, j] = -(closed_loop_abscissas(tp, struct, w0, plants) - base) / 1e-7
        return Jm

    best = [np.array(theta0, float), float(f0.max())]

    def callback(z):
        f, _ = log_objective_and_gradient(th_of(z), struct, fd, rows)
        val = float(f.max())
        history.append(float(np.exp(val)))
        if (val < best[1] and np.all(con_stab(z) >= -1e-12)
                and controller_pole_radius(th_of(z), struct) <= pole_bound):
            best[0], best[1] = th_of(z).copy(), val

    z0 = np.concatenate([theta0 / scale, [f0.max()]])
    res = scipy.optimize.minimize(
        obj, z0, jac=obj_grad, method="SLSQP",
        constraints=[{"type": "ineq", "fun": con_perf, "jac": con_perf_jac},
                     {"type": "ineq", "fun": con_stab, "jac": con_stab_jac}],
        options={"maxiter": maxiter, "ftol": 1e-9}, callback=callback)
    callback(res.x)
    return best[0], history
