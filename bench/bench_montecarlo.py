"""Benchmark: Monte Carlo throughput, engines, and the tolerance study of two controllers.

Targets (each printed as a ratio or a time measured in this run):

1. >= 1000 sampled nonlinear trajectories per second on this machine's 2
   cores (10 s at Ts = 10 ms, 0.05 deg rms sensor noise, |U| <= 15 V), and
   >= 100x the same loop integrated by scipy's solve_ivp one trajectory at a
   time (RK45 over each sample interval with U held, the controller stepped
   in numpy; a few trajectories timed and extrapolated);
2. a Dask LocalCluster (127.0.0.1, processes) with 2 workers >= 1.6x one
   worker on the same Monte Carlo;
3. paper:ncfmr2 and the pipeline's order-2 fixed-structure controller, +-5 %
   on I_f, T_m, T_e, R and +-10 % on h_b, 10^4 vehicles per load case
   (continuous controller, 2 deg): both fractions with their 95 % Wilson
   intervals, in under 60 s each on the local engine.

The machine is shared: the load average (``uptime``) is printed with the
numbers.

Run:  python3 bench/bench_montecarlo.py [--n 10000] [--skip-dask] [--parts 123]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import time

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from derive import load_parameters, parameters_from_dict
from derive.casadi_model import dynamics_function
from derive.controllers import load_controller
from validate import montecarlo as mc
from validate.engine import executor
from validate.simulator import ClosedLoopSimulator, SensorModel

TOL = {"I_f": 0.05, "T_m": 0.05, "T_e": 0.05, "R": 0.05, "h_b": 0.10}
T_FINAL, TS, NOISE_DEG, TILT = 10.0, 0.01, 0.05, math.radians(2.0)
BATCH = mc.CHUNK


def _load():
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _with_tolerance(ps, tol):
    data = {"parameters": ps.nominal.as_dict(),
            "load_case": [{"name": c.name, "description": c.description, **dict(c.overrides)} for c in ps.cases[1:]],
            "tolerance": tol}
    return parameters_from_dict(data, "paper.toml + [tolerance]")


_SIM = {}


def _sim_chunk(mats, seed):
    """One batch of sampled, noisy 10 s trajectories (the simulator alone); returns the count."""
    sim = _SIM.get(mats)
    if sim is None:
        sim = _SIM[mats] = ClosedLoopSimulator(ct.ss(*(np.array(m) for m in mats)), sampled=True, Ts=TS)
    x0 = np.tile([TILT, 0.0, 0.0], (BATCH, 1))
    res = sim.simulate(x0, T_FINAL, sensor=SensorModel(noise_std=math.radians(NOISE_DEG), seed=seed), record_every=5)
    return res.n_batch


def _peer_trajectory(K, params, seed):
    """The same sampled loop with scipy: solve_ivp (RK45) over each sample interval, controller in numpy."""
    f = dynamics_function()
    p = np.array(params.vector(), float)
    Kd = ct.sample_system(K, TS, method="tustin")
    A, B, C, D = (np.asarray(m, float) for m in (Kd.A, Kd.B, Kd.C, Kd.D))
    rng = np.random.default_rng(seed)
    x, xk = np.array([TILT, 0.0, 0.0]), np.zeros(A.shape[0])
    for _ in range(int(round(T_FINAL / TS))):
        e = -(x[0] + math.radians(NOISE_DEG) * rng.standard_normal())
        u = float(np.clip((C @ xk)[0] + D[0, 0] * e, -params.U_max, params.U_max))
        xk = A @ xk + B[:, 0] * e
        x = solve_ivp(lambda t, z: np.asarray(f(z, u, p)).ravel(), (0.0, TS), x, rtol=1e-8, atol=1e-10).y[:, -1]
    return x


def throughput(K, chunks=40, peer_runs=2):
    mats = tuple(tuple(map(tuple, np.asarray(m, float))) for m in (K.A, K.B, K.C, K.D))
    _sim_chunk(mats, 0)                                   # build + compile here; forked workers inherit it
    t0 = time.perf_counter()
    for s in range(4):
        _sim_chunk(mats, s)
    one = 4 * BATCH / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    with executor(2) as pool:
        n = sum(f.result() for f in [pool.submit(_sim_chunk, mats, s) for s in range(chunks)])
    two = n / (time.perf_counter() - t0)
    params = load_parameters().nominal
    t0 = time.perf_counter()
    for s in range(peer_runs):
        _peer_trajectory(K, params, s)
    peer = peer_runs / (time.perf_counter() - t0)
    return one, two, peer


def dask_scaling(K, ps, n):
    from distributed import Client, LocalCluster

    out = {}
    job = None
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster, Client(cluster) as client:
            if job is None:
                mats = tuple(tuple(map(tuple, np.asarray(m, float))) for m in (K.A, K.B, K.C, K.D))
                job = mc._Job(mats, True, TS, ps.tolerance, ps.nominal, 0, 0, 1, 0, 2.0, T_FINAL)
            client.run(mc._worker_state, job)             # every worker builds its simulator before timing
            st = mc.monte_carlo(K, ps, n, sampled=True, Ts=TS, t_sim=T_FINAL, scheduler=cluster.scheduler_address)
            out[workers] = (st.seconds, st)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000, help="vehicles per load case for the tolerance study")
    ap.add_argument("--dask-n", type=int, default=16 * mc.CHUNK)
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--parts", default="123", help="which of the three parts to run (default 123)")
    args = ap.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores; {_load()}")

    ps = load_parameters()
    t0 = time.perf_counter()
    from synth.fixed import fixed_structure_search
    from synth.weights import default_weights
    fixed2 = fixed_structure_search(ps, order=2, weights=default_weights(ps), seed=0).controller
    print(f"fixed-structure order-2 controller (as the pipeline designs it): {time.perf_counter() - t0:.1f} s")

    # 1. throughput of the sampled nonlinear loop
    one, two, peer = throughput(fixed2) if "1" in args.parts else (math.nan, math.nan, math.nan)
    print(f"\n1. sampled nonlinear trajectories (fixed:2, 10 s at Ts = 10 ms, noise {NOISE_DEG} deg rms, 15 V):")
    print(f"   batch RK4, 1 process : {one:9.0f} traj/s")
    print(f"   batch RK4, 2 workers : {two:9.0f} traj/s   target >= 1000: {'met' if two >= 1000 else 'NOT met'}")
    print(f"   solve_ivp per traj.  : {peer:9.2f} traj/s   ratio 2 workers / solve_ivp {two / peer:.0f}x, "
          f"1 process / solve_ivp {one / peer:.0f}x   target >= 100x: {'met' if two / peer >= 100 else 'NOT met'}")
    print(f"   load: {_load()}")

    # 2. Dask LocalCluster scaling
    if not args.skip_dask and "2" in args.parts:
        nominal_only = parameters_from_dict({"parameters": ps.nominal.as_dict(),
                                             "tolerance": {**TOL, "sensor_noise_deg": NOISE_DEG}})
        res = dask_scaling(fixed2, nominal_only, args.dask_n)
        (t1, s1), (t2, s2) = res[1], res[2]
        same = all(np.array_equal(a.upright, b.upright) and np.array_equal(a.stable, b.stable)
                   for a, b in zip(s1.cases, s2.cases))
        print(f"\n2. Dask LocalCluster (127.0.0.1, processes), Monte Carlo of {args.dask_n} sampled noisy vehicles:")
        print(f"   1 worker {t1:.2f} s, 2 workers {t2:.2f} s: speed-up {t1 / t2:.2f}x   target >= 1.6x: "
              f"{'met' if t1 / t2 >= 1.6 else 'NOT met'}; identical verdicts: {same}")
        print(f"   load: {_load()}")

    # 3. the tolerance study of two controllers
    tol_ps = _with_tolerance(ps, TOL)
    if "3" not in args.parts:
        return 0
    print(f"\n3. tolerance study: +-5 % I_f, T_m, T_e, R, +-10 % h_b; {args.n} vehicles per load case, "
          f"continuous controller, 2 deg, local engine (2 workers)")
    for name, K in (("paper:ncfmr2", load_controller("paper:ncfmr2").ss), ("fixed:2", fixed2)):
        st = mc.monte_carlo(K, tol_ps, args.n, seed=0, workers=2, name=name)
        print(f"   {name}: {st.seconds:.1f} s for {args.n * len(st.cases)} vehicles "
              f"({args.n * len(st.cases) / st.seconds:.0f}/s)   target < 60 s: {'met' if st.seconds < 60 else 'NOT met'}")
        for c in st.cases:
            s, u = c.stable_ci, c.upright_ci
            print(f"     {c.case:<8} stable {100 * c.stable_fraction:7.3f} % [{100 * s[0]:.3f}, {100 * s[1]:.3f}]   "
                  f"upright {100 * c.upright_fraction:7.3f} % [{100 * u[0]:.3f}, {100 * u[1]:.3f}]")
        print(f"   load: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
