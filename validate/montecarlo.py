"""Monte Carlo over the tolerances of the parameter file: how likely a controller keeps the vehicle up.

For every load case, ``n`` vehicles are drawn around it from the file's
``[tolerance]`` table (:mod:`derive.tolerance`: plain pseudo-random, seeded,
chunk ``c`` of case ``i`` from the generator seeded with ``(seed, i, c)``).
Each vehicle is checked twice, with the project's existing rules:

* **stable**: rule 1 of :mod:`validate.recoverable`
  (:func:`validate.recoverable.linear_gate`): every pole of the linearised
  interconnection strictly in the open left half-plane (continuous
  controller), or strictly inside the unit circle (controller sampled at Ts
  by Tustin's rule, ZOH plant with the sample's computation delay,
  :func:`validate.deploy.sampled_plant`);
* **upright**: the success rule of :func:`validate.recoverable.recoverable_tilt`
  at the given initial tilt (default 2 deg): the saturated nonlinear loop
  (:class:`validate.simulator.ClosedLoopSimulator`, continuous or sampled,
  with the sample's sensor noise, bias and delay) is back below 0.1 deg
  over the last 5 s of 30 s and the exact linear tail keeps it there.  A
  linearly unstable loop is not upright; a *marginal* one (semisimple axis
  poles, e.g. the printed R15) can be.

With every tolerance zero, each sample is the deterministic ``validate``
check of the load case, so the verdicts are those of ``validate`` (tested).

Reported per load case: both fractions with 95 % Wilson score intervals
(the samples are independent, so the binomial interval applies), the
sensitivity of failure to each varying quantity (Spearman's rank
correlation between the quantity and the failure indicator; positive means
larger values fail more often), and the failing samples closest to the
nominal vehicle (Euclidean distance of the offsets in units of their
tolerance: half-widths for uniform, standard deviations for normal).

Chunks of :data:`CHUNK` samples go to an executor (:mod:`validate.engine`:
local worker processes or a Dask cluster); each chunk is a pure function of
its index, so the result is identical whatever the engine and the number of
workers.

References
----------
E. B. Wilson, "Probable inference, the law of succession, and statistical
inference", J. Amer. Statist. Assoc. 22, 1927.
A. Agresti, B. A. Coull, "Approximate is better than 'exact' for interval
estimation of binomial proportions", Amer. Statist. 52, 1998.
C. Spearman, "The proof and measurement of association between two things",
Amer. J. Psychol. 15, 1904.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy import stats
from threadpoolctl import threadpool_limits

from derive.checks import is_finite_real, positive_number
from derive.errors import InputError, SystemTypeError
from derive.params import ParameterSet
from derive.lti import as_siso
from derive.tolerance import Tolerances, draw_samples

from .engine import executor
from .recoverable import DEG, linear_gate, recovered, tail_steps
from .simulator import ClosedLoopSimulator, SensorModel, check_compute_delay, read_only

__all__ = ["CHUNK", "MonteCarloCase", "MonteCarloStudy", "monte_carlo", "wilson_interval", "run_chunk",
           "monte_carlo_figure", "format_study", "check_monte_carlo", "T_SIM", "SETTLE_WINDOW", "WORST"]

#: Samples per chunk (one batched simulation); fixed, so that results do not depend on the workers.
CHUNK = 256
#: Horizon and settle window of the success rule (s), as ``validate`` uses them.
T_SIM = 30.0
SETTLE_WINDOW = 5.0
#: Failing samples reported per load case.
WORST = 5


def wilson_interval(k, n, confidence=0.95):
    """``lo, hi = wilson_interval(k, n)``: Wilson score interval of a binomial proportion k/n.

    Parameters
    ----------
    k, n : int
        Successes and trials, 0 <= k <= n, n >= 1.
    confidence : float

    References
    ----------
    E. B. Wilson, J. Amer. Statist. Assoc. 22, 1927.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1 and 0 <= k <= n):
        raise InputError(f"wilson_interval: expected integers 0 <= k <= n, n >= 1 but found k = {k!r}, n = {n!r}")
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # exact ends at k = 0 and k = n (0 and 1), and p itself inside despite rounding
    lo = 0.0 if k == 0 else min(p, max(0.0, centre - half))
    hi = 1.0 if k == n else max(p, min(1.0, centre + half))
    return (lo, hi)


