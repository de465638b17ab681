"""Benchmark: cost of `flywheel-bike run` per load case.

Runs the console command in a subprocess on two generated parameter files
with the paper's nominal vehicle (Table 1): the nominal vehicle alone (the
peer in the same run) and the nominal vehicle plus N load cases drawn
uniformly from the load box (load 0-10 kg on m_b, h_b 0.05-0.16 m,
I_b = m_b h_b^2, seed 0).  Prints both wall times, the cost per added load
case ((t_N - t_0)/N, wall and CPU time of the run's processes: the machine is
shared, and CPU time depends less on the other load) and the ratio t_N/t_0,
plus the progress lines' longest silence on stderr (the bar is a progress line
at least every 10 s).

Run: python3 bench/bench_cases.py [N]   (default N = 8; N = 200 takes long)

Measured on this 2-core machine, shared with other sessions (load average
about 6 during the runs; one BLAS thread, OPENBLAS_NUM_THREADS=1):

* before (every fixed-structure search designed on every case, recoverable
  tilt by 49 simulations and a step-by-step linear tail, 8 IPOPT solves per
  physical limit): N = 4: t_0 = 86 s, t_4 = 241 s, 38.8 s wall per added
  load case; a 200-case run did not finish in 49 min;
* after (design on at most 8 representative cases plus the binding ones,
  certified on every case, synth.cases; the tail in one product and 25
  simulations per recoverable tilt; 4 solves per physical limit): N = 8:
  t_0 = 44.5 s, t_8 = 200.6 s: 19.5 s wall, 10.3 s CPU per added load case
  (at N = 8 the design still sees 8 of the 9 cases); N = 200, twice:
  t_0 = 46.6 s, t_200 = 1202 s wall (20 min), 832 s CPU, 5.8 s wall and
  4.0 s CPU per added load case, load average 5-8; longest silence 25.8 s,
  after the pipeline (claims, recommendation, report and figures of every
  case), which now has its own progress lines; then t_0 = 45.2 s,
  t_200 = 757 s wall (12.6 min), 772 s CPU, 3.6 s wall and 3.7 s CPU per
  added load case, load average 2-5, longest silence 10.0 s;
* then (each convex-concave step by constraint generation, synth.fixed.active_set;
  the cheaper load-box search; both physical limits of up to 8 cases in one
  job): N = 200: t_0 = 11.3 s, t_200 = 355 s wall (5.9 min), 691 s CPU,
  1.7 s wall and 3.4 s CPU per added load case, load average about 2 (this
  run alone), longest silence 10.0 s.
"""

import os
import re
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

NOMINAL = {"I_b": 0.1105, "h_b": 0.105, "I_f": 0.03289, "h_f": 0.205, "m_b": 10.024, "m_f": 3.976,
           "T_e": 0.045, "T_m": 0.045, "R": 0.52, "k": 1.0, "g": 9.81, "U_max": 15.0}  # Table 1


def write_cases(path, n, seed=0):
    """A parameter file: the nominal vehicle and ``n`` load cases from the load box."""
    rng = np.random.default_rng(seed)
    lines = ["[parameters]"] + [f"{k} = {v!r}" for k, v in NOMINAL.items()]
    for i in range(n):
        load, h_b = float(rng.uniform(0.0, 10.0)), float(rng.uniform(0.05, 0.16))
        m_b = NOMINAL["m_b"] + load
        lines += ["", "[[load_case]]", f'name = "gen{i:03d}"',
                  f'description = "generated: load {load:.3f} kg at h_b = {h_b:.4f} m"',
                  f"m_b = {m_b!r}", f"h_b = {h_b!r}", f"I_b = {m_b * h_b * h_b!r}"]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


def _cpu_children():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(params, out):
    c0 = _cpu_children()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "validate.cli", "run", "--params", params, "--out", out],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    last, gap = time.perf_counter(), 0.0
    for line in proc.stderr:
        now = time.perf_counter()
        if re.match(r"\[(run|progress)\]", line):
            gap, last = max(gap, now - last), now
    if proc.wait() != 0:
        raise SystemExit(f"run failed on {params}")
    return time.perf_counter() - t0, gap, _cpu_children() - c0


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    with tempfile.TemporaryDirectory() as tmp:
        p0, pn = os.path.join(tmp, "nominal.toml"), os.path.join(tmp, f"cases{n}.toml")
        write_cases(p0, 0)
        write_cases(pn, n)
        t0, g0, c0 = _run(p0, os.path.join(tmp, "r0"))
        tn, gn, cn = _run(pn, os.path.join(tmp, "rn"))
    print(f"run, nominal vehicle only (peer):  {t0:8.1f} s wall, {c0:8.1f} s CPU "
          f"(longest silence on stderr {g0:.1f} s)")
    print(f"run, nominal + {n} load cases:      {tn:8.1f} s wall, {cn:8.1f} s CPU "
          f"(longest silence on stderr {gn:.1f} s)")
    print(f"cost per added load case: {(tn - t0) / n:.2f} s wall, {(cn - c0) / n:.2f} s CPU; "
          f"ratio t_{n}/t_0 = {tn / t0:.2f}")
    print(f"machine load (uptime): {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
