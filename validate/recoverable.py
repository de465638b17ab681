"""Recoverable tilt of a controller and the physical limit of the vehicle.

Recoverable tilt
----------------
The largest initial tilt alpha_0 from rest (alpha_dot = delta_dot = 0,
controller state 0) from which the saturated nonlinear closed loop
(:mod:`validate.simulator`, continuous controller by default) returns to
|alpha| < 0.1 deg and stays there with the flywheel speed bounded.

A closed-loop pole at +0.01 1/s looks stable for 30 s, so a finite simulation
alone cannot decide "stays there".  The rule used here combines linear
stability of the interconnection with the simulation and an exact linear
tail:

1. Linear gate: every pole of the full interconnection A_cl
   (:func:`validate.closed_loop.analyze_closed_loop`) must be in the open
   left half-plane, or on the imaginary axis and semisimple (``marginal``,
   modes bounded, e.g. the printed R15's hidden pole at s = 0).  Otherwise
   the recoverable tilt is 0: the upright equilibrium is not stable and
   every tilt, however small, eventually leaves (or, for a pole exactly at
   0 with a Jordan block, drifts).
2. Nonlinear simulation over ``t_sim`` (30 s by default): no state may
   become non-finite, and |alpha| < 0.1 deg over the last ``settle_window``
   (5 s).  A trajectory that has fallen (|alpha| beyond
   :data:`validate.simulator.FALL_ANGLE`, the body on the ground) is held
   there and not integrated further (``stop_fallen``): it fails this rule,
   where the model, which has no ground, might have swung it round.
3. Linear tail from the final state z(t_sim): with |alpha| < 0.1 deg
   (sin alpha = alpha to 5e-7) and the voltage unsaturated, the nonlinear
   loop *is* the linear interconnection, so z(t_sim + t) = exp(A_cl t)
   z(t_sim) exactly.  It is evaluated on a grid up to 10 time constants of
   the slowest decaying pole (t_tail = 10/|max Re lambda| over the poles off
   the axis), and must keep |alpha| < 0.1 deg, |U| < U_max (so the
   linearity assumption holds all along) and |delta_dot| <= U_max/T_e (the
   speed the motor can hold, "bounded flywheel speed").  Modes on the axis
   (marginal case) stay at their value, and are included.

The search: the recovered set is assumed to be an interval [0, a); a is
bracketed by multisection: each round splits the current bracket by 16
tilts, keeps the last recovered tilt below the first failure, and stops when
the bracket is below 0.01 deg.  The first round simulates all 16 tilts of
[0, 20 deg] (one batched simulator call: the assumption is tested at 16
tilts); the later rounds find the same first failure among their 16 tilts by
bisection over them (5 simulations instead of 16; the same bracket whenever
the recovered set is an interval).  Reported is the lower (recovered) end, a
lower bound within 0.01 deg.

Physical limit
--------------
The largest initial tilt from rest that *any* input with |U| <= U_max can
bring back upright: an optimal-control problem by direct multiple shooting
(CasADi, RK4 on derive's nonlinear dynamics, piecewise-constant U on N
intervals over a horizon T, solved by IPOPT): minimise alpha(T)^2 +
alpha_dot(T)^2 subject to the dynamics, |U| <= U_max and |T_e delta_dot(T)|
<= U_max (an upright equilibrium that the motor can hold: at alpha = 0 it
needs U = T_e delta_dot), with |alpha| <= 60 deg along the way (the model has
no ground; the guess is a saturated LQR simulated on the nonlinear model).  A tilt is recoverable if the minimum is below
(1e-4 deg)^2; bisection on alpha_0 to 0.01 deg.

With a computation delay of d samples (:func:`delayed_physical_limit`) the
same problem starts with U = 0 over d Ts (a controller starting from rest
has nothing to apply before its first result; the free motion is RK4 on the
same model), and after it the input is as free as in the undelayed problem
(piecewise constant on the shooting intervals, not held for whole samples):
the least restrictive admissible input after the delay, so the limit bounds
what any controller with that delay recovers.  With 60 or 150 intervals over
3 s the limits agree to 1e-4 deg (measured on the paper's nominal vehicle and
its Case 3), so the interval length does not restrict the input.

References
----------
M. Diehl et al., "Fast direct multiple shooting algorithms for optimal
robot control", Fast Motions in Biomechanics and Robotics, 2006.
A. Waechter, L. T. Biegler, "On the implementation of an interior-point
filter line-search algorithm for large-scale nonlinear programming", Math.
Prog. 106, 2006 (IPOPT).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from derive.casadi_model import dynamics_function, rk4_hold_function
from derive.errors import InputError, SystemTypeError
from derive.linearize import linear_plant, matrices
from derive.lti import as_siso, classify_poles, closed_loop_matrix
from derive.params import ParameterSet, VehicleParameters, load_parameters

from .simulator import ALPHA_BAND_DEG, ClosedLoopSimulator, SuccessRule, residualise_fast_modes

__all__ = ["RecoverableTilt", "PhysicalLimit", "recoverable_tilt", "physical_limit", "delayed_physical_limit",
           "RecoveryCase",
           "recovery_cases", "ALPHA_BAND_DEG", "TILT_TOLERANCE_DEG", "LinearGate", "linear_gate", "recovered",
           "tail_steps", "tail_rows"]

#: The OCP keeps |alpha| <= 60 deg (a trajectory beyond that has fallen).
ALPHA_BOUND = math.pi / 3
TILT_TOLERANCE_DEG = 0.01
DEG = math.pi / 180


@dataclass(frozen=True)
class RecoverableTilt:
    """Result of :func:`recoverable_tilt`.

    Attributes
    ----------
    tilt_deg : float
        Largest recovered initial tilt found (deg), 0 if the linear gate fails.
    first_failure_deg : float
        Smallest tilt above it that was not recovered (deg); the true limit
        lies in [tilt_deg, first_failure_deg).
    linear_gate : str
        "stable", "marginal" or "unstable" (then tilt_deg = 0).
    t_sim, t_tail : float
        Nonlinear simulation horizon and linear tail length (s).
    simulations : int
        Number of closed-loop trajectories run.
    sampled : bool
    """

    tilt_deg: float
    first_failure_deg: float
    linear_gate: str
    t_sim: float
    t_tail: float
    simulations: int
    sampled: bool


@dataclass(frozen=True)
class PhysicalLimit:
    """Result of :func:`physical_limit`.

    Attributes
    ----------
    limit_deg : float
        Largest recoverable tilt found (deg) (lower end of the final bracket).
    infeasible_deg : float
        Smallest tilt found not recoverable (deg).
    horizon, intervals : float, int
        OCP horizon T (s) and number of shooting intervals N.
    U : tuple of float
        Optimal input sequence (V) at ``limit_deg``.
    terminal_error : float
        sqrt(alpha(T)^2 + alpha_dot(T)^2) at ``limit_deg``.
    solves : int
    lead : float
        U = 0 over the first ``lead`` s (the computation delay), then the
        N intervals over ``horizon``; 0 for the undelayed limit.
    """

    limit_deg: float
    infeasible_deg: float
    horizon: float
    intervals: int
    U: tuple
    terminal_error: float
    solves: int
    lead: float = 0.0


def _check_params(params):
    if params is None:
        return load_parameters().nominal
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"params: expected VehicleParameters but found {type(params).__name__}")
    return params


def _sampled_gate(plant, controller, Ts, compute_delay=0.0, discrete_controller=None):
    """Linear gate of the sampled loop: ZOH plant + Tustin controller, spectral radius < 1.

    Returns (gate, t_tail, ("discrete", Phi), C_d, D_d), Phi the discrete
    closed loop; t_tail is 10 time constants of its slowest decaying mode.  With a compute delay the plant is
    :func:`validate.deploy.sampled_plant`'s (the held U is a state after the
    plant's three).  ``discrete_controller``: the Tustin controller, if
    already computed.
    """
    import control as ct
    from validate.deploy.discretise import sampled_plant
    pd = sampled_plant(plant, Ts, compute_delay)
    kd = ct.sample_system(controller, Ts, method="tustin") if discrete_controller is None else discrete_controller
    A, B, C = (np.asarray(m, float) for m in (pd.A, pd.B, pd.C))
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (kd.A, kd.B, kd.C, kd.D))
    phi = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]]) if Ak.size else A - B @ Dk @ C
    mu = np.abs(np.linalg.eigvals(phi))
    r = float(np.max(mu))
    on = np.abs(mu - 1) <= 1e-9
    if r < 1 - 1e-9:
        gate = "stable"
    elif np.all(mu[~on] < 1) and on.any():
        gate = "marginal"
    else:
        gate = "unstable"
    inner = mu[~on]
    slow = -math.log(float(np.max(inner))) / Ts if inner.size and np.max(inner) > 0 else 1.0
    return gate, 10.0 / slow, ("discrete", phi), Ck, Dk


N_TAIL = 2000


def _tail_step(acl, t_tail, Ts):
    """Transition matrix of one tail grid step (t_tail / N_TAIL, or a whole number of samples).

    A continuous ``acl`` may be a stack (n, nz, nz) with ``t_tail`` (n,): one
    batched matrix exponential.
    """
    if isinstance(acl, tuple):  # sampled loop: powers of the discrete closed loop
        stride = max(1, int(math.ceil(t_tail / Ts / N_TAIL)))
        return np.linalg.matrix_power(acl[1], stride)
    return sla.expm(np.asarray(acl) * (np.asarray(t_tail, float)[..., None, None] / N_TAIL))


def tail_rows(phi, cu, du, nk, n_tail=N_TAIL):
    """(n_tail + 1, 3, nz): the rows giving alpha, U and delta_dot after k tail steps ``phi`` of one loop.

    Row k is R phi^k with R = [e_alpha; U's output map; e_delta_dot]: the tail of rule 3 for any
    number of final states is then one product (:func:`_recovered` with ``rows``).
    """
    nz = phi.shape[-1]
    nd = nz - 3 - nk
    R = np.zeros((3, nz))
    R[0, 0], R[2, 2] = 1.0, 1.0
    R[1, 0] = -float(du)
    if nk:
        R[1, 3 + nd:] = np.ravel(cu)
    out = np.empty((n_tail + 1, 3, nz))
    out[0] = R
    for k in range(n_tail):
        out[k + 1] = out[k] @ phi
    return out


def _recovered(res, phi, cu, du, umax, t_e, nk, settle_window, n_tail=N_TAIL, rows=None):
    """Apply rules 2-3 of the module docstring to a batch SimulationResult; bool array.

    ``phi`` is one tail step for the whole batch, or one per trajectory
    (n_batch, nz, nz); ``umax`` and ``t_e`` scalars or per trajectory.  ``rows``
    (:func:`tail_rows` of the one ``phi``) evaluates the whole tail in one product.

    Rule 2 is the success rule :class:`validate.simulator.SuccessRule` (:data:`RECOVERED`
    with this ``settle_window``); rule 3 the linear tail.
    """
    band = ALPHA_BAND_DEG * DEG
    nb = res.n_batch
    nd = phi.shape[-1] - 3 - nk  # 1 with a compute delay: the held U
    per_trajectory = np.ndim(phi) == 3
    ok = SuccessRule(ALPHA_BAND_DEG, settle_window).holds(res)
    z = np.vstack([res.alpha[:, -1], res.alpha_dot[:, -1], res.delta_dot[:, -1],
                   *([res.held_voltage] if nd else []),
                   res.controller_state.T if nk else np.zeros((0, nb))])
    z = np.where(np.isfinite(z), z, 0.0)
    w_max = umax / t_e
    if rows is not None and not per_trajectory:
        y = rows @ z                                    # (n_tail + 1, 3, n_batch)
        return ok & np.all((np.abs(y[:, 0]) < band) & (np.abs(y[:, 1]) < umax) & (np.abs(y[:, 2]) <= w_max),
                           axis=0)
    for _ in range(n_tail + 1):
        u = np.ravel((cu @ z[3 + nd:] if nk else 0.0) - du * z[0])
        ok &= (np.abs(z[0]) < band) & (np.abs(u) < umax) & (np.abs(z[2]) <= w_max)
        z = np.einsum("bij,jb->ib", phi, z) if per_trajectory else phi @ z
    return ok


#: The rule of :func:`recoverable_tilt` (rules 2-3) for a batch of given trajectories.
recovered = _recovered


@dataclass(frozen=True)
class LinearGate:
    """Rule 1 of the module docstring and what the linear tail of rule 3 needs.

    ``gate`` is "stable", "marginal" or "unstable"; ``measure`` the largest
    real part of the interconnection's poles (continuous) or its spectral
    radius (sampled); ``loop`` the interconnection the tail follows (A_cl
    of the integrated controller, or ``("discrete", Phi)``), over ``t_tail``;
    ``C``, ``D`` the output map of the integrated controller.
    """

    gate: str
    measure: float
    t_tail: float
    loop: object
    C: np.ndarray
    D: float
    nk: int

    def tail_step(self, Ts):
        """One step of the tail grid (rule 3)."""
        return _tail_step(self.loop, self.t_tail, Ts)


def tail_steps(gates, Ts):
    """``phi = tail_steps(gates, Ts)``: (n, nz, nz) tail steps of many gates (identity where unstable).

    Continuous loops in one batched matrix exponential.
    """
    nz = next((g.loop.shape[0] if not isinstance(g.loop, tuple) else g.loop[1].shape[0]
               for g in gates if g.gate != "unstable"), 0)
    out = np.tile(np.eye(nz), (len(gates), 1, 1))
    live = [i for i, g in enumerate(gates) if g.gate != "unstable"]
    cont = [i for i in live if not isinstance(gates[i].loop, tuple)]
    if cont:
        out[cont] = _tail_step(np.stack([gates[i].loop for i in cont]), np.array([gates[i].t_tail for i in cont]), Ts)
    for i in live:
        if isinstance(gates[i].loop, tuple):
            out[i] = gates[i].tail_step(Ts)
    return out


def linear_gate(controller, params, sampled=False, Ts=0.01, compute_delay=0.0, effective_controller=None,
                discrete_controller=None):
    """``g = linear_gate(K, params, sampled=False)``: the linear gate of :func:`recoverable_tilt` alone.

    Parameters
    ----------
    controller : control.StateSpace
    params : VehicleParameters
    sampled, Ts, compute_delay : bool, float, float
        The continuous interconnection, or the sampled one (ZOH plant with
        the computation delay, Tustin controller).
    effective_controller : control.StateSpace, optional
        Continuous mode: the controller the simulator integrates
        (``ClosedLoopSimulator.effective_controller``), which the tail
        continues; :func:`validate.simulator.residualise_fast_modes` of
        ``controller`` by default.
    discrete_controller : control.StateSpace, optional
        The Tustin controller at Ts, if already computed (sampled mode).

    Returns
    -------
    LinearGate
    """
    import control as ct
    A, B, _ = matrices(params)   # derive's linear model without building a named StateSpace
    C = np.array([[1.0, 0.0, 0.0]])
    Ak, Bk, Ck, Dk = as_siso(controller, "controller")
    nk = Ak.shape[0]
    if sampled:
        gate, t_tail, acl, Ck, Dk = _sampled_gate(ct.ss(A, B, C, 0.0), controller, Ts, compute_delay,
                                                  discrete_controller)
        measure = float(np.max(np.abs(np.linalg.eigvals(acl[1]))))
    else:
        sc = classify_poles(closed_loop_matrix(A, B, C, np.zeros((1, 1)), Ak, Bk, Ck, Dk))
        gate = "stable" if sc.stable else ("marginal" if sc.marginal else "unstable")
        slow = -sc.abscissa_off_boundary if math.isfinite(sc.abscissa_off_boundary) else 1.0
        t_tail, measure = 10.0 / slow, sc.abscissa
        if gate != "unstable":
            # The tail continues the simulated state, so it uses the integrated controller
            # (identical to ``controller`` unless fast stable modes were residualised).
            eff = residualise_fast_modes(controller)[0] if effective_controller is None else effective_controller
            Ak, Bk, Ck, Dk = as_siso(eff, "controller")
            nk = Ak.shape[0]
            acl = closed_loop_matrix(A, B, C, np.zeros((1, 1)), Ak, Bk, Ck, Dk)
    if gate == "unstable":
        return LinearGate(gate, float(measure), 0.0, None, np.asarray(Ck), float(Dk[0, 0]), nk)
    return LinearGate(gate, float(measure), float(t_tail), acl, np.asarray(Ck, float), float(Dk[0, 0]), nk)


def recoverable_tilt(controller, params=None, sampled=False, Ts=0.01, t_sim=30.0, settle_window=5.0,
                     upper_deg=20.0, batch=16, tol_deg=TILT_TOLERANCE_DEG, simulator=None, compute_delay=0.0):
    """``r = recoverable_tilt(controller, params=None, sampled=False, t_sim=30.0)``.

    Parameters
    ----------
    controller : control.StateSpace
        e (rad) -> U (V).
    params : VehicleParameters, optional
        The vehicle (nominal by default); U_max is taken from it.
    sampled, Ts : bool, float
        Controller implementation (see :class:`validate.simulator.ClosedLoopSimulator`).
    t_sim : float
        Nonlinear simulation horizon (s), >= 2 * settle_window.
    settle_window : float
        |alpha| < 0.1 deg must hold over the last ``settle_window`` s of it.
    upper_deg : float
        Upper end of the initial search bracket (deg); if even this tilt is
        recovered, ``tilt_deg = upper_deg`` is only a lower bound.
    batch : int
        Tilts per multisection round (one batched simulation).
    tol_deg : float
        Final bracket width (deg).
    simulator : ClosedLoopSimulator, optional
        Reuse a built simulator (its controller must be ``controller``).
    compute_delay : float
        Sampled only: sample instant to new U (s), see :class:`ClosedLoopSimulator`.

    Returns
    -------
    RecoverableTilt
    """
    as_siso(controller, "controller")
    params = _check_params(params)
    for name, v in (("t_sim", t_sim), ("settle_window", settle_window), ("upper_deg", upper_deg),
                    ("tol_deg", tol_deg)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{name}: expected a positive number but found {v!r}")
    if t_sim < 2 * settle_window:
        raise InputError(f"t_sim: expected at least 2 * settle_window = {2 * settle_window} s but found {t_sim}")
    if not (isinstance(batch, int) and batch >= 1):
        raise InputError(f"batch: expected an integer >= 1 but found {batch!r}")
    if sampled and simulator is not None and not (simulator.sampled and math.isclose(simulator.Ts, Ts)):
        raise InputError(f"simulator: expected a ClosedLoopSimulator sampled at Ts = {Ts} s but found "
                         f"{'Ts = %g s' % simulator.Ts if simulator.sampled else 'a continuous one'}")
    if simulator is not None and simulator.controller is not controller:
        raise InputError("simulator: expected a ClosedLoopSimulator built for this controller")
    if simulator is not None and simulator.compute_delay != compute_delay:
        raise InputError(f"simulator: expected a ClosedLoopSimulator with compute delay {compute_delay} s but "
                         f"found {simulator.compute_delay} s")
    g = linear_gate(controller, params, sampled=sampled, Ts=Ts, compute_delay=compute_delay,
                    effective_controller=None if simulator is None else simulator.effective_controller)
    gate, t_tail = g.gate, g.t_tail
    if gate == "unstable":
        return RecoverableTilt(0.0, 0.0, gate, 0.0, 0.0, 0, bool(sampled))
    sim = simulator or ClosedLoopSimulator(controller, sampled=sampled, Ts=Ts, compute_delay=compute_delay)
    record_every = max(1, int(round(0.05 / sim.Ts)))
    phi = g.tail_step(sim.Ts)
    rows = tail_rows(phi, g.C, g.D, g.nk)

    def run(tilts_deg):
        x0 = np.zeros((len(tilts_deg), 3))
        x0[:, 0] = np.asarray(tilts_deg) * DEG
        res = sim.simulate(x0, t_sim, params=params, record_every=record_every, stop_fallen=True)
        return _recovered(res, phi, g.C, g.D, params.U_max, params.T_e, g.nk, settle_window, rows=rows)

    lo, hi = 0.0, float(upper_deg)
    count = 0
    if run([hi])[0]:
        return RecoverableTilt(hi, math.inf, gate, float(t_sim), t_tail, 1, bool(sampled))
    count += 1
    first = True
    while hi - lo > tol_deg:
        grid = np.linspace(lo, hi, batch + 2)[1:-1]
        if first:
            # the first round simulates every tilt of [0, upper_deg]'s grid (the interval assumption
            # is tested there); k = its first failure
            ok = run(grid)
            count += len(grid)
            fails = np.flatnonzero(~ok)
            k = int(fails[0]) if fails.size else len(grid)
            first = False
        else:
            # inside the bracket: the same first failure k, found by bisection over the grid's indices
            a, b = -1, len(grid)        # grid[a] recovered (or lo), grid[b] failed (or hi)
            while b - a > 1:
                m = (a + b) // 2
                count += 1
                if run(grid[m:m + 1])[0]:
                    a = m
                else:
                    b = m
            k = b
        if k == len(grid):
            lo = float(grid[-1])
        else:
            hi = float(grid[k])
            lo = float(grid[k - 1]) if k > 0 else lo
    return RecoverableTilt(lo, hi, gate, float(t_sim), t_tail, count, bool(sampled))


#: RK4 steps of the free drift before the shooting intervals (delay of a few samples).
LEAD_STEPS = 4


def _start(x0, pv, lead):
    """The state at the first shooting node: x0 after the free motion (U = 0) over ``lead`` s (RK4,
    :data:`LEAD_STEPS` steps; exactly x0 for lead = 0, backwards for lead < 0); ``lead`` may be symbolic."""
    return rk4_hold_function(None, LEAD_STEPS, "flywheel_bike_ocp_lead")(x0, 0.0, pv, lead)


@functools.lru_cache(maxsize=8)
def _ocp(horizon, intervals, substeps):
    """The multiple-shooting NLP (casadi nlpsol, IPOPT), parametrised by [alpha0, p, U_max, lead].

    ``lead`` > 0: U = 0 on [0, lead) (:func:`_start`), then the N intervals over ``horizon``.
    """
    f = dynamics_function()
    npar = f.size1_in(2)
    F = rk4_hold_function(horizon / intervals, substeps, "flywheel_bike_ocp_interval")
    # SX graph: slower to build (about 7 s once per process) than MX, but each IPOPT solve is
    # 4-5x faster (measured), and a bisection needs about ten
    X = ca.SX.sym("X", 3, intervals + 1)
    U = ca.SX.sym("U", intervals)
    par = ca.SX.sym("par", 1 + npar + 2)   # alpha0, p, U_max, lead
    alpha0, pv, umax, lead = par[0], par[1:1 + npar], par[1 + npar], par[2 + npar]
    g = [X[:, 0] - _start(ca.vertcat(alpha0, 0, 0), pv, lead)]
    Fm = F.map(intervals)
    g.append(ca.vec(Fm(X[:, :-1], U.T, ca.repmat(pv, 1, intervals)) - X[:, 1:]))
    te = pv[6]  # T_e, DYNAMIC_PARAMETER_NAMES order
    g.append(te * X[2, -1] / umax)          # |T_e delta_dot(T)| <= U_max, scaled
    g.append(U / umax)                       # |U| <= U_max, scaled
    scale = 1.0 / (1e-2) ** 2
    obj = scale * (X[0, -1] ** 2 + X[1, -1] ** 2)
    w = ca.vertcat(ca.vec(X), U)
    nlp = {"x": w, "p": par, "f": obj, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("flywheel_bike_physical_limit", "ipopt", nlp,
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.max_iter": 500, "ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-10})
    n_eq = 3 + 3 * intervals
    lbg = np.concatenate([np.zeros(n_eq), [-1.0], -np.ones(intervals)])
    ubg = np.concatenate([np.zeros(n_eq), [1.0], np.ones(intervals)])
    return solver, lbg, ubg, F


@functools.lru_cache(maxsize=8)
def _max_tilt_nlp(horizon, intervals, substeps):
    """NLP: maximise alpha_0 subject to dynamics, |U| <= U_max, alpha(T) = alpha_dot(T) = 0 (the estimate).

    Parameters [p, U_max, lead]; with ``lead`` > 0 the first node is the state after the free drift and
    the tilt at rest that led there its backward drift (RK4 backwards: the estimate only brackets the
    bisection).
    """
    _, _, _, F = _ocp(horizon, intervals, substeps)
    npar = F.size1_in(2)
    X = ca.SX.sym("X", 3, intervals + 1)
    U = ca.SX.sym("U", intervals)
    par = ca.SX.sym("par", npar + 2)
    pv, umax, lead = par[:npar], par[npar], par[npar + 1]
    x0 = _start(X[:, 0], pv, -lead)
    g = [x0[1:], ca.vec(F.map(intervals)(X[:, :-1], U.T, ca.repmat(pv, 1, intervals)) - X[:, 1:]),
         X[:2, -1], pv[6] * X[2, -1] / umax, U / umax]
    nlp = {"x": ca.vertcat(ca.vec(X), U), "p": par, "f": -x0[0] / DEG, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("flywheel_bike_max_tilt", "ipopt", nlp,
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 500})
    n_eq = 2 + 3 * intervals + 2
    lbg = np.concatenate([np.zeros(n_eq), [-1.0], -np.ones(intervals)])
    ubg = np.concatenate([np.zeros(n_eq), [1.0], np.ones(intervals)])
    return solver, lbg, ubg


def _estimate_limit(params, horizon, intervals, substeps, warm, lead=0.0):
    solver, lbg, ubg = _max_tilt_nlp(horizon, intervals, substeps)
    nx = 3 * (intervals + 1)
    lbx = np.full(nx + intervals, -np.inf)
    ubx = np.full(nx + intervals, np.inf)
    lbx[0:nx:3], ubx[0:nx:3] = -ALPHA_BOUND, ALPHA_BOUND
    par = np.concatenate([np.array(params.vector(), float), [params.U_max, lead]])
    sol = solver(x0=warm, p=par, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
    if not solver.stats().get("success", False):
        return None
    return -float(sol["f"])


def _solve_ocp(alpha0, params, horizon, intervals, substeps, warm=None, lead=0.0):
    solver, lbg, ubg, F = _ocp(horizon, intervals, substeps)
    pv = np.array(params.vector(), float)
    par = np.concatenate([[alpha0], pv, [params.U_max, lead]])
    if warm is None:
        # initial guess: a saturated LQR state feedback (linear plant) simulated on the intervals
        import control as ct
        plant = linear_plant(params).ss
        gain, _, _ = ct.lqr(plant.A, plant.B, np.diag([100.0, 1.0, 1e-4]), [[1e-3]])
        Ug = np.zeros(intervals)
        Xg = np.zeros((3, intervals + 1))
        Xg[:, 0] = np.asarray(_start(np.array([alpha0, 0.0, 0.0]), pv, lead)).ravel()
        for k in range(intervals):
            Ug[k] = float(np.clip(-(gain @ Xg[:, k])[0], -params.U_max, params.U_max))
            Xg[:, k + 1] = np.asarray(F(Xg[:, k], Ug[k], pv)).ravel()
        Xg[0] = np.clip(Xg[0], -ALPHA_BOUND, ALPHA_BOUND)
        Xg = np.where(np.isfinite(Xg), Xg, 0.0)
        w0 = np.concatenate([Xg.ravel(order="F"), Ug])
    else:
        w0 = warm
    nx = 3 * (intervals + 1)
    lbx = np.full(nx + intervals, -np.inf)
    ubx = np.full(nx + intervals, np.inf)
    lbx[0:nx:3], ubx[0:nx:3] = -ALPHA_BOUND, ALPHA_BOUND
    sol = solver(x0=w0, p=par, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
    w = np.asarray(sol["x"]).ravel()
    X = w[:3 * (intervals + 1)].reshape((3, intervals + 1), order="F")
    err = float(math.hypot(X[0, -1], X[1, -1]))
    return err, w, tuple(float(v) for v in w[3 * (intervals + 1):])


def _check_unrecoverable(hi_deg, params, horizon, intervals, substeps, lead, ftol):
    """InputError unless the tilt ``hi_deg`` is unrecoverable (the bisection's upper end)."""
    err_hi, _, _ = _solve_ocp(hi_deg * DEG, params, horizon, intervals, substeps, lead=lead)
    if err_hi < ftol:
        raise InputError(f"hi_deg: expected a tilt that cannot be recovered but {hi_deg} deg can; raise hi_deg")


def physical_limit(params=None, horizon=3.0, intervals=60, substeps=4, lo_deg=0.0, hi_deg=20.0,
                   tol_deg=TILT_TOLERANCE_DEG, feasibility_tol_deg=1e-4, estimate=True, lead=0.0):
    """``lim = physical_limit(params=None, horizon=3.0, intervals=60)``: largest tilt any |U| <= U_max recovers.

    Parameters
    ----------
    params : VehicleParameters, optional
        Nominal vehicle by default; U_max from it.
    horizon : float
        OCP horizon T (s).
    intervals, substeps : int
        Shooting intervals N (U piecewise constant on each) and RK4 steps per interval.
    lo_deg, hi_deg : float
        Initial bracket (lo recoverable, hi not; both are checked).
    tol_deg : float
        Bisection tolerance (deg).
    feasibility_tol_deg : float
        A tilt counts as recovered when sqrt(alpha(T)^2 + alpha_dot(T)^2)
        (rad, rad/s) is below this (converted to rad).
    estimate : bool
        First solve the direct problem "maximise alpha_0 subject to reaching
        upright" and, when feasibility solves confirm that its maximiser is
        recoverable and ``tol_deg`` more is not, take that bracket (no
        bisection, and ``hi_deg`` needs no check of its own; the verdict
        still rests on the feasibility solves alone); otherwise bisect from
        the bracket that is confirmed.  With a ``lead`` the estimate is only
        approximate (its drift runs backwards): the bracket is then
        ``2 tol_deg`` either side of it, and the bisection continues there;
        its upper end is solved for only when no tilt below it turns out
        unrecoverable (an unrecoverable tilt takes several times the solver
        iterations of a recoverable one).
    lead : float
        U = 0 over the first ``lead`` s, before the N intervals (the limit
        with a computation delay: :func:`delayed_physical_limit`).

    Returns
    -------
    PhysicalLimit
    """
    params = _check_params(params)
    if not (isinstance(intervals, int) and intervals >= 2 and isinstance(substeps, int) and substeps >= 1):
        raise InputError(f"intervals, substeps: expected integers >= 2 and >= 1 but found {intervals!r}, {substeps!r}")
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon: expected a positive time in s but found {horizon!r}")
    if not (0 <= lo_deg < hi_deg):
        raise InputError(f"lo_deg, hi_deg: expected 0 <= lo_deg < hi_deg but found {lo_deg!r}, {hi_deg!r}")
    if not (isinstance(lead, (int, float)) and math.isfinite(lead) and lead >= 0):
        raise InputError(f"lead: expected a time >= 0 in s but found {lead!r}")
    lead = float(lead)
    ftol = feasibility_tol_deg * DEG
    solves = 0
    lo, hi = float(lo_deg), float(hi_deg)
    best_U, best_err, warm = (), 0.0, None
    if lo > 0:
        err, w, Useq = _solve_ocp(lo * DEG, params, horizon, intervals, substeps, lead=lead)
        solves += 1
        if err >= ftol:
            raise InputError(f"lo_deg: expected a recoverable tilt but {lo_deg} deg is not")
        best_U, best_err, warm = Useq, err, w
    hi_checked = False
    pending = None      # an upper end the bisection may establish before it needs checking
    if estimate:
        # the bracket [est, est + tol] at the direct maximiser (lead 0), each end verified by a
        # feasibility solve: then no bisection is needed (nor the check of hi_deg, which lies above)
        _, w_lo, _ = _solve_ocp(max(lo, 0.5) * DEG, params, horizon, intervals, substeps, lead=lead)
        est = _estimate_limit(params, horizon, intervals, substeps, w_lo, lead)
        solves += 2
        if est is not None and lo + 4 * tol_deg < est < hi - 4 * tol_deg:
            a_lo, a_hi = (est, est + tol_deg) if lead == 0 else (est - 2 * tol_deg, est + 2 * tol_deg)
            err_a, w_a, U_a = _solve_ocp(a_lo * DEG, params, horizon, intervals, substeps, lead=lead)
            solves += 1
            if err_a < ftol:
                lo, best_U, best_err, warm = a_lo, U_a, err_a, w_a
                if lead == 0:
                    err_b, _, _ = _solve_ocp(a_hi * DEG, params, horizon, intervals, substeps, w_a, lead=lead)
                    solves += 1
                    if err_b >= ftol:
                        hi, hi_checked = a_hi, True
                else:
                    # the delayed estimate's bracket [est - 2 tol, est + 2 tol]: the bisection inside it
                    # meets an unrecoverable tilt below est + 2 tol (an unrecoverable tilt costs several
                    # times the solves of a recoverable one); est + 2 tol is checked only if it does not
                    hi, pending = a_hi, a_hi
    if not hi_checked and pending is None:
        _check_unrecoverable(hi_deg, params, horizon, intervals, substeps, lead, ftol)
        solves += 1
    while True:
        while hi - lo > tol_deg + 1e-12:     # (the estimate's bracket is tol_deg wide up to rounding)
            mid = 0.5 * (lo + hi)
            err, w, Useq = _solve_ocp(mid * DEG, params, horizon, intervals, substeps, warm, lead=lead)
            if err >= ftol and warm is not None:  # retry cold: a warm start may sit in a poor local minimum
                err2, w2, U2 = _solve_ocp(mid * DEG, params, horizon, intervals, substeps, lead=lead)
                solves += 1
                if err2 < err:
                    err, w, Useq = err2, w2, U2
            solves += 1
            if err < ftol:
                lo, best_U, best_err, warm = mid, Useq, err, w
            else:
                hi, pending = mid, None
        if pending is None:
            break
        # every tilt tried below est + 2 tol was recovered: that end is checked now, and where it is
        # recovered too the bisection goes on above it, up to hi_deg (checked as without an estimate)
        top, pending = pending, None
        err, w, Useq = _solve_ocp(top * DEG, params, horizon, intervals, substeps, warm, lead=lead)
        solves += 1
        if err >= ftol:
            break
        lo, best_U, best_err, warm, hi = top, Useq, err, w, float(hi_deg)
        _check_unrecoverable(hi_deg, params, horizon, intervals, substeps, lead, ftol)
        solves += 1
    return PhysicalLimit(lo, hi, float(horizon), intervals, best_U, best_err, solves, lead)


def delayed_physical_limit(params=None, ts=0.01, delay=1, **options):
    """``lim = delayed_physical_limit(params, ts=0.01, delay=1)``: the physical limit with a computation delay.

    The largest initial tilt from rest that any input recovers when the
    input is 0 for the first ``delay`` samples (a controller starting from
    rest with ``delay`` samples of computation delay has nothing to apply
    before its first result arrives) and any |U| <= U_max after it: the
    optimal-control problem of :func:`physical_limit` with ``lead = delay *
    ts``.  After the delay the input is the same free input as in the
    undelayed limit (piecewise constant on the N shooting intervals, which
    are not tied to the samples), not one held for whole samples of Ts: the
    least restrictive admissible input, so the limit bounds what any
    controller with this delay can recover, sampled at Ts or faster.

    Parameters
    ----------
    params : VehicleParameters, optional
    ts : float
        Sampling time (s).
    delay : float
        Computation delay in samples (>= 0; 0 gives :func:`physical_limit`).
    **options
        Passed to :func:`physical_limit` (``horizon``, ``intervals``, ...).

    Returns
    -------
    PhysicalLimit
        ``lead`` = delay * ts.
    """
    if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
        raise InputError(f"ts: expected a positive sampling time in s but found {ts!r}")
    if not (isinstance(delay, (int, float)) and not isinstance(delay, bool) and math.isfinite(delay) and delay >= 0):
        raise InputError(f"delay: expected a number of samples >= 0 but found {delay!r}")
    return physical_limit(params, lead=float(delay) * float(ts), **options)


def case_limits(cases, ts=0.01, delay=0):
    """``[(name, limit, delayed)] = case_limits(cases, ts, delay)``: both physical limits of each case.

    ``cases`` are ``(name, VehicleParameters)`` pairs; ``limit`` is
    :func:`physical_limit`, ``delayed`` :func:`delayed_physical_limit` with
    ``delay`` samples of ``ts`` (None for ``delay = 0``).  One job for a few
    cases: the optimal-control problems are built once per process (about
    1.8 s, more than one case's solves), and every case reuses them.
    """
    return [(name, physical_limit(p), delayed_physical_limit(p, ts, delay) if delay else None)
            for name, p in cases]


@dataclass(frozen=True)
class RecoveryCase:
    """Recoverable tilt and physical limit on one load case; ``fraction`` = tilt / limit."""

    case: str
    recoverable: RecoverableTilt
    limit: PhysicalLimit

    @property
    def fraction(self):
        return self.recoverable.tilt_deg / self.limit.limit_deg if self.limit.limit_deg > 0 else math.nan


@functools.lru_cache(maxsize=64)
def _cached_limit(params, horizon, intervals, lead=0.0):
    return physical_limit(params, horizon=horizon, intervals=intervals, lead=lead)


def recovery_cases(controller, params=None, sampled=False, t_sim=30.0, horizon=3.0, intervals=60, progress=None,
                   compute_delay=0.0, Ts=0.01, limits=None):
    """``cases = recovery_cases(controller, params=None)``: :class:`RecoveryCase` for every load case.

    ``sampled, Ts, compute_delay``: the recoverable tilt of the loop with the controller sampled
    at ``Ts`` (Tustin, ZOH; :func:`recoverable_tilt`).  The physical limit depends only on the
    vehicle and is cached per parameter set within a process; ``limits`` (case name ->
    :class:`PhysicalLimit`, computed with the same ``horizon`` and ``intervals``) supplies limits
    computed elsewhere.  ``progress`` (callable taking a str) is told about each case.
    """
    as_siso(controller, "controller")
    if params is None:
        params = load_parameters()
    if not isinstance(params, ParameterSet):
        raise SystemTypeError(f"params: expected a ParameterSet but found {type(params).__name__}")
    sim = ClosedLoopSimulator(controller, sampled=sampled, Ts=Ts, compute_delay=compute_delay)
    out = []
    for c in params.cases:
        if progress:
            progress(f"recoverable tilt and physical limit: {c.name}")
        rec = recoverable_tilt(controller, c.parameters, sampled=sampled, Ts=Ts, t_sim=t_sim, simulator=sim,
                               compute_delay=compute_delay)
        lim = (limits or {}).get(c.name) or _cached_limit(c.parameters, float(horizon), int(intervals))
        out.append(RecoveryCase(c.name, rec, lim))
    return tuple(out)
