"""Recoverable tilt of the sampled loop with a computation delay, against the physical limit.

The loop on the board: every Ts the tilt is read, the discrete controller
K_d computes a new duty, and (with a delay of d samples) the H-bridge applies
it d samples later, holding it for Ts (ZOH).  The saturated nonlinear loop is
run by :func:`validate.recoverable.recoverable_tilt` (batched CasADi
simulation, the linear gate on the discrete closed loop, the exact linear
tail, the multisection on the initial tilt) -- the same success rule as
every other recoverable tilt in the project.

That function samples a continuous controller by Tustin's rule; the loop
controller z^-d K_d(z) is handed to it as its exact Tustin preimage
K_eq(s) (:func:`tustin_preimage`): Tustin(K_eq) = z^-d K_d on the whole unit
circle, so the simulated discrete controller *is* z^-d K_d (the delay states
hold the last d outputs, and saturation commutes with a pure delay,
sat(v[k - d]) = (sat v)[k - d]).  No anti-windup is modelled (the
controller state is free, as in :mod:`validate.simulator`).

The physical limit per load case is :func:`validate.recoverable.physical_limit`
(any input |U| <= U_max, no delay), so the fraction recovered is against the
best any controller could do without the delay.

References
----------
K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997,
section 8.2 (Tustin's rule as the bilinear map z = (1 + s Ts/2)/(1 - s Ts/2)).
"""

from __future__ import annotations

import control as ct
import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.params import ParameterSet, load_parameters

__all__ = ["tustin_preimage", "delayed_loop_controller", "sampled_recovery_cases", "delay_recovery_bound"]


def delay_recovery_bound(params, ts, delay):
    """f = delay_recovery_bound(vehicle, ts, delay): exp(-p delay Ts), the best fraction of the physical limit.

    From rest with the delay line empty, the first ``delay`` samples apply
    U = 0; the linearised tilt then moves freely, and its unstable-mode
    coordinate alpha + alpha_dot/p (p the real unstable pole) grows by
    exp(p delay Ts).  A tilt is recoverable only if that coordinate is, so
    no controller with this delay recovers more than exp(-p delay Ts) of the
    undelayed physical limit (to first order in the small tilt; 0.934 on the
    paper's nominal vehicle at Ts = 10 ms, one sample).
    """
    from derive.linearize import matrices
    A, _, _ = matrices(params)
    p = float(max(np.linalg.eigvals(np.asarray(A, float)).real))
    return float(np.exp(-p * delay * ts))


def delayed_loop_controller(Kd, delay):
    """L = delayed_loop_controller(Kd, d): z^-d K_d(z) as a discrete state space (d delay states)."""
    if not isinstance(Kd, ct.StateSpace) or Kd.isctime():
        raise SystemTypeError("delayed_loop_controller: expected a discrete control.StateSpace")
    if delay not in (0, 1):
        raise InputError(f"delay: expected 0 or 1 whole samples but found {delay!r}")
    if delay == 0:
        return Kd
    return ct.series(Kd, ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt=Kd.dt))


def tustin_preimage(Kd):
    """K = tustin_preimage(Kd): the continuous K(s) whose Tustin image at Kd.dt is Kd.

    Inverse of the bilinear map of :func:`control.sample_system` (``method='tustin'``,
    no prewarp): :func:`derive.lti.bilinear_to_continuous` (z = (1 + sigma)/(1 - sigma))
    with sigma = s Ts/2.  Needs no pole of K_d at z = -1.  Checked against
    ``control.sample_system`` in the tests.
    """
    if not isinstance(Kd, ct.StateSpace) or Kd.isctime():
        raise SystemTypeError("tustin_preimage: expected a discrete control.StateSpace")
    from derive.lti import bilinear_to_continuous
    ts = float(Kd.dt)
    Ad, Bd, Cd, Dd = (np.asarray(m, float) for m in (Kd.A, Kd.B, Kd.C, Kd.D))
    n = Ad.shape[0]
    if n == 0:
        return ct.ss([], [], [], Dd)
    if np.linalg.cond(Ad + np.eye(n)) > 1e12:
        raise InputError("tustin_preimage: the discrete controller has a pole at z = -1 (no Tustin preimage)")
    # G_c(sigma) = K_d((1 + sigma)/(1 - sigma)); Tustin's z = (1 + s Ts/2)/(1 - s Ts/2): sigma = s Ts/2
    A, B, C, D = bilinear_to_continuous(Ad, Bd, Cd, Dd)
    return ct.ss((2.0 / ts) * A, (2.0 / ts) * B, C, D)


def sampled_recovery_cases(Kd, delay=0, params=None, t_sim=30.0, horizon=3.0, intervals=60, progress=None):
    """cases = sampled_recovery_cases(Kd, delay=1): recoverable tilt of the sampled, delayed loop.

    Parameters
    ----------
    Kd : control.StateSpace (discrete, dt = Ts)
        The controller as it runs on the board.
    delay : int, 0 or 1
        Computation delay in samples.
    params : ParameterSet, optional

    Returns
    -------
    tuple of :class:`validate.recoverable.RecoveryCase`
        ``fraction`` = recovered tilt / physical limit on each load case.
    """
    from validate.recoverable import RecoveryCase, _cached_limit, recoverable_tilt
    from validate.simulator import ClosedLoopSimulator

    if params is None:
        params = load_parameters()
    if not isinstance(params, ParameterSet):
        raise SystemTypeError(f"params: expected a ParameterSet but found {type(params).__name__}")
    L = delayed_loop_controller(Kd, delay)
    K_eq = tustin_preimage(L)
    sim = ClosedLoopSimulator(K_eq, sampled=True, Ts=float(Kd.dt))
    out = []
    for c in params.cases:
        if progress:
            progress(f"recoverable tilt of the sampled loop ({delay} sample delay): {c.name}")
        rec = recoverable_tilt(K_eq, c.parameters, sampled=True, Ts=float(Kd.dt), t_sim=t_sim, simulator=sim)
        lim = _cached_limit(c.parameters, float(horizon), int(intervals))
        out.append(RecoveryCase(c.name, rec, lim))
    return tuple(out)
