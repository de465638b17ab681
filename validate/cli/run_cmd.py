"""``flywheel-bike run``: the whole pipeline, writing report.md, figures/ and results.json.

``flywheel-bike run [--params FILE] [--out DIR] [--prove] [--json] [--scheduler tcp://HOST:PORT]``

``--prove`` adds the proof that the recommended sampled loop is stable for every load of the
continuous load box, with an upper bound of its worst-case ||S||inf
(:func:`synth.fixed.box_proof.prove_sampled_loop`); without it the recommendation is certified on
the load cases, a dense grid of the box and a local search, and the report says so.

DIR defaults to ``./flywheel-bike-report``; it receives report.md, figures/,
results.json and controller/ (the recommended controller's file and C code,
:func:`validate.report.recommend.recommend`).  The directory is replaced
atomically (an interrupted run leaves the previous one intact); two runs give
the same ``results.json``.  The summary table goes to stdout (only JSON with
``--json``), progress to stderr.

Before any computation, within a second or two of starting: ``--out`` is
checked (exit 2), then the free space of its file system against
:data:`validate.report.space.REPORT_SPACE_NEEDED` (exit 3, naming the path and
the space needed), then the parameter file (exit 2); the pipeline's modules are
imported only after that.  When
writing, the output's directory must still be the one that existed at the
start and the space is checked again; a fault while writing (no space, an I/O
error, a path that vanished) removes the partial report and leaves the
previous one untouched (exit 3).
"""

from __future__ import annotations

import sys
import time

from derive.errors import InputError
from derive.io import (OWNER_MARKER, Heartbeat, check_output_path, clean_stale_siblings, dumps_json, output_place,
                       progress)

from validate.cli.options import add_command, add_json, add_params, add_scheduler
from validate.report.space import check_report_space

__all__ = ["register", "DEFAULT_OUT"]

#: Names of the pipeline and the report, imported on first use (module ``__getattr__``, PEP 562).
_DEFERRED = ("run_pipeline", "evaluate_claims", "recommend", "summary_header", "summary_rows",
             "write_run_outputs")


def __getattr__(name):
    if name not in _DEFERRED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from validate.report.claims import evaluate_claims
    from validate.report.pipeline import run_pipeline
    from validate.report.recommend import recommend
    from validate.report.writer import summary_header, summary_rows, write_run_outputs

    found = {"run_pipeline": run_pipeline, "evaluate_claims": evaluate_claims, "recommend": recommend,
             "summary_header": summary_header, "summary_rows": summary_rows, "write_run_outputs": write_run_outputs}
    for key, value in found.items():
        globals().setdefault(key, value)  # a name set already (a test's stand-in) is kept
    return globals()[name]

DEFAULT_OUT = "flywheel-bike-report"


def register(subparsers):
    p = add_command(subparsers, "run", _run,
                    help="the whole pipeline: derive, synth, reduce, fixed-structure search, validate, report",
                    description="Run every stage on a parameter file (the paper's by default) and write "
                                "report.md, figures/*.png and results.json into DIR.")
    add_params(p)
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"output directory (default ./{DEFAULT_OUT})")
    p.add_argument("--prove", action="store_true",
                   help="prove the recommended sampled loop stable for every load of the continuous load box "
                        "and bound its worst-case ||S||inf (ball arithmetic; some seconds more, longer for a "
                        "wide box or a loop near its stability boundary; the report gives the time)")
    add_json(p, help="print the summary as JSON only on stdout")
    add_scheduler(p, help="run the independent jobs on this Dask scheduler instead of local worker processes")


def _run(args):
    target = check_output_path(args.out, "dir", owner_marker=OWNER_MARKER)  # before any computation
    clean_stale_siblings(target, report=progress)
    # a full disk is found now, within a second of starting, not after the computation (loading the
    # parameter file imports python-control and sympy, seconds on a busy machine)
    check_report_space(target)
    place = output_place(target)  # and the output's directory must still be this one when writing
    from derive.formatting import text_table
    from derive.params import load_parameters
    from validate.feasibility import voltage_floor_problems

    ps = load_parameters(args.params)
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None:
        from validate.engine import check_scheduler
        check_scheduler(scheduler)
    floor = voltage_floor_problems(ps)
    if floor:
        raise InputError("; ".join(floor))
    api = sys.modules[__name__]   # the deferred names (module __getattr__)
    t0 = time.perf_counter()
    options = {**({"scheduler": scheduler} if scheduler else {}), **({"prove": True} if args.prove else {})}
    report = api.run_pipeline(ps, progress=progress, **options)
    # a progress line at least every 10 s here too (many load cases: the sampled checks of the
    # recommendation and the figures of every case take a while)
    with Heartbeat(progress, "claims and the recommendation") as beat:
        claims = api.evaluate_claims(report)
        rec = api.recommend(report)
        progress("[run] writing report, figures, results.json and the recommended controller ...")
        beat.track("writing report, figures, results.json and the recommended controller")
        t1 = time.perf_counter()
        out = api.write_run_outputs(report, claims, target, timings=report.timings, recommendation=rec,
                                    place=place)
    total = time.perf_counter() - t0
    progress(f"[run] done in {total:.1f} s (figures {time.perf_counter() - t1:.1f} s): {out}")
    rows, header = api.summary_rows(report), api.summary_header(report)
    if args.json:
        doc = {"out": str(out), "recommended": rec.name, "summary": [dict(zip(header, r)) for r in rows]}
        if report.is_paper:
            doc["claims"] = [c.as_dict() for c in claims]
        sys.stdout.write(dumps_json(doc) + "\n")
    else:
        print(text_table(header, rows))
        print()
        for c in claims:
            print(f"claim {c.number:2d} [{c.verdict:9s}] {c.claim} ({c.source})")
        if rec.name is not None:
            print(f"recommended: {rec.name}: {rec.why}")
            print(f"controller: {out}/controller/recommended.json, C code in {out}/controller/")
        else:
            print(f"recommended: none; {rec.why}")
        print(f"\nreport: {out}/report.md")
    return 0
