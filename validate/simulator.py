"""The closed-loop simulator of the vehicle: the one simulator, sensor model and success rule.

The plant is derive's nonlinear model (:func:`derive.disturbed_dynamics_function`,
generated from the sympy Lagrange equations, with sin(alpha) and the back-EMF),
never retyped.  The controller is a state space (A_k, B_k, C_k, D_k) fed with
the measured error e = -(alpha + n) (regulation, r = 0; sign convention of
ARCHITECTURE.md), and its output is saturated:

    U = sat(C_k x_k + D_k e),   |U| <= U_max.

The controller's own state is *not* limited: an unstable controller (which
every stabilising controller of this plant is, by parity interlacing) may
grow without bound under saturation; the closed loop decides.

Three controller implementations (:class:`ClosedLoopSimulator`):

* ``sampled=False``: continuous-time controller, the whole state
  z = [x, x_k] integrated together;
* ``sampled=True``: as on the paper's Arduino: the controller is discretised
  by Tustin's rule at Ts (default 10 ms), U is held by a zero-order hold over
  each sample, and the plant is integrated between samples.  With
  ``compute_delay`` tau > 0 (sensor read and computation, e.g. measured on
  the processor, :mod:`validate.deploy.pil`) the previous U stays on for tau
  after each sample instant; the held U is then one more state, last in z.
* a :class:`ControllerStep` (:class:`DiscreteStep` in float64, or the generated C's float32
  arithmetic :class:`validate.deploy.float32.Float32Step`): called once per sample in Python
  while the plant is integrated with U held (:func:`derive.casadi_model.rk4_hold_function`,
  10 substeps of 1 ms at Ts = 10 ms by default), with the measurement quantised and U
  rounded to the PWM resolution of the :class:`SensorModel`.
  With ``delay_per_trajectory=True`` each trajectory of a batch has its own delay
  (``simulate(compute_delay=...)``, for the Monte Carlo).

The CasADi integrator is a fixed-step classical Runge-Kutta method (RK4) built as a
named casadi.Function and chained with ``Function.mapaccum``; a batch of
initial conditions / parameter vectors / disturbances / noise sequences is
run in one call with ``Function.map``.  Its accuracy against CVODES is checked
in the tests (:func:`reference_trajectory` gives the CVODES solution).

The step h of the continuous mode is chosen from the spectra of the
controller and of the closed loop: h * max|lambda| <= 1
(well inside RK4's stability region |h lambda| < 2.78, with the
controller's fast modes resolved), and h <= 5 ms.  For the paper's
controllers (fastest pole about -200 1/s) this is h = 10/3 ms.

The sensor is one :class:`SensorModel` (angles in rad): white Gaussian tilt noise, one value
per controller sample (Ts) held between samples, a constant bias (one for all, or one per trajectory: ``simulate(bias=...)``),
quantisation, and the PWM
resolution of U; seeded, so runs repeat exactly (:data:`BOARD_SENSOR`: an MPU-6050 with a
complementary filter, about 0.05 deg rms at 100 Hz, and the Arduino's 8-bit PWM).  Whether a
run recovered is one :class:`SuccessRule`.  The disturbance torque tau_d (N m on the body; the eccentric load
of the paper's Fig. 21) is constant per trajectory.

References
----------
J. A. E. Andersson et al., "CasADi: a software framework for nonlinear
optimization and optimal control", Math. Prog. Comp. 11, 2019.
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, section 4.3.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import platform
import subprocess
import tempfile
from dataclasses import dataclass

import casadi as ca
import control as ct
import numpy as np

from derive.cache import cache_dir
from derive.casadi_model import BufferedFunction, disturbed_dynamics_function, rk4_hold_function
from derive.errors import InputError, SystemTypeError
from derive.io import progress
from derive.linearize import linear_plant
from derive.params import DYNAMIC_PARAMETER_NAMES, VehicleParameters, load_parameters

from derive.lti import as_siso, closed_loop_system

__all__ = ["SensorModel", "BOARD_SENSOR", "NO_SENSOR_ERRORS", "SuccessRule", "RECOVERED", "RECOVERED_ON_BOARD",
           "ALPHA_BAND_DEG", "FALL_ANGLE", "FALL_CHECK_INTERVAL", "check_compute_delay", "ControllerStep",
           "DiscreteStep", "SimulationResult", "ClosedLoopSimulator", "simulate", "reference_trajectory",
           "closed_loop_rhs", "residualise_fast_modes"]

NP = len(DYNAMIC_PARAMETER_NAMES)
#: Stable controller modes faster than this (rad/s) are residualised for simulation
#: (:func:`residualise_fast_modes`); the paper's controllers are all below 250 rad/s.
FAST_MODE_LIMIT = 1e4
#: Up to this many RK4 substeps per sample are unrolled into one expression; more run as a loop.
UNROLL_SUBSTEPS = 8
#: Largest RK4 step (s) of a ControllerStep loop by default (10 substeps of the paper's 10 ms).
STEP_ENGINE_MAX_STEP = 1e-3
#: A batch of at most this many RK4 steps (trajectories x samples x substeps) runs on CasADi's
#: virtual machine even with ``jit``: about 2 us a step there, so at most about 0.05 s, against
#: about 0.6 s to generate and compile its C code on a cold cache (measured on this project's
#: 2-core machine; e.g. the single trajectory that opens each recoverable-tilt search).
VM_MAX_STEPS = 25_000
#: Flags of the C compiler for the simulators (part of the cache key): the compiler's default,
#: portable instruction set of the machine's architecture (x86-64: SSE2 doubles, no FMA) and no
#: contraction of a*b + c into a fused multiply-add, so that the generated code gives the same
#: bits on every CPU of the architecture (``-march=native`` did not: FMA where the host has it,
#: and AVX-512 code that another CPU sharing the cache cannot run).  The C export uses the same
#: ``-ffp-contract=off``.  ``-O1``: without contraction or fast-math the optimisation level does not
#: change the arithmetic (the same bits as ``-O2``), and it compiles in about 0.8 of the time with
#: the same simulation speed (a cold cache compiles some twenty simulators for the paper's run).
#: ``bench/bench_cc_flags.py`` measures compile and simulation times against ``-O2`` and ``-O3
#: -march=native``.
CC_FLAGS = ("-O1", "-ffp-contract=off")


@dataclass(frozen=True)
class SensorModel:
    """The tilt sensor and the actuator's resolution, every angle in rad.

    Each controller sample measures y = q(alpha + b + n_k): n_k white Gaussian with standard
    deviation ``noise_std``, one value per sample Ts (held between samples), a constant bias
    b, and q rounding to a multiple of ``quantum`` (0: none).  ``pwm_levels`` quantises the
    voltage to that many steps of U_max (the Arduino's 8-bit PWM has 255; 0: none).  The
    noise comes from numpy's default Generator seeded with ``seed``, so runs repeat exactly.

    :data:`BOARD_SENSOR` is the board of the paper's section 4.3; :data:`NO_SENSOR_ERRORS`
    (the default of every simulation) measures alpha exactly.
    """

    noise_std: float = 0.0
    bias: float = 0.0
    quantum: float = 0.0
    pwm_levels: int = 0
    seed: int = 0

    def __post_init__(self):
        problems = []
        if not (isinstance(self.noise_std, (int, float)) and math.isfinite(self.noise_std) and self.noise_std >= 0):
            problems.append(f"noise_std: expected a finite number >= 0 (rad) but found {self.noise_std!r}")
        if not (isinstance(self.bias, (int, float)) and math.isfinite(self.bias)):
            problems.append(f"bias: expected a finite number (rad) but found {self.bias!r}")
        if not (isinstance(self.quantum, (int, float)) and math.isfinite(self.quantum) and self.quantum >= 0):
            problems.append(f"quantum: expected a finite number >= 0 (rad) but found {self.quantum!r}")
        if not (isinstance(self.pwm_levels, int) and self.pwm_levels >= 0):
            problems.append(f"pwm_levels: expected an integer >= 0 but found {self.pwm_levels!r}")
        if problems:
            raise InputError("sensor model: " + "; ".join(problems))

    @property
    def ideal(self):
        """True if the sensor measures alpha exactly and U is not quantised."""
        return self.noise_std == 0 and self.bias == 0 and self.quantum == 0 and self.pwm_levels == 0

    def noise(self, n_batch, n_samples):
        """``n = sensor.noise(n_batch, n_samples)``: bias + noise (rad), one row per trajectory."""
        if self.noise_std == 0:
            return np.full((n_batch, n_samples), float(self.bias))
        rng = np.random.default_rng(self.seed)
        return self.bias + self.noise_std * rng.standard_normal((n_batch, n_samples))

    def measure(self, alpha, noise):
        """``y = sensor.measure(alpha, n)``: alpha + n rounded to the quantum."""
        y = alpha + noise
        return round(y / self.quantum) * self.quantum if self.quantum > 0 else y

    def actuate(self, u, u_max):
        """``u = sensor.actuate(u, u_max)``: U rounded to the PWM steps and limited to +-u_max."""
        if self.pwm_levels:
            q = u_max / self.pwm_levels
            u = round(u / q) * q
        return min(max(u, -u_max), u_max)


#: The paper's board (section 4.3): tilt noise 0.05 deg rms (a complementary-filtered MPU-6050
#: tilt; an assumption, not a datasheet figure), the accelerometer's resolution at +-2 g (16-bit,
#: 1/16384 g, i.e. asin(1/16384) = 6.1e-5 rad) and the Arduino's 8-bit PWM (255 steps of U_max).
BOARD_SENSOR = SensorModel(noise_std=math.radians(0.05), quantum=math.asin(1.0 / 16384.0), pwm_levels=255)
NO_SENSOR_ERRORS = SensorModel()

#: The loop has recovered when |alpha| < this over the last settle window (deg).
ALPHA_BAND_DEG = 0.1
#: A trajectory is frozen once |alpha| exceeds this (rad): the body lies on the ground.
FALL_ANGLE = math.pi


def _fallen(states):
    """The fall rule: where a trajectory has fallen, a non-finite state or |alpha| > :data:`FALL_ANGLE`
    (the body on the ground); ``states`` holds the state components on its first axis, alpha first."""
    states = np.asarray(states)
    with np.errstate(invalid="ignore"):
        return ~np.all(np.isfinite(states), axis=0) | (np.abs(states[0]) > FALL_ANGLE)


#: With ``stop_fallen``, the batch integrator looks for fallen trajectories this often (s of
#: simulated time): a trajectory that falls is integrated at most this long after its fall.
FALL_CHECK_INTERVAL = 1.0


@dataclass(frozen=True)
class SuccessRule:
    """When a closed-loop trajectory counts as recovered: back upright and staying there.

    Every state stays finite, |alpha| stays below ``fall_deg`` the whole time, and the
    ``statistic`` ("max" or "mean") of |alpha| over the last ``settle_window`` seconds (the
    records with t >= t_final - settle_window) is below ``band_deg``.

    Two parameter sets are in use: :data:`RECOVERED` (the recoverable tilt, noise-free) and
    :data:`RECOVERED_ON_BOARD` (the deployment study, with the board's sensor noise).
    """

    band_deg: float = ALPHA_BAND_DEG
    settle_window: float = 5.0
    fall_deg: float = math.inf
    statistic: str = "max"

    def __post_init__(self):
        if self.statistic not in ("max", "mean"):
            raise InputError(f"statistic: expected 'max' or 'mean' but found {self.statistic!r}")

    def holds(self, res):
        """``ok = rule.holds(res)``: bool array (n_batch,) for a :class:`SimulationResult`."""
        band = math.radians(self.band_deg)
        window = res.time >= res.time[-1] - self.settle_window
        ok = ~np.asarray(res.diverged, bool)
        reduce = np.max if self.statistic == "max" else np.mean
        with np.errstate(invalid="ignore"):
            ok &= reduce(np.abs(res.alpha[:, window]), axis=1) < band
            if math.isfinite(self.fall_deg):
                ok &= np.all(np.abs(res.alpha) < math.radians(self.fall_deg), axis=1)
        return ok


#: Noise-free loops (recoverable tilt): |alpha| < 0.1 deg over the last 5 s.
RECOVERED = SuccessRule()
#: The deployment study (the board's loop with sensor noise, and the continuous loop beside it):
#: never beyond 10 deg, and the mean |alpha|
#: over the last second below 0.5 deg.  0.05 deg rms of tilt noise through the controller's
#: feedthrough (45 kV/rad for ncfmr2) keeps |alpha| near 0.1-0.7 deg, so :data:`RECOVERED`
#: would count every noisy run as failed.
RECOVERED_ON_BOARD = SuccessRule(band_deg=0.5, settle_window=1.0, fall_deg=10.0, statistic="mean")


def check_compute_delay(compute_delay, ts):
    """``tau = check_compute_delay(tau, ts)``: a computation delay in [0, Ts] s, else :class:`InputError`.

    tau is the time from the sample instant to the new U (sensor read and
    computation); the previous U is held until then.  tau = Ts is one whole
    sample of delay: the new duty lands at the next sample instant (the
    ``delay = 1`` of the parameter file's ``[requirements]``).
    """
    try:
        tau = float(compute_delay)
    except (TypeError, ValueError):
        raise InputError(f"compute delay must be a number of seconds but found {compute_delay!r}") from None
    if not math.isfinite(tau) or not 0.0 <= tau <= ts:
        raise InputError(f"compute delay must lie in [0, Ts] = [0, {ts:g}] s but found {compute_delay!r}")
    return tau


class ControllerStep:
    """A sampled controller run sample by sample: the pluggable step of :class:`ClosedLoopSimulator`.

    Subclasses set ``Ts`` (s) and ``u_max`` (V) and implement ``reset()`` (zero state) and
    ``u = step(y)``: the saturated voltage for the measured tilt y (rad); the controller's input
    is the error e = -y.  ``state`` is the controller state after the last step.
    :class:`DiscreteStep` is a float64 discrete state space;
    :class:`validate.deploy.float32.Float32Step` is the generated C's float32 arithmetic.
    """

    Ts: float
    u_max: float

    def reset(self):  # pragma: no cover - interface
        raise NotImplementedError

    def step(self, y):  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def state(self):  # pragma: no cover - interface
        raise NotImplementedError


class DiscreteStep(ControllerStep):
    """``DiscreteStep(Kd, u_max)``: x+ = A x + B e, U = sat(C x + D e) in float64 (Kd discrete)."""

    def __init__(self, controller, u_max):
        if not isinstance(controller, ct.StateSpace) or not controller.isdtime(strict=True):
            raise SystemTypeError(f"expected a discrete-time control.StateSpace but found {controller!r:.60}")
        self._A, self._B, self._C, self._D = (np.asarray(m, float) for m in
                                              (controller.A, controller.B, controller.C, controller.D))
        self.Ts = float(controller.dt)
        self.u_max = float(u_max)
        self.reset()

    def reset(self):
        self._x = np.zeros(self._A.shape[0])

    @property
    def state(self):
        return self._x.copy()

    def step(self, y):
        e = -y
        v = float(self._C[0] @ self._x + self._D[0, 0] * e) if self._x.size else float(self._D[0, 0] * e)
        self._x = self._A @ self._x + self._B[:, 0] * e
        return min(max(v, -self.u_max), self.u_max)


def read_only(a, dtype=None):
    """``r = read_only(a, dtype=None)``: a read-only copy of ``a`` (the arrays of the frozen result records)."""
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


def _ro(a):
    return read_only(a, float)


@dataclass(frozen=True)
class SimulationResult:
    """A batch of closed-loop trajectories (arrays read-only).

    Attributes
    ----------
    time : ndarray (n_t,)
        Recording instants (s), from 0 to t_final.
    alpha, alpha_dot, delta_dot : ndarray (n_batch, n_t)
        Tilt (rad), tilt rate (rad/s), flywheel speed relative to the body (rad/s).
    U : ndarray (n_batch, n_t)
        Applied (saturated) voltage at the recording instants (V); the last
        column repeats the value computed from the final state.
    controller_state : ndarray (n_batch, n_k)
        Controller state at t_final.
    saturated_fraction : ndarray (n_batch,)
        Fraction of integration steps (controller samples when sampled) with |U| at the limit.
    diverged : ndarray of bool (n_batch,)
        A state became non-finite (the trajectory is then nan after that instant).
    step : float
        Integration step (s).
    sampled : bool
    held_voltage : ndarray (n_batch,) or None
        With a compute delay: the U still applied for that delay after t_final.
    """

    time: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    delta_dot: np.ndarray
    U: np.ndarray
    controller_state: np.ndarray
    saturated_fraction: np.ndarray
    diverged: np.ndarray
    step: float
    sampled: bool
    held_voltage: np.ndarray | None = None

    @property
    def final_state(self):
        """Plant state at t_final, (n_batch, 3)."""
        return np.stack([self.alpha[:, -1], self.alpha_dot[:, -1], self.delta_dot[:, -1]], axis=1)

    @property
    def n_batch(self):
        return self.alpha.shape[0]

    def frozen_after_fall(self):
        """The result with each trajectory held at its first state with |alpha| > FALL_ANGLE (or non-finite).

        The model has no ground: beyond that the body lies on it, and the record stops there
        (U keeps its last value before the fall).
        """
        alpha = np.array(self.alpha)
        arrays = [alpha, np.array(self.alpha_dot), np.array(self.delta_dot)]
        U = np.array(self.U)
        for b in range(alpha.shape[0]):
            over = np.flatnonzero(_fallen(alpha[None, b]))
            if over.size:
                k = int(over[0])
                for a in arrays:
                    a[b, k + 1:] = a[b, k]
                U[b, k:] = U[b, max(k - 1, 0)]
        return dataclasses.replace(self, alpha=_ro(arrays[0]), alpha_dot=_ro(arrays[1]), delta_dot=_ro(arrays[2]),
                                   U=_ro(U))


def sparse_realisation(controller, condmax=100.0):
    """``K_bd, T = sparse_realisation(controller)``: block-diagonal (modal Schur) form for fast simulation.

    ``ct.bdschur`` (SLICOT MB03RD) block-diagonalises A_k with a similarity T
    of condition number bounded by about ``condmax`` (ill-conditioned
    clusters, such as a double pole at s = 0, stay together in one block), so
    A_k x_k costs a few operations per state instead of n.  The controller in
    the original coordinates is x_k = T x_bd.

    Returns
    -------
    K_bd : control.StateSpace
    T : ndarray (n_k, n_k)
    """
    Ak, Bk, Ck, Dk = as_siso(controller, "controller")
    if Ak.shape[0] == 0:
        return controller, np.zeros((0, 0))
    a, t, _ = ct.bdschur(Ak, condmax=condmax)
    b = np.linalg.solve(t, Bk)
    c = Ck @ t
    return ct.ss(a, b, c, Dk), np.asarray(t, float)


def residualise_fast_modes(controller, omega_max=None):
    """``K_r, poles, error = residualise_fast_modes(K, omega_max=1e4)``: drop stable modes faster than omega_max.

    Stable controller modes with |lambda| > ``omega_max`` (rad/s) would force
    an RK4 step below 1/|lambda| (an LMI design at gamma_opt can have a pole
    at -2e5 1/s) although they act like a static gain below omega_max.  They
    are residualised (singular perturbation: x_f = -A_f^-1 B_f e, adding
    -C_f A_f^-1 B_f to D_k, so K_r(0) = K(0)).  Returned with the removed poles and
    the exact error ||K - K_r||inf / ||K||inf at frequencies up to
    ``omega_max / 10`` (on a grid); the simulator reports both.  Unstable or
    slow modes are never touched.
    """
    omega_max = FAST_MODE_LIMIT if omega_max is None else float(omega_max)
    Ak, Bk, Ck, Dk = as_siso(controller, "controller")
    if Ak.shape[0] == 0:
        return controller, (), 0.0
    lam = np.linalg.eigvals(Ak)
    if not np.any((np.abs(lam) > omega_max) & (lam.real < 0)):
        return controller, (), 0.0
    a, t, blocks = ct.bdschur(Ak, condmax=1e4, sort="continuous")
    b, c = np.linalg.solve(t, Bk), Ck @ t
    keep = np.ones(a.shape[0], bool)
    i = 0
    for nb in np.atleast_1d(blocks).astype(int):
        ev = np.linalg.eigvals(a[i:i + nb, i:i + nb])
        if np.all(ev.real < 0) and np.all(np.abs(ev) > omega_max):
            keep[i:i + nb] = False
        i += nb
    f = ~keep
    if not f.any():
        return controller, (), 0.0
    d = Dk - c[:, f] @ np.linalg.solve(a[np.ix_(f, f)], b[f])
    Kr = ct.ss(a[np.ix_(keep, keep)], b[keep], c[:, keep], d)
    w = np.logspace(-3, np.log10(omega_max / 10), 400)
    full = controller.frequency_response(w).complex.ravel()
    red = Kr.frequency_response(w).complex.ravel()
    err = float(np.max(np.abs(full - red)) / np.max(np.abs(full)))
    return Kr, tuple(complex(x) for x in np.linalg.eigvals(a[np.ix_(f, f)])), err


def _sat(u, umax):
    return ca.fmin(ca.fmax(u, -umax), umax)


def closed_loop_rhs(controller):
    """``f = closed_loop_rhs(controller)``: casadi.Function ``flywheel_bike_closed_loop(z, p, umax, tau_d, n) -> zdot``.

    The continuous-time saturated closed loop, z = [alpha, alpha_dot,
    delta_dot, x_k], measurement noise n (rad) on alpha.  Also returns
    nothing else; U is ``sat(C_k x_k - D_k (alpha + n))``.
    """
    Ak, Bk, Ck, Dk = as_siso(controller, "controller")
    nk = Ak.shape[0]
    f = disturbed_dynamics_function()
    z = ca.SX.sym("z", 3 + nk)
    p = ca.SX.sym("p", NP)
    umax = ca.SX.sym("umax")
    tau = ca.SX.sym("tau_d")
    n = ca.SX.sym("n")
    x, xk = z[:3], z[3:]
    e = -(x[0] + n)
    u = _sat(ca.mtimes(ca.DM(Ck), xk) + Dk[0, 0] * e if nk else Dk[0, 0] * e, umax)
    xdot = f(x, u, tau, p)
    parts = [xdot]
    if nk:
        parts.append(ca.mtimes(ca.DM(Ak), xk) + ca.DM(Bk) * e)
    return ca.Function("flywheel_bike_closed_loop", [z, p, umax, tau, n], [ca.vertcat(*parts)],
                       ["z", "p", "umax", "tau_d", "n"], ["zdot"])


def _rk4_step(rhs, nz, h, name):
    """One RK4 step of ``rhs(z, p, umax, tau, n)`` as a named casadi.Function."""
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", NP)
    umax = ca.SX.sym("umax")
    tau = ca.SX.sym("tau_d")
    n = ca.SX.sym("n")
    k1 = rhs(z, p, umax, tau, n)
    k2 = rhs(z + h / 2 * k1, p, umax, tau, n)
    k3 = rhs(z + h / 2 * k2, p, umax, tau, n)
    k4 = rhs(z + h * k3, p, umax, tau, n)
    return ca.Function(name, [z, p, umax, tau, n], [z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["z", "p", "umax", "tau_d", "n"], ["z_next"])


class ClosedLoopSimulator:
    """``sim = ClosedLoopSimulator(controller, sampled=False, Ts=0.01, step=None, jit=True)``; ``res = sim.simulate(...)``.

    Parameters
    ----------
    controller : control.StateSpace or ControllerStep
        SISO continuous-time, e (rad) -> U (V), integrated by CasADi (continuous, or
        Tustin-sampled with ``sampled``); or a :class:`ControllerStep` (a discrete controller
        in float64, the generated C's float32 arithmetic...) called once per sample Ts = its
        ``Ts`` while the plant is integrated with U held
        (:func:`derive.casadi_model.rk4_hold_function`).
    sampled : bool
        Tustin-discretised controller at ``Ts`` with zero-order hold on U.
    Ts : float
        Controller sampling period (s); also the period of the sensor noise
        samples in both modes.
    step : float, optional
        Integration step (s); must divide Ts.  Default: the largest
        h = Ts / m with h <= 1 ms and h * max|lambda| <= 1, lambda over the
        eigenvalues of A_k and of the nominal closed loop (continuous mode;
        plant only when sampled).
    compute_delay : float
        Sampled or ControllerStep loops: time (s) from the sample instant to the new U (sensor
        read and computation), 0 <= delay <= Ts (Ts: one whole sample); the previous U is held until then.
    delay_per_trajectory : bool
        Sampled only: the delay is given per trajectory to
        :meth:`simulate` instead (a parameter of the compiled integrator);
        each part of the period then gets as many RK4 steps as the whole
        period has without a delay.
    jit : bool
        Generate C code for the batch integrator (casadi.CodeGenerator),
        compile it with the system C compiler (:data:`CC_FLAGS`) into a cache
        directory and load it with ``casadi.external`` (about 10x faster than
        CasADi's virtual machine); falls back to the virtual machine, with a
        note on stderr, when no compiler works.  Batches of at most
        :data:`VM_MAX_STEPS` RK4 steps run on the virtual machine anyway (cheaper
        than compiling them; the two agree to rounding, about 1e-12 rad).

    Notes
    -----
    A compiled integrator is cached per number of samples, so repeated calls
    with the same horizon are cheap.
    """

    def __init__(self, controller, sampled=False, Ts=0.01, step=None, jit=True, compute_delay=0.0,
                 delay_per_trajectory=False):
        if isinstance(controller, ControllerStep):
            if delay_per_trajectory:
                raise InputError("delay_per_trajectory: expected False for a ControllerStep loop")
            self._init_steps(controller, step, compute_delay)
            return
        self.engine = "casadi"
        as_siso(controller, "controller")
        self.full_controller = controller
        controller, self.residualised_poles, self.residualisation_error = residualise_fast_modes(controller)
        Ak, Bk, Ck, Dk = as_siso(controller, "controller")
        if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
            raise InputError(f"Ts: expected a positive sampling period in s but found {Ts!r}")
        self.controller = self.full_controller
        #: The controller actually integrated (fast stable modes residualised, see
        #: :func:`residualise_fast_modes`); ``controller_state`` of the results is its state.
        self.effective_controller = controller
        self._K, self._T = sparse_realisation(controller)
        self.sampled = bool(sampled)
        self.Ts = float(Ts)
        if isinstance(compute_delay, bool) or not isinstance(compute_delay, (int, float)):
            raise InputError(f"compute_delay: expected a number of seconds but found {compute_delay!r}")
        compute_delay = check_compute_delay(compute_delay, self.Ts)
        if compute_delay and not self.sampled:
            raise InputError("compute_delay: a computation delay needs the sampled controller (sampled=True)")
        self.compute_delay = float(compute_delay)
        self.delay_per_trajectory = bool(delay_per_trajectory)
        if self.delay_per_trajectory and (not self.sampled or self.compute_delay):
            raise InputError("delay_per_trajectory: expected the sampled controller (sampled=True) and "
                             "compute_delay = 0 (the delays are given to simulate)")
        self._nd = 1 if self.compute_delay > 0 or self.delay_per_trajectory else 0  # the held U as an extra state
        self._np = NP + (1 if self.delay_per_trajectory else 0)  # p carries the delay last
        self.nk = Ak.shape[0]
        self.jit = bool(jit)
        nominal = load_parameters().nominal
        if self.sampled:
            rho = np.max(np.abs(np.linalg.eigvals(linear_plant(nominal).ss.A)))
        else:
            ev = [np.linalg.eigvals(closed_loop_system(linear_plant(nominal).ss, controller).A)]
            if self.nk:
                ev.append(np.linalg.eigvals(Ak))
            rho = float(np.max(np.abs(np.concatenate(ev))))
        m = _substeps(self.Ts, step, min(5e-3, 1.0 / rho) if rho > 0 else 5e-3)
        self.substeps = m
        self.step = self.Ts / m
        self._sample_fn = self._build_sample()
        self._cache = {}
        if self.sampled and self.nk:
            d = ct.sample_system(self._K, self.Ts, method="tustin")
            self._Cu, self._Du = np.asarray(d.C, float), float(np.asarray(d.D)[0, 0])
        else:
            self._Cu, self._Du = np.asarray(self._K.C, float), float(Dk[0, 0])

    def _init_steps(self, controller, step, compute_delay):
        self.engine = "steps"
        self.controller = self.full_controller = self.effective_controller = controller
        self.residualised_poles, self.residualisation_error = (), 0.0
        self.sampled = True
        self.Ts = float(controller.Ts)
        self.jit = False
        if not (math.isfinite(self.Ts) and self.Ts > 0):
            raise InputError(f"controller step: expected a positive sampling period Ts but found {self.Ts!r}")
        self.compute_delay = check_compute_delay(compute_delay, self.Ts)
        m = _substeps(self.Ts, step, STEP_ENGINE_MAX_STEP)
        self.substeps = m
        self.step = self.Ts / m
        self.nk = None

    def _simulate_steps(self, x0, nsamp, P, umax, sensor, record_every):
        """Sample by sample: measure, ``controller.step``, quantise U, hold it over Ts (RK4 substeps)."""
        ctrl, ts, tau, m = self.controller, self.Ts, self.compute_delay, self.substeps
        # one call a sample from Python: through the functions' evaluation buffers
        if tau >= ts:  # one whole sample: the previous U over the whole period
            F1, F2 = BufferedFunction(rk4_hold_function(ts, m)), (lambda x, _u, _p: x)
        elif tau > 0:
            n1 = max(1, int(round(m * tau / ts)))
            F1 = BufferedFunction(rk4_hold_function(tau, n1))
            F2 = BufferedFunction(rk4_hold_function(ts - tau, max(1, m - n1)))
        else:
            F = BufferedFunction(rk4_hold_function(ts, m))
        nb = x0.shape[0]
        noise = sensor.noise(nb, nsamp)
        Xs, Us, states, sat = [], [], [], []
        for b in range(nb):
            ctrl.reset()
            p = P[b]
            x = x0[b].copy()
            X = np.empty((nsamp + 1, 3))
            U = np.zeros(nsamp + 1)
            X[0] = x
            u_prev = 0.0
            for k in range(nsamp):
                u = sensor.actuate(ctrl.step(sensor.measure(x[0], noise[b, k])), umax[b])
                U[k] = u
                if tau > 0:
                    x = F2(F1(x, u_prev, p), u, p)
                    u_prev = u
                else:
                    x = F(x, u, p)
                x = np.asarray(x).reshape(-1)
                X[k + 1] = x
                # fallen over (:func:`_fallen`, here on one state at a time): stop integrating
                if not np.all(np.isfinite(x)) or abs(x[0]) > FALL_ANGLE:
                    X[k + 2:] = X[k + 1]
                    U[k + 1:] = u
                    break
            U[-1] = U[-2]
            Xs.append(X[::record_every])
            Us.append(U[::record_every])
            states.append(np.asarray(ctrl.state, float).reshape(-1))
            sat.append(float(np.mean(np.abs(U) >= umax[b] * (1 - 1e-6))))
        X = np.stack(Xs)
        t = np.arange(X.shape[1]) * (record_every * ts)
        return SimulationResult(time=_ro(t), alpha=_ro(X[:, :, 0]), alpha_dot=_ro(X[:, :, 1]),
                                delta_dot=_ro(X[:, :, 2]), U=_ro(np.stack(Us)), controller_state=_ro(np.stack(states)),
                                saturated_fraction=_ro(sat), diverged=~np.all(np.isfinite(X), axis=(1, 2)),
                                step=self.step, sampled=True)

    # -- building blocks -------------------------------------------------------------------------
    def _build_sample(self):
        """casadi.Function ``flywheel_bike_sample(z, p, umax, tau, n) -> (z_next, u, sat)`` over one Ts."""
        nk, h, m = self.nk, self.step, self.substeps
        nz = 3 + nk
        z = ca.SX.sym("z", nz + self._nd)
        p = ca.SX.sym("p", self._np)
        umax = ca.SX.sym("umax")
        tau = ca.SX.sym("tau_d")
        n = ca.SX.sym("n")
        Ak, Bk, Ck, Dk = as_siso(self._K, "controller")
        if self.sampled:
            if nk:
                d = ct.sample_system(self._K, self.Ts, method="tustin")
                Ad, Bd, Cd, Dd = (np.asarray(M, float) for M in (d.A, d.B, d.C, d.D))
            else:
                Ad = Bd = Cd = np.zeros((0, 0))
                Dd = Dk
            e = -(z[0] + n)
            xk = z[3:3 + nk]
            u_raw = (ca.mtimes(ca.DM(Cd), xk) + Dd[0, 0] * e) if nk else Dd[0, 0] * e
            u = _sat(u_raw, umax)
            f = disturbed_dynamics_function()
            xs = ca.SX.sym("x", 3)
            us = ca.SX.sym("u")
            pr = ca.SX.sym("p", NP)
            rhs = ca.Function("plant_held_u", [xs, pr, us, tau, n], [f(xs, us, tau, pr)])
            step = _rk4_step(lambda zz, pp, uu, tt, nn: rhs(zz, pp, uu, tt, nn), 3, h, "flywheel_bike_rk4_plant")
            x = z[:3]
            if self.delay_per_trajectory:  # the same with the delay p[NP] of each trajectory, m steps each
                pv, delay, hs = p[:NP], p[NP], ca.SX.sym("h")
                xs2, pp = ca.SX.sym("x", 3), ca.SX.sym("p", NP)
                k1 = f(xs2, us, tau, pp)
                k2 = f(xs2 + hs / 2 * k1, us, tau, pp)
                k3 = f(xs2 + hs / 2 * k2, us, tau, pp)
                k4 = f(xs2 + hs * k3, us, tau, pp)
                part = ca.Function("flywheel_bike_rk4_plant_span", [xs2, pp, us, tau, hs],
                                   [xs2 + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
                for span, held in ((delay, z[3 + nk]), (self.Ts - delay, u)):
                    for _ in range(m):
                        x = part(x, pv, held, tau, span / m)
            elif self._nd:  # the previous U for the delay, then the new one for the rest of the period
                for span, held in ((self.compute_delay, z[3 + nk]), (self.Ts - self.compute_delay, u)):
                    k = max(1, int(math.ceil(span / h - 1e-9)))
                    part = _rk4_step(lambda zz, pp, uu, tt, nn: rhs(zz, pp, uu, tt, nn), 3, span / k,
                                     "flywheel_bike_rk4_plant_held")
                    for _ in range(k):
                        x = part(x, p, held, tau, n)
            else:
                for _ in range(m):
                    x = step(x, p, u, tau, n)
            parts = [x]
            if nk:
                parts.append(ca.mtimes(ca.DM(Ad), xk) + ca.DM(Bd) * e)
            if self._nd:
                parts.append(u)
            znext = ca.vertcat(*parts)
            satd = ca.if_else(ca.fabs(u_raw) >= umax, 1.0, 0.0)
        else:
            rhs = closed_loop_rhs(self._K)
            step = _rk4_step(rhs, nz, h, "flywheel_bike_rk4_closed_loop")
            e0 = -(z[0] + n)
            u_raw = (ca.mtimes(ca.DM(Ck), z[3:]) + Dk[0, 0] * e0) if nk else Dk[0, 0] * e0
            u = _sat(u_raw, umax)
            if m <= UNROLL_SUBSTEPS:
                zz = z
                satd = 0
                for i in range(m):
                    ei = -(zz[0] + n)
                    ui = (ca.mtimes(ca.DM(Ck), zz[3:]) + Dk[0, 0] * ei) if nk else Dk[0, 0] * ei
                    satd = satd + ca.if_else(ca.fabs(ui) >= umax, 1.0, 0.0)
                    zz = step(zz, p, umax, tau, n)
                znext = zz
                satd = satd / m
            else:
                # Many substeps (fast controller modes): a loop instead of an unrolled
                # expression, so that the generated code stays small.
                ei = -(z[0] + n)
                ui = (ca.mtimes(ca.DM(Ck), z[3:]) + Dk[0, 0] * ei) if nk else Dk[0, 0] * ei
                sub = ca.Function("flywheel_bike_substep", [z, p, umax, tau, n],
                                  [step(z, p, umax, tau, n), ca.if_else(ca.fabs(ui) >= umax, 1.0, 0.0)],
                                  ["z", "p", "umax", "tau_d", "n"], ["z_next", "sat"])
                chain = sub.mapaccum("flywheel_bike_substeps", m, ["z"], ["z_next"])
                zm, pm, um, tm, nm = (ca.MX.sym(k, sub.size1_in(i)) for i, k in
                                      enumerate(["z", "p", "umax", "tau_d", "n"]))
                zs, ss = chain(zm, ca.repmat(pm, 1, m), ca.repmat(um, 1, m), ca.repmat(tm, 1, m),
                               ca.repmat(nm, 1, m))
                e_m = -(zm[0] + nm)
                u_m = (ca.mtimes(ca.DM(Ck), zm[3:]) + Dk[0, 0] * e_m) if nk else Dk[0, 0] * e_m
                return ca.Function("flywheel_bike_sample", [zm, pm, um, tm, nm],
                                   [zs[:, -1], _sat(u_m, um), ca.sum2(ss) / m],
                                   ["z", "p", "umax", "tau_d", "n"], ["z_next", "u", "sat"])
        return ca.Function("flywheel_bike_sample", [z, p, umax, tau, n], [znext, u, satd],
                           ["z", "p", "umax", "tau_d", "n"], ["z_next", "u", "sat"])

    def _trajectory_function(self, n_rec, record_every, per_record=False):
        """casadi.Function ``(z0, p, umax, tau_d, n[1 x n_rec*record_every]) -> (Z[nz x n_rec], U[1 x n_rec], sat)``.

        Z holds the state at the end of each record interval, U the voltage
        applied at its start, sat the summed saturated fraction (``per_record``:
        1 x n_rec, each record interval's sum).
        """
        f = self._sample_fn
        inner = f.mapaccum("flywheel_bike_block_steps", record_every, ["z"], ["z_next"])
        z, p, umax, tau = (ca.MX.sym(n, f.size1_in(i)) for i, n in enumerate(["z", "p", "umax", "tau_d"]))
        nn = ca.MX.sym("n", 1, record_every)
        zs, us, ss = inner(z, p, umax, tau, nn)
        block = ca.Function("flywheel_bike_block", [z, p, umax, tau, nn], [zs[:, -1], us[:, 0], ca.sum2(ss)],
                            ["z", "p", "umax", "tau_d", "n"], ["z_next", "u", "sat"])
        outer = block.mapaccum("flywheel_bike_records", n_rec, ["z"], ["z_next"])
        z, p, umax, tau = (ca.MX.sym(n, f.size1_in(i)) for i, n in enumerate(["z", "p", "umax", "tau_d"]))
        nn = ca.MX.sym("n", 1, n_rec * record_every)
        Z, U, S = outer(z, p, umax, tau, nn)
        return ca.Function("flywheel_bike_trajectory", [z, p, umax, tau, nn], [Z, U, S if per_record else ca.sum2(S)],
                           ["z0", "p", "umax", "tau_d", "n"], ["Z", "U", "sat"])

    def _integrator(self, n_rec, record_every, n_batch, parallel, steps=None, per_record=False):
        """The batch integrator of ``n_batch`` trajectories over ``n_rec`` records.

        ``steps`` (RK4 steps of the whole batch and horizon, by default these) decides
        between compiled code and CasADi's virtual machine, whose last bits differ: the
        pieces of one horizon (:meth:`_run_pieces`) run where the whole would.
        """
        steps = n_batch * n_rec * record_every * self.substeps if steps is None else steps
        compiled = self.jit and steps > VM_MAX_STEPS
        key = (n_rec, record_every, n_batch, parallel, compiled, per_record)
        fn = self._cache.get(key)
        if fn is None:
            if compiled:
                # one trajectory compiled, and a batch maps that compiled code: one compilation per
                # controller and horizon, whatever the batch sizes (the same numbers as a compiled map)
                ckey = ("compiled", n_rec, record_every, per_record)
                if ckey not in self._cache:
                    self._cache[ckey] = _compile(self._trajectory_function(n_rec, record_every, per_record))
                single = self._cache[ckey]
            else:
                single = self._trajectory_function(n_rec, record_every, per_record)
            fn = single.map(n_batch, parallel) if n_batch > 1 else single
            self._cache[key] = fn
        return fn

    def _run_pieces(self, z0, P, umax, tau, nseq, n_rec, record_every, parallel):
        """Integrate the batch piece by piece, freezing each trajectory once it has fallen.

        The horizon is cut into pieces of about :data:`FALL_CHECK_INTERVAL` s (a whole
        number of records); after each piece, a trajectory with a non-finite state or
        |alpha| > :data:`FALL_ANGLE` at a record leaves the batch and is held at that
        record's state (U at the voltage before it, as
        :meth:`SimulationResult.frozen_after_fall`; each later sample counts as saturated
        when that U is).  A trajectory that stays up gets the same numbers, bit for bit, as
        from one call over the whole horizon: the pieces run the same compiled (or
        virtual-machine) steps with the state carried over exactly.

        Returns Zfull (nz, n_batch, n_rec + 1), U (n_batch, n_rec) and the summed
        saturated fraction (n_batch,).
        """
        nz, nb = z0.shape[1], z0.shape[0]
        per_rec = record_every * self.Ts
        piece = max(d for d in range(1, n_rec + 1)
                    if n_rec % d == 0 and d * per_rec <= max(FALL_CHECK_INTERVAL, per_rec) * (1 + 1e-9))
        steps = nb * n_rec * record_every * self.substeps
        Zfull = np.empty((nz, nb, n_rec + 1))
        Zfull[:, :, 0] = z0.T
        Uo = np.empty((nb, n_rec))
        sat = np.zeros((nb, n_rec))
        live = np.arange(nb)
        for j0 in range(0, n_rec, piece):
            if not live.size:
                break
            fn = self._integrator(piece, record_every, live.size, parallel, steps=steps, per_record=True)
            s0, s1 = j0 * record_every, (j0 + piece) * record_every
            out = fn(Zfull[:, live, j0], P[live].T, umax[None, live], tau[None, live],
                     np.ascontiguousarray(nseq[live, s0:s1]).reshape(1, -1))
            Zfull[:, live, j0 + 1:j0 + piece + 1] = np.asarray(out[0]).reshape(nz, live.size, piece)
            Uo[live, j0:j0 + piece] = np.asarray(out[1]).reshape(live.size, piece)
            sat[live, j0:j0 + piece] = np.asarray(out[2]).reshape(live.size, piece)
            down = _fallen(Zfull[:, live, j0 + 1:j0 + piece + 1])
            keep = np.ones(live.size, bool)
            for i in np.flatnonzero(np.any(down, axis=1)):
                b, k = live[i], j0 + 1 + int(np.flatnonzero(down[i])[0])
                Zfull[:, b, k + 1:] = Zfull[:, b, k:k + 1]
                Uo[b, k:] = Uo[b, k - 1]
                sat[b, k:] = record_every * float(abs(Uo[b, k - 1]) >= umax[b])
                keep[i] = False
            live = live[keep]
        return Zfull, Uo, np.cumsum(sat, axis=1)[:, -1]

    # -- public ----------------------------------------------------------------------------------
    def simulate(self, x0, t_final, params=None, tau_d=0.0, sensor=None, U_max=None, xk0=None,
                 record_every=1, parallel=None, bias=None, compute_delay=None, stop_fallen=False):
        """``res = sim.simulate(x0, t_final, params=None, tau_d=0.0, sensor=None, U_max=None)``.

        Parameters
        ----------
        x0 : array_like (3,) or (n_batch, 3)
            Initial plant states [alpha, alpha_dot, delta_dot] (rad, rad/s, rad/s).
        t_final : float
            Horizon (s), rounded to a whole number of samples Ts.
        params : VehicleParameters or sequence of them, optional
            One per trajectory (or one for all); the paper's nominal vehicle by default.
        tau_d : float or array_like (n_batch,)
            Constant disturbance torque on the body (N m).
        sensor : SensorModel, optional
            Tilt sensor and PWM resolution; :data:`NO_SENSOR_ERRORS` by default.  Quantisation
            (``quantum``, ``pwm_levels``) needs a :class:`ControllerStep`.
        U_max : float or array_like, optional
            Saturation level (V); from ``params`` (U_max of the parameter file) by default.
        xk0 : array_like (n_k,) or (n_batch, n_k), optional
            Initial controller state; zero by default.
        record_every : int
            Record every this many samples Ts.
        parallel : str, optional
            casadi map parallelisation ("serial", "thread", "openmp"); serial by default.
        bias : float or array_like (n_batch,), optional
            Tilt-sensor bias per trajectory (rad), added to ``sensor``'s.
        compute_delay : float or array_like (n_batch,), optional
            With ``delay_per_trajectory``: the delay of each trajectory (s,
            0 <= tau < Ts); 0 by default.
        stop_fallen : bool
            Stop integrating a trajectory once it has fallen (|alpha| > :data:`FALL_ANGLE`, the
            body on the ground, or a non-finite state) and hold it there, as the
            :class:`ControllerStep` loop does (checked every :data:`FALL_CHECK_INTERVAL` s);
            the trajectories that stay up are the same bit for bit.  By default every
            trajectory is integrated over the whole horizon (the model has no ground).

        Returns
        -------
        SimulationResult
        """
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        if x0.ndim != 2 or x0.shape[1] != 3:
            raise InputError(f"x0: expected shape (3,) or (n_batch, 3) but found {np.shape(x0)}")
        nb = x0.shape[0]
        if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final > 0):
            raise InputError(f"t_final: expected a positive horizon in s but found {t_final!r}")
        if not (isinstance(record_every, int) and record_every >= 1):
            raise InputError(f"record_every: expected an integer >= 1 but found {record_every!r}")
        nsamp = max(1, int(round(t_final / self.Ts)))
        nsamp = int(math.ceil(nsamp / record_every) * record_every)
        if params is None:
            params = load_parameters().nominal
        plist = [params] if isinstance(params, VehicleParameters) else list(params)
        for i, pp in enumerate(plist):
            if not isinstance(pp, VehicleParameters):
                raise SystemTypeError(f"params[{i}]: expected VehicleParameters but found {type(pp).__name__}")
        if len(plist) == 1:
            plist = plist * nb
        if len(plist) != nb:
            raise InputError(f"params: expected 1 or {nb} parameter sets (one per initial state) but found {len(plist)}")
        P = np.array([pp.vector() for pp in plist], dtype=float)
        umax = np.array([pp.U_max for pp in plist]) if U_max is None else np.broadcast_to(
            np.asarray(U_max, float), (nb,)).copy()
        if np.any(~np.isfinite(umax)) or np.any(umax <= 0):
            raise InputError(f"U_max: expected positive voltages but found {umax}")
        tau = np.broadcast_to(np.asarray(tau_d, float), (nb,)).copy()
        sensor = NO_SENSOR_ERRORS if sensor is None else sensor
        if not isinstance(sensor, SensorModel):
            raise SystemTypeError(f"sensor: expected SensorModel but found {type(sensor).__name__}")
        if self.engine == "steps":
            if np.any(tau != 0) or xk0 is not None or bias is not None or compute_delay is not None:
                raise InputError("tau_d, xk0, bias and compute_delay: expected the defaults (0, None, None, None) "
                                 "for a ControllerStep loop (its delay is the simulator's compute_delay)")
            return self._simulate_steps(x0, nsamp, P, umax, sensor, record_every)
        if sensor.quantum or sensor.pwm_levels:
            raise InputError("sensor: quantisation (quantum, pwm_levels) is simulated with a ControllerStep "
                             "(e.g. validate.deploy.float32.Float32Step), not by the batch integrator")
        if xk0 is None:
            xk = np.zeros((nb, self.nk))
        else:
            xk = np.atleast_2d(np.asarray(xk0, float))
            if xk.shape[1] != self.nk:
                raise InputError(f"xk0: expected {self.nk} controller states but found {xk.shape[1]}")
            xk = np.linalg.solve(self._T, np.broadcast_to(xk, (nb, self.nk)).T).T if self.nk else xk
        nseq = sensor.noise(nb, nsamp)
        if bias is not None:
            bias = np.broadcast_to(np.asarray(bias, float), (nb,))
            if not np.all(np.isfinite(bias)):
                raise InputError(f"bias: expected finite numbers (rad) but found {bias}")
            nseq = nseq + bias[:, None]
        if self.delay_per_trajectory:
            dl = np.broadcast_to(np.asarray(0.0 if compute_delay is None else compute_delay, float), (nb,))
            if not np.all((dl >= 0) & (dl <= self.Ts)):
                raise InputError(f"compute_delay: expected delays in [0, Ts] = [0, {self.Ts:g}] s but found {dl}")
            P = np.hstack([P, dl[:, None]])
        elif compute_delay is not None:
            raise InputError("compute_delay: per-trajectory delays need ClosedLoopSimulator(delay_per_trajectory=True)")
        z0 = np.hstack([x0, xk, np.zeros((nb, self._nd))])  # no voltage before the first sample

        n_rec = nsamp // record_every
        if stop_fallen:
            Zfull, Uo, satsum = self._run_pieces(z0, P, umax, tau, nseq, n_rec, record_every, parallel or "serial")
            satfrac = satsum / nsamp
        else:
            fn = self._integrator(n_rec, record_every, nb, parallel or "serial")
            out = fn(z0.T, P.T, umax[None, :], tau[None, :], nseq.reshape(1, -1))
            nz = 3 + self.nk + self._nd
            Z = np.asarray(out[0]).reshape(nz, nb, n_rec)
            Uo = np.asarray(out[1]).reshape(nb, n_rec)
            satfrac = np.asarray(out[2]).reshape(nb) / nsamp
            Zfull = np.concatenate([z0.T[:, :, None], Z], axis=2)  # (nz, nb, n_rec + 1)
        zf = Zfull[:, :, -1]
        with np.errstate(invalid="ignore", over="ignore"):
            u_last = np.clip((self._Cu @ zf[3:3 + self.nk] if self.nk else 0.0) - self._Du * zf[0], -umax,
                             umax).reshape(nb)
        Ufull = np.concatenate([Uo, u_last[:, None]], axis=1)
        diverged = ~np.all(np.isfinite(Zfull), axis=(0, 2))
        t = np.arange(n_rec + 1) * (record_every * self.Ts)
        return SimulationResult(time=_ro(t), alpha=_ro(Zfull[0]), alpha_dot=_ro(Zfull[1]),
                                delta_dot=_ro(Zfull[2]), U=_ro(Ufull),
                                controller_state=_ro((self._T @ zf[3:3 + self.nk]).T if self.nk else zf[3:3].T), saturated_fraction=_ro(satfrac),
                                diverged=np.array(diverged, dtype=bool), step=self.step, sampled=self.sampled,
                                held_voltage=_ro(zf[3 + self.nk]) if self._nd else None)


def _cache_dir():
    base = cache_dir()
    os.makedirs(base, exist_ok=True)
    return str(base)


@functools.lru_cache(maxsize=None)
def _compiler_id(cc):
    """The compiler's first ``--version`` line (part of the cache key), or None if it does not run."""
    try:
        out = subprocess.run([cc, "--version"], check=True, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.splitlines() or [""])[0].strip()


def _sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _library_ok(lib, record, expected):
    """Whether the cached library ``lib`` is the one its record describes (hash, compiler, flags, CPU)."""
    try:
        with open(record, encoding="utf-8") as f:
            meta = json.load(f)
    except (OSError, ValueError):
        return False
    return (isinstance(meta, dict) and all(meta.get(k) == v for k, v in expected.items())
            and os.path.isfile(lib) and meta.get("sha256") == _sha256_file(lib))


def _write_synced(path, data):
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _compile(fn):
    """Compile a casadi.Function to a shared library (cached by a hash of its C code) and load it.

    The cache key names the C code, the compiler, its flags and the machine's architecture;
    beside each library a record holds the same with the library's SHA-256, and a library
    that does not match its record (cut short, damaged, built elsewhere) is rebuilt, never
    loaded.  Library and record are written to temporary files, flushed to disk and then
    renamed into place.
    """
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cname = "flywheel_bike_gen.c"
            cg = ca.CodeGenerator(cname, {"with_header": False})
            cg.add(fn)
            cg.generate(tmp + os.sep)
            code = open(os.path.join(tmp, cname), encoding="utf-8").read()
            cc = os.environ.get("CC", "cc")
            compiler = _compiler_id(cc)
            if compiler is None:
                raise OSError(f"the C compiler {cc!r} does not run")
            expected = {"compiler": compiler, "flags": list(CC_FLAGS), "machine": platform.machine(),
                        "system": platform.system()}
            key = json.dumps({"code": hashlib.sha256(code.encode()).hexdigest(), **expected}, sort_keys=True)
            digest = hashlib.sha256(key.encode()).hexdigest()[:20]
            lib = os.path.join(_cache_dir(), f"sim_{digest}.so")
            record = lib[:-3] + ".json"
            if not _library_ok(lib, record, expected):
                tmp_lib = os.path.join(tmp, "lib.so")
                subprocess.run([cc, *CC_FLAGS, "-shared", "-fPIC", os.path.join(tmp, cname), "-o", tmp_lib],
                               check=True, capture_output=True)
                with open(tmp_lib, "rb") as f:
                    data = f.read()
                meta = json.dumps({**expected, "sha256": hashlib.sha256(data).hexdigest()}, sort_keys=True)
                part = f"{lib}.{os.getpid()}.tmp"
                try:
                    _write_synced(part, data)
                    os.replace(part, lib)
                    _write_synced(part, meta.encode())
                    os.replace(part, record)
                finally:
                    if os.path.exists(part):
                        os.unlink(part)
                # load the bytes just verified, not whatever another process may have renamed over it
                if not _library_ok(lib, record, expected):
                    raise OSError(f"the compiled simulator {lib} changed while it was written")
            return ca.external(fn.name(), lib)
    except (OSError, subprocess.CalledProcessError, subprocess.SubprocessError, RuntimeError) as exc:
        progress(f"simulator: C compilation failed ({exc}); using CasADi's virtual machine")
        return fn


def simulate(controller, x0, t_final, sampled=False, Ts=0.01, **kwargs):
    """``res = simulate(controller, x0, t_final, sampled=False, Ts=0.01, **kwargs)``.

    One-shot wrapper of :class:`ClosedLoopSimulator` (``kwargs`` go to
    :meth:`ClosedLoopSimulator.simulate`, except ``step`` and ``jit``).
    """
    ctor = {k: kwargs.pop(k) for k in ("step", "jit") if k in kwargs}
    return ClosedLoopSimulator(controller, sampled=sampled, Ts=Ts, **ctor).simulate(x0, t_final, **kwargs)


def reference_trajectory(controller, x0, t_grid, params=None, tau_d=0.0, U_max=None, rtol=1e-11, atol=1e-12):
    """``Z = reference_trajectory(controller, x0, t_grid)``: CVODES solution of the continuous saturated loop.

    High-accuracy reference (casadi ``integrator("cvodes")``, BDF, tight
    tolerances) for checking :class:`ClosedLoopSimulator`; no noise,
    controller state starting at zero.

    Returns
    -------
    ndarray (len(t_grid), 3 + n_k)
        States [alpha, alpha_dot, delta_dot, x_k] at ``t_grid`` (t_grid[0] = 0).
    """
    params = load_parameters().nominal if params is None else params
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"params: expected VehicleParameters but found {type(params).__name__}")
    rhs = closed_loop_rhs(controller)
    nz = rhs.size1_in(0)
    z = ca.SX.sym("z", nz)
    umax = params.U_max if U_max is None else float(U_max)
    ode = {"x": z, "ode": rhs(z, ca.DM(params.vector()), umax, float(tau_d), 0.0)}
    t_grid = np.asarray(t_grid, float)
    I = ca.integrator("flywheel_bike_cvodes", "cvodes", ode, float(t_grid[0]), list(t_grid[1:]),
                      {"reltol": rtol, "abstol": atol, "max_num_steps": 10_000_000})
    z0 = np.concatenate([np.asarray(x0, float).reshape(3), np.zeros(nz - 3)])
    xf = np.asarray(I(x0=z0)["xf"])
    return np.vstack([z0[None, :], xf.T])


def _substeps(ts, step, hmax):
    """Number of RK4 substeps per sample: ``step`` (a divisor of ``ts``) if given, else the fewest
    substeps no longer than ``hmax``."""
    if step is None:
        return max(1, int(math.ceil(ts / hmax - 1e-9)))
    if not (isinstance(step, (int, float)) and 0 < step <= ts):
        raise InputError(f"step: expected 0 < step <= Ts = {ts} but found {step!r}")
    m = int(round(ts / step))
    if abs(m * step - ts) > 1e-9 * ts:
        raise InputError(f"step: expected a divisor of Ts = {ts} but found {step!r}")
    return m
