"""Synthetic bench logs for the identification tests, from the simulator's own integrator.

The plant is :func:`derive.casadi_model.rk4_hold_function` (10 RK4 steps of 1 ms per 10 ms
sample, as :class:`validate.simulator.ClosedLoopSimulator` integrates it; the clamped model
for the clamped experiment), with what a bench adds: 100 Hz sampling, U saturated at U_max
and logged after saturation, an input delay (the previous U stays on for the delay after each
sample), a tilt sensor with 0.05 deg rms white noise and a constant bias, and an incremental
encoder (2048 counts per revolution) whose count difference over a sample gives delta_dot.
The balancing experiment runs under an LQR state feedback on the measured signals with a
PRBS excitation added to its voltage; :func:`sil_balancing_log` runs it instead under the exported
C controller itself, compiled for the host (software in the loop), as the sketch's logging mode
does on the board.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import control as ct
import numpy as np

from derive.casadi_model import BufferedFunction, rk4_hold_function
from derive.linearize import linear_plant
from validate.simulator import BOARD_SENSOR

TS = 0.01
SUB = 10
NOISE_DEG = 0.05
ENCODER_COUNTS = 2048


def _prbs(rng, n, level, min_hold, max_hold):
    u = np.empty(n)
    i, sign = 0, 1.0
    while i < n:
        hold = int(rng.integers(min_hold, max_hold + 1))
        u[i:i + hold] = sign * level
        sign = -sign
        i += hold
    return u


@functools.lru_cache(maxsize=None)
def _sample_function(clamped, delayed):
    """One sample of the bench as one casadi.Function of (x, u_prev, u, p, delay): [x_next; the
    integral of delta_dot over the sample (trapezoids of the substeps)].  Without delay, SUB RK4
    substeps with u; with it, ``delay`` s of u_prev, the rest of the first substep and SUB - 1
    substeps with u (the previous U stays on for the delay after each sample)."""
    F = rk4_hold_function(TS / SUB, 1, name="identify_test_step", clamped=clamped)
    Fd = rk4_hold_function(None, 1, name="identify_test_delay", clamped=clamped)
    x = ca.MX.sym("x", F.size1_in(0))
    u_prev, u, delay = ca.MX.sym("u_prev"), ca.MX.sym("u"), ca.MX.sym("delay")
    p = ca.MX.sym("p", F.size1_in(2))
    k = 0 if clamped else 2
    xk = x
    integral = ca.MX(0.0)
    if delayed:
        x1 = Fd(xk, u_prev, p, delay)
        integral += 0.5 * delay * (xk[k] + x1[k])
        xk = x1
        rest = TS / SUB - delay
        x1 = Fd(xk, u, p, rest)
        integral += 0.5 * rest * (xk[k] + x1[k])
        xk = x1
        n = SUB - 1
    else:
        n = SUB
    for _ in range(n):
        x1 = F(xk, u, p)
        integral += 0.5 * TS / SUB * (xk[k] + x1[k])
        xk = x1
    fn = ca.Function("identify_test_sample", [x, u_prev, u, p, delay], [ca.vertcat(xk, integral)])
    return BufferedFunction(fn)


def _integrate(x, u_prev, u, p, delay, clamped):
    """One sample: x after TS with u_prev for ``delay`` then u; also the integral of delta_dot."""
    out = _sample_function(clamped, delay > 0)(x, u_prev, u, p, delay)
    return out[:-1], float(out[-1])


def _sensor(rng, alpha, bias_deg):
    return alpha + math.radians(bias_deg) + rng.normal(0.0, math.radians(NOISE_DEG), alpha.shape)


def _encoder(delta):
    q = 2 * math.pi / ENCODER_COUNTS
    counts = np.floor(delta / q)
    dd = np.empty_like(delta)
    dd[1:] = np.diff(counts) * q / TS
    dd[0] = dd[1]
    return dd


def clamped_log(vehicle, rng, duration=20.0, delay=0.002, level=6.0):
    n = int(round(duration / TS)) + 1
    u = np.clip(_prbs(rng, n, level, 30, 120), -vehicle.U_max, vehicle.U_max)
    p = np.asarray(vehicle.vector(), float)
    x = np.zeros(1)
    delta = np.zeros(n)
    for i in range(n - 1):
        x, inc = _integrate(x, u[i - 1] if i else u[0], u[i], p, delay, True)
        delta[i + 1] = delta[i] + inc
    return {"t": np.arange(n) * TS, "u": u, "delta_dot": _encoder(delta)}


def balancing_log(vehicle, rng, duration=20.0, delay=0.002, bias_deg=0.3, level=2.0, with_delta_dot=True):
    n = int(round(duration / TS)) + 1
    plant = linear_plant(vehicle)
    K, _, _ = ct.lqr(plant.ss.A, plant.ss.B, np.diag([100.0, 1.0, 1e-3]), np.array([[1.0]]))
    K = np.asarray(K).ravel()
    exc = _prbs(rng, n, level, 5, 40)
    p = np.asarray(vehicle.vector(), float)
    x = np.array([math.radians(1.0), 0.0, 0.0])
    t = np.arange(n) * TS
    alpha = np.zeros(n)
    u = np.zeros(n)
    delta = np.zeros(n)
    noise = rng.normal(0.0, math.radians(NOISE_DEG), n)
    gyro = rng.normal(0.0, math.radians(0.5), n)
    q = 2 * math.pi / ENCODER_COUNTS
    for i in range(n):
        alpha[i] = x[0]
        a_meas = x[0] + math.radians(bias_deg) + noise[i]
        dd_meas = 0.0 if i == 0 else (math.floor(delta[i] / q) - math.floor(delta[i - 1] / q)) * q / TS
        u[i] = float(np.clip(-K @ np.array([a_meas, x[1] + gyro[i], dd_meas]) + exc[i], -vehicle.U_max,
                             vehicle.U_max))
        if i == n - 1:
            break
        x, inc = _integrate(x, u[i - 1] if i else u[0], u[i], p, delay, False)
        delta[i + 1] = delta[i] + inc
    log = {"t": t, "u": u, "alpha": alpha + math.radians(bias_deg) + noise}
    if with_delta_dot:
        log["delta_dot"] = _encoder(delta)
    return log


def sil_balancing_log(vehicle, step, rng, duration=20.0, delay=0.002, bias_deg=0.3, level=2.0):
    """A balancing log with the exported C in the loop, as ``docs/arduino`` logs it in ``LOG=2``.

    ``step`` is the C's ``flywheel_bike_step`` (tilt in rad -> saturated V, float32), called once
    per sample on the measured tilt; as in the sketch's ``log_sample``, the PRBS is added to its
    output, the sum limited to +-U_max and driven through the 8-bit PWM (255 steps of U_max, the
    sketch's ``motor``), and that applied voltage is what the log's ``u`` holds and what the plant
    receives ``delay`` s after the sample instant.  The tilt sensor and the PWM are
    :data:`validate.simulator.BOARD_SENSOR`'s (0.05 deg rms, the accelerometer's quantum, 255
    steps of U_max), the tilt with ``bias_deg`` added; delta_dot is the encoder's.
    """
    n = int(round(duration / TS)) + 1
    exc = _prbs(rng, n, level, 5, 40)
    p = np.asarray(vehicle.vector(), float)
    x = np.array([math.radians(1.0), 0.0, 0.0])
    alpha = np.zeros(n)
    u = np.zeros(n)
    delta = np.zeros(n)
    noise = rng.normal(0.0, math.radians(NOISE_DEG), n)
    for i in range(n):
        alpha[i] = BOARD_SENSOR.measure(x[0], math.radians(bias_deg) + noise[i])
        v = float(np.float32(step(float(np.float32(alpha[i])))) + np.float32(exc[i]))
        u[i] = BOARD_SENSOR.actuate(v, vehicle.U_max)
        if i == n - 1:
            break
        x, inc = _integrate(x, u[i - 1] if i else u[0], u[i], p, delay, False)
        delta[i + 1] = delta[i] + inc
    return {"t": np.arange(n) * TS, "u": u, "alpha": alpha, "delta_dot": _encoder(delta)}


def hanging_log(vehicle, rng, duration=20.0, bias_deg=-0.2, swing_deg=40.0, with_delta_dot=True):
    n = int(round(duration / TS)) + 1
    p = np.asarray(vehicle.vector(), float)
    x = np.array([math.pi + math.radians(swing_deg), 0.0, 0.0])
    alpha = np.zeros(n)
    delta = np.zeros(n)
    u = np.zeros(n)
    for i in range(n):
        alpha[i] = x[0]
        if i == n - 1:
            break
        x, inc = _integrate(x, 0.0, 0.0, p, 0.0, False)
        delta[i + 1] = delta[i] + inc
    log = {"t": np.arange(n) * TS, "u": u, "alpha": _sensor(rng, alpha, bias_deg)}
    if with_delta_dot:
        log["delta_dot"] = _encoder(delta)
    return log


def write_log(path, log):
    cols = [c for c in ("t", "u", "alpha", "delta_dot") if c in log]
    with open(path, "w", encoding="ascii") as fh:
        fh.write(",".join(cols) + "\n")
        for row in zip(*(log[c] for c in cols)):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


def bench_logs(vehicle, directory, seed, duration=20.0):
    """The three experiments written as CSV under ``directory``: [(kind, path), ...]."""
    rng = np.random.default_rng(seed)
    return [("clamped", write_log(directory / "clamped.csv", clamped_log(vehicle, rng, duration))),
            ("balancing", write_log(directory / "balancing.csv", balancing_log(vehicle, rng, duration))),
            ("hanging", write_log(directory / "hanging.csv", hanging_log(vehicle, rng, duration)))]
