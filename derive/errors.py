"""Exception hierarchy shared by every stage of flywheel-bike.

Every error raised for bad input derives from :class:`FlywheelBikeError` and
from the matching builtin (``ValueError`` or ``TypeError``), so callers can
catch either.  The CLI turns any :class:`FlywheelBikeError` into a one-line
message on stderr and exit status 2.
"""

from __future__ import annotations

__all__ = [
    "FlywheelBikeError",
    "InputError",
    "ParameterError",
    "ControllerSpecError",
    "SystemTypeError",
    "AssumptionError",
    "InfeasibleError",
    "ReductionError",
    "collect_errors",
]


class FlywheelBikeError(Exception):
    """Base class of every error that flywheel-bike raises on purpose."""


class InputError(FlywheelBikeError, ValueError):
    """An argument or file has a value that is not what was expected."""


class ParameterError(InputError):
    """A parameter file is invalid.

    Parameters
    ----------
    problems : list of str
        Every problem found, each naming the offending key.  The message joins
        them, so that a user sees all of them at once.
    source : str, optional
        Where the parameters came from (a path, or ``"<dict>"``).
    """

    def __init__(self, problems, source="<parameters>"):
        self.problems = list(problems)
        self.source = source
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(
            f"{source}: {len(self.problems)} problem(s) in the parameter file:\n{lines}"
        )


class ControllerSpecError(InputError):
    """A controller file or ``paper:NAME`` specification is invalid."""


class SystemTypeError(FlywheelBikeError, TypeError):
    """An object of the wrong type was passed where an LTI system was expected."""


class AssumptionError(InputError):
    """A synthesis or reduction method's named assumption does not hold."""


class InfeasibleError(FlywheelBikeError, ValueError):
    """An optimisation problem has no solution at the requested level."""


class ReductionError(InputError):
    """A model-reduction request cannot be honoured (order, stability, ...)."""


def collect_errors(*calls):
    """``a, b = collect_errors(load_a, load_b)``: run every call, report every failure at once.

    Each call takes no argument.  If exactly one raises a
    :class:`FlywheelBikeError`, that error is re-raised unchanged; if several
    do, one :class:`InputError` lists all their messages, so that a bad
    controller file and a bad parameter file are reported together.
    """
    results, errors = [], []
    for call in calls:
        try:
            results.append(call())
        except FlywheelBikeError as exc:
            errors.append(exc)
            results.append(None)
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise InputError(f"{len(errors)} inputs are invalid:\n" + "\n".join(f"* {e}" for e in errors))
    return results
