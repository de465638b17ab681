"""Benchmark: `flywheel-bike run` end to end (target: <= 60 s on this 2-core machine).

Runs the console command twice in a subprocess, into temporary directories:
once with an empty cache of compiled simulators (a fresh machine) and once
warm, and prints both wall times against the target.  The peer in the same
run is the serial pipeline (one worker process), so the ratio shows what the
worker processes bring.

Run: python3 bench/bench_run.py
"""

import os
import subprocess
import sys
import tempfile
import time

TARGET = 60.0


def _run(out, cache, workers=None):
    env = dict(os.environ, FLYWHEEL_BIKE_CACHE=cache)
    code = ("import sys; from validate.cli import main; import validate.report.pipeline as p; "
            + (f"p.default_workers = lambda: {workers}; " if workers else "")
            + f"sys.exit(main(['run', '--out', {out!r}]))")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main():
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "cache")
        cold = _run(os.path.join(tmp, "a"), cache)
        warm = _run(os.path.join(tmp, "b"), cache)
        serial = _run(os.path.join(tmp, "c"), cache, workers=1)
    for name, t in (("cold cache", cold), ("warm cache", warm)):
        print(f"flywheel-bike run, {name}: {t:7.1f} s (target <= {TARGET:g} s): {'MET' if t <= TARGET else 'NOT MET'}")
    print(f"peer: the same run with one worker process (warm): {serial:7.1f} s; ratio parallel/serial = "
          f"{warm / serial:.2f}")


if __name__ == "__main__":
    main()
