"""CasADi functions generated from the sympy equations of motion.

The nonlinear right-hand side ẋ = f(x, U, p) of :mod:`derive.mechanics`
(with sin α and the back-EMF) is turned into named :class:`casadi.Function`
objects by evaluating the sympy expression tree on CasADi ``SX`` symbols
(:func:`sympy.lambdify` with CasADi's elementary functions), so nothing is
retyped.

* ``flywheel_bike_dynamics(x[3], u, p[11]) -> xdot[3]``
* ``flywheel_bike_dynamics_disturbed(x[3], u, tau_d, p[11]) -> xdot[3]``
* ``flywheel_bike_clamped(x[1], u, p[11]) -> xdot[1]``: the body held upright
  (α ≡ 0), the flywheel driven alone: Lagrange's equation of δ (eq. (10)) with
  α = α̇ = α̈ = 0, solved for δ̈; state x = [δ̇];
* ``rk4_hold_function(h, substeps)``: ``x_next = F(x, u, p)`` over one interval
  of length h with U held (classical RK4, ``substeps`` steps); ``clamped=True``
  integrates the clamped model instead.

``p`` is in :data:`derive.params.DYNAMIC_PARAMETER_NAMES` order
(see :meth:`derive.params.VehicleParameters.vector`).

The sympy derivation takes seconds; the generated function is therefore kept
(CasADi's own serialisation) in the cache directory (:mod:`derive.cache`) under
a hash of the source of :mod:`derive.mechanics` and this module and of the
CasADi version, so a new process loads it instead of deriving again; any change
of the equations changes the hash.
"""

from __future__ import annotations

import functools
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from . import mechanics
from .cache import cache_entry
from .errors import InputError
from .io import atomic_write_text
from .mechanics import equations_of_motion

__all__ = ["dynamics_function", "disturbed_dynamics_function", "clamped_dynamics_function", "clamped_rhs", "sympy_to_casadi",
           "rk4_hold_function", "BufferedFunction"]

_CASADI_MODULE = {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "sqrt": ca.sqrt, "exp": ca.exp,
                  "Abs": ca.fabs, "sign": ca.sign}


def sympy_to_casadi(args, exprs, casadi_args):
    """Evaluate sympy ``exprs`` (a Matrix or list) on CasADi symbols.

    Parameters
    ----------
    args : list of sympy.Symbol
    exprs : sympy.Matrix or sequence of sympy.Expr
    casadi_args : list of casadi.SX
        One (scalar) CasADi expression per sympy symbol in ``args``.

    Returns
    -------
    casadi.SX
        Column vector of the expressions.
    """
    f = sp.lambdify(args, list(sp.Matrix(exprs)), modules=[_CASADI_MODULE])
    return ca.vertcat(*f(*casadi_args))


def _cache_path():
    return cache_entry("dynamics", ".casadi", Path(mechanics.__file__).read_bytes(), Path(__file__).read_bytes(),
                       ca.__version__)


@functools.lru_cache(maxsize=None)
def disturbed_dynamics_function():
    """``casadi.Function`` ẋ = f(x, U, τ_d, p), named ``flywheel_bike_dynamics_disturbed``.

    Loaded from the cache directory when present (see the module docstring).
    """
    path = _cache_path()
    try:
        return ca.Function.deserialize(path.read_text(encoding="ascii"))
    except (OSError, RuntimeError, UnicodeDecodeError):
        pass
    fn = _derive_disturbed_dynamics()
    try:
        atomic_write_text(path, fn.serialize())
    except (OSError, InputError):  # a read-only cache (or something odd in its place) only costs time
        pass
    return fn


def _derive_disturbed_dynamics():
    eom = equations_of_motion()
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    tau = ca.SX.sym("tau_d")
    p = ca.SX.sym("p", len(eom.params))
    args = list(eom.state) + list(eom.inputs) + list(eom.params)
    cargs = [x[0], x[1], x[2], u, tau] + [p[i] for i in range(len(eom.params))]
    xdot = sympy_to_casadi(args, eom.rhs, cargs)
    return ca.Function("flywheel_bike_dynamics_disturbed", [x, u, tau, p], [xdot],
                       ["x", "u", "tau_d", "p"], ["xdot"])


@functools.lru_cache(maxsize=None)
def dynamics_function():
    """``casadi.Function`` ẋ = f(x, U, p) (no disturbance), named ``flywheel_bike_dynamics``."""
    fd = disturbed_dynamics_function()
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", fd.size1_in(3))
    return ca.Function("flywheel_bike_dynamics", [x, u, p], [fd(x, u, 0, p)], ["x", "u", "p"], ["xdot"])


