"""Benchmark of the synthesis routes on the nominal plant, side by side with python-control's hinfsyn.

    python3 bench/bench_synth.py [--repeat N]

Targets: LMI route <= 2 s, Youla route <= 1 s.  Prints, for every
route, the best wall time of N runs, the ratio to python-control's
``hinfsyn`` on the same generalised plant, the reported and re-checked
gamma, and closed-loop stability.  python-control's own result is re-checked
the same way (its gamma search returns a controller whose closed loop may be
unstable on this problem: the table shows it).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import control as ct

from derive import linear_plant, load_parameters
from synth.lmi import synthesize_lmi
from synth.riccati import synthesize_riccati
from derive.lti import closed_loop_system, hinf_norm, is_stable
from synth.weights import WeightKnobs, default_weights, generalized_plant, weighted_objective
from synth.youla import synthesize_youla

TARGETS = {"lmi": 2.0, "youla": 1.0}


def _best(fn, repeat):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    P = load_parameters()
    G = linear_plant(P.case("nominal").parameters, "nominal").ss
    W = default_weights(P)
    Pg = generalized_plant(G, W)

    t_ref, (K_ref, _, g_ref, _) = _best(lambda: ct.hinfsyn(Pg, 1, 1), args.repeat)
    ref_stable = is_stable(closed_loop_system(G, K_ref).A)
    ref_checked = hinf_norm(weighted_objective(G, K_ref, W))[0] if ref_stable else math.inf

    rows = [("control.hinfsyn (peer)", t_ref, g_ref, ref_checked, ref_stable, K_ref.nstates, None)]
    for name, fn in (("riccati", lambda: synthesize_riccati(G, W)),
                     ("lmi", lambda: synthesize_lmi(G, W)),
                     ("youla", lambda: synthesize_youla(G, W))):
        t, res = _best(fn, args.repeat)
        rows.append((name, t, res.gamma, res.gamma_checked, res.closed_loop_stable, res.order, TARGETS.get(name)))

    print(f"nominal plant, generalised plant of order {Pg.nstates}; best of {args.repeat} runs")
    print(f"{'route':24s} {'time [s]':>9s} {'ratio':>7s} {'gamma':>9s} {'checked':>9s} {'stable':>7s} "
          f"{'order':>6s}  target")
    for name, t, g, gc, st, order, target in rows:
        verdict = "" if target is None else (f"<= {target:g} s: {'met' if t <= target else 'NOT met'}")
        print(f"{name:24s} {t:9.3f} {t / t_ref:7.2f} {g:9.4f} {gc:9.4f} {str(st):>7s} {order:6d}  {verdict}")
    print("ratio = time / time of control.hinfsyn on the same generalised plant. "
          "youla's gamma is its own objective ||S||inf (paper eq. (30)), not the mixed one.")
    print()
    print("variants of the weights: reported gamma vs the closed loop actually achieved")
    print(f"{'knobs':28s} {'hinfsyn gamma':>13s} {'its checked':>11s} {'stable':>7s} | "
          f"{'riccati gamma':>13s} {'checked':>9s} {'lmi gamma':>9s} {'checked':>9s}")
    for label, kw in (("tilt_scale=0.005", dict(tilt_scale=0.005)),
                      ("drift_gain=1.0001", dict(drift_gain=1.0001))):
        Wv = default_weights(P, WeightKnobs(**kw))
        Pv = generalized_plant(G, Wv)
        K, _, g, _ = ct.hinfsyn(Pv, 1, 1)
        st = is_stable(closed_loop_system(G, K).A)
        chk = hinf_norm(weighted_objective(G, K, Wv))[0] if st else math.inf
        r = synthesize_riccati(G, Wv)
        s = synthesize_lmi(G, Wv)
        print(f"{label:28s} {g:13.4f} {chk:11.4f} {str(st):>7s} | {r.gamma:13.4f} {r.gamma_checked:9.4f} "
              f"{s.gamma:9.4f} {s.gamma_checked:9.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
