"""The one check that an object is a single-input single-output state space.

Every function of :mod:`derive.lti` and of the stages built on it takes LTI
systems as ``control.StateSpace`` and checks them here, so that the same fault
always raises the same error with the same message:

* not a ``control.StateSpace`` (a ``TransferFunction`` included: converting it
  would go through polynomial coefficients), not SISO, or of the wrong time
  domain: :class:`derive.errors.SystemTypeError`;
* non-finite entries in A, B, C or D: :class:`derive.errors.InputError`.

References
----------
python-control, ``control.StateSpace`` (https://python-control.readthedocs.io).
"""

from __future__ import annotations

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError

__all__ = ["as_siso", "TIME_DOMAINS"]

#: Accepted values of ``time`` in :func:`as_siso`.
TIME_DOMAINS = ("continuous", "discrete", "any")


def as_siso(sys, what="system", time="continuous"):
    """``A, B, C, D = as_siso(sys, what="system", time="continuous")``: check a SISO state space.

    Parameters
    ----------
    sys : control.StateSpace
        The system to check.
    what : str
        Its name in error messages (``"plant"``, ``"controller"``, ...).
    time : {"continuous", "discrete", "any"}
        The time domain expected: ``dt`` 0 or None (unspecified) for
        continuous, ``dt`` True or positive for discrete.

    Returns
    -------
    A, B, C, D : numpy.ndarray
        Float arrays of shapes (n, n), (n, 1), (1, n), (1, 1).

    Raises
    ------
    SystemTypeError
        If ``sys`` is not a ``control.StateSpace``, is not SISO, or is not of
        the expected time domain.
    InputError
        If a matrix has an inf or nan entry.

    References
    ----------
    python-control, ``control.StateSpace``.
    """
    if time not in TIME_DOMAINS:
        raise InputError(f"time: expected one of {TIME_DOMAINS} but found {time!r}")
    if not isinstance(sys, ct.StateSpace):
        hint = (" (convert once with derive.controllers.tf_to_ss, not control.ss, to avoid "
                "high-degree polynomials)") if isinstance(sys, ct.TransferFunction) else ""
        raise SystemTypeError(f"{what}: expected a control.StateSpace but found "
                              f"{type(sys).__name__}{hint}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise SystemTypeError(f"{what}: expected a SISO system (1 input, 1 output) but found "
                              f"{sys.ninputs} inputs and {sys.noutputs} outputs")
    if time == "continuous" and sys.dt not in (0, None):
        raise SystemTypeError(f"{what}: expected a continuous-time system but found dt = {sys.dt}")
    if time == "discrete" and sys.dt in (0, None, False):
        raise SystemTypeError(f"{what}: expected a discrete-time system but found dt = {sys.dt}")
    n = sys.nstates
    mats = tuple(np.asarray(m, dtype=float).reshape(s) for m, s in
                 ((sys.A, (n, n)), (sys.B, (n, 1)), (sys.C, (1, n)), (sys.D, (1, 1))))
    bad = [k for k, m in zip("ABCD", mats) if not np.all(np.isfinite(m))]
    if bad:
        raise InputError(f"{what}: expected finite matrices but found inf or nan entries in "
                         f"{', '.join(bad)}")
    return mats