@functools.lru_cache(maxsize=None)
def clamped_rhs():
    """The clamped model's δ̈ as a sympy expression in (delta_dot, U) and the parameters (solved once
    per process: every identification of a clamped log reads it).

    Lagrange's equation of δ (:attr:`derive.mechanics.EquationsOfMotion.lagrange_equations`,
    eq. (10)) with the body held upright (α ≡ 0, so α̇ = α̈ = 0), solved for δ̈.

    Returns
    -------
    expr : sympy.Expr
    args : tuple
        (delta_dot, U) plain symbols, then the parameters.
    """
    eom = equations_of_motion()
    s = mechanics.symbols()
    t = s.t
    dd, ddd = s.delta.diff(t), s.delta.diff(t, 2)
    eq = eom.lagrange_equations[1]
    eq = eq.subs({s.alpha.diff(t, 2): 0}).subs({s.alpha.diff(t): 0}).subs({s.alpha: 0})
    x3 = eom.state[2]
    u = eom.inputs[0]
    (acc,) = sp.solve(eq, ddd)
    acc = sp.together(acc.subs({dd: x3, s.U: u}))
    return acc, (x3, u) + tuple(eom.params)


@functools.lru_cache(maxsize=None)
def clamped_dynamics_function():
    """``casadi.Function`` ẋ = f(x, U, p) of the clamped vehicle (x = [δ̇]), named ``flywheel_bike_clamped``."""
    acc, args = clamped_rhs()
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", len(args) - 2)
    xdot = sympy_to_casadi(list(args), [acc], [x[0], u] + [p[i] for i in range(len(args) - 2)])
    return ca.Function("flywheel_bike_clamped", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])


@functools.lru_cache(maxsize=None)
def rk4_hold_function(h, substeps, name="flywheel_bike_rk4_hold", clamped=False):
    """``F = rk4_hold_function(h, substeps)``: casadi.Function ``x_next = F(x, u, p)``.

    ``substeps`` classical RK4 steps of length ``h / substeps`` of
    :func:`dynamics_function` with the input held constant (zero-order hold),
    as an SX expression graph.  ``h = None``: the interval is a fourth input,
    ``x_next = F(x, u, p, h)`` (any real h, also 0 or negative).  ``clamped=True``:
    the same of :func:`clamped_dynamics_function` (x = [δ̇]).
    """
    f = clamped_dynamics_function() if clamped else dynamics_function()
    x = ca.SX.sym("x", f.size1_in(0))
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", f.size1_in(2))
    hs = ca.SX.sym("h") if h is None else h
    dt = hs / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, p)
        k2 = f(xk + dt / 2 * k1, u, p)
        k3 = f(xk + dt / 2 * k2, u, p)
        k4 = f(xk + dt * k3, u, p)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if h is None:
        return ca.Function(name, [x, u, p, hs], [xk], ["x", "u", "p", "h"], ["x_next"])
    return ca.Function(name, [x, u, p], [xk], ["x", "u", "p"], ["x_next"])


class BufferedFunction:
    """``f = BufferedFunction(F)``; ``y = f(x, u, p)``: a casadi.Function of dense inputs and a dense
    first output, evaluated through its evaluation buffer (``casadi.Function.buffer``).

    The same evaluation as ``F(x, u, p)`` (CasADi's virtual machine or the compiled code, on the
    same numbers), without the conversion of every argument to a ``casadi.DM`` and back: about
    0.2 us of overhead a call instead of some 40 us, which decides the cost of a loop that calls
    a small function once per sample from Python.  Scalars broadcast into their input; the output
    is a new 1-D float array.
    """

    def __init__(self, fn):
        if not isinstance(fn, ca.Function):
            raise TypeError(f"expected a casadi.Function but found {type(fn).__name__}")
        self.function = fn
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = np.zeros(fn.nnz_out(0))
        self._buffer, self._eval = fn.buffer()
        for i, a in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(a))
        self._buffer.set_res(0, memoryview(self._out))

    def __call__(self, *args):
        if len(args) != len(self._args):
            raise TypeError(f"{self.function.name()}: expected {len(self._args)} arguments but found {len(args)}")
        for slot, v in zip(self._args, args):
            slot[...] = np.reshape(v, -1) if np.ndim(v) else v
        self._eval()
        return self._out.copy()
