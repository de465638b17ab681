"""Fixed-structure design for the loop that runs: sampled at Ts, with computation delay, over the load box.

The design model is the deployed loop, not the continuous one:

    L_i(z) = G_i,zoh(z) z^-d K_d(z),

with G_i,zoh the zero-order-hold plant of load case / box point i (the H-bridge
holds the duty for one period) with a computation delay (d = 0 or 1 whole
samples, the new duty landing one sample later, or any tau in seconds, e.g. the
sensor read plus the step's measured time: :func:`derive.lti.sampling.zoh_delayed`)
and K_d the discretised
controller (Tustin, optionally prewarped, or ZOH) of a continuous
fixed-structure K(s) = x(s)/y(s) (:mod:`synth.fixed.core`).  The discrete
interconnection U = K_d (r - alpha) gives S = 1/(1 + L), KS = K_d S,
T = L S on the unit circle z = exp(j w Ts), 0 <= w <= pi/Ts.

The objective is what a user reads: minimise the worst-case ||S||inf over
the design plants (the five load cases and a grid of the load box; its
inverse is the disk margin of skew +1) subject to

* the effort budget ||KS||inf <= ks_max on the nominal plant (delay
  included), and
* strict stability |z| < 1 of every pole of every discrete interconnection
  (plant, delay and controller states).

Tustin's rule maps the unit circle onto the imaginary axis,
K_d(exp(j w Ts)) = K(j c tan(w Ts / 2)) with c = 2/Ts (or w_p / tan(w_p Ts/2)
when prewarped at w_p), so the controller's response and its gradient in
the coefficients are exact and cheap on a frequency grid; the ZOH
controller is sampled by :func:`scipy.signal.cont2discrete` at every
evaluation (finite-difference gradients).  The program

    minimise t  s.t.  t >= log|S_ik|, log|KS_nom,k| <= log ks_max,
                      log rho_i <= -eps Ts      (rho_i: spectral radius of loop i)

is solved by SLSQP on a grid that is refined at the exact peak frequencies
(:func:`derive.lti.hinf_norm`) between rounds.  The optimum is flat (on the
paper's vehicle at ks_max = 3000 V/rad, one sample of delay: along its
valley, worst-case ||S|| changes by 1e-5 while the controller's
coefficients move by 3e-3 and other figures, ||T|| and each load case's
||S||, by 2e-4 to 3e-3).  A search stopped short therefore ends at a point that its
path (seeds, warm start, the rounding of a BLAS kernel) decides; the design
ends with a convergence stage (:func:`_converge`) that refines and re-solves
until the coefficients stop moving, so two searches that reach the same
valley end at the same design (the paper's front under four BLAS kernels:
certified worst-case figures within 4.3e-5 of each other, the recommended
point's within 1e-6; before, 1.9e-4, and 2.7e-3 per load case).  The refinements
only add points, so by the last rounds the grid holds some 2000 frequencies on 14 design
plants; the convergence stage's programs hold only the rows near the active set and add
those their solution brings near (constraint generation, :func:`_slsqp`), which solves
the same program at a tenth of the rows.

Certification (:func:`certify_sampled`) does not trust the design grid: the
controller is re-sampled with :func:`control.sample_system`, every load case
and every point of a dense grid of the load box (15 x 15 by default) is
closed in state space (:func:`derive.lti.closed_loop_matrix`), its stability
decided by :func:`derive.lti.is_stable`, |S|, |T| evaluated on a dense
unit-circle grid (:func:`derive.lti.freqresp`); the worst points are
re-evaluated exactly (:func:`derive.lti.hinf_norm`) and a bounded local
search over the continuous box starts from them.  The worst case
reported is the largest of all these values.

References
----------
K. J. Astrom, B. Wittenmark, Computer-Controlled Systems, 3rd ed., 1997,
sections 7.2 (ZOH sampling), 8.2 (Tustin, prewarping).
P. Seiler, A. Packard, P. Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 2020, 78-95 (skew-dependent disk margins).
P. Apkarian, D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51 (2006) 71-86.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from derive.checks import positive_number
from derive.errors import InfeasibleError, InputError

from derive.lti import (classify_poles, closed_loop_matrix, closed_loop_system, disk_margin, freqresp, hinf_norm,
                        is_stable, tustin_constant, tustin_matrices)
from derive.lti.norms import peak_frequency
from derive.lti.rounding import DESIGN_RTOL, FAILS, decide_at_most, first_tied_max
from derive.lti.sampling import split_delay, zoh_delayed
from derive.lti.threads import single_blas_thread

from derive.loadbox import load_box_of
from synth.fixed.core import _poly_eval, controller_ss, make_structure, theta_from_ss

__all__ = ["METHODS", "SampledSpec", "sampled_spec", "requirements_spec", "discrete_plant", "discrete_controller",
           "SampledContext",
           "WorstCase", "SampledDesign", "certify_sampled", "sampled_design", "lower_bounds",
           "LowerBounds"]

METHODS = ("tustin", "zoh")
#: Strict stability: every discrete closed-loop pole has |z| <= exp(-STABILITY_RATE Ts)
#: in the design (rad/s; a pole at s = -1e-3 1/s, time constant 1000 s, is the slowest allowed).
STABILITY_RATE = 1e-3
#: Default dense grid of the load box used for certification (load mass x h_b).
CERTIFY_BOX_GRID = (15, 15)


# --------------------------------------------------------------------------- specification

@dataclass(frozen=True)
class SampledSpec:
    """The deployed loop: sampling time ``ts`` (s), computation delay, controller discretisation
    ``method`` ('tustin' or 'zoh') and Tustin ``prewarp`` (rad/s or None).

    The delay is ``delay`` whole samples, or, when ``compute_delay`` (s) is given, that many
    seconds from the sample instant to the new duty (any value >= 0, fractional included:
    :func:`derive.lti.sampling.zoh_delayed`); ``tau`` is the delay in seconds either way."""

    ts: float
    delay: int = 0
    method: str = "tustin"
    prewarp: float | None = None
    compute_delay: float | None = None

    @property
    def nyquist(self):
        return math.pi / self.ts

    @property
    def tau(self):
        """The computation delay in seconds."""
        return self.delay * self.ts if self.compute_delay is None else self.compute_delay

    def describe(self):
        how = self.method + ("" if self.prewarp is None else f" prewarped at {self.prewarp:g} rad/s")
        if self.compute_delay is not None:
            return f"Ts = {self.ts:g} s, {how}, computation delay {self.compute_delay * 1e3:g} ms"
        return f"Ts = {self.ts:g} s, {how}, {self.delay} sample{'s' if self.delay != 1 else ''} of delay"

    def to_dict(self):
        return {"ts": self.ts, "delay": self.delay, "compute_delay": self.tau, "method": self.method,
                "prewarp": self.prewarp}


def sampled_spec(ts, delay=0, method="tustin", prewarp=None, compute_delay=None):
    """spec = sampled_spec(0.01, delay=1): check every field and build a :class:`SampledSpec`.

    ``delay``: whole samples (0 or 1); ``compute_delay``: the delay in seconds instead (>= 0,
    fractional allowed; with it ``delay`` must stay 0).  Every problem is collected and
    reported in one :class:`InputError`.
    """
    problems = []
    ts_v = positive_number(ts, "sampling time Ts", "seconds", problems)
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or int(delay) not in (0, 1):
        problems.append(f"delay: expected 0 or 1 whole samples of computation delay but found {delay!r}")
    tau = None
    if compute_delay is not None:
        try:
            tau = float(compute_delay)
        except (TypeError, ValueError):
            tau = math.nan
        if isinstance(compute_delay, bool) or not (math.isfinite(tau) and tau >= 0.0):
            problems.append(f"compute delay: expected a number of seconds >= 0 but found {compute_delay!r}")
            tau = None
        elif not isinstance(delay, bool) and delay not in (0, None):
            problems.append(f"delay: give the computation delay either in whole samples (delay) or in seconds "
                            f"(compute delay), not both, but found delay = {delay!r} and compute delay = "
                            f"{compute_delay!r}")
    if method not in METHODS:
        problems.append(f"discretization: expected one of {list(METHODS)} but found {method!r}")
    pw = None
    if prewarp is not None:
        try:
            pw = float(prewarp)
        except (TypeError, ValueError):
            problems.append(f"prewarp: expected a frequency in rad/s but found {prewarp!r}")
        else:
            if method != "tustin":
                problems.append(f"prewarp: applies to the Tustin method only but the method is {method!r}")
            if ts_v is not None and ts_v > 0 and math.isfinite(ts_v) and not (0 < pw < math.pi / ts_v):
                problems.append(f"prewarp: expected a frequency in (0, pi/Ts) = (0, {math.pi / ts_v:.6g}) "
                                f"rad/s but found {prewarp!r}")
            elif not (math.isfinite(pw) and pw > 0):
                problems.append(f"prewarp: expected a positive frequency in rad/s but found {prewarp!r}")
    if problems:
        raise InputError("; ".join(problems))
    return SampledSpec(ts_v, int(delay), method, pw, tau)


def requirements_spec(requirements, method="tustin", prewarp=None):
    """spec = requirements_spec(req): the :class:`SampledSpec` of a parameter file's ``[requirements]``.

    ``delay`` whole samples, or ``compute_delay`` seconds (:class:`derive.requirements.Requirements`);
    a delay still to be measured on the chip (``compute_delay = "measured"``) is an
    :class:`InputError`: it must be measured first (:mod:`validate.deploy.timing`).
    """
    if requirements.measured:
        raise InputError("requirements: compute_delay = 'measured' must be measured on the chip before a design")
    if requirements.compute_delay is None:
        return sampled_spec(requirements.ts, requirements.delay, method, prewarp)
    return sampled_spec(requirements.ts, 0, method, prewarp, compute_delay=requirements.compute_delay)


# --------------------------------------------------------------------------- discrete systems

def _plant_matrices(A, B, C, spec):
    """Discrete (A, B, C) of the ZOH plant with the spec's delay (:func:`derive.lti.sampling.zoh_delayed`)."""
    return zoh_delayed(A, B, C, spec.ts, spec.tau)