# ------------------------------------------------------------------------------------ the chunk job

@dataclass(frozen=True)
class _Job:
    """Everything one chunk needs (plain data: it travels to worker processes or Dask workers)."""

    matrices: tuple          # controller (A, B, C, D) as nested tuples
    sampled: bool
    Ts: float
    tolerance: Tolerances
    vehicle: object          # VehicleParameters of the load case
    case_index: int
    chunk_index: int
    n: int                   # samples in this chunk (<= CHUNK)
    seed: int
    tilt_deg: float
    t_sim: float


_SIMULATORS = {}


def _worker_state(job):
    """Controller, simulator and Tustin controller, built once per worker process."""
    lo, hi = job.tolerance.delay
    key = (job.matrices, job.sampled, job.Ts, job.tolerance.delay)
    got = _SIMULATORS.get(key)
    if got is None:
        K = ct.ss(*(np.array(m, float) for m in job.matrices))
        # a fixed delay is the simulator validate uses; a range needs one delay per trajectory
        sim = ClosedLoopSimulator(K, sampled=job.sampled, Ts=job.Ts, compute_delay=lo if lo == hi else 0.0,
                                  delay_per_trajectory=hi > lo)
        kd = ct.sample_system(K, job.Ts, method="tustin") if job.sampled and K.nstates else None
        got = _SIMULATORS[key] = (K, sim, kd)
    return got


def _noise_seed(seed, case_index, chunk_index):
    return int(np.random.SeedSequence((int(seed), int(case_index), int(chunk_index), 1)).generate_state(1)[0])


def run_chunk(job):
    """``stable, upright, measure, offsets = run_chunk(job)``: the two verdicts of one chunk of samples.

    BLAS runs single-threaded here: the chunk's matrices are 3x3 to about
    10x10, and a multi-threaded OpenBLAS on a busy machine makes each small
    product up to 100x slower (measured on scipy's matrix exponential).
    """
    with threadpool_limits(1):
        return _run_chunk(job)


def _run_chunk(job):
    K, sim, kd = _worker_state(job)
    tol = job.tolerance
    d = draw_samples(tol, job.vehicle, job.n, job.seed, job.case_index, job.chunk_index)
    gates = [linear_gate(K, p, sampled=job.sampled, Ts=job.Ts, compute_delay=float(dl),
                         effective_controller=sim.effective_controller, discrete_controller=kd)
             for p, dl in zip(d.parameters, d.delay)]
    stable = np.array([g.gate == "stable" for g in gates])
    live = np.array([g.gate != "unstable" for g in gates])
    measure = np.array([g.measure for g in gates])
    upright = np.zeros(job.n, bool)
    if live.any():
        pad = CHUNK - job.n      # always a full batch: one compiled integrator per controller
        params = list(d.parameters) + [d.parameters[0]] * pad
        ref = next(g for g in gates if g.gate != "unstable")
        phi = tail_steps(gates + [ref] * pad, sim.Ts)
        x0 = np.zeros((CHUNK, 3))
        x0[:, 0] = job.tilt_deg * DEG
        sensor = (SensorModel(noise_std=math.radians(tol.sensor_noise_deg),
                              seed=_noise_seed(job.seed, job.case_index, job.chunk_index))
                  if tol.sensor_noise_deg > 0 else None)
        extra = {}
        if tol.bias is not None:
            extra["bias"] = np.radians(np.concatenate([d.bias_deg, np.zeros(pad)]))
        if sim.delay_per_trajectory:
            extra["compute_delay"] = np.concatenate([d.delay, np.zeros(pad)])
        with np.errstate(over="ignore", invalid="ignore"):
            res = sim.simulate(x0, job.t_sim, params=params, sensor=sensor,
                               record_every=max(1, int(round(0.05 / sim.Ts))), **extra)
            ok = recovered(res, phi, ref.C, ref.D, np.array([p.U_max for p in params]),
                           np.array([p.T_e for p in params]), ref.nk, SETTLE_WINDOW)
        upright = ok[:job.n] & live
    return stable, upright, measure, np.asarray(d.offsets, float)


