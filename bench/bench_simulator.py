"""Benchmark: batch CasADi simulator vs scipy solve_ivp (LSODA) on the same saturated closed loop.

Target: >= 100x more trajectories per second than solve_ivp(LSODA,
rtol=1e-8) at matched accuracy (final-state difference <= 1e-6 rad), on
paper:R15, 10 s, initial tilt 2 deg, |U| <= 15 V, continuous controller.

The peer integrates the same right-hand side (validate.simulator.closed_loop_rhs,
derive's nonlinear model + the controller state space, saturation) one
trajectory at a time; its right-hand side is the CasADi Function evaluated
numerically.  Both run in this process, on the same machine, side by side.

Run:  python3 bench/bench_simulator.py [--batch 256] [--peer-runs 5]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

import derive
from derive.controllers import load_controller
from validate.simulator import ClosedLoopSimulator, closed_loop_rhs, reference_trajectory


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="paper:R15")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--peer-runs", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--tilt-deg", type=float, default=2.0)
    args = ap.parse_args(argv)

    K = load_controller(args.controller).ss
    params = derive.load_parameters().nominal
    p = np.array(params.vector(), float)
    x0 = np.array([math.radians(args.tilt_deg), 0.0, 0.0])
    z0 = np.concatenate([x0, np.zeros(K.nstates)])

    # --- peer: scipy solve_ivp, LSODA, rtol 1e-8 ---------------------------------------------
    f = closed_loop_rhs(K)

    def rhs(t, z):
        return np.asarray(f(z, p, params.U_max, 0.0, 0.0)).ravel()

    t0 = time.perf_counter()
    for _ in range(args.peer_runs):
        peer = solve_ivp(rhs, (0.0, args.t_final), z0, method="LSODA", rtol=1e-8, atol=1e-10)
    t_peer = (time.perf_counter() - t0) / args.peer_runs
    peer_final = peer.y[:3, -1]

    # --- ours: batch RK4, compiled ------------------------------------------------------------
    sim = ClosedLoopSimulator(K)
    t0 = time.perf_counter()
    sim.simulate(np.tile(x0, (args.batch, 1)), args.t_final, params=params, record_every=10)  # build + compile
    t_build = time.perf_counter() - t0
    reps = 3
    t0 = time.perf_counter()
    for _ in range(reps):
        res = sim.simulate(np.tile(x0, (args.batch, 1)), args.t_final, params=params, record_every=10)
    t_ours = (time.perf_counter() - t0) / reps / args.batch
    ours_final = res.final_state[0]

    ref = reference_trajectory(K, x0, [0.0, args.t_final])[-1, :3]   # CVODES, rtol 1e-11
    diff = np.abs(ours_final - peer_final)
    print(f"closed loop: {args.controller} ({K.nstates} controller states), {args.t_final:g} s, "
          f"tilt {args.tilt_deg:g} deg, |U| <= {params.U_max:g} V, saturated fraction "
          f"{res.saturated_fraction[0]:.3%}")
    print(f"solve_ivp LSODA rtol 1e-8 : {t_peer * 1e3:9.3f} ms/trajectory  ({1 / t_peer:10.1f} traj/s, "
          f"{peer.nfev} rhs evaluations)")
    print(f"batch RK4 (h = {sim.step * 1e3:.3g} ms, batch {args.batch}): {t_ours * 1e3:9.3f} ms/trajectory  "
          f"({1 / t_ours:10.1f} traj/s; build + compile {t_build:.2f} s once)")
    print(f"ratio (trajectories per second, ours / LSODA): {t_peer / t_ours:.1f}x   target >= 100x: "
          f"{'met' if t_peer / t_ours >= 100 else 'NOT met'}")
    print(f"final-state difference vs LSODA: alpha {diff[0]:.2e} rad, alpha_dot {diff[1]:.2e} rad/s, "
          f"delta_dot {diff[2]:.2e} rad/s   target alpha <= 1e-6 rad: {'met' if diff[0] <= 1e-6 else 'NOT met'}")
    print(f"vs CVODES (rtol 1e-11): ours alpha {abs(ours_final[0] - ref[0]):.2e} rad, "
          f"LSODA alpha {abs(peer_final[0] - ref[0]):.2e} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
