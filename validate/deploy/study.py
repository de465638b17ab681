"""Embedded deployment: sampling a controller, a float32-safe realisation, sampled-data checks.

The paper runs its 2nd-order controller on an Arduino Uno at Ts = 10 ms
(section 4.3).  This module takes any continuous controller K(s) to that
board and checks, with numbers, that it still does what it did in
continuous time:

1. :func:`discretize` samples K(s) by Tustin (optionally prewarped) or
   zero-order hold, wrapping :func:`control.sample_system`.
2. :func:`sampled_closed_loop` closes the loop with the ZOH-discretised plant
   of every load case and reports all poles of the discrete interconnection
   (plant states + controller states), the spectral radius, and the
   stability margin 1/||S||inf next to the continuous one.
   :func:`require_sampled_stability` turns an unstable discrete loop into a
   :class:`SamplingError` and a collapsing margin into a
   :class:`SamplingWarning`, both with the numbers.
3. :func:`sos_realization` realises the discrete controller as a cascade of
   second-order sections (from its zeros, poles and gain, never from the
   coefficients of a high-degree polynomial), each a 2-state system in modal
   form so that float32 holds the poles themselves, rounds every
   coefficient to float32 (the AVR's ``double`` is 32-bit), and
   :func:`check_float32` re-computes the controller poles, every discrete
   closed loop and the cascade's frequency response from the rounded
   coefficients.
4. :func:`simulate_float32` runs that realisation exactly as the generated C
   does (same operation order, IEEE float32), including saturation at
   +-U_max and the anti-windup correction.
5. :func:`simulate_sampled` and :func:`simulate_continuous` close the loop
   around the nonlinear CasADi model (fixed-step RK4), with sensor noise and
   quantisation for the sampled loop; :func:`upright_table` and
   :func:`anti_windup_comparison` put the results side by side.

Sign convention (ARCHITECTURE.md): U = K (r - alpha) with r = 0, so the
controller input is e = -alpha.

Measured with the paper's 2nd-order controllers (Table 4) and parameter file
(tests/test_export*.py pin these): ``ncfmr2`` stabilises every load case in
continuous time, but sampled at 10 ms with plain Tustin the loop is unstable
on case3 (|z| = 1.0434); Tustin prewarped at 150 rad/s, or Ts = 5 ms, is
stable on every case.  ``zhou2`` is a stable controller and cannot stabilise
the plant (parity interlacing): closed-loop pole +0.0098 1/s (nominal) to
+0.0180 1/s (case4); it looks upright for 10 s and falls within 300 s on
case4 as the flywheel runs to its back-EMF speed.  On the nonlinear vehicle
with 15 V, 10 ms, 0.05 deg noise and quantisation, ncfmr2 (prewarped) stays
upright on every load case with the ``conditioning`` anti-windup and falls
on every case without it.

Anti-windup
-----------
The controller is unstable by necessity (parity interlacing), so a
saturated actuator lets its unstable mode run away unless the controller is
told what the actuator actually did.  The cascade of sections is a state
space s+ = A s + B e, v = C s + D e; the correction used is

    s+ = A s + B e + L (u - v),   u = sat(v),

which is the plain controller whenever the actuator is not saturated
(u = v).  Under saturation the controller state evolves with A - L C, so L
must make A - L C stable:

* ``"none"``: L = 0 (the linear controller; winds up).
* ``"conditioning"``: the Hanus conditioning technique, L = B / D: the state
  is updated as if the error had been the one that produces the saturated
  u.  A - L C = A - B C / D has the controller's zeros as eigenvalues, so it
  needs D != 0 and a minimum-phase discrete controller.
* ``"observer"``: observer-based anti-windup, L from the discrete LQR of the
  dual pair (A^T, C^T) with a small state weight, i.e. the minimum-energy
  choice that mirrors the unstable controller poles into the unit disc and
  leaves the stable ones (almost) where they are; needs (C, A) detectable.

References
----------
D. T. Vu and T. H. Nguyen, "Design Low-Order Robust Controller for
Self-Balancing Two-Wheel Vehicle", Math. Probl. Eng. 2021, 6693807,
section 4.3 (10 ms on an Arduino Uno), Table 4 (2nd-order controllers).
K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997,
sections 8.2 (Tustin, prewarping) and 9.5 (anti-windup, observer form).
R. Hanus, M. Kinnaert, J.-L. Henrotte, "Conditioning technique, a general
anti-windup and bumpless transfer method", Automatica 23(6), 1987.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import casadi as ca
import control as ct
import numpy as np

from derive.errors import ControllerSpecError, InputError, SystemTypeError
from derive.params import ParameterSet, VehicleParameters, load_parameters
from derive.linearize import linear_plant
from derive.casadi_model import dynamics_function, rk4_hold_function

from validate.closed_loop import stability_tolerance

__all__ = [
    "METHODS", "ANTI_WINDUP", "DEFAULT_TS", "SamplingError", "SamplingWarning", "Float32Error",
    "DiscreteController", "CaseLoop", "SampledLoopCheck", "SOSRealization", "Float32Check",
    "SensorModel", "LoopRun",
    "as_controller", "check_ts", "discretize", "interconnection_matrix", "sampled_plant", "sampled_closed_loop",
    "require_sampled_stability", "sos_realization", "check_float32", "simulate_float32",
    "simulate_float64", "rk4_step_function", "simulate_sampled", "simulate_continuous",
    "upright_table", "anti_windup_comparison", "format_upright_table", "format_anti_windup_table",
    "NO_SENSOR_ERRORS", "SECTION_LAYOUT", "DeploymentStudy", "deployment_study",
]

METHODS = ("tustin", "zoh")
ANTI_WINDUP = ("none", "conditioning", "observer")
DEFAULT_TS = 0.01  # s, section 4.3 of the paper

#: Relative pole movement (in the s-plane equivalent, log(z)/Ts) that counts
#: as material when the coefficients are rounded to float32.
FLOAT32_POLE_TOL = 1e-3
#: Poles slower than this (rad/s) are compared in absolute terms.
FLOAT32_POLE_FLOOR = 1e-3
#: A discrete stability margin below this fraction of the continuous one
#: counts as collapsing (the sensitivity peak more than doubled, +6 dB).
MARGIN_COLLAPSE_RATIO = 0.5


class SamplingError(InputError):
    """The sampled closed loop is not stable (Ts too long for the design)."""


class SamplingWarning(UserWarning):
    """The sampled closed loop is stable but its margins collapsed."""


class Float32Error(InputError):
    """Rounding the realisation to float32 changes the controller materially."""


# --------------------------------------------------------------------------- inputs

def as_controller(controller, name=None, allow_discrete=False):
    """``name, K = as_controller(controller)``: a continuous SISO ``control.StateSpace``.

    With ``allow_discrete=True`` a discrete controller (a controller file with
    ``"dt"``) is returned as it is.

    Parameters
    ----------
    controller : control.StateSpace, control.TransferFunction, str or object with ``.ss``
        A string is a controller spec (a JSON path or ``paper:NAME``) resolved by
        ``derive.controllers.load_controller``; an object with ``ss`` (and
        ``name``) is a loaded ``Controller``.
    name : str, optional

    Returns
    -------
    name : str
    K : control.StateSpace (continuous, 1 input, 1 output)
    """
    if isinstance(controller, str):
        try:
            from derive.controllers import load_controller
        except ModuleNotFoundError as exc:  # pragma: no cover - until derive.controllers lands
            raise ControllerSpecError(
                f"cannot resolve controller spec {controller!r}: derive.controllers is not available"
            ) from exc
        loaded = load_controller(controller)
        return as_controller(loaded.ss, name or getattr(loaded, "name", controller), allow_discrete)
    if hasattr(controller, "ss") and not isinstance(controller, (ct.StateSpace, ct.TransferFunction)):
        return as_controller(controller.ss, name or getattr(controller, "name", None), allow_discrete)
    if isinstance(controller, ct.TransferFunction):
        controller = ct.ss(controller)
    if not isinstance(controller, ct.StateSpace):
        raise SystemTypeError(
            f"expected a control.StateSpace controller (or a spec string) but found "
            f"{type(controller).__name__}")
    if controller.ninputs != 1 or controller.noutputs != 1:
        raise SystemTypeError(
            f"expected a SISO controller (1 input, 1 output) but found {controller.ninputs} "
            f"input(s), {controller.noutputs} output(s)")
    if controller.dt not in (0, None) and not (allow_discrete and isinstance(controller.dt, (int, float))
                                               and not isinstance(controller.dt, bool) and controller.dt > 0):
        raise SystemTypeError(f"expected a continuous-time controller but found dt = {controller.dt}")
    mats = [np.asarray(m, float) for m in (controller.A, controller.B, controller.C, controller.D)]
    if not all(np.all(np.isfinite(m)) for m in mats):
        raise InputError("the controller's state-space matrices contain non-finite entries")
    return (name or controller.name or "controller"), controller


def check_ts(ts):
    """``ts = check_ts(ts)``: the sampling time as a positive finite float, else :class:`InputError`."""
    try:
        value = float(ts)
    except (TypeError, ValueError):
        raise InputError(f"sampling time Ts must be a number of seconds but found {ts!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise InputError(f"sampling time Ts must be positive and finite (s) but found {value!r}")
    return value


def _check_method(method):
    if method not in METHODS:
        raise InputError(f"unknown discretisation method {method!r}; expected one of {list(METHODS)}")
    return method


# --------------------------------------------------------------------------- discretisation

@dataclass(frozen=True)
class DiscreteController:
    """A sampled controller: the continuous original and its discrete state space."""

    name: str
    continuous: ct.StateSpace
    discrete: ct.StateSpace
    ts: float
    method: str
    prewarp: float | None = None

    @property
    def poles(self):
        return np.linalg.eigvals(np.asarray(self.discrete.A, float))


def discretize(controller, ts=DEFAULT_TS, method="tustin", prewarp=None, name=None, allow_discrete=None):
    """``Kd = discretize(K, ts=0.01, method="tustin", prewarp=None)``.

    Wraps :func:`control.sample_system` (which wraps
    :func:`scipy.signal.cont2discrete`).

    Parameters
    ----------
    controller : see :func:`as_controller`
    ts : float
        Sampling time in s (default 10 ms, the paper's Arduino loop).
    method : {"tustin", "zoh"}
    prewarp : float, optional
        Tustin only: frequency (rad/s) at which the discrete and continuous
        frequency responses agree exactly.  Must be below the Nyquist
        frequency pi/Ts.
    allow_discrete : bool, optional
        Accept a discrete controller (used as it is at its own dt, which must
        equal ``ts``); by default only for a controller file or a loaded
        :class:`derive.controllers.Controller`.

    Returns
    -------
    DiscreteController
    """
    ts = check_ts(ts)
    _check_method(method)
    if allow_discrete is None:      # a controller file or a loaded Controller may be discrete ("dt")
        allow_discrete = isinstance(controller, str) or (
            hasattr(controller, "ss") and not isinstance(controller, (ct.StateSpace, ct.TransferFunction)))
    name, K = as_controller(controller, name, allow_discrete=allow_discrete)
    if not K.isctime():
        # a discrete design (a controller file with "dt") is used as it is, at its own Ts; its
        # continuous counterpart for the side-by-side checks is the exact Tustin preimage
        if abs(float(K.dt) - ts) > 1e-12 * ts:
            raise InputError(f"controller {name!r} is discrete at dt = {float(K.dt):g} s but Ts = {ts:g} s was "
                             f"asked: a discrete design is exported at its own sampling time")
        from validate.deploy.sampled_recovery import tustin_preimage
        return DiscreteController(name=name, continuous=tustin_preimage(K), discrete=K, ts=ts, method=method,
                                  prewarp=None)
    if prewarp is not None:
        if method != "tustin":
            raise InputError(f"prewarping applies to the Tustin method only but method is {method!r}")
        try:
            prewarp = float(prewarp)
        except (TypeError, ValueError):
            raise InputError(f"prewarp frequency must be a number (rad/s) but found {prewarp!r}") from None
        nyquist = math.pi / ts
        if not math.isfinite(prewarp) or not 0.0 < prewarp < nyquist:
            raise InputError(f"prewarp frequency must lie in (0, pi/Ts) = (0, {nyquist:.6g}) rad/s "
                             f"but found {prewarp!r}")
    Kd = ct.sample_system(K, ts, method=method, prewarp_frequency=prewarp, name=f"{name}_d")
    return DiscreteController(name=name, continuous=K, discrete=Kd, ts=ts, method=method, prewarp=prewarp)


def interconnection_matrix(plant, controller):
    """``A_cl = interconnection_matrix(G, K)``: the state matrix of the loop U = K (0 - alpha).

    A_cl = [[A - B D_k C, B C_k], [-B_k C, A_k]] (ARCHITECTURE.md); plant and
    controller must both be continuous or both discrete with the same Ts.
    The plant is taken strictly proper (D = 0), as the vehicle's is.
    """
    A, B, C, D = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C, plant.D))
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (controller.A, controller.B, controller.C, controller.D))
    if np.any(D != 0):
        raise SystemTypeError(f"expected a strictly proper plant (D = 0) but found D = {D.tolist()}")
    if Ak.size == 0:
        return A - B @ Dk @ C
    return np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])


@dataclass(frozen=True)
class CaseLoop:
    """The continuous and the sampled closed loop of one load case side by side.

    ``*_stability_margin`` is 1/||S||inf (the smallest distance of the loop's
    Nyquist curve to -1); it is 0 for an unstable closed loop.
    """

    name: str
    continuous_poles: np.ndarray
    discrete_poles: np.ndarray
    continuous_stable: bool
    discrete_stable: bool
    continuous_max_real: float
    spectral_radius: float
    continuous_stability_margin: float
    discrete_stability_margin: float
    ts: float

    @property
    def equivalent_poles(self):
        """log(z)/Ts of the discrete poles (rad/s), comparable with the continuous ones."""
        return _log_poles(self.discrete_poles, self.ts)


@dataclass(frozen=True)
class SampledLoopCheck:
    """Every load case's sampled closed loop, with the problems found."""

    controller: str
    ts: float
    method: str
    prewarp: float | None
    cases: tuple
    errors: tuple
    warnings: tuple
    compute_delay: float = 0.0

    @property
    def all_stable(self):
        return all(c.discrete_stable for c in self.cases)


def _continuous_stable(A, poles):
    """Strict: every Re p < -tol (validate.closed_loop.stability_tolerance); a pole at 0 is not stable."""
    return bool(np.max(poles.real) < -stability_tolerance(A)) if poles.size else True


def _discrete_stable(A, poles):
    """Strict: every |z| < 1 - tol, with the same numerical tolerance; a pole on the circle is not stable."""
    return bool(np.max(np.abs(poles)) < 1.0 - stability_tolerance(A)) if poles.size else True


def _log_poles(z, ts):
    z = np.asarray(z, complex)
    with np.errstate(divide="ignore"):
        return np.log(np.where(z == 0, 1e-300, z)) / ts


def _sensitivity_margin(plant, controller):
    """1/||S||inf of the loop (exact norm by python-control's linfnorm), 0 if unstable."""
    L = ct.series(controller, plant)
    S = ct.feedback(ct.ss([], [], [], [[1.0]], dt=plant.dt), L, sign=-1)
    norm, _ = ct.linfnorm(S)
    norm = float(norm)
    return 0.0 if not math.isfinite(norm) or norm == 0 else 1.0 / norm


def _check_delay(compute_delay, ts):
    try:
        tau = float(compute_delay)
    except (TypeError, ValueError):
        raise InputError(f"compute delay must be a number of seconds but found {compute_delay!r}") from None
    if not math.isfinite(tau) or not 0.0 <= tau < ts:
        raise InputError(f"compute delay must lie in [0, Ts) = [0, {ts:g}) s but found {compute_delay!r}")
    return tau


def sampled_plant(plant, ts, compute_delay=0.0):
    """``Gd = sampled_plant(G, ts, compute_delay=0.0)``: the ZOH plant, with an optional computation delay.

    With tau = ``compute_delay`` > 0 the new U reaches the motor tau after
    the sample instant (sensor read and computation), the previous U being
    held until then:  x+ = Phi x + Gamma0 u + Gamma1 u_prev, u_prev+ = u,
    with Phi = Phi(Ts - tau) Phi(tau), Gamma1 = Phi(Ts - tau) Gamma(tau),
    Gamma0 = Gamma(Ts - tau), each piece from :func:`control.sample_system`
    (ZOH).  The extra state is u_prev.
    """
    ts = check_ts(ts)
    tau = _check_delay(compute_delay, ts)
    if tau == 0.0:
        return ct.sample_system(plant, ts, method="zoh")
    first = ct.sample_system(plant, tau, method="zoh")
    second = ct.sample_system(plant, ts - tau, method="zoh")
    P1, G1 = np.asarray(first.A, float), np.asarray(first.B, float)
    P2, G2 = np.asarray(second.A, float), np.asarray(second.B, float)
    n, m = P1.shape[0], G1.shape[1]
    A = np.block([[P2 @ P1, P2 @ G1], [np.zeros((m, n)), np.zeros((m, m))]])
    B = np.vstack([G2, np.eye(m)])
    C = np.hstack([np.asarray(plant.C, float), np.zeros((plant.noutputs, m))])
    return ct.ss(A, B, C, np.zeros((plant.noutputs, m)), dt=ts)


def sampled_closed_loop(dc, params=None, compute_delay=0.0):
    """``check = sampled_closed_loop(Kd, params=None)``: the discrete loop on every load case.

    The plant of each load case is discretised with a zero-order hold (the
    H-bridge holds the PWM duty for one period), optionally with a
    computation delay (:func:`sampled_plant`), closed with ``dc.discrete``
    and compared with the continuous loop.

    Parameters
    ----------
    dc : DiscreteController
    params : ParameterSet, optional (default :func:`derive.params.load_parameters`)
    compute_delay : float, s in [0, Ts)

    Returns
    -------
    SampledLoopCheck
        ``errors`` lists every load case whose discrete loop is unstable;
        ``warnings`` every case whose stability margin fell below
        MARGIN_COLLAPSE_RATIO times the continuous one.
    """
    if not isinstance(dc, DiscreteController):
        raise SystemTypeError(f"expected a DiscreteController but found {type(dc).__name__}")
    params = params if params is not None else load_parameters()
    if not isinstance(params, ParameterSet):
        raise SystemTypeError(f"expected a ParameterSet but found {type(params).__name__}")
    tau = _check_delay(compute_delay, dc.ts)
    how = f"Ts = {dc.ts:g} s ({dc.method}" + (f", compute delay {tau:g} s)" if tau else ")")
    cases, errors, warns = [], [], []
    for case in params.cases:
        G = linear_plant(case.parameters, case.name).ss
        Gd = sampled_plant(G, dc.ts, tau)
        Ac, Ad = interconnection_matrix(G, dc.continuous), interconnection_matrix(Gd, dc.discrete)
        pc, pd = np.linalg.eigvals(Ac), np.linalg.eigvals(Ad)
        c_stable = _continuous_stable(Ac, pc)
        d_stable = _discrete_stable(Ad, pd)
        sm_c = _sensitivity_margin(G, dc.continuous) if c_stable else 0.0
        sm_d = _sensitivity_margin(Gd, dc.discrete) if d_stable else 0.0
        rho = float(np.max(np.abs(pd)))
        loop = CaseLoop(case.name, pc, pd, c_stable, d_stable, float(np.max(pc.real)), rho,
                        sm_c, sm_d, dc.ts)
        cases.append(loop)
        worst = pd[np.argmax(np.abs(pd))]
        if not c_stable:
            errors.append(f"{case.name}: the continuous closed loop is already unstable "
                          f"(max Re = {loop.continuous_max_real:+.4g} 1/s)")
        elif not d_stable:
            errors.append(f"{case.name}: the discrete closed loop at {how} is "
                          f"unstable: |z| = {rho:.6g}{'' if rho > 1 + 5e-7 else f' ({rho - 1:+.3g} from 1)'} >= 1 at "
                          f"z = {worst.real:.6g}{worst.imag:+.6g}j "
                          f"(continuous max Re = {loop.continuous_max_real:+.4g} 1/s)")
        elif sm_d < MARGIN_COLLAPSE_RATIO * sm_c:
            warns.append(f"{case.name}: stability margin 1/||S||inf collapses from {sm_c:.3g} "
                         f"(continuous) to {sm_d:.3g} ({how[:-1].replace(' (', ', ')})")
    return SampledLoopCheck(dc.name, dc.ts, dc.method, dc.prewarp, tuple(cases), tuple(errors), tuple(warns),
                            tau)


def require_sampled_stability(check, allow_unstable=False):
    """``require_sampled_stability(check)``: raise :class:`SamplingError` on an unstable loop.

    Margin collapses are issued as :class:`SamplingWarning`.  With
    ``allow_unstable=True`` the errors become warnings too (for exporting a
    design that is known to fail, e.g. to reproduce the paper).
    """
    for w in check.warnings:
        warnings.warn(w, SamplingWarning, stacklevel=2)
    if check.errors:
        text = "; ".join(check.errors)
        sampling_only = [c for c in check.cases if c.continuous_stable and not c.discrete_stable]
        hint = (". Try a shorter Ts or Tustin prewarping near the crossover frequency" if sampling_only
                else ". The continuous design itself does not stabilise these cases: no sampling time helps")
        if allow_unstable:
            warnings.warn(text, SamplingWarning, stacklevel=2)
        else:
            raise SamplingError(
                f"controller {check.controller!r} at Ts = {check.ts:g} s ({check.method}"
                f"{'' if check.prewarp is None else f', prewarp {check.prewarp:g} rad/s'}"
                f"{f', compute delay {check.compute_delay:g} s' if check.compute_delay else ''}) does not "
                f"stabilise every load case: {text}{hint}")
    return check


# --------------------------------------------------------------------------- float32 realisation

def _f32(x):
    return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)


