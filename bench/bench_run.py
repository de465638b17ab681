"""Benchmark: `flywheel-bike run` end to end, on a user's own vehicle and on the paper's.

Targets on this 2-core machine: the user's own vehicle (tests/data/small_vehicle.toml:
4 kg body, two load cases) <= 30 s, the paper's vehicle (derive/data/paper.toml, five
load cases, every printed controller and the claims ledger) <= 60 s.

Runs the console command in a subprocess, into temporary directories: each vehicle
once with an empty cache (compiled simulators and the derived nonlinear model: a
fresh machine) and once warm, and prints the wall times against the targets with the
machine's load average (the machine is shared).  The peer in the same run is the
own-vehicle pipeline with one worker process (warm), so the ratio shows what the
worker processes bring.

Run: python3 bench/bench_run.py
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMALL = str(Path(__file__).resolve().parents[1] / "tests" / "data" / "small_vehicle.toml")
TARGETS = {"own vehicle": (SMALL, 30.0), "paper's vehicle": (None, 60.0)}


def _run(out, cache, params=None, workers=None):
    env = dict(os.environ, FLYWHEEL_BIKE_CACHE=cache)
    argv = ["run", "--out", out] + (["--params", params] if params else [])
    code = ("import sys; from validate.cli import main; import validate.report.pipeline as p; "
            + (f"p.default_workers = lambda: {workers}; " if workers else "")
            + f"sys.exit(main({argv!r}))")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _load():
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (params, target) in TARGETS.items():
            cache = os.path.join(tmp, f"cache-{len(rows)}")
            for kind in ("cold cache", "warm cache"):
                before = _load()
                t = _run(os.path.join(tmp, f"out-{len(rows)}"), cache, params)
                rows.append((name, kind, t, target, before, _load()))
        serial = _run(os.path.join(tmp, "serial"), os.path.join(tmp, "cache-0"), SMALL, workers=1)
    for name, kind, t, target, before, after in rows:
        print(f"flywheel-bike run, {name}, {kind}: {t:7.1f} s (target <= {target:g} s): "
              f"{'MET' if t <= target else 'NOT MET'} ({before} before, {after} after)")
    warm = next(t for name, kind, t, *_ in rows if name == "own vehicle" and kind == "warm cache")
    print(f"peer: the own-vehicle run with one worker process (warm): {serial:7.1f} s; ratio parallel/serial = "
          f"{warm / serial:.2f}")


if __name__ == "__main__":
    main()