# ------------------------------------------------------------------------------------ results

@dataclass(frozen=True)
class MonteCarloCase:
    """The Monte Carlo of one load case.

    Attributes
    ----------
    case : str
    n, seed : int
    stable, upright : ndarray of bool (n,)
        Verdicts per sample (module docstring).
    measure : ndarray (n,)
        Largest real part of the interconnection's poles (1/s, continuous) or
        spectral radius of the sampled loop.
    offsets : ndarray (n, n_varying)
        Offsets of the varying quantities (relative for parameters, deg, s).
    varying : tuple of derive.tolerance.ParameterTolerance
    nominal : VehicleParameters
        The load case's vehicle.
    """

    case: str
    n: int
    seed: int
    stable: np.ndarray
    upright: np.ndarray
    measure: np.ndarray
    offsets: np.ndarray
    varying: tuple
    nominal: object

    @property
    def stable_fraction(self):
        return float(np.mean(self.stable))

    @property
    def upright_fraction(self):
        return float(np.mean(self.upright))

    @property
    def stable_ci(self):
        return wilson_interval(int(self.stable.sum()), self.n)

    @property
    def upright_ci(self):
        return wilson_interval(int(self.upright.sum()), self.n)

    @property
    def failed(self):
        """Samples that are not both stable and upright."""
        return ~(self.stable & self.upright)

    def sensitivity(self):
        """``{name: (rho_fall, rho_unstable)}``: Spearman correlation of each quantity with failure.

        ``nan`` where the indicator or the quantity is constant.
        """
        out = {}
        for j, t in enumerate(self.varying):
            x = self.offsets[:, j]
            out[t.name] = tuple(_spearman(x, bad) for bad in (~self.upright, ~self.stable))
        return out

    def distances(self):
        """Distance of every sample from the nominal vehicle, in units of the tolerances."""
        if not self.varying:
            return np.zeros(self.n)
        z = np.column_stack([t.normalised(self.offsets[:, j]) for j, t in enumerate(self.varying)])
        return np.sqrt(np.sum(z * z, axis=1))

    def value(self, name, offset):
        """Absolute value of a varying quantity for an offset (parameters: nominal * (1 + offset))."""
        if name in ("sensor_bias_deg", "delay"):
            return float(offset)
        return float(getattr(self.nominal, name) * (1.0 + offset))

    def worst(self, count=WORST):
        """The failing samples closest to the nominal vehicle, as dicts (nearest first)."""
        bad = np.flatnonzero(self.failed)
        dist = self.distances()
        order = bad[np.lexsort((bad, dist[bad]))][:count]
        return [{"index": int(i), "distance": float(dist[i]), "stable": bool(self.stable[i]),
                 "upright": bool(self.upright[i]), "measure": float(self.measure[i]),
                 "values": {t.name: self.value(t.name, self.offsets[i, j]) for j, t in enumerate(self.varying)},
                 "offsets": {t.name: float(self.offsets[i, j]) for j, t in enumerate(self.varying)}}
                for i in order]

    def as_dict(self):
        return {"n": self.n, "seed": self.seed,
                "stable_fraction": self.stable_fraction, "stable_ci": list(self.stable_ci),
                "upright_fraction": self.upright_fraction, "upright_ci": list(self.upright_ci),
                "sensitivity": {k: {"fall": v[0], "unstable": v[1]} for k, v in self.sensitivity().items()},
                "worst": self.worst()}


def _spearman(x, bad):
    if np.all(bad == bad[0]) or np.all(x == x[0]):
        return math.nan
    return float(stats.spearmanr(x, bad.astype(float)).statistic)


