"""Benchmark by hand: what the portable compile flags of the simulators cost against other flags.

The simulators are compiled with ``validate.simulator.CC_FLAGS`` (the architecture's portable
instruction set, ``-ffp-contract=off``), so that every CPU computes the same bits and a shared
cache never holds code another CPU cannot run.  The peers in the same run are the earlier
choices, ``-O2 -ffp-contract=off`` (the same bits: without contraction or fast-math, the
optimisation level does not change the arithmetic) and ``-O3 -march=native``: the same batch
(paper:R15 and paper:ncfmr2, 256 trajectories, 10 s, tilts 0.5-8 deg) is simulated with each, in
fresh caches; printed are the compile time (a cold cache pays it once per controller and horizon),
the wall time of the simulation as a ratio to the portable flags', and the largest difference of
the trajectories (zero against -O2; zero against -march=native where the host has no FMA,
rounding-level otherwise).

Run: python3 bench/bench_cc_flags.py [--batch 256] [--repeat 3]
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import derive  # noqa: E402
import validate.simulator as simulator  # noqa: E402
from derive.controllers import load_controller  # noqa: E402

PEERS = (("-O2", "-ffp-contract=off"), ("-O3", "-march=native"))


def _run(flags, K, x0, params, cache, repeat):
    simulator.CC_FLAGS = flags
    os.environ["FLYWHEEL_BIKE_CACHE"] = cache
    sim = simulator.ClosedLoopSimulator(K)
    t0 = time.perf_counter()
    res = sim.simulate(x0, 10.0, params=params)          # generates and compiles (timed apart)
    compile_time = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = sim.simulate(x0, 10.0, params=params)
        best = min(best, time.perf_counter() - t0)
    return compile_time - best, best, np.asarray(res.alpha)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    params = derive.load_parameters().nominal
    tilts = np.deg2rad(np.linspace(0.5, 8.0, args.batch))
    x0 = np.column_stack([tilts, np.zeros_like(tilts), np.zeros_like(tilts)])
    portable = tuple(simulator.CC_FLAGS)
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("paper:R15", "paper:ncfmr2"):
            K = load_controller(name).ss
            c_port, t_port, a_port = _run(portable, K, x0, params, os.path.join(tmp, name + "-portable"),
                                          args.repeat)
            print(f"{name:14s} {' '.join(portable):22s} compile {c_port:6.2f} s, simulate {t_port:7.3f} s")
            for k, peer in enumerate(PEERS):
                c_peer, t_peer, a_peer = _run(peer, K, x0, params, os.path.join(tmp, f"{name}-peer{k}"), args.repeat)
                with np.errstate(invalid="ignore"):
                    diff = float(np.nanmax(np.abs(a_port - a_peer)))
                print(f"{'':14s} {' '.join(peer):22s} compile {c_peer:6.2f} s, simulate {t_peer:7.3f} s   "
                      f"ratio portable/peer {t_port / t_peer:5.2f}   max |alpha difference| {diff:.2e} rad")
    simulator.CC_FLAGS = portable


if __name__ == "__main__":
    main()