def _eval_ss(sys, z):
    A, B, C, D = (np.asarray(m, complex) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return complex(D[0, 0])
    return complex((C @ np.linalg.solve(z * np.eye(n) - A, B) + D)[0, 0])


def _zeros_poles(sys):
    """Finite zeros (SLICOT, via control.zeros) and poles (eigenvalues) of a SISO state space."""
    poles = np.linalg.eigvals(np.asarray(sys.A, float)) if sys.nstates else np.array([], complex)
    zeros = np.atleast_1d(np.asarray(ct.zeros(sys), complex)) if sys.nstates else np.array([], complex)
    return zeros[np.isfinite(zeros)], poles


def _discrete_zeros_poles(dc):
    """Zeros and poles of the sampled controller.

    Tustin maps every root exactly, z = (c + s)/(c - s) with c = 2/Ts (or
    w0/tan(w0 Ts/2) when prewarped at w0), and puts the n - m zeros at
    infinity at z = -1; so they are mapped from the continuous roots rather
    than recomputed from the discrete matrices (where a multiple zero at
    -1 would scatter by eps^(1/k)).  ZOH poles are exp(p Ts); its sampling
    zeros have no closed form and come from the discrete state space.
    """
    zc, pc = _zeros_poles(dc.continuous)
    if dc.method == "tustin":
        c = 2.0 / dc.ts if dc.prewarp is None else dc.prewarp / math.tan(dc.prewarp * dc.ts / 2.0)
        zd = (c + zc) / (c - zc)
        pd = (c + pc) / (c - pc)
        zd = np.concatenate([zd, -np.ones(len(pc) - len(zc))])
        return zd, pd
    zd, _ = _zeros_poles(dc.discrete)
    return zd, np.exp(pc * dc.ts)


def _zpk_of(sys, zeros=None, poles=None):
    """Zeros, poles and gain of a SISO state space (SLICOT zeros, eigenvalue poles unless given)."""
    if zeros is None or poles is None:
        zeros, poles = _zeros_poles(sys)
    # gain: match the response at points away from every pole and zero
    radius = 1.5 + np.max(np.abs(np.concatenate([poles, zeros, [0.0]])))
    best = None
    for angle in (0.3, 1.1, 2.3, 0.7):
        z0 = radius * np.exp(1j * angle)
        k = _eval_ss(sys, z0) / (np.prod(z0 - zeros) / np.prod(z0 - poles))
        if best is None or abs(k.imag) < abs(best.imag):
            best = k
    return zeros, poles, float(best.real)


#: Column layout of one section's coefficients.
SECTION_LAYOUT = ("a11", "a12", "a21", "a22", "b1", "b2", "c1", "c2", "d")


@dataclass(frozen=True)
class SOSRealization:
    """A discrete SISO controller as a cascade of second-order sections, rounded to float32.

    Section i is a 2-state system ``s+ = A_i s + b_i w``, ``y = c_i s + d_i w``
    whose input w is the previous section's output (the first's is the error
    e = -alpha).  ``A_i`` is held in modal form, so that its eigenvalues are
    stored directly and keep float32's relative accuracy: a complex pair
    sigma +- j omega as [[sigma, omega], [-omega, sigma]], two real poles as
    the triangle [[p1, 1], [0, p2]] (a double pole included), a single real
    pole as [[p, 0], [0, 0]].  Rows of ``sections`` follow
    :data:`SECTION_LAYOUT` and hold the float32 values (as float64);
    ``sections64`` the unrounded ones.  ``L`` (2 per section) is the
    anti-windup gain, float32-rounded.
    """

    name: str
    ts: float
    method: str
    prewarp: float | None
    sections: np.ndarray
    sections64: np.ndarray
    u_max: float
    anti_windup: str
    L: np.ndarray
    discrete: ct.StateSpace
    continuous: ct.StateSpace

    @property
    def n_sections(self):
        return int(self.sections.shape[0])

    def state_space(self, rounded=True):
        """The cascade as one discrete ``control.StateSpace`` (two states per section)."""
        return _cascade_ss(self.sections if rounded else self.sections64, self.ts)

    def poles(self, rounded=True):
        """Controller poles: the eigenvalues of each section's 2x2 A (exact for the modal forms)."""
        sos = self.sections if rounded else self.sections64
        return np.concatenate([_section_poles(row) for row in sos])

    def antiwindup_matrix(self):
        """A - L C of the cascade: the controller's dynamics while saturated."""
        sys = self.state_space()
        return np.asarray(sys.A, float) - np.outer(self.L, np.asarray(sys.C, float)[0])


def _section_poles(row):
    A = np.array([[row[0], row[1]], [row[2], row[3]]])
    if A[1, 0] == 0.0:  # triangular (real poles): the diagonal, exactly
        if A[0, 1] == 0.0 and A[1, 1] == 0.0 and row[5] == 0.0 and row[7] == 0.0:
            return np.array([A[0, 0] + 0j])  # first-order section, second state unused
        return np.array([A[0, 0] + 0j, A[1, 1] + 0j])
    if A[0, 0] == A[1, 1] and A[0, 1] == -A[1, 0]:  # rotation form: sigma +- j omega, exactly
        return np.array([A[0, 0] + 1j * A[0, 1], A[0, 0] - 1j * A[0, 1]])
    return np.linalg.eigvals(A).astype(complex)


def _cascade_ss(sos, ts):
    n = sos.shape[0]
    A = np.zeros((2 * n, 2 * n))
    B = np.zeros((2 * n, 1))
    cin = np.zeros(2 * n)  # the input of section i is w_i = cin s + din e
    din = 1.0
    for i, (a11, a12, a21, a22, b1, b2, c1, c2, d) in enumerate(sos):
        j = 2 * i
        bi = np.array([b1, b2])
        A[j:j + 2, j:j + 2] = [[a11, a12], [a21, a22]]
        A[j:j + 2, :] += np.outer(bi, cin)
        B[j:j + 2, 0] = bi * din
        cout = d * cin
        cout[j] += c1
        cout[j + 1] += c2
        cin, din = cout, d * din
    return ct.ss(A, B, cin.reshape(1, -1), [[din]], dt=ts)


def _group(zeros, poles):
    """Group poles into sections (complex pairs; real poles two by two, sorted) and give each
    section its nearest zeros (complex zero pairs first, to the 2-pole sections)."""
    tol = 1e-9
    cplx = sorted([p for p in poles if p.imag > tol * max(1.0, abs(p))], key=abs)
    real = sorted([p.real for p in poles if abs(p.imag) <= tol * max(1.0, abs(p))])
    groups = [[c, c.conjugate()] for c in cplx]
    groups += [[complex(real[i]), complex(real[i + 1])] for i in range(0, len(real) - 1, 2)]
    if len(real) % 2:
        groups.append([complex(real[-1])])
    groups.sort(key=lambda g: max(abs(x) for x in g))  # poles nearest the unit circle last
    assigned = [[] for _ in groups]
    zc = sorted([z for z in zeros if z.imag > tol * max(1.0, abs(z))], key=lambda z: -abs(z))
    zr = [z.real for z in zeros if abs(z.imag) <= tol * max(1.0, abs(z))]
    for z in zc:
        free = [i for i, g in enumerate(groups) if len(g) == 2 and not assigned[i]]
        i = min(free, key=lambda i: min(abs(z - p) for p in groups[i]))
        assigned[i] = [z, z.conjugate()]
    for z in sorted(zr, key=lambda z: -abs(z)):
        free = [i for i, g in enumerate(groups) if len(assigned[i]) < len(g)]
        i = min(free, key=lambda i: min(abs(z - p) for p in groups[i]))
        assigned[i].append(complex(z))
    return groups, assigned


def _section_row(poles, zeros, gain):
    """Modal 2-state realisation of gain * prod(z - zeros) / prod(z - poles) (at most 2 of each)."""
    num = np.real(np.poly(zeros)) * gain if zeros else np.array([gain])
    if len(poles) == 1:
        p = poles[0].real
        d = num[0] if len(num) == 2 else 0.0
        n0 = num[-1] - d * (-p) if len(num) == 2 else num[0]  # N - d (z - p)
        beta = math.sqrt(abs(n0)) or 1.0
        return [p, 0.0, 0.0, 0.0, beta, 0.0, n0 / beta, 0.0, d]
    den = np.real(np.poly(poles))
    num = np.concatenate([np.zeros(3 - len(num)), num])
    d = num[0]
    n1, n0 = num[1] - d * den[1], num[2] - d * den[2]  # N - d D = n1 z + n0
    if abs(poles[0].imag) > 0:
        sigma, omega = poles[0].real, abs(poles[0].imag)
        A = [sigma, omega, -omega, sigma]
        c2, c1 = n1, (n0 + n1 * sigma) / omega
    else:
        p1, p2 = poles[0].real, poles[1].real
        A = [p1, 1.0, 0.0, p2]
        c2, c1 = n1, n0 + n1 * p1
    beta = math.sqrt(math.hypot(c1, c2)) or 1.0
    return A + [0.0, beta, c1 / beta, c2 / beta, d]


def _antiwindup_gain(sys, mode):
    A = np.asarray(sys.A, float)
    B = np.asarray(sys.B, float)[:, 0]
    C = np.asarray(sys.C, float)[0]
    D = float(np.asarray(sys.D)[0, 0])
    n = A.shape[0]
    if mode == "none":
        return np.zeros(n)
    if mode == "conditioning":
        if D == 0.0:
            raise InputError("anti-windup 'conditioning' needs a controller with a direct feedthrough "
                             "(D != 0) but D = 0 here; use 'observer'")
        L = B / D
        rho = float(np.max(np.abs(np.linalg.eigvals(A - np.outer(L, C)))))
        if rho >= 1.0:
            raise InputError(f"anti-windup 'conditioning' needs the discrete controller's zeros inside "
                             f"the unit circle but the largest has |z| = {rho:.6g}; use 'observer'")
        return L
    if mode == "observer":
        Q = 1e-6 * np.eye(n)
        try:
            K, _, _ = ct.dlqr(A.T, C.reshape(-1, 1), Q, np.array([[1.0]]))
        except Exception as exc:  # slycot/scipy raise various types for undetectable pairs
            raise InputError(f"anti-windup 'observer' needs (C, A) detectable: {exc}") from None
        return np.asarray(K, float).reshape(-1)
    raise InputError(f"unknown anti-windup scheme {mode!r}; expected one of {list(ANTI_WINDUP)}")


def sos_realization(dc, u_max=15.0, anti_windup="none"):
    """``real = sos_realization(Kd, u_max=15.0, anti_windup="none")``: float32 second-order sections.

    The zeros (SLICOT transmission zeros), poles (eigenvalues) and gain of
    ``dc.discrete`` are grouped into sections of at most two poles and two
    zeros (each zero goes to the section with the nearest pole), every
    section is realised in modal form (see :class:`SOSRealization`; no
    polynomial of degree above 2 is ever formed) and the coefficients are
    rounded to float32.  The gain sits in the first section.

    Parameters
    ----------
    dc : DiscreteController
    u_max : float
        Saturation of the output (V), > 0.
    anti_windup : {"none", "conditioning", "observer"}
        See the module docstring.

    Returns
    -------
    SOSRealization
    """
    if not isinstance(dc, DiscreteController):
        raise SystemTypeError(f"expected a DiscreteController but found {type(dc).__name__}")
    try:
        u_max = float(u_max)
    except (TypeError, ValueError):
        raise InputError(f"U_max must be a number of volts but found {u_max!r}") from None
    if not math.isfinite(u_max) or u_max <= 0:
        raise InputError(f"U_max must be positive and finite (V) but found {u_max!r}")
    if anti_windup not in ANTI_WINDUP:
        raise InputError(f"unknown anti-windup scheme {anti_windup!r}; expected one of {list(ANTI_WINDUP)}")
    Kd = dc.discrete
    if Kd.nstates == 0:
        rows = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(np.asarray(Kd.D)[0, 0])]]
    else:
        z, p, k = _zpk_of(Kd, *_discrete_zeros_poles(dc))
        if len(z) > len(p):
            raise SystemTypeError(f"expected a proper controller but found {len(z)} zeros, {len(p)} poles")
        groups, assigned = _group(z, p)
        rows = [_section_row(g, a, k if i == 0 else 1.0) for i, (g, a) in enumerate(zip(groups, assigned))]
    sos64 = np.array(rows, float)
    sos32 = _f32(sos64)
    # the gain is designed on the unrounded cascade; check_float32 re-checks it after rounding
    L = _f32(_antiwindup_gain(_cascade_ss(sos64, dc.ts), anti_windup))
    return SOSRealization(dc.name, dc.ts, dc.method, dc.prewarp, sos32, sos64, u_max, anti_windup, L,
                          Kd, dc.continuous)