@dataclass(frozen=True)
class MonteCarloStudy:
    """Result of :func:`monte_carlo`: one :class:`MonteCarloCase` per load case, and how it ran."""

    controller: str
    n: int
    seed: int
    sampled: bool
    Ts: float
    tilt_deg: float
    t_sim: float
    tolerance: Tolerances
    cases: tuple
    engine: str
    seconds: float

    def case(self, name):
        return next(c for c in self.cases if c.case == name)

    def as_dict(self):
        """``monte_carlo`` of ``validate --json``: settings, then one entry per load case."""
        return {"n": self.n, "seed": self.seed, "sampled": self.sampled, "Ts": self.Ts, "tilt_deg": self.tilt_deg,
                "t_sim": self.t_sim, "sampling": "pseudo-random (numpy PCG64), seeded per chunk",
                "confidence": 0.95, "interval": "Wilson score", "tolerance": self.tolerance.as_dict(),
                "engine": self.engine, "seconds": self.seconds,
                "cases": {c.case: c.as_dict() for c in self.cases}}


def monte_carlo(controller, parameter_set, n, seed=0, sampled=False, Ts=0.01, tilt_deg=2.0, t_sim=T_SIM,
                workers=None, scheduler=None, name="controller", progress=None, compute_delay=0.0):
    """``study = monte_carlo(K, load_parameters(FILE), n=10000)``: the tolerance study of a controller.

    Parameters
    ----------
    controller : control.StateSpace
        e (rad) -> U (V).
    parameter_set : ParameterSet
        Its ``tolerance`` (the file's ``[tolerance]`` table) is applied
        around every load case.
    n : int
        Vehicles per load case.
    seed : int
    sampled, Ts : bool, float
        Controller sampled at Ts (Tustin, ZOH; computation delay from the
        tolerances) or continuous.
    tilt_deg : float
        Initial tilt from rest (deg).
    t_sim : float
        Simulation horizon of the success rule (s), >= 10.
    workers, scheduler : int, str
        Engine (:func:`validate.engine.executor`).
    compute_delay : float
        Sampled only: a fixed computation delay (s) for every vehicle when
        the tolerance table has no ``delay`` (``validate --compute-delay``).
    progress : callable(str), optional

    Returns
    -------
    MonteCarloStudy
    """
    Ak, Bk, Ck, Dk = as_siso(controller, "controller")
    check_monte_carlo(parameter_set, n, seed, sampled, Ts, tilt_deg, t_sim)
    tol = parameter_set.tolerance
    if compute_delay and tol.delay == (0.0, 0.0):
        if not sampled:
            raise InputError(f"compute_delay: a computation delay needs the sampled loop but found {compute_delay!r}")
        check_compute_delay(compute_delay, Ts)
        tol = dataclasses.replace(tol, delay=(float(compute_delay), float(compute_delay)))
    mats = tuple(tuple(map(tuple, np.asarray(m, float))) for m in (Ak, Bk, Ck, Dk))
    return _study(controller, parameter_set, n, seed, sampled, Ts, tilt_deg, t_sim, workers, scheduler, name,
                  progress, tol, mats)