def discrete_plant(G, spec):
    """Gd = discrete_plant(G, spec): the ZOH plant with the computation delay, a ``control.StateSpace`` (dt = Ts).

    The plant must be strictly proper (the vehicle's is); :func:`derive.lti.sampling.zoh_delayed`.
    """
    if np.any(np.asarray(G.D) != 0):
        raise InputError(f"discrete plant: expected a strictly proper plant (D = 0) but found "
                         f"D = {np.asarray(G.D).tolist()}")
    A, B, C = zoh_delayed(G.A, G.B, G.C, spec.ts, spec.tau)
    return ct.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])), dt=spec.ts)


def discrete_controller(K, spec):
    """Kd = discrete_controller(K, spec): :func:`control.sample_system` with the spec's method/prewarp.

    A controller that is already discrete with dt = Ts (a controller file of the sampled design)
    is returned as it is."""
    if K.dt:
        if K.dt is True or not math.isclose(float(K.dt), spec.ts, rel_tol=1e-12):
            raise InputError(f"discrete controller: expected dt = Ts = {spec.ts:g} s (or a continuous "
                             f"controller) but found dt = {K.dt!r}")
        return K
    return ct.sample_system(K, spec.ts, method=spec.method, prewarp_frequency=spec.prewarp)


def _controller_matrices(K, spec):
    """Fast discrete (A, B, C, D) of K for the optimiser (:func:`derive.lti.tustin_matrices`, or
    scipy.signal.cont2discrete for ZOH).

    Prewarped Tustin at w_p equals plain Tustin of K(kappa s), kappa = (w_p Ts/2)/tan(w_p Ts/2)
    ... scaled as A/kappa', B/kappa' with kappa' = c_w Ts/2, c_w = w_p/tan(w_p Ts/2).
    """
    A, B, C, D = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    if spec.method == "tustin" and spec.prewarp is not None:
        kap = tustin_constant(spec.ts, spec.prewarp) * spec.ts / 2
        A, B = A / kap, B / kap
    if spec.method == "tustin":
        # an iterate with a controller pole at (or within rounding of) s = 2/Ts has no Tustin image:
        # I - A Ts/2 is singular; it gets non-finite matrices, which the constraints read as unstable
        if np.linalg.cond(np.eye(A.shape[0]) - A * spec.ts / 2) > 1e12:
            return tuple(np.full(M.shape, np.nan) for M in (A, B, C, D))
        with np.errstate(all="ignore"):
            return tustin_matrices(A, B, C, D, spec.ts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = scipy.signal.cont2discrete((A, B, C, D), spec.ts, method="zoh")
    return tuple(np.asarray(M, float) for M in out[:4])


def _loop_A(plants_A, plants_B, plants_C, Km):
    """State matrices of the discrete interconnections (batched over plants): derive.lti.closed_loop_matrix."""
    Ak, Bk, Ck, Dk = Km
    return closed_loop_matrix(plants_A, plants_B, plants_C, np.zeros(plants_C.shape[:-1] + (1,)), Ak, Bk, Ck, Dk)


def _plant_ss(p, ts):
    return ct.ss(p.A, p.B, p.C, np.zeros((1, 1)), dt=ts)


def _response(A, B, C, D, w, ts):
    """SISO response(s) on the unit circle z = exp(j w Ts): derive.lti.freqresp (batched)."""
    return freqresp((A, B, C, D), w, dt=ts)


def _dense_grid(ts, n):
    top = math.pi / ts
    return np.unique(np.concatenate([np.logspace(-3, math.log10(top), n), top * np.linspace(0.5, 1.0, n // 4)]))


# --------------------------------------------------------------------------- plants of the box

def _continuous_plant(params):
    from derive.linearize import matrices
    A, B, _ = matrices(params)
    return np.asarray(A, float), np.asarray(B, float), np.array([[1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class _DiscretePlant:
    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    role: str            # "case" or "box"
    point: tuple         # (load_mass, h_b) or ()


class SampledContext:
    """Everything that does not depend on the controller, computed once per (vehicle, spec, order).

    ``design`` plants: the load cases (nominal first; for a file of more than
    :data:`synth.cases.DESIGN_CASES` cases the representative ones, and any case
    found binding later) and an ``n_box`` x ``n_box`` grid of the load box; ``dense``: a ``certify_grid`` grid of the box for
    certification.  Holds their discrete matrices and unit-circle responses.
    """

    def __init__(self, parameter_set, spec, order=2, structure="tf", n_box=3,
                 certify_grid=CERTIFY_BOX_GRID, n_grid=200, n_dense=1500):
        self.parameter_set = parameter_set
        self.spec = spec
        self.struct = make_structure(structure, order)
        nom = parameter_set.nominal
        A, B, C = _continuous_plant(nom)
        self.w0 = float(max(np.linalg.eigvals(A).real))
        self.unstable_pole = self.w0
        cases = [_DiscretePlant(c.name, *_plant_matrices(*_continuous_plant(c.parameters), spec), "case", ())
                 for c in parameter_set.cases]
        self.cases = tuple(cases)
        self.named = {p.name: p for p in cases}
        self.box = load_box_of(parameter_set)
        # many cases: design on representative ones (synth.cases), certify on every one
        from synth.cases import representative_cases
        keep = set(representative_cases(parameter_set))
        self.design = [p for p in cases if p.name in keep] + [self._box_plant(m, h)
                                                             for m, h in self.box.grid(n_box, n_box)]
        self.dense = tuple(self._box_plant(m, h) for m, h in self.box.grid(*certify_grid))
        self.certify_grid = tuple(certify_grid)
        top = spec.nyquist
        # w = 0 (z = 1) is on the design grid: the plant's zero at s = 0 makes S(1) = 1 and
        # KS(1) = K_d(1), and a controller whose slow unstable pole lies below the grid's first
        # point has its ||KS|| peak there (seen: 3006.5 at w = 0 against 2999.7 on a grid from
        # 1e-2 rad/s, on the paper's vehicle at ks_max = 3000)
        self.grid = np.unique(np.concatenate([[0.0], np.logspace(-2, math.log10(top * (1 - 1e-4)), n_grid),
                                              top * np.linspace(0.6, 1 - 1e-4, 40)]))
        self.dense_w = _dense_grid(spec.ts, n_dense)
        self.dense_w = self.dense_w[self.dense_w < top * (1 - 1e-9)]
        self._radii_cache = {}
        self._stack_cache = {}
        self._dense_cache = {}
        self._hinf_cache = {}
        self.lower_bounds = lower_bounds(parameter_set, spec)
        self._dense_G = self.dense_responses(self.cases + self.dense)

    def _box_plant(self, m, h):
        name = f"box_m{m:.4g}kg_h{h * 1000:.4g}mm".replace(".", "p")
        if name in self.named:
            return self.named[name]
        p = self.box.parameters(self.parameter_set.nominal, m, h, validate=False)
        plant = _DiscretePlant(name, *_plant_matrices(*_continuous_plant(p), self.spec), "box", (float(m), float(h)))
        self.named[name] = plant
        return plant

    def _response(self, p, w):
        return _response(p.A, p.B, p.C, np.zeros((1, 1)), w, self.spec.ts)

    def plant_at(self, m, h):
        """The discrete plant at box point (m, h)."""
        return self._box_plant(m, h)

    def add_design_point(self, m, h):
        self.design.append(self._box_plant(m, h))

    def controller_response(self, theta, w):
        """K_d(exp(j w Ts)) and its derivative in theta, shape (k,), (k, n_params)."""
        spec, struct = self.spec, self.struct
        w = np.asarray(w, float)
        if spec.method == "tustin":
            c = tustin_constant(spec.ts, spec.prewarp)
            zeta = 1j * c * np.tan(w * spec.ts / 2) / self.w0
            a, b = struct.split(theta)
            y = _poly_eval(np.concatenate([a, [1.0]]), zeta)
            x = _poly_eval(b, zeta)
            K = x / y
            cols = [-K / y * zeta ** j for j in range(struct.order)]
            cols += [zeta ** j / y for j in range(struct.num_degree + 1)]
            return K, np.stack(cols, axis=1)
        def resp(th):
            return _response(*_controller_matrices(controller_ss(th, struct, self.w0), spec), w, spec.ts)

        K = resp(theta)
        cols = []
        for j in range(theta.size):
            h = 1e-7 * max(abs(theta[j]), 1e-3)
            tp = np.array(theta, float)
            tp[j] += h
            cols.append((resp(tp) - K) / h)
        return K, np.stack(cols, axis=1)

    def radii(self, theta, plants=None):
        """Spectral radius of every design plant's discrete loop (batched eigenvalues, cached per theta)."""
        plants = self.design if plants is None else plants
        key = (np.asarray(theta, float).tobytes(), len(plants))
        hit = self._radii_cache.get(key)
        if hit is not None:
            return hit
        Kd = _controller_matrices(_companion(theta, self.struct, self.w0), self.spec)
        if not all(np.all(np.isfinite(M)) for M in Kd):
            out = np.full(len(plants), np.inf)
        else:
            A = _loop_A(*self._stack(plants), Kd)
            out = np.max(np.abs(np.linalg.eigvals(A)), axis=1)
        if len(self._radii_cache) > 64:
            self._radii_cache.clear()
        self._radii_cache[key] = out
        return out

    def _stack(self, plants):
        key = tuple(p.name for p in plants)
        hit = self._stack_cache.get(key)
        if hit is None:
            hit = self._stack_cache[key] = tuple(np.array([getattr(p, k) for p in plants]) for k in "ABC")
        return hit

    def hinf(self, sys, cross_check=True):
        """:func:`derive.lti.hinf_norm` of ``sys``, kept per system (its time base and the bytes of its
        matrices): the design and its certificate close the same loop more than once (a refinement
        at the end of one descent and at the start of the next, a front's point starting from its
        neighbour's controller, the certificate of the controller the last refinement was made at;
        ``control.sample_system`` and the optimiser's Tustin give the same discrete matrices).
        ``cross_check=False`` (the refinement, which only places grid points at the peaks): see
        :func:`derive.lti.hinf_norm`; kept apart from the cross-checked values."""
        mats = tuple(np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
        key = (sys.dt, bool(cross_check)) + tuple(M.shape for M in mats) + tuple(M.tobytes() for M in mats)
        hit = self._hinf_cache.get(key)
        if hit is None:
            if len(self._hinf_cache) > 4096:
                self._hinf_cache.clear()
            hit = self._hinf_cache[key] = hinf_norm(sys, cross_check=cross_check)
        return hit

    def dense_responses(self, plants):
        """Unit-circle responses of ``plants`` on the dense certification grid (cached by name)."""
        out = []
        for p in plants:
            r = self._dense_cache.get(p.name)
            if r is None:
                r = self._dense_cache[p.name] = self._response(p, self.dense_w)
            out.append(r)
        return np.array(out)


def _companion(theta, struct, w0):
    """Unbalanced observer-canonical (A, B, C, D) of K(theta): for pole computations only (n <= 3).

    :func:`synth.fixed.core.controller_ss` is the same system, diagonally balanced; the
    closed-loop eigenvalues do not depend on the realisation.
    """
    a, b = struct.split(theta)
    n = struct.order
    bb = np.zeros(n + 1)
    bb[: b.size] = b
    d = bb[n]
    A = np.zeros((n, n))
    A[:, 0] = -a[::-1]
    if n > 1:
        A[:-1, 1:] = np.eye(n - 1)
    B = (bb[:n] - d * a)[::-1].reshape(n, 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return _Matrices(w0 * A, w0 * B, C, np.array([[d]]))


@dataclass(frozen=True)
class _Matrices:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


# --------------------------------------------------------------------------- lower bounds

@dataclass(frozen=True)
class LowerBounds:
    """What no controller can beat on the sampled, delayed loop, per load case.

    ``ks`` : tuple of (case, 1/|G_s(p_d)|): ||KS||inf >= it, G_s = G_zoh z^-d with
    its unstable pole p_d = exp(p Ts) mirrored into the disc by an all-pass;
    ``t`` : tuple of (case, p_d^(d + 1)): ||T||inf >= it, the ZOH's one-sample
    lag and the delay's d whole samples (T = z^-(d+1) T', T'(p_d) p_d^-(d+1) = 1;
    a fractional part of the delay leaves the relative degree at d + 1 and adds nothing
    to this bound, which ignores the plant's sampling zeros and so stays a lower bound);
    ``s`` : max over cases of max(1, t - 1) (||S||inf >= 1 since S(inf) = 1,
    ||S|| >= ||T|| - 1).
    """

    ks: tuple
    t: tuple
    s: float

    @property
    def ks_nominal(self):
        return self.ks[0][1]

    def to_dict(self):
        return {"KS_inf": dict(self.ks), "T_inf": dict(self.t), "S_inf": self.s}


def lower_bounds(parameter_set, spec):
    """lb = lower_bounds(ps, spec): :class:`LowerBounds` of every load case for the deployed loop."""
    ks, tb = [], []
    for c in parameter_set.cases:
        A, B, C = _plant_matrices(*_continuous_plant(c.parameters), spec)
        # the right and left eigenvectors of the unstable pole alone: with two or more whole samples
        # of delay the delay states form a Jordan block at z = 0 and the full eigenvector matrix is singular
        ev, W, V = scipy.linalg.eig(A, left=True, right=True)
        k = int(np.argmax(np.abs(ev)))
        p = ev[k]
        if abs(p) <= 1:
            ks.append((c.name, 0.0))
            tb.append((c.name, 1.0))
            continue
        v, w = V[:, k], W[:, k]
        res = complex((C @ v)[0] * (w.conj() @ B)[0] / (w.conj() @ v))   # residue of G at p (simple pole)
        # G_s = G (z - p)/(1 - p z) -> G_s(p) = res / (1 - p^2)
        ks.append((c.name, float(abs(1 - p * p) / abs(res))))
        tb.append((c.name, float(abs(p) ** (split_delay(spec.tau, spec.ts)[0] + 1))))
    return LowerBounds(tuple(ks), tuple(tb), float(max(1.0, max(t for _, t in tb) - 1.0)))


# --------------------------------------------------------------------------- certification

@dataclass(frozen=True)
class WorstCase:
    """Certified worst case of a controller over the load cases and the load box.

    ``S_inf``, ``T_inf``: largest ||S||inf and ||T||inf (exact on the worst
    points, dense unit-circle grid elsewhere); ``S_plant``, ``T_plant``: the
    first point (load cases, then the grid, then the local search) whose norm
    ties with the largest within ``DESIGN_RTOL`` = 1e-3; ``S_frequency``: the
    lowest frequency of the peaks of that plant's |S| that tie with S_inf
    (:func:`derive.lti.norms.peak_frequency`); ``KS_inf``: ||KS||inf on the
    nominal plant (exact); ``disk_margin`` = 1/S_inf (skew +1);
    ``disk_margin_control``: python-control's :func:`control.disk_margins`
    (skew +1) on the worst plant, ``balanced_disk_margin`` (skew 0) there;
    ``spectral_radius``: largest |z| over every certified loop;
    ``stable``: all of them strictly inside the unit circle.
    """

    S_inf: float
    S_plant: str
    S_frequency: float
    T_inf: float
    T_plant: str
    KS_inf: float
    disk_margin: float
    disk_margin_control: float
    balanced_disk_margin: float
    spectral_radius: float
    stable: bool
    n_points: int
    box_grid: tuple

    def to_dict(self):
        return {"S_inf": self.S_inf, "T_inf": self.T_inf, "KS_inf": self.KS_inf,
                "disk_margin": self.disk_margin, "disk_margin_control": self.disk_margin_control,
                "balanced_disk_margin": self.balanced_disk_margin, "S_plant": self.S_plant,
                "S_frequency": self.S_frequency, "T_plant": self.T_plant,
                "spectral_radius": self.spectral_radius, "stable": self.stable,
                "points": self.n_points, "box_grid": list(self.box_grid)}


def _exact_plant(p, Kd, ctx):
    """||S||inf (and where), ||T||inf of plant p's discrete loop, and the loop (outputs T, S, KS)."""
    M = closed_loop_system(_plant_ss(p, ctx.spec.ts), Kd)
    s, fs = ctx.hinf(M[1, 0])
    t, _ = ctx.hinf(M[0, 0])
    return s, fs, t, M


def certify_sampled(K, ctx, local_search=True, top=4, margins=True):
    """wc, table = certify_sampled(K, ctx): :class:`WorstCase` and per-load-case rows.

    K is the continuous controller; it is discretised with
    :func:`control.sample_system` (the same call ``export`` makes).  Every
    load case and every dense box point is closed in state space; all poles
    must satisfy |z| < 1.  |S| and |T| are evaluated on the dense unit-circle
    grid for every point; the ``top`` worst points and every load case are
    re-evaluated exactly (:func:`derive.lti.hinf_norm`), and from the worst box
    points a bounded local search over the continuous box (Powell) looks for
    a larger ||S||inf (``local_search``).  ``margins``: python-control's disk
    margins on the worst plant (else NaN).  ``table``: tuple of (case, rho, S_inf, T_inf, KS_inf).
    """
    spec = ctx.spec
    Kd = discrete_controller(K, spec)
    Km = tuple(np.asarray(X, float) for X in (Kd.A, Kd.B, Kd.C, Kd.D))
    pts = ctx.cases + ctx.dense
    Acl = _loop_A(*ctx._stack(pts), Km)
    poles = np.linalg.eigvals(Acl)
    rho = np.max(np.abs(poles), axis=1)
    stable = bool(all(classify_poles(A, spec.ts, poles=ev).stable for A, ev in zip(Acl, poles)))
    Kz = _response(*Km, ctx.dense_w, spec.ts)
    L = ctx._dense_G * Kz[None, :]
    S = np.max(np.abs(1.0 / (1.0 + L)), axis=1)
    T = np.max(np.abs(L / (1.0 + L)), axis=1)
    if not stable:
        k = int(np.argmax(rho))
        wc = WorstCase(math.inf, pts[k].name, math.nan, math.inf, pts[k].name, math.inf, 0.0, 0.0, 0.0,
                       float(np.max(rho)), False, len(pts), ctx.certify_grid)
        return wc, tuple((p.name, float(r), math.inf, math.inf, math.inf) for p, r in zip(ctx.cases, rho))
    table = []
    ks_nom = math.nan
    exact = {}
    for i, p in enumerate(ctx.cases):
        s, fs, t, M = _exact_plant(p, Kd, ctx)
        ks, _ = ctx.hinf(M[2, 0])
        if i == 0:
            ks_nom = ks
        exact[i] = (s, fs, t)
        table.append((p.name, float(rho[i]), s, t, ks))
    order = np.argsort(-S)
    for i in order[:top]:
        if i not in exact:
            s, fs, t, _ = _exact_plant(pts[i], Kd, ctx)
            exact[int(i)] = (s, fs, t)
    s_seen, t_seen = [], []   # (value, name) in a fixed order: load cases, grid, local search
    for i in range(len(pts)):
        s, fs, t = exact.get(i, (float(S[i]), math.nan, float(T[i])))
        s_seen.append((s, pts[i].name))
        t_seen.append((t, pts[i].name))
    n_points = len(pts)
    if local_search:
        starts = [pts[i].point for i in order[:2] if pts[i].role == "box"]
        for m0, h0 in starts:
            found = _box_local_search(ctx, Km, m0, h0)
            if found is None:
                continue
            (m, h), n_eval = found
            n_points += n_eval
            p = ctx.plant_at(m, h)
            Ap = _loop_A(p.A, p.B, p.C, Km)
            r = float(np.max(np.abs(np.linalg.eigvals(Ap))))
            if not is_stable(Ap, spec.ts):
                wc = WorstCase(math.inf, p.name, math.nan, math.inf, p.name, ks_nom, 0.0, 0.0, 0.0, r,
                               False, n_points, ctx.certify_grid)
                return wc, tuple(table)
            s, fs, t, _ = _exact_plant(p, Kd, ctx)
            s_seen.append((s, p.name))
            t_seen.append((t, p.name))
    s_best, t_best = _tied_worst(s_seen), _tied_worst(t_seen)
    worst_p = next((p for p in pts if p.name == s_best[1]), None) or _plant_by_name(ctx, s_best[1])
    # where ||S||inf is attained: the lowest of the peaks that tie with it (a minimax design
    # equalises its peaks; which one a computation finds is decided by rounding)
    fs, _ = peak_frequency(closed_loop_system(_plant_ss(worst_p, spec.ts), Kd)[1, 0], s_best[0], DESIGN_RTOL)
    s_best = (s_best[0], s_best[1], fs)
    dm_c, dm_b = _disk_margins(worst_p, Kd, spec.ts, ctx.dense_w) if margins else (math.nan, math.nan)
    wc = WorstCase(float(s_best[0]), s_best[1], float(s_best[2]), float(t_best[0]), t_best[1], float(ks_nom),
                   1.0 / float(s_best[0]), dm_c, dm_b, float(np.max(rho)), stable, n_points, ctx.certify_grid)
    return wc, tuple(table)


#: Relative accuracy of an exactly re-evaluated ||KS||inf (:func:`derive.lti.hinf_norm` runs at
#: rtol 1e-9; the design holds its steps to ks_max (1 - 1e-4), so a certified value above
#: ks_max (1 + BUDGET_RTOL) is a real violation, not rounding).
BUDGET_RTOL = 1e-6


def meets_budget(ks, ks_max):
    """The one budget rule: whether ``||KS||inf <= ks_max`` holds, rounding-level excess (within
    :data:`BUDGET_RTOL`) counted as met (:func:`derive.lti.rounding.decide_at_most`)."""
    return decide_at_most(ks, ks_max, BUDGET_RTOL) != FAILS


def _tied_worst(seen):
    """``(value, name)``: the largest value, named by the first entry (in the given fixed order) whose
    value ties with it within :data:`derive.lti.rounding.DESIGN_RTOL` (the tie rule: two plants
    whose norms a designed controller equalises are not told apart by rounding)."""
    top = max(v for v, _ in seen)
    return top, seen[first_tied_max([v for v, _ in seen], DESIGN_RTOL)][1]


def _plant_by_name(ctx, name):
    """A plant the context has built (load case, design or dense point, local-search point)."""
    return ctx.named[name]


def _disk_margins(p, Kd, ts, w):
    """python-control's disk margin of skew +1 (= 1/||S||inf, on the grid w) and the exact balanced
    disk margin (skew 0, :func:`derive.lti.disk_margin`) of L = G_d K_d on plant p."""
    G = _plant_ss(p, ts)
    w = np.asarray(w)[np.asarray(w) < math.pi / ts][::3]
    dm1 = float(ct.disk_margins(ct.series(Kd, G), w, skew=1.0)[0])
    return dm1, float(disk_margin(G, Kd, skew=0.0))


def _box_local_search(ctx, Km, m0, h0):
    """Bounded Powell search for the largest grid ||S|| over the continuous box, from (m0, h0)."""
    (m_lo, m_hi), (h_lo, h_hi) = ctx.box.bounds
    Kz = _response(*Km, ctx.dense_w, ctx.spec.ts)
    count = [0]
    values = {}         # per plant: the box points the search visits map onto few named plants

    def neg_s(v):
        m = min(max(v[0], m_lo), m_hi)
        h = min(max(v[1], h_lo), h_hi)
        p = ctx.plant_at(m, h)
        count[0] += 1
        hit = values.get(p.name)
        if hit is None:
            if not is_stable(_loop_A(p.A, p.B, p.C, Km), ctx.spec.ts):
                hit = -1e6
            else:
                L = ctx.dense_responses((p,))[0] * Kz
                hit = -float(np.max(np.abs(1.0 / (1.0 + L))))
            values[p.name] = hit
        return hit

    r = scipy.optimize.minimize(neg_s, [m0, h0], method="Powell",
                                bounds=[(m_lo, m_hi), (h_lo, h_hi)],
                                options={"maxfev": 24, "xtol": 1e-3, "ftol": 1e-4})
    return (float(min(max(r.x[0], m_lo), m_hi)), float(min(max(r.x[1], h_lo), h_hi))), count[0]


# --------------------------------------------------------------------------- the design

@dataclass(frozen=True)
class SampledDesign:
    """One certified design of the deployed loop at one effort budget.

    ``controller``: the continuous K(s) (U = K (r - alpha)); ``discrete``: K_d
    (``control.sample_system`` of it, dt = Ts); ``worst_case``: the
    certificate (:class:`WorstCase`); ``meets_budget``: nominal exact
    ||KS||inf <= ``ks_max`` (:func:`meets_budget`); ``cases``: per-load-case rows
    (name, rho, S_inf, T_inf, KS_inf); ``design_value``: the optimiser's grid
    value of the worst ||S|| over the design plants.
    """

    controller: ct.StateSpace
    discrete: ct.StateSpace
    spec: SampledSpec
    order: int
    structure: str
    ks_max: float
    worst_case: WorstCase
    meets_budget: bool
    cases: tuple
    design_value: float
    design_points: tuple
    theta: tuple
    elapsed: float
    history: tuple = field(default_factory=tuple)

    @property
    def certified(self):
        return bool(self.worst_case.stable and self.meets_budget and math.isfinite(self.worst_case.S_inf))


def _plant_responses(plants, w, ts):
    A, B, C = (np.array([getattr(p, k) for p in plants]) for k in "ABC")
    return _response(A, B, C, np.zeros((1, 1)), w, ts)


def _rows(ctx, theta, w, G):
    """log|S| on every design plant (responses G) and log|KS| on the nominal one (row 0), with gradients."""
    K, dK = ctx.controller_response(theta, w)
    one = 1.0 + G * K[None, :]
    a2 = np.abs(one) ** 2
    logS = -np.log(np.abs(one))
    gS = -np.real(np.conj(one)[:, :, None] * G[:, :, None] * dK[None]) / a2[:, :, None]
    logKS = np.log(np.abs(K)) + logS[0]
    gKS = np.real(np.conj(K)[:, None] * dK) / (np.abs(K) ** 2)[:, None] + gS[0]
    return logS.ravel(), gS.reshape(-1, theta.size), logKS, gKS


def _theta_scale(theta):
    """The solver's scale of the coefficients: |theta_i| + 1e-2 max(1, max |theta|)."""
    theta = np.asarray(theta, float)
    return np.abs(theta) + 1e-2 * max(1.0, float(np.max(np.abs(theta))))


def _corrected_budget(budget, ks_certified, ks_max):
    """The grid budget lowered by the certified excess of ||KS||inf over ks_max (less 1e-4): the
    grid missed part of the ||KS|| peak."""
    return budget * ks_max / ks_certified * (1 - 1e-4)


#: Rows of the convergence stage's SLSQP programs (:func:`_slsqp` with ``generate``): |S| within
#: this factor of the worst, |KS| within it of the budget, at the point the program starts from
#: and at every solution it returns.  Whatever the band, a program that stops on no new rows
#: solves the whole grid's program; the band sets how many rows each solve carries, and the cost
#: of an SLSQP iteration grows with them.  A minimax design flattens |S| over much of the axis: on
#: the own vehicle's front the programs carried on average 8,513 of the grid's 12,632 |S| rows at
#: 1.5, and 1,122 at 1.1.  Measured on the front of the shipped files' vehicles (one job,
#: this project's machine): 11.9-12.6 s at 1.5, 10.5-11.1 s at 1.2, 9.5-9.6 s at 1.1, 12.6 s at
#: 1.05 (the own vehicle's example); 13.8-15.7, 13.8, 12.4-12.8 and 12.1 s (the paper's).  At 1.1
#: no program needed more than two row sets, and the fronts' certified figures moved by at most
#: 1.2e-6 relative against 1.5 (the recommendation's by 3e-8).
ROW_BAND = 1.1
#: At most this many row sets are solved in one such program: each adds the rows its solution
#: brought within :data:`ROW_BAND`, until none is new.
ROW_GENERATIONS = 8


def _slsqp(ctx, theta0, w, ks_max, maxiter=150, band=math.log(4.0), generate=False):
    """One SLSQP solve on grid w; returns the best strictly stable iterate meeting the grid budget.

    Rows of |S| more than a factor exp(``band``) below the current worst are
    left out of this solve (the caller refines and re-solves).

    ``generate=True`` (the convergence stage, which starts next to its solution): the program
    holds the rows near the active set only, |S| rows within a factor :data:`ROW_BAND` of the
    worst and |KS| rows within it of the budget; when the solution brings rows outside the set
    within that band, they join it and the program is solved again from there (constraint
    generation, at most :data:`ROW_GENERATIONS` sets).  When it stops on no new rows, every row
    left out lies more than the band below the solution's worst (or its budget), so the result
    solves the program of the whole grid, at a cost that grows with the active rows rather than
    with the grid (the grid grows with every refinement).  Either way the value returned is the
    iterate's worst over the whole grid, and its budget is checked on every row.  Far from a
    solution (the descent from seeds) the few rows let one solve step much further than the whole
    program would, into another local optimum (seen: 10.30 instead of 2.857 at Ts = 5 ms): there
    every row within ``band`` is kept.
    """
    plants = list(ctx.design)
    G = _plant_responses(plants, w, ctx.spec.ts)
    theta0 = np.asarray(theta0, float)
    npar = theta0.size
    scale = _theta_scale(theta0)
    lks = math.log(ks_max * (1 - 1e-4))
    lrho = -STABILITY_RATE * ctx.spec.ts
    cache = {}
    sel = {}

    def ev(zv):
        key = zv[:npar].tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _rows(ctx, zv[:npar] * scale, w, G)
        return cache[key]

    def th(zv):
        return zv[:npar] * scale

    def c_s(zv):
        return zv[-1] - ev(zv)[0][sel["s"]]

    def c_s_jac(zv):
        g = ev(zv)[1][sel["s"]]
        return np.hstack([-g * scale[None, :], np.ones((g.shape[0], 1))])

    def c_ks(zv):
        return lks - ev(zv)[2][sel["ks"]]

    def c_ks_jac(zv):
        g = ev(zv)[3][sel["ks"]]
        return np.hstack([-g * scale[None, :], np.zeros((g.shape[0], 1))])

    def c_rho(zv):
        return lrho - np.log(ctx.radii(th(zv), plants))

    def c_rho_jac(zv):
        base = c_rho(zv)
        J = np.zeros((base.size, zv.size))
        for j in range(npar):
            zp = np.array(zv, float)
            zp[j] += 1e-7
            J[:, j] = (c_rho(zp) - base) / 1e-7
        return J

    def near(zv):
        lS, _, lK, _ = ev(zv)
        if not generate:
            return np.flatnonzero(lS >= float(np.max(lS)) - band), np.arange(lK.size)
        b = math.log(ROW_BAND)
        return (np.flatnonzero(lS >= float(np.max(lS)) - b),
                np.flatnonzero(lK >= min(lks, float(np.max(lK))) - b))

    z = np.concatenate([theta0 / scale, [0.0]])
    z[-1] = float(np.max(ev(z)[0]))
    sel["s"], sel["ks"] = near(z)
    best = [None, math.inf]

    def consider(zv):
        t_ = th(zv)
        hit = cache.get(zv[:npar].tobytes())        # the iterate's rows, when the solver has just evaluated them
        lS, _, lK, _ = hit if hit is not None else _rows(ctx, t_, w, G)
        if np.max(lK) > math.log(ks_max) or np.any(np.log(ctx.radii(t_, plants)) > 0.5 * lrho):
            return
        v = float(np.max(lS))
        if v < best[1]:
            best[0], best[1] = t_.copy(), v

    consider(z)
    for _ in range(ROW_GENERATIONS):
        res = scipy.optimize.minimize(lambda zv: zv[-1], z, jac=lambda zv: np.eye(zv.size)[-1], method="SLSQP",
                                      constraints=[{"type": "ineq", "fun": c_s, "jac": c_s_jac},
                                                   {"type": "ineq", "fun": c_ks, "jac": c_ks_jac},
                                                   {"type": "ineq", "fun": c_rho, "jac": c_rho_jac}],
                                      options={"maxiter": maxiter, "ftol": 1e-9}, callback=consider)
        consider(res.x)
        if not generate or not np.all(np.isfinite(res.x)):
            break
        s_new, ks_new = near(res.x)
        s_add, ks_add = np.setdiff1d(s_new, sel["s"]), np.setdiff1d(ks_new, sel["ks"])
        if s_add.size == 0 and ks_add.size == 0:
            break
        sel["s"], sel["ks"] = np.union1d(sel["s"], s_add), np.union1d(sel["ks"], ks_add)
        z = np.array(res.x, float)
        z[-1] = max(z[-1], float(np.max(ev(z)[0][sel["s"]])))
    return best[0], best[1]


#: Relative offsets of the grid points added around each peak frequency (:func:`_refine`).  A peak
#: that moved by a relative delta since it was located is sampled within delta + 1e-3 of its
#: frequency; the grid value is then below the peak by about (delta w)^2 |S''| / 2, so the grid's
#: value of a converged design is its exact worst case (the paper's front: worst-case ||S|| within
#: 1e-8 between two BLAS kernels).
PEAK_NEIGHBOURS = (0.97, 0.99, 0.997, 0.999, 1.0, 1.001, 1.003, 1.01, 1.03)
#: The convergence stage (:func:`_converge`) stops when no coefficient moves by more than this,
#: relative to the solver's scale of the coefficients, between two rounds ...
CONVERGE_STEP = 1e-7
#: ... or after this many rounds.
CONVERGE_ROUNDS = 10
#: A certified worst case within this relative excess of the design's grid value agrees with it
#: (the grid misses a peak's top by about that much); beyond it, the worst point joins the design set.
CERTIFY_AGREEMENT = 2e-3


def _refine(ctx, theta, w):
    """Grid w plus the peak frequencies of |S| (every design plant) and |KS| (nominal).

    Peaks from :func:`derive.lti.hinf_norm` (without its cross-checks) and from the dense unit-circle
    grid, with neighbours (:data:`PEAK_NEIGHBOURS`).
    """
    K = controller_ss(theta, ctx.struct, ctx.w0)
    Km = _controller_matrices(K, ctx.spec)
    top = ctx.spec.nyquist * (1 - 1e-4)
    Kz, _ = ctx.controller_response(theta, ctx.dense_w)
    G = ctx.dense_responses(ctx.design)
    S = np.abs(1.0 / (1.0 + G * Kz[None, :]))
    KS = np.abs(Kz / (1.0 + G[0] * Kz))
    fs = list(ctx.dense_w[np.argmax(S, axis=1)]) + [float(ctx.dense_w[np.argmax(KS)])]
    Kd = ct.ss(*Km, dt=ctx.spec.ts)
    for i, p in enumerate(ctx.design):
        M = closed_loop_system(_plant_ss(p, ctx.spec.ts), Kd)
        # the peaks of S (0.0 when unstable: nothing to add) and of the nominal KS: only grid points,
        # the certificate decides on the cross-checked norms
        fs.append(ctx.hinf(M[1, 0], cross_check=False)[1])
        if i == 0:
            fs.append(ctx.hinf(M[2, 0], cross_check=False)[1])
    new = [w]
    for f in fs:
        if math.isfinite(f) and f > 0:
            new.append(np.clip(f * np.array(PEAK_NEIGHBOURS), 1e-3, top))
    return np.unique(np.concatenate(new))


def _converge(ctx, theta, w, budget):
    """(theta, grid value, grid, rounds): the design converged on its own peaks.

    Each round refines the grid at the current design's peaks (:func:`_refine`) and re-solves
    (:func:`_slsqp`), until no coefficient moves by more than :data:`CONVERGE_STEP` (relative to
    |theta_i| + 1e-2 max |theta|) or :data:`CONVERGE_ROUNDS` rounds.  The search before it stops
    on its value's progress (1e-4), which a flat optimum reaches far from its minimum; this stage
    stops on the coefficients, so two searches that reach the same valley end at the same design.
    """
    cur = np.asarray(theta, float)
    val = math.inf
    scale = _theta_scale(cur)
    for k in range(CONVERGE_ROUNDS):
        w = _refine(ctx, cur, w)
        new, v = _slsqp(ctx, cur, w, budget, generate=True)
        if new is None:
            break
        step = float(np.max(np.abs(new - cur) / scale))
        cur, val = new, v
        if step <= CONVERGE_STEP:
            return cur, val, w, k + 1
    return cur, val, w, CONVERGE_ROUNDS


def _seed_candidates(ctx):
    """Structured starting controllers from the plant's poles (continuous, state space).

    The nominal plant has one real unstable pole p and a slow stable pole r
    next to its zero at s = 0.  Parity interlacing asks for one real unstable
    controller pole, placed at c = 0.35 r; the lead zeros sit at r and at
    z2 = {0.5, 1, 2} p, the roll-off poles at f = {2, 4, 8} p (order 3: one
    more zero/pole pair at p / 4p).  The gain k is scanned on a log grid with
    either sign.
    """
    A, B, C = _continuous_plant(self_nominal(ctx))
    ev = np.linalg.eigvals(A)
    p = float(max(ev.real))
    stable = ev.real[ev.real < 0]
    r = float(-max(stable)) if stable.size else p / 50
    r = min(r, p / 5)
    c = 0.35 * r
    n = ctx.struct.order
    out = []
    for z2 in (0.5 * p, p, 2 * p):
        for f in (2 * p, 4 * p, 8 * p):
            if n == 1:
                zeros, poles = [-z2], [c]
            elif n == 2:
                zeros, poles = [-r, -z2], [-f, c]
            else:
                zeros, poles = [-r, -z2, -p], [-f, c, -4 * p]
            if ctx.struct.name == "pd":
                zeros = [-z2]
            K1 = ct.ss(ct.zpk(zeros, poles, 1.0))
            g = abs(complex(np.squeeze(K1(1j * p))))
            gp = abs(complex(ct.ss(A, B, C, 0)(1j * p).squeeze()))
            for k in np.geomspace(0.3, 30, 13) / (g * gp):
                for sign in (-1.0, 1.0):
                    out.append(ct.ss(K1.A, K1.B, sign * k * K1.C, sign * k * K1.D))
    return out


def self_nominal(ctx):
    return ctx.parameter_set.nominal


def initial_thetas(ctx, ks_max=None, count=3):
    """Starts for the design: the structured candidates of :func:`_seed_candidates` that are strictly
    stable on every design plant, best worst-case grid ||S|| first; those meeting ``ks_max`` on the
    grid come before the others."""
    G = _plant_responses(ctx.design, ctx.grid, ctx.spec.ts)
    lim = math.log(1 - 1e-9)
    scored = []
    for K in _seed_candidates(ctx):
        try:
            th = theta_from_ss(K, ctx.struct, ctx.w0)
        except InputError:
            continue
        if np.max(np.log(ctx.radii(th))) >= lim:
            continue
        lS, _, lK, _ = _rows(ctx, th, ctx.grid, G)
        over = 0.0 if ks_max is None else max(0.0, float(np.max(lK)) - math.log(ks_max))
        scored.append((over, float(np.max(lS)), len(scored), th))
    if not scored:
        raise InfeasibleError(f"sampled design ({ctx.spec.describe()}): no starting controller of order "
                              f"{ctx.struct.order} stabilises every discrete loop")
    scored.sort(key=lambda e: (e[0], e[1], e[2]))
    return [e[3] for e in scored[:count]]


def sampled_design(ctx, ks_max, theta0=None, n_seeds=2, rounds=4, max_added=3, verbose=False):
    """d = sampled_design(ctx, ks_max): the certified order-n design of the deployed loop at one budget.

    Minimises the worst-case discrete ||S||inf over ``ctx.design`` subject to
    the nominal ||KS||inf <= ``ks_max`` and strict stability, from
    ``theta0`` (a warm start, e.g. the previous point of a front) or from
    ``n_seeds`` seeds; then certifies (:func:`certify_sampled`).  When the
    certified worst point of the box lies off the design set and exceeds the
    design value, it is added to the design set and the design repeated (at
    most ``max_added`` times).  The best certified design is then converged on
    its own peaks at ``ks_max`` (:func:`_converge`) and certified again; the
    converged design is kept where it certifies within :data:`CERTIFY_AGREEMENT`
    of the one it started from.

    Raises
    ------
    InputError
        ``ks_max`` not above the nominal lower bound 1/|G_s(p_d)|.
    InfeasibleError
        no stabilising start, or no iterate meets the budget.
    """
    with single_blas_thread():
        return _sampled_design(ctx, ks_max, theta0, n_seeds, rounds, max_added, verbose)


def _sampled_design(ctx, ks_max, theta0, n_seeds, rounds, max_added, verbose):
    t0 = time.perf_counter()
    lb = ctx.lower_bounds
    try:
        ks_max = float(ks_max)
    except (TypeError, ValueError):
        raise InputError(f"ks_max: expected a number of V/rad but found {ks_max!r}") from None
    if not math.isfinite(ks_max) or ks_max <= lb.ks_nominal:
        raise InputError(f"ks_max: expected a budget above the lower bound ||KS||inf >= 1/|G_s(p)| = "
                         f"{lb.ks_nominal:.6g} V/rad of the nominal plant ({ctx.spec.describe()}) but "
                         f"found {ks_max!r}")
    starts = [np.asarray(theta0, float)] if theta0 is not None else initial_thetas(ctx, ks_max, n_seeds)
    history = []

    def descend(th, w, budget, n_rounds):
        # the grid returned is not refined at the last iterate: a later descent from it starts by
        # refining there (the same grid: a refinement adds the peaks of the current design plants,
        # which only grow in number, to the grid it is given)
        cur, val = th, math.inf
        w = _refine(ctx, th, w)
        for k in range(n_rounds):
            new, v = _slsqp(ctx, cur, w, budget)
            if new is None:
                break
            done = math.isfinite(val) and val - v < 1e-4
            cur, val = new, v
            history.append(math.exp(v))
            if done or k == n_rounds - 1:
                break
            w = _refine(ctx, cur, w)
        return cur, val, w

    best = None
    for th in starts:
        cur, val, w = descend(th, ctx.grid, ks_max, rounds)
        if math.isfinite(val) and (best is None or val < best[1]):
            best = (cur, val, w)
    if best is None:
        raise InfeasibleError(f"sampled design ({ctx.spec.describe()}, order {ctx.struct.order}): no "
                              f"strictly stable iterate met ||KS||inf <= {ks_max:g} V/rad")
    th, val, w = best
    budget = ks_max
    seen = []           # (certificate, table, theta, design value) of every candidate certified

    def good(wc):
        return wc.stable and meets_budget(wc.KS_inf, ks_max) and math.isfinite(wc.S_inf)

    for k in range(max_added + 1):
        wc, table = certify_sampled(controller_ss(th, ctx.struct, ctx.w0), ctx, margins=False)
        seen.append((wc, table, th, val))
        if k == max_added:
            break
        if wc.stable and not meets_budget(wc.KS_inf, ks_max):
            budget = _corrected_budget(budget, wc.KS_inf, ks_max)   # the grid missed part of the KS peak
        elif wc.stable and wc.S_inf <= math.exp(val) * (1 + CERTIFY_AGREEMENT):
            break
        else:
            worst = _plant_by_name(ctx, wc.S_plant)
            if worst.point and worst.name not in {p.name for p in ctx.design}:
                ctx.add_design_point(*worst.point)
            elif worst.role == "case" and worst.name not in {p.name for p in ctx.design}:
                ctx.design.append(worst)     # a binding load case outside the representative ones
        new, v, w = descend(th, w, budget, 2)
        if not math.isfinite(v):
            break
        th, val = new, v
    ok = [e for e in seen if good(e[0])]
    wc, table, th, val = min(ok, key=lambda e: e[0].S_inf) if ok else seen[-1]
    if good(wc):
        # converge on the design's own peaks at the requested budget (not the certificate loop's
        # corrected one, which its path decides), and keep the result where it certifies no worse
        # than CERTIFY_AGREEMENT allows; a grid that missed part of the ||KS|| peak gets the
        # certificate loop's budget correction, once
        conv_budget = ks_max
        for _ in range(2):
            th2, v2, w, _n = _converge(ctx, th, w, conv_budget)
            if not math.isfinite(v2):
                break
            wc2, table2 = certify_sampled(controller_ss(th2, ctx.struct, ctx.w0), ctx, margins=False)
            if good(wc2):
                if wc2.S_inf <= wc.S_inf * (1 + CERTIFY_AGREEMENT):
                    wc, table, th, val = wc2, table2, th2, v2
                break
            if not (wc2.stable and not meets_budget(wc2.KS_inf, ks_max)):
                break
            conv_budget = _corrected_budget(conv_budget, wc2.KS_inf, ks_max)
    K = controller_ss(th, ctx.struct, ctx.w0)
    if wc.stable:
        dm_c, dm_b = _disk_margins(_plant_by_name(ctx, wc.S_plant), discrete_controller(K, ctx.spec), ctx.spec.ts,
                                   ctx.dense_w)
        wc = replace(wc, disk_margin_control=dm_c, balanced_disk_margin=dm_b)
    if verbose:
        from derive.io import progress
        progress(f"sampled design order {ctx.struct.order} at ||KS|| <= {ks_max:g}: worst ||S|| "
                 f"{wc.S_inf:.4f} ({wc.S_plant}), nominal ||KS|| {wc.KS_inf:.1f}")
    return SampledDesign(controller=K, discrete=discrete_controller(K, ctx.spec), spec=ctx.spec,
                         order=ctx.struct.order, structure=ctx.struct.name, ks_max=ks_max, worst_case=wc,
                         meets_budget=meets_budget(wc.KS_inf, ks_max), cases=table,
                         design_value=float(math.exp(val)), design_points=tuple(p.name for p in ctx.design),
                         theta=tuple(float(v) for v in th), elapsed=time.perf_counter() - t0,
                         history=tuple(history))


def theta_of(K, ctx):
    """theta of a continuous controller of the context's structure (warm start)."""
    return theta_from_ss(K, ctx.struct, ctx.w0)