@dataclass(frozen=True)
class Float32Check:
    """What rounding to float32 did to the controller and to every sampled closed loop."""

    poles64: np.ndarray
    poles32: np.ndarray
    max_relative_shift: float
    unstable_poles64: int
    unstable_poles32: int
    cases: tuple  # (name, rho64, rho32)
    realization_error: float
    problems: tuple

    @property
    def ok(self):
        return not self.problems


def check_float32(real, params=None, raise_on_error=True, tol=FLOAT32_POLE_TOL, compute_delay=0.0):
    """``chk = check_float32(real, params=None)``: poles and closed loops after float32 rounding.

    Checks (a) every controller pole, computed section by section from the
    rounded coefficients, against the unrounded one (relative shift of
    log(z)/Ts, slower poles than FLOAT32_POLE_FLOOR rad/s compared in absolute
    terms); (b) the number of controller poles outside the unit circle; (c)
    every load case's discrete closed loop with the rounded cascade; (d) the
    cascade against the discretised controller (largest relative frequency
    response error up to Nyquist, which catches a wrong grouping).

    Raises
    ------
    Float32Error
        if any check fails and ``raise_on_error`` (the message gives the numbers).
    """
    if not isinstance(real, SOSRealization):
        raise SystemTypeError(f"expected an SOSRealization but found {type(real).__name__}")
    params = params if params is not None else load_parameters()
    ts = real.ts
    p64_list, p32_list, shift, worst = [], [], 0.0, (0j, 0j)
    for r64, r32 in zip(real.sections64, real.sections):
        a, b = _section_poles(r64), _section_poles(r32)
        if len(a) != len(b):
            shift, worst = math.inf, (complex(a[0]) if len(a) else 0j, complex(b[0]) if len(b) else 0j)
            continue
        if len(a) == 2 and (abs(a[0] - b[1]) + abs(a[1] - b[0]) < abs(a[0] - b[0]) + abs(a[1] - b[1])):
            b = b[::-1]
        sa, sb = _log_poles(a, ts), _log_poles(b, ts)
        for x, y, za, zb in zip(sa, sb, a, b):
            if za == 0 or zb == 0:
                d = abs(za - zb)
            else:
                d = abs(x - y) / max(abs(x), FLOAT32_POLE_FLOOR)
            if d > shift:
                shift, worst = float(d), (complex(za), complex(zb))
        p64_list.extend(a)
        p32_list.extend(b)
    p64, p32 = np.array(p64_list), np.array(p32_list)
    tol_k = stability_tolerance(np.asarray(real.discrete.A, float)) if real.discrete.nstates else 0.0
    u64 = int(np.sum(np.abs(p64) >= 1.0 - tol_k))
    u32 = int(np.sum(np.abs(p32) >= 1.0 - tol_k))
    problems = []
    if shift > tol:
        problems.append(f"float32 rounding moves a controller pole by {shift:.3g} (relative, in log(z)/Ts) "
                        f"> {tol:g}: z = {worst[0]:.9g} -> {worst[1]:.9g}")
    if u64 != u32:
        moved = [(a, b) for a, b in zip(p64, p32) if (abs(a) >= 1.0 - tol_k) != (abs(b) >= 1.0 - tol_k)]
        detail = ", ".join(f"z = {complex(a):.12g} -> {complex(b):.12g}" for a, b in moved[:3])
        problems.append(f"float32 rounding changes the number of controller poles on/outside the unit "
                        f"circle (|z| >= 1 - {tol_k:.3g}) from {u64} to {u32} ({detail})")
    cascade = real.state_space(rounded=True)
    cases = []
    for case in params.cases:
        Gd = sampled_plant(linear_plant(case.parameters, case.name).ss, ts, compute_delay)
        A64, A32 = interconnection_matrix(Gd, real.discrete), interconnection_matrix(Gd, cascade)
        e64, e32 = np.linalg.eigvals(A64), np.linalg.eigvals(A32)
        r64, r32 = float(np.max(np.abs(e64))), float(np.max(np.abs(e32)))
        cases.append((case.name, r64, r32))
        if _discrete_stable(A64, e64) and not _discrete_stable(A32, e32):
            problems.append(f"{case.name}: float32 rounding makes the discrete closed loop unstable: "
                            f"spectral radius {r64:.12g} -> {r32:.12g}")
    if real.anti_windup != "none":
        A64 = np.asarray(_cascade_ss(real.sections64, ts).A, float)
        C64 = np.asarray(_cascade_ss(real.sections64, ts).C, float)[0]
        rho_aw64 = float(np.max(np.abs(np.linalg.eigvals(A64 - np.outer(real.L, C64)))))
        rho_aw32 = float(np.max(np.abs(np.linalg.eigvals(real.antiwindup_matrix()))))
        if rho_aw64 < 1.0 <= rho_aw32:
            problems.append(f"float32 rounding makes the saturated ({real.anti_windup}) controller "
                            f"dynamics unstable: spectral radius {rho_aw64:.9g} -> {rho_aw32:.9g}")
    w = np.pi / ts * np.logspace(-5, 0, 200)[:-1]
    h_ref = np.array([_eval_ss(real.discrete, np.exp(1j * wi * ts)) for wi in w])
    h_sos = np.array([_eval_ss(_cascade_ss(real.sections64, ts), np.exp(1j * wi * ts)) for wi in w])
    err = float(np.max(np.abs(h_sos - h_ref) / np.maximum(np.abs(h_ref), 1e-300)))
    if err > 1e-6:
        problems.append(f"the section cascade does not reproduce the discretised controller: largest "
                        f"relative frequency-response error {err:.3g} > 1e-6")
    chk = Float32Check(p64, p32, shift, u64, u32, tuple(cases), err, tuple(problems))
    if problems and raise_on_error:
        raise Float32Error(f"controller {real.name!r} is not safe in float32: " + "; ".join(problems))
    return chk


