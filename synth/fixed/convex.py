"""Approach (a): convex-concave SOCP iteration (cvxpy + Clarabel) with a stability certificate.

For plant i with one unstable pole p_i write the controller K = x/y (y monic of
degree n, scaled variable s_hat = s/w0) and

    Psi_i = (y + G_i x) M_i / F,      M_i = (s - p_i)/(s + p_i),  F = (s_hat + 1)^n.

Psi_i = (y den_i + x num_i)/(F den_i~) with den_i~ the plant denominator with
p_i mirrored, so Psi_i is in RH-inf, Psi_i(inf) = 1, and its zeros in the
closed RHP are exactly the closed-loop poles there.  With
v_i = [W_S y, W_KS x, W_T G_i x]/F (|M_i| = 1) the objective is
gamma_i = sup_w |v_i|/|Psi_i|; v_i and Psi_i are affine in the coefficients
theta.

Around the current controller theta_c the concave |Psi| is bounded below by
its linearisation l_i = Re(conj(Psi_c) Psi)/|Psi_c| <= |Psi|, and one
Dinkelbach step of the resulting generalised fractional program is the SOCP

    minimise tau   s.t.  |v_ik(theta)|/|Psi_c,ik| - gamma_c l_ik(theta)/|Psi_c,ik| <= tau,
                         l_ik(theta)/|Psi_c,ik| >= delta           (all plants, all w_k),
                         |theta - theta_c| <= rho (|theta_c| + 1)   (trust region),

with gamma_c the current grid value.  theta_c is feasible with tau = 0, so
tau* <= 0 and every ratio |v|/|Psi| <= |v|/l <= gamma_c: the grid objective
never increases.  Re(conj(Psi_c) Psi) > 0 on the whole axis means Psi/Psi_c
has a positive real part, hence Psi and Psi_c have the same winding number
and the same number of RHP zeros (none): the closed loop stays stable (the
certificate holds on the grid; stability is re-checked from eigenvalues after
every step and a step is shortened if a grid gap let a pole slip).

The SOCP has npar + 1 <= 8 variables but hundreds of cones and thousands of
certificate rows, of which a handful are active at its optimum; each step is
solved by constraint generation on a few of them
(:mod:`synth.fixed.active_set`), the full problem being solved only when that
does not close.

References
----------
A. Karimi, C. Kammer, "A data-driven approach to robust control of
multivariable systems by convex optimization", Automatica 85 (2017) 227-233.
J.-P. Crouzeix, J. A. Ferland, S. Schaible, "An algorithm for generalized
fractional programs", J. Optim. Theory Appl. 47 (1985) 35-49 (Dinkelbach-type
iteration for a max of ratios).
T. Lipp, S. Boyd, "Variations and extension of the convex-concave procedure",
Optim. Eng. 17 (2016) 263-287.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synth.fixed.active_set import StepSOCP, solve_active_set
from synth.fixed.core import grid_objective
from synth.fixed.seeds import closed_loop_abscissas

__all__ = ["ConvexConcaveProblem", "StepRows", "convex_concave"]


@dataclass(frozen=True)
class StepRows:
    """The numbers of one step's SOCP in theta (npar) and tau.

    SOC rows r (objective plant x frequency): ||V_r theta + v_r|| <= tau + L_r theta + l_r
    (V: (R, 6, npar), v: (R, 6), L: (R, npar), l: (R,));
    certificate rows q (every plant x frequency): S_q theta + s_q >= delta;
    trust region: |theta - center| <= radius (elementwise).  Rows run plant by plant,
    each over the ``n_freq`` grid frequencies in increasing order.
    """

    V: np.ndarray
    v: np.ndarray
    L: np.ndarray
    l: np.ndarray
    S: np.ndarray
    s: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    delta: float
    n_freq: int


class ConvexConcaveProblem:
    """The SOCP of one convex-concave step on a frequency grid: its numbers (:meth:`step_rows`) and solves."""

    def __init__(self, struct, w0, plants, fd, delta=1e-3):
        self.struct, self.w0, self.plants, self.fd = struct, w0, plants, fd
        n, m = struct.order, struct.num_degree
        z = fd.zhat
        K = z.size
        P = len(plants.plants)
        pw = np.array([z ** j for j in range(n + 1)])            # (n+1, K)
        F = (z + 1.0) ** n
        poles = [max(np.linalg.eigvals(p.ss.A).real) for p in plants.plants]
        s = 1j * fd.w
        Mi = np.array([(s - pi) / (s + pi) for pi in poles])     # (P, K)
        phi = Mi / F[None, :]
        npar = struct.n_params
        # Psi_ik = const + dPsi @ theta
        dPsi = np.zeros((P, K, npar), complex)
        for j in range(n):
            dPsi[:, :, j] = pw[j][None, :] * phi
        for j in range(m + 1):
            dPsi[:, :, n + j] = fd.G * pw[j][None, :] * phi
        self.dPsi = dPsi
        self.cPsi = pw[n][None, :] * phi
        # v_ik (3 complex components) for objective plants
        obj = np.flatnonzero(fd.objective_mask)
        self.obj = obj
        R = obj.size * K
        dV = np.zeros((obj.size, K, 3, npar), complex)
        cV = np.zeros((obj.size, K, 3), complex)
        for j in range(n):
            dV[:, :, 0, j] = (fd.WS * pw[j] / F)[None, :]
        cV[:, :, 0] = (fd.WS * pw[n] / F)[None, :]
        for j in range(m + 1):
            dV[:, :, 1, n + j] = (fd.WKS * pw[j] / F)[None, :]
            dV[:, :, 2, n + j] = fd.WT[None, :] * fd.G[obj] * (pw[j] / F)[None, :]
        self.dV = dV.reshape(R, 3, npar)
        self.cV = cV.reshape(R, 3)
        self.R, self.K, self.P = R, K, P
        self.npar, self.delta = npar, delta
        self._full = None
        self.last_info = None

    def step_rows(self, theta_c, gamma_c, rho):
        """rows = step_rows(theta_c, gamma_c, rho): the numbers of the step's SOCP (:class:`StepRows`)."""
        Psi_c = self.cPsi + self.dPsi @ theta_c                 # (P, K)
        a = np.abs(Psi_c)
        u = np.conj(Psi_c) / a ** 2                             # l/|Psi_c| = Re(u Psi)
        Lrow = np.real(u[:, :, None] * self.dPsi)               # (P, K, npar)
        lrow = np.real(u * self.cPsi)
        ao = a[self.obj].reshape(-1)                            # (R,)
        dV = self.dV / ao[:, None, None]
        cV = self.cV / ao[:, None]
        V6 = np.concatenate([dV.real, dV.imag], axis=1)         # (R, 6, npar)
        c6 = np.concatenate([cV.real, cV.imag], axis=1)
        return StepRows(V=V6, v=c6, L=gamma_c * Lrow[self.obj].reshape(self.R, -1),
                        l=gamma_c * lrow[self.obj].reshape(-1),
                        S=Lrow.reshape(-1, Lrow.shape[-1]), s=lrow.reshape(-1),
                        center=np.array(theta_c, float), radius=rho * (np.abs(theta_c) + 1.0),
                        delta=self.delta, n_freq=self.K)

    def solve_full(self, rows):
        """theta, tau = solve_full(rows): the SOCP on every row (None, inf when the solver fails).

        :class:`synth.fixed.active_set.StepSOCP` on all cones and certificate rows,
        built on first use.  An optimal_inaccurate solution is returned like an optimal
        one: a step is accepted only by the exact re-evaluation that follows.
        """
        if self._full is None:
            self._full = StepSOCP(self.npar, self.R, self.P * self.K)
        return self._full.solve(rows, np.arange(self.R), np.arange(self.P * self.K))

    def step(self, theta_c, gamma_c, rho):
        """theta, tau = step(theta_c, gamma_c, rho): the step's SOCP, by constraint generation.

        :func:`synth.fixed.active_set.solve_active_set` on the rows of
        :meth:`step_rows`, with :meth:`solve_full` as its fallback; ``self.last_info``
        records how the step was solved.
        """
        theta, tau, self.last_info = solve_active_set(self.step_rows(theta_c, gamma_c, rho), self.solve_full)
        return theta, tau


