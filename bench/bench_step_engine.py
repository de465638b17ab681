"""Benchmark: one sample of the exported controller on the nonlinear vehicle (the step engine).

The deployment study runs the generated C's float32 arithmetic once per sample in Python and
integrates the vehicle over the held input with a CasADi RK4 function
(:class:`validate.simulator.ClosedLoopSimulator` with :class:`validate.deploy.float32.Float32Step`).
The engine calls that function through its evaluation buffer
(:class:`derive.casadi_model.BufferedFunction`); the peer in the same run is the same loop with
the function called the usual way (``F(x, u, p)``, every argument converted to a ``casadi.DM``).
Both loops must give the same trajectory bit for bit; the ratio is the time per sample.

Run: python3 bench/bench_step_engine.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from derive.casadi_model import BufferedFunction, rk4_hold_function
from derive.params import load_parameters
from validate.deploy.discretise import discretize
from validate.deploy.float32 import Float32Step
from validate.deploy.sections import sos_realization


def _loop(F, step, x0, p, n, umax):
    x = np.array(x0, float)
    X = np.empty((n + 1, 3))
    X[0] = x
    for k in range(n):
        u = min(max(step.step(float(x[0])), -umax), umax)
        x = np.asarray(F(x, u, p)).reshape(-1)
        X[k + 1] = x
    return X


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args(argv)
    ps = load_parameters()
    dc = discretize("paper:ncfmr2", 0.01, "tustin", prewarp=150.0)
    real = sos_realization(dc, u_max=ps.nominal.U_max, anti_windup="conditioning")
    p = np.array(ps.nominal.vector(), float)
    n = int(round(args.seconds / real.ts))
    F = rk4_hold_function(real.ts, 10)
    rows = []
    for name, fn in (("evaluation buffer", BufferedFunction(F)), ("casadi call (peer)", F)):
        step = Float32Step(real)
        t0 = time.perf_counter()
        X = _loop(fn, step, [np.radians(2.0), 0.0, 0.0], p, n, real.u_max)
        rows.append((name, time.perf_counter() - t0, X))
    same = np.array_equal(rows[0][2], rows[1][2])
    for name, t, _ in rows:
        print(f"{name:<20} {n} samples: {t:7.3f} s, {1e6 * t / n:7.1f} us a sample")
    print(f"the same trajectory bit for bit: {'yes' if same else 'NO'}; ratio peer/buffer = {rows[1][1] / rows[0][1]:.2f}")


if __name__ == "__main__":
    main()
