"""Which combinations of the vehicle's parameters a set of experiments determines.

Decided from the symbolic model of :mod:`derive.mechanics` before any fit.
Each experiment determines the coefficients of the equations it observes
(its *observable coefficients*, functions of the parameters):

* full state observed (``alpha`` and ``delta_dot`` logged; the clamped
  model's one state ``delta_dot``): the accelerations are linear in sin(α),
  U and δ̇ with constant coefficients (the mass matrix does not depend on the
  state), and with an exciting input each coefficient is determined
  (a linear regression on the state's derivative); U's coefficients only
  when U varies;
* tilt alone (``alpha`` logged, no ``delta_dot``): only the input-output map,
  the coefficients of the transfer function U -> α of the linearisation
  (for a hanging log with U = 0, the characteristic polynomial at α = π:
  the free response's modes).  For the upright vehicle these are functions of
  E − I_f and F only, among m_b, h_b, I_b (the paper's eqs. (37)-(40), see
  :mod:`derive.paper`).

A set of free parameters is identifiable (locally, generically) when the
Jacobian of all the experiments' coefficients with respect to the free
parameters has full column rank; computed in logarithmic coordinates
(∂ log φ / ∂ log θ, dimensionless) at the first guess, with the rank decided
against the rounding level of the evaluation.  A null direction v means that
scaling the free parameters by exp(c v) changes no logged signal; it is
reported by the quantities that change along it at a common rate (e.g. T_m,
I_f, E − I_f and F all by one factor) and the free parameters one of which
must be fixed or measured.

References
----------
E. Walter, L. Pronzato, Identification of Parametric Models from Experimental Data,
Springer, 1997, chapter 2 (structural identifiability, the rank of the sensitivity).
L. Ljung, System Identification: Theory for the User, 2nd ed., Prentice Hall, 1999, sec. 4.6.
G. H. Golub, C. F. Van Loan, Matrix Computations, 4th ed., 2013, sec. 5.4 (numerical rank).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..casadi_model import clamped_rhs
from ..errors import InputError
from ..lti.rounding import EPS
from ..mechanics import equations_of_motion, symbols
from ..params import DYNAMIC_PARAMETER_NAMES, PARAMETER_NAMES

__all__ = ["IdentifiabilityReport", "IdentifiabilityError", "Observation", "observable_coefficients",
           "identifiability", "check_identifiable", "DERIVED_QUANTITIES"]

#: Rank tolerance factor: a singular value of the log-sensitivity matrix J is zero when it is at most
#: RANK_FACTOR * max(m, n) * eps * ||J||_2 (each entry is a rational function of the parameters
#: evaluated to a few ulps; the factor 64 as for the plant's coefficients in derive.linearize).
RANK_FACTOR = 64.0
#: Two rates along a null direction are "common" when they agree to this relative tolerance.
RATE_RTOL = 1e-6


class IdentifiabilityError(InputError):
    """The free parameters are not determined by the experiments (the report says which combination is)."""

    def __init__(self, report):
        self.report = report
        super().__init__(report.message)


@dataclass(frozen=True)
class Observation:
    """What one experiment observes: its kind, logged channels, and whether U varies."""

    kind: str
    channels: tuple
    u_excited: bool = True
    label: str = ""


@functools.lru_cache(maxsize=None)
def _free_body_coefficients():
    """Coefficients of sin(α), U, δ̇ in α̈ and δ̈ (tau_d = 0); checked to be the whole rhs."""
    eom = equations_of_motion()
    a, _, dd = eom.state
    u, tau = eom.inputs
    S = sp.Symbol("S")
    out = []
    for expr in eom.accelerations:
        e = sp.expand(sp.together(expr).subs(tau, 0).subs(sp.sin(a), S))
        coeffs = {v: sp.factor(sp.diff(e, v)) for v in (S, u, dd)}
        if sp.expand(e - sum(sp.diff(e, v) * v for v in (S, u, dd))) != 0 or any(c.free_symbols & {S, u, dd, a}
                                                                              for c in coeffs.values()):
            raise RuntimeError("the accelerations are expected to be linear in sin(alpha), U and delta_dot")
        out.append(coeffs)
    return out, (S, u, dd)


@functools.lru_cache(maxsize=None)
def _linear_at(upside_down):
    """Symbolic A, B of the free-body model linearised at α = 0 (or π), U = 0."""
    eom = equations_of_motion()
    a, ad, dd = eom.state
    u, tau = eom.inputs
    f = eom.rhs.subs(tau, 0)
    x = sp.Matrix([a, ad, dd])
    op = {a: sp.pi if upside_down else 0, ad: 0, dd: 0, u: 0}
    A = f.jacobian(x).subs(op).applyfunc(sp.factor)
    B = f.jacobian(sp.Matrix([u])).subs(op).applyfunc(sp.factor)
    return A, B


@functools.lru_cache(maxsize=None)
def _transfer_coefficients(upside_down, with_numerator):
    """Transfer function U -> α of the linearisation: monic denominator and numerator coefficients."""
    A, B = _linear_at(upside_down)
    s = sp.Symbol("s")
    M = s * sp.eye(3) - A
    den = sp.Poly(sp.expand(M.det()), s)
    coeffs = [sp.factor(c) for c in den.all_coeffs()[1:]]
    if with_numerator:
        num = sp.Poly(sp.expand((sp.Matrix([[1, 0, 0]]) * M.adjugate() * B)[0, 0]), s)
        coeffs += [sp.factor(c) for c in num.all_coeffs()]
    return tuple(c for c in coeffs if c != 0)


@functools.lru_cache(maxsize=None)
def _clamped_coefficients(u_excited):
    """d δ̈ / d δ̇ (and d δ̈ / d U when U is excited) of the clamped model."""
    acc, args = clamped_rhs()
    x3, u = args[:2]
    out = [sp.factor(sp.diff(acc, x3))]
    if u_excited:
        out.append(sp.factor(sp.diff(acc, u)))
    return tuple(out)


def observable_coefficients(obs):
    """The functions of the parameters one experiment determines (:class:`Observation`), as sympy.

    Returns
    -------
    tuple of sympy.Expr
    """
    if obs.kind == "clamped":
        return _clamped_coefficients(bool(obs.u_excited))
    upside_down = obs.kind == "hanging"
    if "delta_dot" in obs.channels:
        coeffs, (S, u, dd) = _free_body_coefficients()
        out = []
        for c in coeffs:
            out += [c[S], c[dd]] + ([c[u]] if obs.u_excited else [])
        return tuple(e for e in out if e != 0)
    return _transfer_coefficients(upside_down, obs.u_excited)


@functools.lru_cache(maxsize=None)
def _derived():
    s = symbols()
    E = sum(s[n] for n in ("I_b", "I_f")) + s["m_b"] * s["h_b"] ** 2 + s["m_f"] * s["h_f"] ** 2
    return {"E - I_f": E - s["I_f"], "F": s["m_b"] * s["h_b"] + s["m_f"] * s["h_f"],
            "k T_m/R": s["k"] * s["T_m"] / s["R"], "k T_m T_e/R": s["k"] * s["T_m"] * s["T_e"] / s["R"]}


#: Named combinations of the parameters (sympy, in :func:`derive.mechanics.symbols`).
DERIVED_QUANTITIES = ("E - I_f", "F", "k T_m/R", "k T_m T_e/R")


def derived_expression(name):
    """The sympy expression of one of :data:`DERIVED_QUANTITIES`."""
    return _derived()[name]


@functools.lru_cache(maxsize=None)
def _jacobian_function(exprs, free):
    s = symbols()
    syms = [s[n] for n in free]
    J = sp.Matrix([[sp.diff(e, v) * v / e for v in syms] for e in exprs])
    return sp.lambdify(list(s.params), J, modules="numpy", cse=True)


def log_sensitivity(exprs, free, params):
    """``J[i, j] = d log phi_i / d log theta_j`` at ``params`` (VehicleParameters)."""
    if not exprs:
        return np.zeros((0, len(free)))
    f = _jacobian_function(tuple(exprs), tuple(free))
    return np.atleast_2d(np.asarray(f(*params.vector()), dtype=float))


@functools.lru_cache(maxsize=None)
def _motor_enters_as_ratio(exprs):
    """Whether every expression depends on T_m, R and k only through k T_m/R (substitution test)."""
    s = symbols()
    q = sp.Symbol("q", positive=True)
    for e in exprs:
        r = sp.cancel(e.subs(s["T_m"], q * s["R"] / s["k"]))
        if r.free_symbols & {s["R"], s["k"], s["T_m"]}:
            return False
    return True


def _numeric_rank(J):
    if J.size == 0:
        return 0, np.zeros(0), 0.0
    sv = np.linalg.svd(J, compute_uv=False)
    tol = RANK_FACTOR * max(J.shape) * EPS * (sv[0] if sv.size else 0.0)
    return int(np.sum(sv > tol)), sv, tol


@dataclass(frozen=True)
class IdentifiabilityReport:
    """The identifiability of ``free`` from a set of experiments.

    Attributes
    ----------
    free : tuple of str
    experiments : tuple of str
        Labels of the experiments.
    combinations : tuple of tuple of str
        Per experiment, the functions of the parameters it determines (sympy text).
    rank : int
        How many independent combinations of the free parameters they determine.
    singular_values : tuple of float
        Of the log-sensitivity matrix.
    common_scale : tuple of tuple of str
        Per null direction, the quantities that change along it by one common factor.
    fix_one_of : tuple of str
        Free parameters whose value, fixed or measured, removes one null direction.
    motor_ratio : bool
        T_m, R and k enter every determined function only as k T_m/R.
    message : str
        The reason, when not identifiable; "" otherwise.
    """

    free: tuple
    experiments: tuple
    combinations: tuple
    rank: int
    singular_values: tuple
    common_scale: tuple
    fix_one_of: tuple
    motor_ratio: bool
    message: str = ""

    @property
    def identifiable(self):
        return self.rank == len(self.free)

    def as_dict(self):
        return {"free": list(self.free), "experiments": list(self.experiments),
                "combinations": [list(c) for c in self.combinations], "rank": self.rank,
                "identifiable": self.identifiable, "singular_values": list(self.singular_values),
                "common_scale": [list(c) for c in self.common_scale], "fix_one_of": list(self.fix_one_of),
                "motor_enters_as_k_T_m_over_R": self.motor_ratio, "message": self.message}


def _common_scale(v, free, params):
    """The quantities changing along the log-direction v (over ``free``) at the largest common rate."""
    rates = {}
    for n in DYNAMIC_PARAMETER_NAMES:
        rates[n] = float(v[free.index(n)]) if n in free else 0.0
    for name in ("E - I_f", "F"):
        rates[name] = float(log_sensitivity((derived_expression(name),), free, params)[0] @ v)
    big = max(abs(r) for r in rates.values())
    moving = {n: r / big for n, r in rates.items() if abs(r) > RATE_RTOL * big}
    groups = []
    for n, r in moving.items():
        for g in groups:
            if abs(g[0][1] - r) <= RATE_RTOL * max(abs(r), 1.0):
                g.append((n, r))
                break
        else:
            groups.append([(n, r)])
    best = max(groups, key=len)
    order = ["T_m", "I_f", "E - I_f", "F"]
    return tuple(sorted((n for n, _ in best), key=lambda n: (order.index(n) if n in order else 9, n)))


def identifiability(params, observations, free):
    """``rep = identifiability(vehicle, [Observation(...), ...], ("I_b", "I_f", "T_m", "T_e"))``.

    Parameters
    ----------
    params : VehicleParameters
        The first guess (where the rank is evaluated: generic, away from special values).
    observations : sequence of Observation
    free : sequence of str
        Names of the free parameters.

    Returns
    -------
    IdentifiabilityReport
    """
    free = tuple(free)
    unknown = [n for n in free if n not in DYNAMIC_PARAMETER_NAMES]
    if unknown:
        bad = [n for n in unknown if n in PARAMETER_NAMES]
        raise InputError(f"--free {','.join(free)}: expected names of parameters the model contains "
                         f"({', '.join(DYNAMIC_PARAMETER_NAMES)}) but found {', '.join(unknown)}"
                         + (" (U_max is a limit of the supply, not a parameter of the equations)" if bad else ""))
    if len(set(free)) != len(free):
        raise InputError(f"--free {','.join(free)}: a parameter is named twice")
    per = [observable_coefficients(o) for o in observations]
    exprs = tuple(e for p in per for e in p)
    J = log_sensitivity(exprs, free, params)
    rank, sv, tol = _numeric_rank(J)
    scale, fix = [], []
    motor = _motor_enters_as_ratio(exprs)
    if rank < len(free):
        _, _, vt = np.linalg.svd(J) if J.size else (None, None, np.eye(len(free)))
        null = vt[rank:]
        for v in null:
            scale.append(_common_scale(v, free, params))
        for j, n in enumerate(free):
            r, _, _ = _numeric_rank(np.delete(J, j, axis=1))
            if r == rank:   # fixing n keeps every determined combination: removes a null direction
                fix.append(n)
    labels = tuple(o.label or o.kind for o in observations)
    report = IdentifiabilityReport(free, labels, tuple(tuple(sp.sstr(e) for e in p) for p in per), rank,
                                   tuple(float(x) for x in sv), tuple(scale), tuple(fix), motor)
    if rank < len(free):
        report = _with_message(report)
    return report


def _with_message(rep):
    n_null = len(rep.free) - rep.rank
    scale = "; ".join(f"a common scale of ({', '.join(g)})" for g in rep.common_scale)
    ratio = ""
    if rep.motor_ratio and any("T_m" in g or "R" in g for g in rep.common_scale):
        ratio = " (T_m and R enter only as k T_m/R)"
    what = "one of them" if n_null == 1 else f"{n_null} of them"
    msg = (f"--free {','.join(rep.free)}: the experiments {', '.join(rep.experiments)} determine only {rep.rank} "
           f"independent combination(s) of these {len(rep.free)} parameters: they determine the parameters only "
           f"up to {scale}{ratio}: multiplying these by one factor changes no logged signal, so {what} must be "
           f"measured: fix {what} of {', '.join(rep.fix_one_of)} at its measured value (leave it out of --free)")
    return IdentifiabilityReport(rep.free, rep.experiments, rep.combinations, rep.rank, rep.singular_values,
                                 rep.common_scale, rep.fix_one_of, rep.motor_ratio, msg)


def check_identifiable(params, observations, free):
    """:func:`identifiability`, raising :class:`IdentifiabilityError` when the free parameters are not determined."""
    rep = identifiability(params, observations, free)
    if not rep.identifiable:
        raise IdentifiabilityError(rep)
    return rep
