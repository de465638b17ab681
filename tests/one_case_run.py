"""The one-case vehicle's ``flywheel-bike run`` in a subprocess, for the tests of processes and faults.

``plain`` is the run as a user starts it, with a progress line every 0.5 s instead of every 10 s
(so that every step is seen however fast it is), keeping its pipeline result in a pickle.
``written`` is a run whose pipeline has computed already: its result is that pickle, and
everything after it (the claims, the recommendation, the figures in their worker processes,
the atomic write of the report) is the real code.  Both are entered with ``python3 -c``
(:func:`command`) and return the CLI's exit status.
"""

import pickle
import sys
from pathlib import Path

#: The paper's nominal vehicle (Table 1) alone, one load case and no preset: the quickest full run.
NOMINAL = {"I_b": 0.1105, "h_b": 0.105, "I_f": 0.03289, "h_f": 0.205, "m_b": 10.024, "m_f": 3.976,
           "T_e": 0.045, "T_m": 0.045, "R": 0.52, "k": 1.0, "g": 9.81, "U_max": 15.0}


def write_vehicle(path):
    """Write the one-case parameter file to ``path`` and return it."""
    path = Path(path)
    path.write_text("[parameters]\n" + "".join(f"{k} = {v!r}\n" for k, v in NOMINAL.items()))
    return path


def command(function, *args):
    """``[python3, -c, code]`` that calls ``one_case_run.function(*args)`` and exits with its status."""
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import one_case_run; "
            f"sys.exit(one_case_run.{function}(*{args!r}))")
    return [sys.executable, "-c", code]


def plain(argv, keep):
    """``main(argv)`` with a progress line every 0.5 s; the pipeline's result is pickled to ``keep``."""
    import derive.io
    import validate.cli.run_cmd as run_cmd
    from validate.cli import main
    from validate.report.pipeline import run_pipeline

    derive.io.Heartbeat.__init__.__defaults__ = ("", 0.5)

    def pipeline(ps, **options):
        report = run_pipeline(ps, **options)
        with open(keep, "wb") as f:
            pickle.dump(report, f)
        return report

    run_cmd.run_pipeline = pipeline
    return main(list(argv))


def written(argv, kept):
    """``main(argv)`` whose pipeline returns the result pickled in ``kept`` at once."""
    import validate.cli.run_cmd as run_cmd
    from validate.cli import main

    with open(kept, "rb") as f:
        report = pickle.load(f)
    run_cmd.run_pipeline = lambda ps, **options: report
    return main(list(argv))