# --------------------------------------------------------------------------- the generated C, in Python

def simulate_float32(real, tilt, state=None):
    """``u, state = simulate_float32(real, tilt)``: the generated C's output, bit for bit.

    Runs the cascade in IEEE float32 with exactly the operation order of
    ``flywheel_bike_step``: per section y = (d w + c1 s1) + c2 s2, then the
    saturation, then s1 <- (a11 s1 + a12 s2) + b1 w [+ l1 (u - v)] and
    likewise s2.  A non-finite tilt returns 0 V and leaves the state
    unchanged, as the C does.

    Parameters
    ----------
    real : SOSRealization
    tilt : array_like, measured tilt angles (rad), one per sample
    state : ndarray (n_sections, 2) of float32, optional (default zeros)

    Returns
    -------
    u : ndarray of float32 (V)
    state : ndarray, the final state
    """
    f = np.float32
    rows = [[f(v) for v in row] for row in real.sections]
    L = [[f(v) for v in pair] for pair in real.L.reshape(-1, 2)]
    aw = real.anti_windup != "none"
    umax = f(real.u_max)
    n = real.n_sections
    s = [[f(0), f(0)] for _ in range(n)] if state is None else [[f(a), f(b)] for a, b in np.asarray(state)]
    tilt = np.asarray(tilt, dtype=np.float32)
    out = np.empty(tilt.shape, np.float32)
    win = [f(0)] * n
    with np.errstate(over="ignore", invalid="ignore"):
        for k, a in enumerate(tilt):
            if not np.isfinite(a):
                out[k] = f(0)
                continue
            w = f(0) - a
            for i in range(n):
                r = rows[i]
                win[i] = w
                w = r[8] * w + r[6] * s[i][0] + r[7] * s[i][1]
            v = w
            u = umax if v > umax else (-umax if v < -umax else v)
            dd = u - v
            for i in range(n):
                r, (s1, s2) = rows[i], s[i]
                n1 = r[0] * s1 + r[1] * s2 + r[4] * win[i]
                n2 = r[2] * s1 + r[3] * s2 + r[5] * win[i]
                if aw:
                    n1 = n1 + L[i][0] * dd
                    n2 = n2 + L[i][1] * dd
                s[i] = [n1, n2]
            out[k] = u
    return out, np.array(s, np.float32)


