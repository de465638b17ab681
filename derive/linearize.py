"""Linearisation at the upright equilibrium and fast numeric plants.

:class:`Linearization` linearises the Lagrange equations with sympy's own
linearizer (:meth:`sympy.physics.mechanics.LagrangesMethod.linearize`) at
α = α̇ = δ̇ = 0, U = 0, τ_d = 0, giving eqs. (12)–(13) of Vu & Nguyen (2021)
symbolically in the parameters.  The flywheel angle δ is cyclic (it does not
appear in the equations), so its column is checked to be zero and dropped,
leaving the paper's states x = [α, α̇, δ̇].

The symbolic work is done once (:func:`linearization` is cached, in the process and in
the cache directory); numeric plants for any parameter set come from lambdified
matrices in microseconds (:func:`linear_plant`).

Differences from the printed eq. (13), decided by the derivation
(:data:`PRINTED_B_ERRATA`): the printed B has the opposite sign in both
non-zero rows, and its third row prints the symbol R_m where T_m belongs.
The correct B is [0, −kT_m/(R(E−I_f)), kT_m E/(I_f R(E−I_f))]ᵀ, which gives
the printed transfer function (36) with its negative numerator −0.223 s; the
printed B would give +0.223 s.  A is as printed.

References
----------
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, eqs. (11)–(13).
"""

from __future__ import annotations

import functools
import platform
from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np
import sympy as sp

from . import mechanics
from .cache import cached_derivation
from .errors import SystemTypeError
from .mechanics import VehicleLagrangian, symbols
from .params import VehicleParameters

__all__ = ["Linearization", "LinearModel", "LinearPlant", "linearization", "linear_plant",
           "printed_matrices", "PRINTED_B_ERRATA", "STATE_NAMES", "matrices", "tf_coefficients"]

STATE_NAMES = ("alpha", "alpha_dot", "delta_dot")

PRINTED_B_ERRATA = (
    "B[1]: printed +k*T_m/(R*(E-I_f)); derived -k*T_m/(R*(E-I_f)) (sign)",
    "B[2]: printed -k*R_m*E/(I_f*R*(E-I_f)); derived +k*T_m*E/(I_f*R*(E-I_f)) (sign, and symbol R_m for T_m)",
)


@dataclass(frozen=True)
class LinearModel:
    """Symbolic linear model ẋ = A x + B U + B_d τ_d, y = C x (states [α, α̇, δ̇])."""

    A: sp.Matrix
    B: sp.Matrix
    B_d: sp.Matrix
    C: sp.Matrix
    D: sp.Matrix
    params: tuple
    E: sp.Expr
    F: sp.Expr


class Linearization:
    """Linearise the vehicle's Lagrange equations at the upright equilibrium."""

    def __init__(self, lagrangian=None):
        self.lagrangian = lagrangian or VehicleLagrangian()

    def linearize(self):
        """Return the symbolic :class:`LinearModel`."""
        s = symbols()
        lm = self.lagrangian.method
        lm.form_lagranges_equations()
        t = s.t
        q = [s.alpha, s.delta]
        qd = [qq.diff(t) for qq in q]
        op = {s.alpha: 0, s.delta: 0, qd[0]: 0, qd[1]: 0, qd[0].diff(t): 0, qd[1].diff(t): 0,
              s.U: 0, s.tau_d: 0}
        A4, B4, r = lm.linearize(q_ind=q, qd_ind=qd, A_and_B=True, op_point=op, simplify=True)
        # Full state order from sympy: [alpha, delta, alpha', delta']; inputs in r's order.
        A4, B4 = sp.simplify(A4), sp.simplify(B4)
        if any(sp.simplify(v) != 0 for v in A4[:, 1]):
            raise RuntimeError("delta is expected to be cyclic (zero column in A) but is not")
        keep = [0, 2, 3]
        A = A4.extract(keep, keep)
        r = list(r)
        B = B4.extract(keep, [r.index(s.U)])
        B_d = B4.extract(keep, [r.index(s.tau_d)])
        E = s["m_b"] * s["h_b"] ** 2 + s["m_f"] * s["h_f"] ** 2 + s["I_b"] + s["I_f"]
        F = s["m_b"] * s["h_b"] + s["m_f"] * s["h_f"]
        return LinearModel(A=A, B=B, B_d=B_d, C=sp.Matrix([[1, 0, 0]]), D=sp.Matrix([[0]]),
                           params=s.params, E=E, F=F)


@functools.lru_cache(maxsize=None)
def linearization():
    """The symbolic :class:`LinearModel`, derived once: a process loads it from the cache directory
    (:func:`derive.cache.cached_derivation`) when an earlier one derived it from the same equations
    (under a hash of :mod:`derive.mechanics`, this module and the sympy and Python versions);
    otherwise about 0.7 s of sympy work before the first plant."""
    parts = (Path(mechanics.__file__).read_bytes(), Path(__file__).read_bytes(), sp.__version__,
             platform.python_version())
    return cached_derivation("linearization", parts, lambda: Linearization().linearize(), LinearModel)


def printed_matrices():
    """A and B exactly as printed in eq. (13), in the same symbols (for comparison).

    The printed ``R_m`` is read as the symbol ``R_m``.
    """
    s = symbols()
    k, Tm, Te, R, If, g = (s[n] for n in ("k", "T_m", "T_e", "R", "I_f", "g"))
    lin = linearization()
    E, F = lin.E, lin.F
    R_m = sp.Symbol("R_m", positive=True)
    A = sp.Matrix([[0, 1, 0],
                   [F * g / (E - If), 0, k * Tm * Te / (R * (E - If))],
                   [-F * g / (E - If), 0, -k * Tm * Te * E / (If * R * (E - If))]])
    B = sp.Matrix([[0], [k * Tm / (R * (E - If))], [-k * R_m * E / (If * R * (E - If))]])
    return A, B


