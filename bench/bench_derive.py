"""Benchmark: cold symbolic derivation vs warm numeric regeneration.

Target: warm regeneration of the numeric state space <= 1 ms per parameter
set.  Prints the cold time, the warm time per set for 1,000 sets, and for
comparison the cost of a python-control transfer-function conversion of each
set (the peer a user would otherwise call), with the ratio.

Run: python3 bench/bench_derive.py
"""

import time

import control as ct
import numpy as np


def main():
    t0 = time.perf_counter()
    from derive import linear_plant, load_parameters  # noqa: E402
    from derive.linearize import linearization, _numeric_functions
    ps = load_parameters()
    linearization()
    _numeric_functions()
    cold = time.perf_counter() - t0

    rng = np.random.default_rng(0)
    nominal = ps.nominal
    sets = [nominal.replace(m_b=nominal.m_b + rng.uniform(0, 10), h_b=rng.uniform(0.05, 0.16))
            for _ in range(1000)]
    t0 = time.perf_counter()
    plants = [linear_plant(p) for p in sets]
    warm = (time.perf_counter() - t0) / len(sets)

    t0 = time.perf_counter()
    for pl in plants[:200]:
        ct.ss2tf(pl.ss)
    peer = (time.perf_counter() - t0) / 200

    print(f"cold derive (sympy Lagrange + linearisation + lambdify): {cold:8.3f} s")
    print(f"warm regeneration, 1000 parameter sets: {warm * 1e3:8.4f} ms per set (target <= 1 ms): "
          f"{'MET' if warm <= 1e-3 else 'NOT MET'}")
    print(f"peer: control.ss2tf of the same plant: {peer * 1e3:8.4f} ms per set; "
          f"ratio regeneration/ss2tf = {warm / peer:.2f}")


if __name__ == "__main__":
    main()
