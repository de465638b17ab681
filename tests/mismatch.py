"""Known mismatches with the paper, pinned so that they cannot drift.

A mismatch test is ``@known_mismatch(reason)`` (strict xfail that expects
:class:`PaperMismatch` only): it first asserts the measured values with
``pytest.approx`` -- a drift raises AssertionError and fails the test -- and then
checks the paper's claim with :func:`claim`, which raises PaperMismatch while the
claim does not hold (expected failure) and lets the test pass (strict: reported as
a failure) once it does.
"""

import pytest


class PaperMismatch(Exception):
    """The paper's claim does not hold for the measured values."""


def known_mismatch(reason):
    return pytest.mark.xfail(strict=True, raises=PaperMismatch, reason=reason)


def claim(holds, what):
    if not holds:
        raise PaperMismatch(what)