@functools.lru_cache(maxsize=None)
def _numeric_functions():
    lin = linearization()
    args = list(lin.params)
    fA = sp.lambdify(args, lin.A, modules="numpy", cse=True)
    fB = sp.lambdify(args, lin.B, modules="numpy", cse=True)
    fBd = sp.lambdify(args, lin.B_d, modules="numpy", cse=True)
    return fA, fB, fBd


def matrices(params):
    """Numeric (A, B, B_d) for a :class:`VehicleParameters` (fast, no sympy work)."""
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"expected VehicleParameters but found {type(params).__name__}")
    fA, fB, fBd = _numeric_functions()
    v = params.vector()
    return (np.asarray(fA(*v), dtype=float), np.asarray(fB(*v), dtype=float),
            np.asarray(fBd(*v), dtype=float))


@dataclass(frozen=True)
class LinearPlant:
    """A numeric linear plant: one parameter set, its state space and transfer function.

    ``ss`` maps U (V) to α (rad), states [α, α̇, δ̇]; ``ss_disturbance`` maps
    [U, τ_d] to α.
    """

    name: str
    parameters: VehicleParameters
    ss: ct.StateSpace
    ss_disturbance: ct.StateSpace

    @property
    def tf(self):
        """Transfer function α(s)/U(s) (minimal: the spurious s = 0 residue removed)."""
        num, den = tf_coefficients(self.ss)
        return ct.tf(num, den)

    def poles(self):
        return np.linalg.eigvals(self.ss.A)


def tf_coefficients(sys):
    """Numerator and monic denominator of a low-order SISO state space.

    Descending powers.  The denominator is det(sI − A), from the eigenvalues
    of A.  The numerator comes from the Markov parameters: with
    det(sI − A) = s^n + a_1 s^(n−1) + … + a_n (a_0 = 1),

        C adj(sI − A) B = Σ_{k=1..n} b_k s^(n−k),   b_k = Σ_{j<k} a_j C A^(k−1−j) B,

    plus D det(sI − A).  A coefficient is zero when it is below the rounding
    error bound of its own computation: a sum of products is exact to about
    n u times the sum of the magnitudes of its terms (u the unit roundoff),
    here Σ_j ((n + 1) u |a_j| + δa_j) |C| |A|^(k−1−j) |B| with δa_j the
    first-order error of a_j from eigenvalue errors of size n u ||A||, times a
    safety factor of 64.  The plant's structural zeros are exact this way whatever the
    spread of its time scales (a flywheel inertia I_f of 1e-7 kg m^2 puts
    the motor pole near −4e4 1/s): the s^2 coefficient C B is 0 exactly and
    the constant term (the zero at s = 0) cancels to within its bound.  Meant
    for the plant, not for high-order controllers (Markov parameters of high
    powers of A lose accuracy).

    References
    ----------
    T. Kailath, Linear Systems, Prentice-Hall, 1980, sec. 2.2 (Markov parameters).
    N. J. Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., SIAM, 2002, sec. 3.1.
    """
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if B.shape[1] != 1 or C.shape[0] != 1:
        raise SystemTypeError(f"expected a SISO system but found {C.shape[0]} outputs, {B.shape[1]} inputs")
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    den = np.real(np.poly(lam))
    # first-order error of a_j: eigenvalue errors u ||A|| times e_(j-1)(|lambda|)
    abs_poly = np.real(np.poly(-np.abs(lam)))          # e_j(|lambda|), j = 0..n
    u = np.finfo(float).eps / 2
    norm_a = float(np.linalg.norm(A, 2)) if n else 0.0
    dden = np.concatenate([[0.0], n * u * norm_a * abs_poly[:-1]])
    markov, bound = [], []
    v, w = B[:, 0].copy(), np.abs(B[:, 0])
    for _ in range(n):
        markov.append(float(C[0] @ v))
        bound.append(float(np.abs(C[0]) @ w))
        v, w = A @ v, np.abs(A) @ w
    num = np.zeros(n + 1)
    tol = np.zeros(n + 1)
    for k in range(1, n + 1):
        num[k] = sum(den[j] * markov[k - 1 - j] for j in range(k))
        tol[k] = 64 * sum(((n + 1) * u * abs(den[j]) + dden[j]) * bound[k - 1 - j] for j in range(k))
    num = num + D[0, 0] * den
    tol = tol + 64 * abs(D[0, 0]) * ((n + 1) * u * np.abs(den) + dden)
    num = np.where(np.abs(num) <= tol, 0.0, num)
    nz = np.flatnonzero(num)
    num = num[nz[0]:] if nz.size else np.array([0.0])
    return num, den


def linear_plant(params, name="plant"):
    """Numeric :class:`LinearPlant` for a parameter set.

    Parameters
    ----------
    params : VehicleParameters
    name : str

    Returns
    -------
    LinearPlant
    """
    A, B, Bd = matrices(params)
    C = np.array([[1.0, 0.0, 0.0]])
    sys = ct.ss(A, B, C, [[0.0]], states=list(STATE_NAMES), inputs=["U"], outputs=["alpha"], name=name)
    sysd = ct.ss(A, np.hstack([B, Bd]), C, [[0.0, 0.0]], states=list(STATE_NAMES),
                 inputs=["U", "tau_d"], outputs=["alpha"], name=f"{name}_disturbance")
    return LinearPlant(name, params, sys, sysd)
