"""Benchmark of the fixed-structure search (target: order-2 search <= 30 s on this machine).

Runs the order-2 "tf" search on the paper's parameter set with the default
weights, once per approach (convex, local, convex+local), from the same seeds,
and prints the wall time, the worst-case gamma reached (exact, AB13DD), the
optimiser's grid value and the number of objective evaluations recorded,
side by side with the bar: 1.05 x max over the load cases of each case's own
full-order optimum (Riccati, synth.riccati) and the time of those optima.

With ``--pareto`` it instead traces the Pareto front of the sampled loop
(``--ts``, ``--delay``; order ``--order``) and prints its wall time against
the bar (one front of order 2 <= 20 s on this machine) and against a peer in
the same run: one sampled design at the requirement's budget from seeds
(the front's first point costs about that; the others are warm-started).

Usage: python3 bench/bench_fixed.py [--order N] [--structure tf|pd] [--seeds K]
       python3 bench/bench_fixed.py --pareto [--order N] [--ts 0.01] [--delay 1]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings


def main(argv=None):
    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument("--structure", default="tf")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--pareto", action="store_true")
    ap.add_argument("--ts", type=float, default=0.01)
    ap.add_argument("--delay", type=int, default=1)
    a = ap.parse_args(argv)
    if a.pareto:
        return _pareto(a)

    from derive import load_parameters
    from synth.fixed import APPROACHES, fixed_structure_search, plant_optima
    from synth.weights import default_weights

    ps = load_parameters()
    w = default_weights(ps)                      # warm the symbolic model once
    t = time.perf_counter()
    optima = plant_optima(ps, w)
    t_opt = time.perf_counter() - t
    bar = 1.05 * max(o.gamma for o in optima)
    print(f"per-case full-order optima (riccati, {t_opt:.2f} s): "
          + ", ".join(f"{o.name} {o.gamma:.4f}" for o in optima))
    print(f"bar: worst case <= 1.05 x {max(o.gamma for o in optima):.4f} = {bar:.4f}")
    print(f"{'approach':<14}{'time [s]':>10}{'worst gamma':>13}{'plant':>10}{'grid gamma':>12}"
          f"{'iters':>7}{'<=30 s':>8}{'<= bar':>8}{'certified':>11}{'||KS|| nominal':>16}")
    times = {}
    for approach in APPROACHES:
        t = time.perf_counter()
        r = fixed_structure_search(ps, order=a.order, structure=a.structure, weights=w,
                                   approach=approach, n_seeds=a.seeds)
        dt = time.perf_counter() - t
        times[approach] = dt
        print(f"{approach:<14}{dt:>10.2f}{r.worst_case_gamma:>13.4f}{r.worst_case_plant:>10}"
              f"{r.grid_gamma:>12.4f}{len(r.objective_history):>7}{str(dt <= 30):>8}"
              f"{str(r.worst_case_gamma <= bar):>8}{str(r.certified):>11}{r.ks_norm_nominal:>16.1f}")
    print("time ratios vs local: " + ", ".join(f"{k} {v / times['local']:.2f}" for k, v in times.items()))
    print(f"time ratio default (convex+local) vs the five full-order Riccati optima: "
          f"{times['convex+local'] / t_opt:.1f}")
    return 0


def _pareto(a):
    import os

    from derive import load_parameters
    from synth.fixed.pareto import pareto_front
    from synth.fixed.sampled import SampledContext, sampled_design, sampled_spec

    ps = load_parameters()
    spec = sampled_spec(a.ts, a.delay)
    t = time.perf_counter()
    d = sampled_design(SampledContext(ps, spec, order=a.order), 3000.0)
    t_one = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    f = pareto_front(ps, order=a.order, spec=spec, ks_max=3000.0)
    t_front, c_front = time.perf_counter() - t, time.process_time() - c
    print(f"load average before/after: {os.getloadavg()}")
    print(f"one sampled design (order {a.order}, {spec.describe()}, ||KS|| <= 3000): {t_one:.2f} s, "
          f"worst ||S|| {d.worst_case.S_inf:.4f}")
    print(f"front of {len(f.points)} points (context included): {t_front:.2f} s wall, {c_front:.2f} s CPU "
          f"(bar <= 20 s: "
          f"{t_front <= 20}), monotone {f.monotone}, certified {f.certified}")
    for p in f.points:
        print(f"  budget {p.budget:8.1f}  ||KS|| {p.KS_inf:8.1f}  worst ||S|| {p.S_inf:.4f}"
              f"{'  (carried)' if p.carried else ''}")
    print(f"time ratio front / one design: {t_front / t_one:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
