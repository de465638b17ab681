"""The ``flywheel-bike`` command line.

Every subcommand lives in this package, one module each (``derive_cmd``, ``synth_cmd``,
``reduce_cmd``, ``validate_cmd``, ``export_cmd``, ``run_cmd``); they parse and print.  Every
command prints a human-readable table by default and only JSON on stdout with
``--json``; progress goes to stderr.  Any :class:`derive.errors.FlywheelBikeError`
is reported as one message on stderr with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys

from derive.errors import FlywheelBikeError
from validate.parallel import stop_on_signals

__all__ = ["main", "build_parser", "version"]


def _numeric_errors():
    import numpy as np
    errors = [OverflowError, FloatingPointError, ZeroDivisionError, RecursionError, np.linalg.LinAlgError]
    try:
        from slycot.exceptions import SlycotError
        errors.append(SlycotError)
    except ImportError:  # pragma: no cover - slycot is a dependency
        pass
    return tuple(errors)


_NUMERIC_ERRORS = _numeric_errors()

# (module, function) pairs; each function takes the subparsers object and adds
# one or more subcommands whose ``func`` attribute runs them.
_REGISTRARS = [
    ("validate.cli.derive_cmd", "register"),
    ("validate.cli.synth_cmd", "register"),
    ("validate.cli.reduce_cmd", "register"),
    ("validate.cli.validate_cmd", "register"),
    ("validate.cli.export_cmd", "register"),
    ("validate.cli.run_cmd", "register"),
]


def version():
    """The installed distribution's version (``importlib.metadata``), or "unknown" if not installed."""
    try:
        return importlib.metadata.version("flywheel-bike")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def build_parser():
    """Return the argparse parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="flywheel-bike",
        description="Modelling and low-order robust control of the flywheel-balanced two-wheel vehicle.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name, func_name in _REGISTRARS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:  # stage not built yet
                continue
            raise
        getattr(module, func_name)(sub)
    return parser


def main(argv=None):
    """Entry point of the console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with stop_on_signals():
            status = args.func(args)
    except FlywheelBikeError as exc:
        print(f"flywheel-bike {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flywheel-bike {args.command}: interrupted", file=sys.stderr)
        return _stopped(130, argv)
    except _NUMERIC_ERRORS as exc:  # inputs that passed validation but break the numerics
        inputs = ", ".join(f"--{k} {v}" for k, v in sorted(vars(args).items())
                           if k in ("params", "controller") and v) or "the default inputs"
        print(f"flywheel-bike {args.command}: error: the computation failed numerically on {inputs} "
              f"({type(exc).__name__}: {exc}); the values are outside the range the numerical methods "
              f"handle (expected a physically plausible vehicle and controller)", file=sys.stderr)
        return 2
    except SystemExit as exc:  # SIGTERM, raised by stop_on_signals
        if exc.code == 143:
            print(f"flywheel-bike {args.command}: terminated", file=sys.stderr)
            return _stopped(143, argv)
        raise
    return int(status or 0)


def _stopped(code, argv):
    """Exit status after SIGINT/SIGTERM; from the real command line (``argv`` None), exit at once.

    Workers and half-written output are gone by now; the interpreter's own
    teardown (sympy, CasADi, matplotlib modules) would take another ~2 s.
    """
    if argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