def simulate_float64(real, tilt):
    """``u = simulate_float64(real, tilt)``: the unsaturated discrete controller in float64.

    The reference the float32 code is compared with: ``real.discrete`` (the
    output of :func:`control.sample_system`, not the sections) driven by
    e = -tilt, via :func:`control.forced_response`.
    """
    tilt = np.asarray(tilt, float)
    t = np.arange(tilt.size) * real.ts
    resp = ct.forced_response(real.discrete, T=t, U=-tilt)
    return np.asarray(resp.outputs, float).reshape(-1)


# --------------------------------------------------------------------------- nonlinear sampled-data loop

def rk4_step_function(h, substeps):
    """``F = rk4_step_function(h, substeps)``: :func:`derive.casadi_model.rk4_hold_function` (U held over h)."""
    return rk4_hold_function(h, substeps)


@functools.lru_cache(maxsize=None)
def _continuous_loop_function(A_k, B_k, C_k, D_k, u_max, dt, n_steps):
    """casadi mapaccum of RK4 steps of plant + continuous controller with u = sat(C x_k - D alpha)."""
    f = dynamics_function()
    Ak, Bk, Ck, Dk = (np.array(m, float).reshape(s) for m, s in
                      zip((A_k, B_k, C_k, D_k), ((len(B_k), len(B_k)), (len(B_k), 1), (1, len(B_k)), (1, 1))))
    nk = Ak.shape[0]
    z = ca.SX.sym("z", 3 + nk)
    p = ca.SX.sym("p", f.size1_in(2))

    def rhs(zz):
        x, xk = zz[:3], zz[3:]
        e = -x[0]
        v = ca.mtimes(ca.DM(Ck), xk) + Dk[0, 0] * e if nk else Dk[0, 0] * e
        u = ca.fmin(ca.fmax(v, -u_max), u_max)
        dx = f(x, u, p)
        dxk = ca.mtimes(ca.DM(Ak), xk) + ca.DM(Bk) * e if nk else ca.SX(0, 1)
        return ca.vertcat(dx, dxk), u

    k1, u1 = rhs(z)
    k2, _ = rhs(z + dt / 2 * k1)
    k3, _ = rhs(z + dt / 2 * k2)
    k4, _ = rhs(z + dt * k3)
    znext = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("flywheel_bike_continuous_loop_step", [z, p], [znext, u1])
    return step.mapaccum("flywheel_bike_continuous_loop", n_steps, [0], [0])