def convex_concave(theta0, struct, w0, plants, fd, max_iter=40, rho=0.5, tol=1e-4):
    """theta, history = convex_concave(theta0, struct, w0, plants, fd)

    Iterate the SOCP step from a stabilising ``theta0`` until the relative
    decrease of the grid objective is below ``tol`` (or ``max_iter``).  Every
    accepted iterate is stable on all design plants (eigenvalues checked) and
    has its controller poles below a tenth of the grid's top frequency.
    """
    from synth.fixed.local import controller_pole_radius

    pole_bound = 0.1 * float(np.max(np.abs(fd.zhat)))
    prob = ConvexConcaveProblem(struct, w0, plants, fd)
    th = np.array(theta0, float)

    def value(t):
        return float(np.max(grid_objective(t, struct, fd)[fd.objective_mask]))

    g = value(th)
    history = [g]
    for _ in range(max_iter):
        new, tau = prob.step(th, g, rho)
        if new is None:
            rho *= 0.5
            if rho < 1e-6:
                break
            continue
        g_new = value(new)
        stable = (np.max(closed_loop_abscissas(new, struct, w0, plants)) < 0
                  and controller_pole_radius(new, struct) <= pole_bound)
        if stable and g_new <= g:
            rel = (g - g_new) / g
            th, g = new, g_new
            history.append(g)
            rho = min(2.0 * rho, 4.0) if rel > 1e-3 else rho
            if rel < tol:
                break
        else:
            rho *= 0.5
            if rho < 1e-6:
                break
    return th, history
