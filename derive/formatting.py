"""The text of numbers and tables: one place for the report, the command line and the studies.

Plain text only, no computation: :func:`number` (a value that may be missing, a verdict
or not finite), :func:`complex_number`, :func:`polynomial` (the coefficients of a transfer
function, for reading only: never computed with), :func:`markdown_table` (report.md) and
:func:`text_table` (columns aligned with spaces, the terminal).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["number", "complex_number", "polynomial", "markdown_table", "text_table"]


def number(x, spec=".3g"):
    """``number(x, ".4g")``: ``format(x, spec)``; ``-`` when missing (None, nan), ``yes``/``no`` for a bool.

    Infinite values read ``inf`` / ``-inf`` whatever ``spec`` is (``".1%"`` included).
    """
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x, spec)


def complex_number(z, spec=".4g"):
    """``complex_number(-1+2j)`` = ``"-1+2j"``; a real value without its ``+0j``; -0 shown as 0."""
    z = complex(z)
    text = format(z.real + 0.0, spec)
    return text if z.imag == 0 else text + format(z.imag, "+" + spec) + "j"


def polynomial(coeffs, spec=".4g", var="s", leading_plus=False):
    """``polynomial([1, 0, -2.5])`` = ``"1 s^2 -2.5"``: highest power first, zero terms left out.

    Every coefficient carries its sign (``+0.1284 s^2``) except a positive first one, unless
    ``leading_plus``; an all-zero polynomial is ``"0"``.
    """
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        if c == 0:
            continue
        power = n - i
        mono = "" if power == 0 else (f" {var}" if power == 1 else f" {var}^{power}")
        terms.append(format(c, "+" + spec) + mono)
    if not terms:
        return "0"
    text = " ".join(terms)
    return text if leading_plus else text.lstrip("+")


def markdown_table(header, rows):
    """A GitHub-flavoured markdown table: the header, the ``|---|`` rule, one line per row (``str`` of each cell)."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def text_table(header, rows, sep="  "):
    """Columns left-aligned to their widest cell and separated by ``sep``, under a rule of dashes.

    Every cell is padded (the last column too), so that the lines have one length.
    """
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda r: sep.join(str(x).ljust(w) for x, w in zip(r, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths])] + [line(r) for r in rows])