@dataclass(frozen=True)
class SensorModel:
    """Tilt measurement: alpha + N(0, noise_std) rounded to a multiple of ``quantum`` (rad).

    Defaults: noise 0.05 deg rms (a complementary-filtered MPU-6050 tilt; an
    assumption, not a datasheet figure) and the accelerometer's resolution
    at +-2 g (16-bit, 1/16384 g, i.e. asin(1/16384) = 6.1e-5 rad).
    ``pwm_levels`` quantises U to the Arduino's 8-bit PWM (255 steps of
    U_max); 0 disables it.
    """

    noise_std: float = math.radians(0.05)
    quantum: float = math.asin(1.0 / 16384.0)
    pwm_levels: int = 255
    seed: int = 0

    def measure(self, alpha, rng):
        y = alpha + (self.noise_std * rng.standard_normal() if self.noise_std > 0 else 0.0)
        return round(y / self.quantum) * self.quantum if self.quantum > 0 else y


NO_SENSOR_ERRORS = SensorModel(noise_std=0.0, quantum=0.0, pwm_levels=0)


@dataclass(frozen=True)
class LoopRun:
    """One closed-loop run with the nonlinear plant.

    ``upright``: |alpha| stayed below ``fall_angle`` the whole time and its
    mean over the last second is below ``settle_angle``.
    """

    kind: str  # "sampled" or "continuous"
    case: str
    t: np.ndarray
    alpha: np.ndarray
    delta_dot: np.ndarray
    u: np.ndarray
    upright: bool
    max_abs_alpha: float
    final_abs_alpha: float
    saturated_fraction: float
    max_abs_delta_dot: float


