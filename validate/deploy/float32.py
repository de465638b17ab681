"""The float32 realisation checked, and run exactly as the generated C does.

:func:`check_float32` re-computes the controller poles, every discrete closed loop and the
cascade's frequency response from the rounded coefficients of a
:class:`validate.deploy.sections.SOSRealization`; :func:`simulate_float32` runs that
realisation with the generated C's arithmetic (same operation order, IEEE float32),
including saturation at +-U_max and the anti-windup correction; :func:`simulate_float64` is
the unrounded reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.linearize import linear_plant
from derive.lti import classify_poles, evalfr, stability_tolerance
from derive.params import load_parameters

from validate.simulator import ControllerStep
from validate.deploy.discretise import _log_poles, loop_matrix, sampled_plant
from validate.deploy.sections import SOSRealization, _cascade_ss, _section_poles

__all__ = ["FLOAT32_POLE_TOL", "FLOAT32_POLE_FLOOR", "Float32Error", "Float32Check", "check_float32",
           "simulate_float32", "simulate_float64", "Float32Step"]


#: Relative pole movement (in the s-plane equivalent, log(z)/Ts) that counts
#: as material when the coefficients are rounded to float32.
FLOAT32_POLE_TOL = 1e-3


#: Poles slower than this (rad/s) are compared in absolute terms.
FLOAT32_POLE_FLOOR = 1e-3


class Float32Error(InputError):
    """Rounding the realisation to float32 changes the controller materially."""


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
        A64, A32 = loop_matrix(Gd, real.discrete), loop_matrix(Gd, cascade)
        e64, e32 = np.linalg.eigvals(A64), np.linalg.eigvals(A32)
        r64, r32 = float(np.max(np.abs(e64))), float(np.max(np.abs(e32)))
        cases.append((case.name, r64, r32))
        if classify_poles(A64, ts, e64).stable and not classify_poles(A32, ts, e32).stable:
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
    h_ref = evalfr(real.discrete, np.exp(1j * w * ts))
    h_sos = evalfr(_cascade_ss(real.sections64, ts), np.exp(1j * w * ts))
    err = float(np.max(np.abs(h_sos - h_ref) / np.maximum(np.abs(h_ref), 1e-300)))
    if err > 1e-6:
        problems.append(f"the section cascade does not reproduce the discretised controller: largest "
                        f"relative frequency-response error {err:.3g} > 1e-6")
    chk = Float32Check(p64, p32, shift, u64, u32, tuple(cases), err, tuple(problems))
    if problems and raise_on_error:
        raise Float32Error(f"controller {real.name!r} is not safe in float32: " + "; ".join(problems))
    return chk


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
    c = _Cascade32(real)
    s = c.zero_state() if state is None else [[np.float32(a), np.float32(b)] for a, b in np.asarray(state)]
    tilt = np.asarray(tilt, dtype=np.float32)
    out = np.empty(tilt.shape, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        for k, a in enumerate(tilt):
            out[k] = c.sample(a, s)
    return out, np.array(s, np.float32)


class _Cascade32:
    """The section cascade's coefficients as float32 scalars, converted once; :meth:`sample` is one
    sample of ``flywheel_bike_step`` (:func:`simulate_float32`), updating the state in place."""

    def __init__(self, real):
        f = np.float32
        self.rows = [[f(v) for v in row] for row in real.sections]
        self.L = [[f(v) for v in pair] for pair in real.L.reshape(-1, 2)]
        self.aw = real.anti_windup != "none"
        self.umax = f(real.u_max)
        self.n = real.n_sections
        self.win = [f(0)] * self.n

    def zero_state(self):
        return [[np.float32(0), np.float32(0)] for _ in range(self.n)]

    def sample(self, a, s):
        """u (float32) for the measured tilt ``a`` (float32); ``s`` (list of [s1, s2]) is updated."""
        f = np.float32
        if not np.isfinite(a):
            return f(0)
        rows, win, n = self.rows, self.win, self.n
        w = f(0) - a
        for i in range(n):
            r = rows[i]
            win[i] = w
            w = r[8] * w + r[6] * s[i][0] + r[7] * s[i][1]
        v = w
        umax = self.umax
        u = umax if v > umax else (-umax if v < -umax else v)
        dd = u - v
        for i in range(n):
            r, (s1, s2) = rows[i], s[i]
            n1 = r[0] * s1 + r[1] * s2 + r[4] * win[i]
            n2 = r[2] * s1 + r[3] * s2 + r[5] * win[i]
            if self.aw:
                n1 = n1 + self.L[i][0] * dd
                n2 = n2 + self.L[i][1] * dd
            s[i] = [n1, n2]
        return u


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


class Float32Step(ControllerStep):
    """``Float32Step(real)``: the generated C as the controller step of the simulator.

    One :func:`simulate_float32` sample per call (the C's float32 arithmetic, saturation and
    anti-windup), for :class:`validate.simulator.ClosedLoopSimulator`.
    """

    def __init__(self, real):
        if not isinstance(real, SOSRealization):
            raise SystemTypeError(f"expected an SOSRealization but found {type(real).__name__}")
        self.real = real
        self.Ts = real.ts
        self.u_max = real.u_max
        self._cascade = _Cascade32(real)
        self.reset()

    def reset(self):
        self._s = self._cascade.zero_state()

    @property
    def state(self):
        return np.array(self._s, np.float32)

    def step(self, y):
        with np.errstate(over="ignore", invalid="ignore"):
            return float(self._cascade.sample(np.float32(y), self._s))