def check_monte_carlo(parameter_set, n, seed=0, sampled=False, Ts=0.01, tilt_deg=2.0, t_sim=T_SIM):
    """Every problem with the settings of :func:`monte_carlo`, raised as one InputError (before any work)."""
    if not isinstance(parameter_set, ParameterSet):
        raise SystemTypeError(f"parameter_set: expected a ParameterSet but found {type(parameter_set).__name__}")
    problems = []
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        problems.append(f"--monte-carlo: expected a number of samples >= 1 but found {n!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        problems.append(f"--seed: expected an integer >= 0 but found {seed!r}")
    if not (is_finite_real(tilt_deg) and 0 < tilt_deg < 60):
        problems.append(f"--tilt: expected an initial tilt in (0, 60) deg but found {tilt_deg!r}")
    positive_number(Ts, "--ts", "seconds", problems)
    if not (is_finite_real(t_sim) and t_sim >= 2 * SETTLE_WINDOW):
        problems.append(f"t_sim: expected a horizon >= {2 * SETTLE_WINDOW:g} s but found {t_sim!r}")
    tol = parameter_set.tolerance
    if tol.delay != (0.0, 0.0):
        if not sampled:
            problems.append(f"tolerance.delay: a computation delay {list(tol.delay)} s applies to the sampled "
                            f"loop only; add --sampled or remove it from [tolerance]")
        elif isinstance(Ts, (int, float)) and not tol.delay[1] < Ts:
            problems.append(f"tolerance.delay: expected delays below Ts = {Ts:g} s but found {list(tol.delay)}")
    if problems:
        raise InputError("; ".join(problems))


def _study(controller, parameter_set, n, seed, sampled, Ts, tilt_deg, t_sim, workers, scheduler, name, progress,
           tol, mats):
    say = progress or (lambda _m: None)
    jobs = [(ci, _Job(mats, bool(sampled), float(Ts), tol, c.parameters, ci, k, min(CHUNK, n - k * CHUNK), int(seed),
                      float(tilt_deg), float(t_sim)))
            for ci, c in enumerate(parameter_set.cases) for k in range(-(-n // CHUNK))]
    t0 = time.perf_counter()
    eng = f"dask {scheduler}" if scheduler else "local processes"
    say(f"monte carlo {name}: {n} vehicles x {len(parameter_set.cases)} load cases in {len(jobs)} chunks ({eng})")
    if scheduler is None:
        # build the simulator here, once: forked local workers inherit it (a Dask worker builds its own)
        _worker_state(jobs[0][1])
    with executor(workers, scheduler) as pool:
        futures = [(ci, pool.submit(run_chunk, job)) for ci, job in jobs]
        parts = {ci: [] for ci in range(len(parameter_set.cases))}
        for ci, f in futures:
            parts[ci].append(f.result())
    out = []
    for ci, c in enumerate(parameter_set.cases):
        st, up, me, off = (np.concatenate([p[i] for p in parts[ci]]) for i in range(4))
        out.append(MonteCarloCase(c.name, int(n), int(seed), read_only(st), read_only(up), read_only(me),
                                  read_only(off.reshape(int(n), len(tol.varying))), tol.varying, c.parameters))
    seconds = time.perf_counter() - t0
    say(f"monte carlo {name}: done in {seconds:.1f} s")
    return MonteCarloStudy(name, int(n), int(seed), bool(sampled), float(Ts), float(tilt_deg), float(t_sim), tol,
                           tuple(out), eng, seconds)


# ------------------------------------------------------------------------------------ text and figure

def _pct(x):
    return f"{100 * x:.2f} %"


def format_study(study):
    """Human-readable tables of a :class:`MonteCarloStudy`."""
    tol = study.tolerance
    spread = ", ".join(f"{t.name} {'+-' if t.dist == 'uniform' else 'sigma '}{t.width:g}"
                       + ("" if t.name in ("sensor_bias_deg", "delay") else " (rel)") for t in tol.varying) or "none"
    lines = [f"Monte Carlo: {study.n} vehicles per load case (seed {study.seed}, pseudo-random), tolerances: {spread}; "
             f"sensor noise {tol.sensor_noise_deg:g} deg rms; "
             f"{'sampled at Ts = %g s' % study.Ts if study.sampled else 'continuous controller'}; "
             f"initial tilt {study.tilt_deg:g} deg; {study.seconds:.1f} s ({study.engine})",
             f"{'case':<10}{'stable':>10}  {'95 % CI (Wilson)':<20}{'upright':>10}  {'95 % CI (Wilson)':<20}"]
    for c in study.cases:
        s, u = c.stable_ci, c.upright_ci
        lines.append(f"{c.case:<10}{_pct(c.stable_fraction):>10}  [{_pct(s[0])}, {_pct(s[1])}]".ljust(42)
                     + f"{_pct(c.upright_fraction):>10}  [{_pct(u[0])}, {_pct(u[1])}]")
    if tol.varying:
        lines.append("Sensitivity of failure (Spearman rank correlation with falling / with instability):")
        lines.append(f"{'case':<10}" + "".join(f"{t.name:>18}" for t in tol.varying))
        for c in study.cases:
            sens = c.sensitivity()
            lines.append(f"{c.case:<10}" + "".join(
                f"{_fmt(sens[t.name][0]):>9}/{_fmt(sens[t.name][1]):<8}" for t in tol.varying))
    for c in study.cases:
        worst = c.worst()
        if not worst:
            continue
        lines.append(f"{c.case}: failing samples closest to nominal (distance in tolerance units):")
        for w in worst:
            vals = ", ".join(f"{k} {v:.5g} ({100 * w['offsets'][k]:+.2f} %)" if k not in ("sensor_bias_deg", "delay")
                             else f"{k} {v:.4g}" for k, v in w["values"].items())
            lines.append(f"  #{w['index']:<6} d = {w['distance']:.3f}  stable {'yes' if w['stable'] else 'no':<3} "
                         f"upright {'yes' if w['upright'] else 'no':<3} {vals}")
    return "\n".join(lines)


def _fmt(x):
    return "-" if not math.isfinite(x) else f"{x:+.3f}"


def monte_carlo_figure(study, path):
    """``monte_carlo_figure(study, "mc.png")``: fractions with intervals, and the failures over two quantities.

    Left: stable and upright fractions per load case with their 95 % Wilson
    intervals.  Right: for the load case whose outcomes are most mixed (the
    most samples on the rarer side of upright / fallen, then of stable /
    unstable), the samples over the two quantities whose rank correlation with falling
    is largest in magnitude (green upright, orange stable but fallen, black
    unstable).  Written atomically; returns the path.
    """
    from validate.report.figures import _save, plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    x = np.arange(len(study.cases))
    for off, key, colour in ((-0.18, "stable", "tab:blue"), (0.18, "upright", "tab:green")):
        frac = np.array([getattr(c, f"{key}_fraction") for c in study.cases])
        ci = np.array([getattr(c, f"{key}_ci") for c in study.cases])
        ax.bar(x + off, 100 * frac, width=0.34, color=colour, alpha=0.8, label=key)
        ax.errorbar(x + off, 100 * frac, yerr=100 * np.abs(ci.T - frac), fmt="none", ecolor="k", capsize=3)
    ax.set_xticks(x, [c.case for c in study.cases])
    ax.set_ylabel("fraction of vehicles (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{study.controller}: {study.n} vehicles per case, 95 % Wilson intervals", fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    ax = axes[1]
    worst = max(study.cases, key=lambda c: (min(int(c.upright.sum()), c.n - int(c.upright.sum())),
                                            min(int(c.stable.sum()), c.n - int(c.stable.sum()))))
    if len(worst.varying) >= 1:
        sens = worst.sensitivity()
        rank = sorted(range(len(worst.varying)),
                      key=lambda j: -abs(np.nan_to_num(sens[worst.varying[j].name][0])))
        j0 = rank[0]
        j1 = rank[1] if len(rank) > 1 else None
        xs = 100 * worst.offsets[:, j0] if worst.varying[j0].name not in ("sensor_bias_deg", "delay") \
            else worst.offsets[:, j0]
        ys = (worst.offsets[:, j1] * (100 if worst.varying[j1].name not in ("sensor_bias_deg", "delay") else 1)
              if j1 is not None else np.zeros(worst.n))
        for mask, colour, label in ((worst.upright & worst.stable, "tab:green", "upright"),
                                    (worst.stable & ~worst.upright, "tab:orange", "stable, fallen"),
                                    (~worst.stable & worst.upright, "tab:blue", "not stable, upright"),
                                    (~worst.stable & ~worst.upright, "k", "unstable, fallen")):
            if mask.any():
                ax.scatter(xs[mask], ys[mask], s=4, c=colour, label=f"{label} ({mask.sum()})")
        unit = lambda t: "deg" if t.name == "sensor_bias_deg" else ("s" if t.name == "delay" else "%")  # noqa: E731
        ax.set_xlabel(f"{worst.varying[j0].name} offset ({unit(worst.varying[j0])})")
        if j1 is not None:
            ax.set_ylabel(f"{worst.varying[j1].name} offset ({unit(worst.varying[j1])})")
        ax.legend(loc="upper right", fontsize=7, markerscale=3)
        ax.set_title(f"{worst.case}: samples over the two quantities most correlated with falling", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no tolerances: every sample is the nominal vehicle", ha="center", va="center")
        ax.set_axis_off()
    fig.tight_layout()
    return _save(fig, path)
