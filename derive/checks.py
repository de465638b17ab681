"""The input checks of a scalar shared by every stage: a real number, a positive finite one.

Every stage checks its scalar arguments (a sampling time, a saturation voltage,
a weight knob) with these, so that one fault gives one message form
everywhere: ``"<what>: expected a positive finite number [of <unit>] but
found <value>"``, raised as :class:`derive.errors.InputError`.
"""

from __future__ import annotations

import math

from .errors import InputError

__all__ = ["is_finite_real", "positive_number"]


def is_finite_real(value):
    """True for an ``int`` or ``float`` (numpy floats included) that is finite and not a ``bool``.

    A file's value must already be a number: a string such as ``"0.01"`` is not one.
    """
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def positive_number(value, what, unit=None, problems=None):
    """``x = positive_number(value, "sampling time Ts", "seconds")``: ``float(value)`` if > 0 and finite.

    Parameters
    ----------
    value : object
        A number or the text of one (a command-line argument); ``bool`` is refused.
    what : str
        The quantity, named as the user knows it (an option, a file key, a knob).
    unit : str, optional
        Its unit in words ("seconds", "volts"), shown in the message.
    problems : list, optional
        Where a validation that collects every problem before raising once wants the
        message: it is appended there and None returned instead of raising.

    Returns
    -------
    float or None

    Raises
    ------
    derive.errors.InputError
        ``"<what>: expected a positive finite number of <unit> but found <value!r>"``
        for anything else (not a number, nan, inf, 0 or negative).
    """
    try:
        x = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x > 0.0):
        of = f" of {unit}" if unit else ""
        message = f"{what}: expected a positive finite number{of} but found {value!r}"
        if problems is None:
            raise InputError(message)
        problems.append(message)
        return None
    return x