def _make_run(kind, case, t, X, U, u_max, fall_angle, settle_angle, ts):
    alpha = X[:, 0]
    finite = bool(np.all(np.isfinite(X)))
    max_a = float(np.max(np.abs(alpha))) if finite else math.inf
    tail = max(1, int(round(1.0 / ts)))
    final_a = float(np.mean(np.abs(alpha[-tail:]))) if finite else math.inf
    upright = finite and max_a < fall_angle and final_a < settle_angle
    sat = float(np.mean(np.abs(U) >= u_max * (1 - 1e-6)))
    return LoopRun(kind, case, t, alpha, X[:, 2], U, bool(upright), max_a, final_a, sat,
                   float(np.max(np.abs(X[:, 2]))) if finite else math.inf)


def simulate_sampled(real, params, alpha0=math.radians(2.0), t_final=30.0, sensor=SensorModel(),
                     substeps=10, fall_angle=math.radians(10.0), settle_angle=math.radians(0.5),
                     case="plant", compute_delay=0.0):
    """``run = simulate_sampled(real, params)``: the exported controller on the nonlinear vehicle.

    Every Ts: measure alpha (noise, quantisation), run :func:`simulate_float32`
    for one sample (the C code's arithmetic, with its saturation and
    anti-windup), quantise U to the PWM resolution, hold it for Ts while
    :func:`rk4_step_function` integrates the CasADi model.  With
    ``compute_delay`` = tau > 0 (sensor read + computation, 0 <= tau < Ts)
    the previous U stays on for tau after each sample instant.

    Parameters
    ----------
    real : SOSRealization
    params : VehicleParameters
    alpha0 : float, initial tilt (rad), default 2 deg (the paper's off-angle, section 4.2)
    t_final : float (s)
    sensor : SensorModel
    substeps : int, RK4 steps per sample
    compute_delay : float (s)

    Returns
    -------
    LoopRun
    """
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"expected VehicleParameters but found {type(params).__name__}")
    ts = real.ts
    tau = _check_delay(compute_delay, ts)
    n = int(round(t_final / ts))
    if tau > 0:
        n1 = max(1, int(round(substeps * tau / ts)))
        F1, F2 = rk4_step_function(tau, n1), rk4_step_function(ts - tau, max(1, int(substeps) - n1))
        u_prev = [0.0]

        def F(x, u, p):
            x = F1(x, u_prev[0], p)
            u_prev[0] = u
            return F2(x, u, p)
    else:
        F = rk4_step_function(ts, int(substeps))
    p = np.array(params.vector(), float)
    rng = np.random.default_rng(sensor.seed)
    x = np.array([alpha0, 0.0, 0.0])
    X = np.empty((n + 1, 3))
    U = np.zeros(n + 1)
    X[0] = x
    state = None
    q_u = real.u_max / sensor.pwm_levels if sensor.pwm_levels else 0.0
    for k in range(n):
        y = sensor.measure(x[0], rng)
        u32, state = simulate_float32(real, [y], state)
        u = float(u32[0])
        if q_u:
            u = round(u / q_u) * q_u
        u = min(max(u, -real.u_max), real.u_max)
        U[k] = u
        x = np.asarray(F(x, u, p)).reshape(-1)
        X[k + 1] = x
        if not np.all(np.isfinite(x)) or abs(x[0]) > math.pi:  # fallen over: stop integrating
            X[k + 2:] = X[k + 1]
            U[k + 1:] = u
            n = k + 1
            break
    U[-1] = U[-2]
    t = np.arange(X.shape[0]) * ts
    return _make_run("sampled", case, t, X, U, real.u_max, fall_angle, settle_angle, ts)


def simulate_continuous(controller, params, u_max=15.0, alpha0=math.radians(2.0), t_final=30.0,
                        dt=1e-3, fall_angle=math.radians(10.0), settle_angle=math.radians(0.5),
                        case="plant"):
    """``run = simulate_continuous(K, params)``: the continuous controller on the nonlinear vehicle.

    Plant and controller states integrated together by fixed-step RK4
    (step ``dt``), U = sat(K (0 - alpha)) at +-u_max, no sensor errors and
    no anti-windup (the continuous design as the paper simulates it, but
    with the 15 V motor limit).  Returns a :class:`LoopRun` sampled every
    ``dt``.
    """
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"expected VehicleParameters but found {type(params).__name__}")
    _, K = as_controller(controller)
    nk = K.nstates
    n = int(round(t_final / dt))
    tup = lambda m: tuple(np.asarray(m, float).reshape(-1).tolist())  # noqa: E731
    F = _continuous_loop_function(tup(K.A), tup(K.B), tup(K.C), tup(K.D), float(u_max), float(dt), n)
    z0 = np.concatenate([[alpha0, 0.0, 0.0], np.zeros(nk)])
    Z, Uc = F(z0, np.array(params.vector(), float))
    Z = np.asarray(Z).T
    X = np.vstack([z0[:3], Z[:, :3]])
    U = np.concatenate([np.asarray(Uc).reshape(-1), [np.nan]])
    U[-1] = U[-2]
    over = np.flatnonzero(~np.isfinite(X[:, 0]) | (np.abs(X[:, 0]) > math.pi))
    if over.size:  # fallen over: freeze the record there, as simulate_sampled does
        X[over[0] + 1:] = X[over[0]]
        U[over[0]:] = U[max(over[0] - 1, 0)]
    t = np.arange(n + 1) * dt
    return _make_run("continuous", case, t, X, U, u_max, fall_angle, settle_angle, dt)


