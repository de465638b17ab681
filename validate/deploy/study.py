"""The sampled-data study: the exported controller on the nonlinear vehicle, beside the continuous one.

:func:`simulate_sampled` and :func:`simulate_continuous` close the loop around the nonlinear
CasADi model (fixed-step RK4), with sensor noise and quantisation for the sampled loop;
:func:`upright_table` and :func:`anti_windup_comparison` put the results side by side and
:func:`deployment_study` gathers everything the report shows about one controller on the
10 ms Arduino loop.

Measured with the paper's 2nd-order controllers (Table 4) and parameter file
(tests/test_export*.py pin these): ``ncfmr2`` stabilises every load case in
continuous time, but sampled at 10 ms with plain Tustin the loop is unstable
on case3 (|z| = 1.0434); Tustin prewarped at 150 rad/s, or Ts = 5 ms, is
stable on every case.  ``zhou2`` is a stable controller and cannot stabilise
the plant (parity interlacing): closed-loop pole +0.0098 1/s (nominal) to
+0.0180 1/s (case4); it looks upright for 10 s and falls within 300 s on
case4 as the flywheel runs to its back-EMF speed.  On the nonlinear vehicle
with 15 V, 10 ms, 0.05 deg noise and quantisation, ncfmr2 (prewarped) stays
upright on every load case with the ``conditioning`` anti-windup and falls
on every case without it.

References
----------
D. T. Vu and T. H. Nguyen, "Design Low-Order Robust Controller for
Self-Balancing Two-Wheel Vehicle", Math. Probl. Eng. 2021, 6693807,
section 4.2 (2 deg initial tilt), section 4.3 (10 ms on an Arduino Uno), Table 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from derive.errors import InputError, SystemTypeError
from derive.params import VehicleParameters, load_parameters

from validate.deploy.discretise import DEFAULT_TS, SampledLoopCheck, as_controller, discretize, sampled_closed_loop
from validate.deploy.float32 import Float32Check, Float32Step, check_float32
from validate.deploy.sections import ANTI_WINDUP, SOSRealization, sos_realization
from validate.simulator import BOARD_SENSOR, RECOVERED_ON_BOARD, ClosedLoopSimulator

__all__ = ["ALPHA0_DEG", "ALPHA0", "FINAL_WINDOW", "CONTINUOUS_STEP", "SAMPLED_SUBSTEPS", "LoopRun",
           "simulate_sampled", "simulate_continuous", "upright_table",
           "anti_windup_comparison", "format_upright_table", "format_anti_windup_table", "DeploymentStudy",
           "deployment_study"]


#: Initial tilt of the deployment runs: the paper's off-angle, section 4.2 (deg, and in rad).
ALPHA0_DEG = 2.0
ALPHA0 = math.radians(ALPHA0_DEG)
#: ``final_abs_alpha`` is the mean |alpha| over this last stretch of a run (s).
FINAL_WINDOW = 1.0
#: RK4 step of the continuous runs (s) and RK4 substeps per sample of the sampled runs (1 ms at 10 ms).
CONTINUOUS_STEP = 1e-3
SAMPLED_SUBSTEPS = 10


@dataclass(frozen=True)
class LoopRun:
    """One closed-loop run with the nonlinear plant.

    ``upright``: the run recovered by the success rule of the deployment,
    :data:`validate.simulator.RECOVERED_ON_BOARD` (continuous and sampled runs alike).
    ``final_abs_alpha`` is the mean |alpha| over the last :data:`FINAL_WINDOW` s; a run that
    falls over (|alpha| > pi) is frozen there.
    """

    kind: str  # "sampled" or "continuous"
    case: str
    t: np.ndarray
    alpha: np.ndarray
    delta_dot: np.ndarray
    u: np.ndarray
    upright: bool
    max_abs_alpha: float
    final_abs_alpha: float
    saturated_fraction: float
    max_abs_delta_dot: float


def _make_runs(kind, cases, res, rule):
    """One :class:`LoopRun` per trajectory of a :class:`validate.simulator.SimulationResult`."""
    res = res.frozen_after_fall()
    ok = rule.holds(res)
    dt = float(res.time[1] - res.time[0])
    tail = max(1, int(round(FINAL_WINDOW / dt)))
    runs = []
    for b, case in enumerate(cases):
        alpha, dd, U = res.alpha[b], res.delta_dot[b], res.U[b]
        finite = not res.diverged[b]
        max_a = float(np.max(np.abs(alpha))) if finite else math.inf
        final_a = float(np.mean(np.abs(alpha[-tail:]))) if finite else math.inf
        runs.append(LoopRun(kind, case, res.time, alpha, dd, U, bool(ok[b]), max_a, final_a,
                            float(res.saturated_fraction[b]), float(np.max(np.abs(dd))) if finite else math.inf))
    return runs


def simulate_sampled(real, params, alpha0=ALPHA0, t_final=30.0, sensor=BOARD_SENSOR,
                     substeps=SAMPLED_SUBSTEPS, case="plant", compute_delay=0.0):
    """``run = simulate_sampled(real, params)``: the exported controller on the nonlinear vehicle.

    :class:`validate.simulator.ClosedLoopSimulator` with the generated C as its controller
    step (:class:`validate.deploy.float32.Float32Step`): every Ts measure alpha (noise,
    quantisation), run one sample of the C's arithmetic (with its saturation and anti-windup),
    quantise U to the PWM resolution and hold it for Ts while the CasADi model is integrated
    (``substeps`` RK4 steps).  With ``compute_delay`` = tau > 0 (sensor read + computation,
    0 <= tau < Ts) the previous U stays on for tau after each sample instant.

    Parameters
    ----------
    real : SOSRealization
    params : VehicleParameters
    alpha0 : float, initial tilt (rad), default 2 deg (the paper's off-angle, section 4.2)
    t_final : float (s)
    sensor : validate.simulator.SensorModel, default the board's
    substeps : int, RK4 steps per sample
    compute_delay : float (s)

    Returns
    -------
    LoopRun
    """
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"expected VehicleParameters but found {type(params).__name__}")
    sim = ClosedLoopSimulator(Float32Step(real), step=real.ts / int(substeps), compute_delay=compute_delay)
    res = sim.simulate([alpha0, 0.0, 0.0], t_final, params=params, sensor=sensor, U_max=real.u_max)
    return _make_runs("sampled", [case], res, RECOVERED_ON_BOARD)[0]


def _continuous_runs(controller, params_list, cases, u_max, alpha0, t_final, dt):
    _, K = as_controller(controller)
    sim = ClosedLoopSimulator(K, sampled=False, Ts=dt, step=dt)
    res = sim.simulate(np.tile([alpha0, 0.0, 0.0], (len(cases), 1)), t_final, params=list(params_list),
                       U_max=u_max)
    return _make_runs("continuous", cases, res, RECOVERED_ON_BOARD)


def simulate_continuous(controller, params, u_max=15.0, alpha0=ALPHA0, t_final=30.0,
                        dt=CONTINUOUS_STEP, case="plant"):
    """``run = simulate_continuous(K, params)``: the continuous controller on the nonlinear vehicle.

    :class:`validate.simulator.ClosedLoopSimulator` in continuous mode: plant and controller
    states integrated together by fixed-step RK4 (step ``dt``), U = sat(K (0 - alpha)) at
    +-u_max, no sensor errors and no anti-windup (the continuous design as the paper
    simulates it, but with the 15 V motor limit).  Returns a :class:`LoopRun` sampled every
    ``dt``.
    """
    if not isinstance(params, VehicleParameters):
        raise SystemTypeError(f"expected VehicleParameters but found {type(params).__name__}")
    return _continuous_runs(controller, [params], [case], u_max, alpha0, t_final, dt)[0]


def upright_table(real, params=None, t_final=30.0, sensor=BOARD_SENSOR, alpha0=ALPHA0,
                  compute_delay=0.0):
    """``rows = upright_table(real)``: continuous and sampled runs of every load case, side by side.

    Returns a tuple of ``(case, continuous LoopRun, sampled LoopRun)``.
    """
    params = params if params is not None else load_parameters()
    names = [case.name for case in params.cases]
    continuous = _continuous_runs(real.continuous, [case.parameters for case in params.cases], names,
                                  real.u_max, alpha0, t_final, CONTINUOUS_STEP)
    rows = []
    for case, c in zip(params.cases, continuous):
        s = simulate_sampled(real, case.parameters, alpha0=alpha0, t_final=t_final, sensor=sensor,
                             case=case.name, compute_delay=compute_delay)
        rows.append((case.name, c, s))
    return tuple(rows)


def anti_windup_comparison(dc, params=None, schemes=ANTI_WINDUP, t_final=30.0, sensor=BOARD_SENSOR,
                           alpha0=ALPHA0, u_max=None):
    """``rows = anti_windup_comparison(Kd)``: the sampled loop with each anti-windup scheme.

    Returns a tuple of ``(scheme, case, LoopRun)``; a scheme that does not
    apply to the controller (e.g. conditioning with zeros outside the unit
    circle) is reported as ``(scheme, case, reason)`` with the reason a str.
    """
    params = params if params is not None else load_parameters()
    u_max = params.nominal.U_max if u_max is None else u_max
    rows = []
    for scheme in schemes:
        try:
            real = sos_realization(dc, u_max=u_max, anti_windup=scheme)
        except InputError as exc:
            rows.extend((scheme, c.name, str(exc)) for c in params.cases)
            continue
        for case in params.cases:
            rows.append((scheme, case.name, simulate_sampled(real, case.parameters, alpha0=alpha0,
                                                             t_final=t_final, sensor=sensor,
                                                             case=case.name)))
    return tuple(rows)


def _deg(x):
    return "inf" if not math.isfinite(x) else f"{math.degrees(x):.3f}"


def format_upright_table(rows):
    """``text = format_upright_table(upright_table(real))``: continuous and sampled runs side by side."""
    head = (f"{'case':<9}| {'continuous: upright':>19} {'max|a| deg':>10} {'final deg':>9} {'sat %':>6} "
            f"| {'sampled: upright':>16} {'max|a| deg':>10} {'final deg':>9} {'sat %':>6} {'max|dd| rad/s':>13}")
    out = [head, "-" * len(head)]
    for name, c, s in rows:
        out.append(f"{name:<9}| {('yes' if c.upright else 'NO'):>19} {_deg(c.max_abs_alpha):>10} "
                   f"{_deg(c.final_abs_alpha):>9} {100 * c.saturated_fraction:>6.1f} "
                   f"| {('yes' if s.upright else 'NO'):>16} {_deg(s.max_abs_alpha):>10} "
                   f"{_deg(s.final_abs_alpha):>9} {100 * s.saturated_fraction:>6.1f} {s.max_abs_delta_dot:>13.1f}")
    return "\n".join(out)


def format_anti_windup_table(rows):
    """``text = format_anti_windup_table(anti_windup_comparison(Kd))``: one line per scheme and case."""
    out = [f"{'scheme':<13}{'case':<9}{'upright':>8}{'max|a| deg':>11}{'final deg':>10}{'sat %':>7}"]
    for scheme, case, run in rows:
        if isinstance(run, str):
            out.append(f"{scheme:<13}{case:<9}  not applicable: {run}")
            continue
        out.append(f"{scheme:<13}{case:<9}{('yes' if run.upright else 'NO'):>8}{_deg(run.max_abs_alpha):>11}"
                   f"{_deg(run.final_abs_alpha):>10}{100 * run.saturated_fraction:>7.1f}")
    return "\n".join(out)


@dataclass(frozen=True)
class DeploymentStudy:
    """Everything the report needs about one controller on the 10 ms Arduino loop."""

    controller: str
    sampling: SampledLoopCheck
    realization: SOSRealization
    float32: Float32Check
    upright: tuple
    anti_windup: tuple

    def text(self):
        """Human-readable summary: sampled poles, float32 check, side-by-side runs, anti-windup."""
        s = self.sampling
        lines = [f"Controller {self.controller}: Ts = {s.ts:g} s, {s.method}"
                 + ("" if s.prewarp is None else f" prewarped at {s.prewarp:g} rad/s")
                 + f", |U| <= {self.realization.u_max:g} V, anti-windup {self.realization.anti_windup}",
                 f"{'case':<9}{'cont. max Re':>14}{'disc. |z|max':>14}{'stable':>8}{'1/|S| cont':>12}"
                 f"{'1/|S| disc':>12}"]
        for c in s.cases:
            lines.append(f"{c.name:<9}{c.continuous_max_real:>+14.5g}{c.spectral_radius:>14.7g}"
                         f"{('yes' if c.discrete_stable else 'NO'):>8}{c.continuous_stability_margin:>12.3g}"
                         f"{c.discrete_stability_margin:>12.3g}")
        lines += [f"  {e}" for e in s.errors + s.warnings]
        f = self.float32
        lines.append(f"float32: largest relative pole shift {f.max_relative_shift:.3g}, cascade error "
                     f"{f.realization_error:.3g}, problems: {list(f.problems) or 'none'}")
        lines.append("Nonlinear vehicle, 2 deg initial tilt (continuous: no noise, no anti-windup):")
        lines.append(format_upright_table(self.upright))
        lines.append("Anti-windup schemes, sampled loop:")
        lines.append(format_anti_windup_table(self.anti_windup))
        return "\n".join(lines)


def deployment_study(controller="paper:ncfmr2", ts=DEFAULT_TS, method="tustin", prewarp=150.0,
                     anti_windup="conditioning", params=None, t_final=30.0, sensor=BOARD_SENSOR):
    """``study = deployment_study("paper:ncfmr2", prewarp=150.0)``: the whole sampled-data check.

    Discretises, checks the sampled loop on every load case and the float32
    rounding (without raising: the problems are in the record), runs the
    continuous and sampled nonlinear loops side by side and compares the
    anti-windup schemes.  About 1 s of CPU per 30 s of simulated time and
    load case.

    Returns
    -------
    DeploymentStudy
    """
    params = params if params is not None else load_parameters()
    dc = discretize(controller, ts, method, prewarp=prewarp)
    check = sampled_closed_loop(dc, params)
    real = sos_realization(dc, u_max=params.nominal.U_max, anti_windup=anti_windup)
    f32 = check_float32(real, params, raise_on_error=False)
    upright = upright_table(real, params, t_final=t_final, sensor=sensor)
    aw = anti_windup_comparison(dc, params, t_final=t_final, sensor=sensor)
    return DeploymentStudy(dc.name, check, real, f32, upright, aw)