def upright_table(real, params=None, t_final=30.0, sensor=SensorModel(), alpha0=math.radians(2.0),
                  compute_delay=0.0):
    """``rows = upright_table(real)``: continuous and sampled runs of every load case, side by side.

    Returns a tuple of ``(case, continuous LoopRun, sampled LoopRun)``.
    """
    params = params if params is not None else load_parameters()
    rows = []
    for case in params.cases:
        c = simulate_continuous(real.continuous, case.parameters, u_max=real.u_max, alpha0=alpha0,
                                t_final=t_final, case=case.name)
        s = simulate_sampled(real, case.parameters, alpha0=alpha0, t_final=t_final, sensor=sensor,
                             case=case.name, compute_delay=compute_delay)
        rows.append((case.name, c, s))
    return tuple(rows)


def anti_windup_comparison(dc, params=None, schemes=ANTI_WINDUP, t_final=30.0, sensor=SensorModel(),
                           alpha0=math.radians(2.0), u_max=None):
    """``rows = anti_windup_comparison(Kd)``: the sampled loop with each anti-windup scheme.

    Returns a tuple of ``(scheme, case, LoopRun)``; a scheme that does not
    apply to the controller (e.g. conditioning with zeros outside the unit
    circle) is reported as ``(scheme, case, reason)`` with the reason a str.
    """
    params = params if params is not None else load_parameters()
    u_max = params.nominal.U_max if u_max is None else u_max
    rows = []
    for scheme in schemes:
        try:
            real = sos_realization(dc, u_max=u_max, anti_windup=scheme)
        except InputError as exc:
            rows.extend((scheme, c.name, str(exc)) for c in params.cases)
            continue
        for case in params.cases:
            rows.append((scheme, case.name, simulate_sampled(real, case.parameters, alpha0=alpha0,
                                                             t_final=t_final, sensor=sensor,
                                                             case=case.name)))
    return tuple(rows)


def _deg(x):
    return "inf" if not math.isfinite(x) else f"{math.degrees(x):.3f}"


def format_upright_table(rows):
    """``text = format_upright_table(upright_table(real))``: continuous and sampled runs side by side."""
    head = (f"{'case':<9}| {'continuous: upright':>19} {'max|a| deg':>10} {'final deg':>9} {'sat %':>6} "
            f"| {'sampled: upright':>16} {'max|a| deg':>10} {'final deg':>9} {'sat %':>6} {'max|dd| rad/s':>13}")
    out = [head, "-" * len(head)]
    for name, c, s in rows:
        out.append(f"{name:<9}| {('yes' if c.upright else 'NO'):>19} {_deg(c.max_abs_alpha):>10} "
                   f"{_deg(c.final_abs_alpha):>9} {100 * c.saturated_fraction:>6.1f} "
                   f"| {('yes' if s.upright else 'NO'):>16} {_deg(s.max_abs_alpha):>10} "
                   f"{_deg(s.final_abs_alpha):>9} {100 * s.saturated_fraction:>6.1f} {s.max_abs_delta_dot:>13.1f}")
    return "\n".join(out)


def format_anti_windup_table(rows):
    """``text = format_anti_windup_table(anti_windup_comparison(Kd))``: one line per scheme and case."""
    out = [f"{'scheme':<13}{'case':<9}{'upright':>8}{'max|a| deg':>11}{'final deg':>10}{'sat %':>7}"]
    for scheme, case, run in rows:
        if isinstance(run, str):
            out.append(f"{scheme:<13}{case:<9}  not applicable: {run}")
            continue
        out.append(f"{scheme:<13}{case:<9}{('yes' if run.upright else 'NO'):>8}{_deg(run.max_abs_alpha):>11}"
                   f"{_deg(run.final_abs_alpha):>10}{100 * run.saturated_fraction:>7.1f}")
    return "\n".join(out)


@dataclass(frozen=True)
class DeploymentStudy:
    """Everything the report needs about one controller on the 10 ms Arduino loop."""

    controller: str
    sampling: SampledLoopCheck
    realization: SOSRealization
    float32: Float32Check
    upright: tuple
    anti_windup: tuple

    def text(self):
        """Human-readable summary: sampled poles, float32 check, side-by-side runs, anti-windup."""
        s = self.sampling
        lines = [f"Controller {self.controller}: Ts = {s.ts:g} s, {s.method}"
                 + ("" if s.prewarp is None else f" prewarped at {s.prewarp:g} rad/s")
                 + f", |U| <= {self.realization.u_max:g} V, anti-windup {self.realization.anti_windup}",
                 f"{'case':<9}{'cont. max Re':>14}{'disc. |z|max':>14}{'stable':>8}{'1/|S| cont':>12}"
                 f"{'1/|S| disc':>12}"]
        for c in s.cases:
            lines.append(f"{c.name:<9}{c.continuous_max_real:>+14.5g}{c.spectral_radius:>14.7g}"
                         f"{('yes' if c.discrete_stable else 'NO'):>8}{c.continuous_stability_margin:>12.3g}"
                         f"{c.discrete_stability_margin:>12.3g}")
        lines += [f"  {e}" for e in s.errors + s.warnings]
        f = self.float32
        lines.append(f"float32: largest relative pole shift {f.max_relative_shift:.3g}, cascade error "
                     f"{f.realization_error:.3g}, problems: {list(f.problems) or 'none'}")
        lines.append("Nonlinear vehicle, 2 deg initial tilt (continuous: no noise, no anti-windup):")
        lines.append(format_upright_table(self.upright))
        lines.append("Anti-windup schemes, sampled loop:")
        lines.append(format_anti_windup_table(self.anti_windup))
        return "\n".join(lines)


def deployment_study(controller="paper:ncfmr2", ts=DEFAULT_TS, method="tustin", prewarp=150.0,
                     anti_windup="conditioning", params=None, t_final=30.0, sensor=SensorModel()):
    """``study = deployment_study("paper:ncfmr2", prewarp=150.0)``: the whole sampled-data check.

    Discretises, checks the sampled loop on every load case and the float32
    rounding (without raising: the problems are in the record), runs the
    continuous and sampled nonlinear loops side by side and compares the
    anti-windup schemes.  About 1 s of CPU per 30 s of simulated time and
    load case.

    Returns
    -------
    DeploymentStudy
    """
    params = params if params is not None else load_parameters()
    dc = discretize(controller, ts, method, prewarp=prewarp)
    check = sampled_closed_loop(dc, params)
    real = sos_realization(dc, u_max=params.nominal.U_max, anti_windup=anti_windup)
    f32 = check_float32(real, params, raise_on_error=False)
    upright = upright_table(real, params, t_final=t_final, sensor=sensor)
    aw = anti_windup_comparison(dc, params, t_final=t_final, sensor=sensor)
    return DeploymentStudy(dc.name, check, real, f32, upright, aw)
