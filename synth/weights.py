"""Mixed-sensitivity weights and the generalised plant shared by every synthesis route.

The design problem is the S/KS/T mixed-sensitivity problem

    minimise  gamma = || [W_S S ; W_KS K S ; W_T T] ||inf

for the loop U = K (r - alpha) (negative feedback, L = G K), with
S = 1/(1 + G K), T = G K S.  The weights come from a few physical knobs
(:class:`MixedSensitivityWeights`, built by :func:`default_weights` or
:func:`make_weights`) and are normalised so that gamma < 1 means every
specification is met.

Weights and their knobs
-----------------------
W_S (disturbance rejection).  S(0) = 1 (plant zero at s = 0) and S(inf) = 1
(relative degree 2) for EVERY stabilising controller, so W_S must be small at
both ends: a band-pass

    W_S(s) = (1/M_s) (1 + s/w_lo)(1 + s/(A w_hi)) / ((1 + s/(A w_lo))(1 + s/w_hi))

with |W_S(0)| = |W_S(inf)| = 1/M_s (caps the peak |S| at M_s, the
``peak_sensitivity``) and |W_S| ~ A/M_s in the band [A w_lo, w_hi]
(``sensitivity_band``, ``disturbance_attenuation``): there |S| <= M_s/A.
A weight with |W_S(0)| >= 1 is rejected (:class:`AssumptionError`).

W_KS (control effort and sensor noise).  A tilt disturbance of size
``tilt_scale`` [rad] must not ask for more than U_max [V] (parameter set),
so the low-frequency level is tilt_scale/U_max [rad/V].  Above
``noise_rolloff_frequency`` the weight rises by ``noise_rolloff_gain`` so that
K rolls off against tilt-sensor noise.  W_KS is biproper (never zero on the
imaginary axis), which is what keeps the Riccati assumptions (A2)-(A3) true
although G has a zero at s = 0: P12 = [-W_S G; W_KS; W_T G] has rank 1 at
every frequency because its second entry never vanishes.  Since
||KS||inf >= 860 V/rad for the nominal plant (:mod:`synth.analysis`),
gamma >= |W_KS(p)| * 860; a tilt scale of 0.01 rad would cost
gamma >= 0.57 from this bound alone: the motor cannot reject a tilt
disturbance much above 15 V / 860 V/rad = 0.017 rad.

W_T (robust stability).  First-order W_T = r0 (1 + s/w1)/(1 + s/w2) fitted so
that |W_T(jw)| >= ``uncertainty_margin`` * max_i |G_i(jw)/G_0(jw) - 1| over
the load cases of the parameter set on a frequency grid: r0 is the margin
times the largest spread (0.60 for the paper's cases, at high frequency,
where the load changes the numerator gain), HF level ``unmodelled_gain`` and
|W_T(j unmodelled_frequency)| = 1 (unmodelled actuator/sensor dynamics
reach 100 % there).  ||W_T T||inf < 1 then guarantees stability of every load
case (multiplicative uncertainty).  T(p) = 1 at the unstable pole p, so
gamma >= |W_T(p)|; a W_T with |W_T(p)| >= 1 is rejected.

With the default knobs the optimal gamma for the nominal plant is about 1.02
(measured by :mod:`synth.riccati` and :mod:`synth.lmi`): robust stability for
the disc that covers the load cases (||T|| <~ 1.5), |S| <= 2 and 7500 V/rad
at low frequency are just not all reachable together.  The binding channel
is W_T T.

References
----------
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed. (2005),
sections 2.8 (mixed sensitivity), 7.4 (multiplicative uncertainty weights).
python-control ``augw`` (the generalised plant is built by it).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np

from derive.checks import positive_number
from derive.errors import AssumptionError, InputError, SystemTypeError
from derive.linearize import linear_plant
from derive.lti import as_siso, closed_loop_matrix, closed_loop_system

from .analysis import performance_limits

__all__ = ["MixedSensitivityWeights", "WeightKnobs", "default_weights", "make_weights",
           "fit_uncertainty_weight", "generalized_plant", "weighted_objective",
           "check_weights_feasible", "multiplicative_spread", "lower_lft_matrix", "FREQUENCY_GRID"]

FREQUENCY_GRID = np.logspace(-3, 4, 400)


@dataclass(frozen=True)
class WeightKnobs:
    """The physical knobs the weights are built from (all documented defaults).

    Attributes
    ----------
    peak_sensitivity : float
        M_s, allowed ||S||inf (2.0: gain margin >= 2, phase margin >= 29 deg).
    sensitivity_band : (float, float)
        (w_lo, w_hi) rad/s of the disturbance-rejection band (0.5, 10.0).
    disturbance_attenuation : float
        A: in the band |S| <= M_s/A (default 1.5, i.e. |S| <= 1.33).
    tilt_scale : float
        Tilt disturbance [rad] that may use the full U_max (0.002 rad, i.e. an
        allowance of 7500 V/rad at low frequency; the minimum is 860 V/rad).
    u_max : float or None
        Motor voltage limit [V]; None takes ``U_max`` of the parameter set (15 V).
    noise_rolloff_frequency : float
        rad/s above which the effort weight rises (200 rad/s).
    noise_rolloff_gain : float
        factor by which the effort weight rises at high frequency (10).
    drift_frequency : float
        rad/s below which the effort weight rises again (0.1 rad/s): a
        low-frequency voltage only spins the flywheel up (it cannot hold a
        torque), so slow effort is penalised too.  Without it the optimum
        puts the controller's unstable pole next to the plant zero at s = 0,
        with a closed-loop pole at ~-0.006 and an ill-conditioned problem.
    drift_gain : float
        factor of that low-frequency rise (10).
    uncertainty_margin : float
        cover factor over the load-case spread (1.05).
    unmodelled_frequency : float
        rad/s where the relative uncertainty reaches 100 % (1000 rad/s: motor
        electrical time constant and tilt-sensor filter, not in the model).
    unmodelled_gain : float
        HF level of W_T (2.0).
    """

    peak_sensitivity: float = 2.0
    sensitivity_band: tuple = (0.5, 10.0)
    disturbance_attenuation: float = 1.5
    tilt_scale: float = 0.002
    u_max: object = None
    noise_rolloff_frequency: float = 200.0
    noise_rolloff_gain: float = 10.0
    drift_frequency: float = 0.1
    drift_gain: float = 10.0
    uncertainty_margin: float = 1.05
    unmodelled_frequency: float = 1000.0
    unmodelled_gain: float = 2.0

    def as_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class MixedSensitivityWeights:
    """Frozen S/KS/T weights (SISO ``control.StateSpace``, stable, biproper).

    Attributes
    ----------
    W_S, W_KS, W_T : control.StateSpace
    knobs : WeightKnobs
        The knobs they were built from (for metadata / reproduction).
    u_max : float
        The voltage limit used [V].
    spread : tuple of float
        max_i |G_i/G_0 - 1| on :data:`FREQUENCY_GRID` (empty when no load cases).
    """

    W_S: ct.StateSpace
    W_KS: ct.StateSpace
    W_T: ct.StateSpace
    knobs: WeightKnobs = field(default_factory=WeightKnobs)
    u_max: float = 15.0
    spread: tuple = ()

    def to_dict(self):
        """Knobs and weight zpk data, JSON-ready (for controller metadata)."""
        def zpk(w):
            return {"poles": [complex(p) for p in w.poles()], "zeros": [complex(z) for z in w.zeros()],
                    "dc_gain": float(np.real(w(0.0))), "hf_gain": float(np.asarray(w.D)[0, 0])}
        return {"knobs": self.knobs.as_dict(), "u_max": self.u_max,
                "W_S": zpk(self.W_S), "W_KS": zpk(self.W_KS), "W_T": zpk(self.W_T)}


def _lead_lag(k, w_zero, w_pole):
    """k (1 + s/w_zero)/(1 + s/w_pole) as StateSpace."""
    return ct.ss(ct.tf([k / w_zero, k], [1.0 / w_pole, 1.0]))


def _positive(name, value):
    return positive_number(value, f"weight knob {name}")


def multiplicative_spread(plants, omega=FREQUENCY_GRID):
    """spread = multiplicative_spread([G0, G1, ...])

    max_i |G_i(jw)/G_0(jw) - 1| on ``omega`` (G_0 the first, nominal plant).
    """
    plants = list(plants)
    for i, G in enumerate(plants):
        as_siso(G, f"plant {i}")
    if len(plants) < 2:
        return np.zeros_like(omega)
    f0 = plants[0].frequency_response(omega).complex.reshape(-1)
    out = np.zeros(omega.size)
    for G in plants[1:]:
        fi = G.frequency_response(omega).complex.reshape(-1)
        out = np.maximum(out, np.abs(fi / f0 - 1.0))
    return out


def fit_uncertainty_weight(spread, omega=FREQUENCY_GRID, margin=1.1, unmodelled_frequency=100.0,
                           unmodelled_gain=2.0):
    """W_T = fit_uncertainty_weight(spread, omega)

    First-order W_T = r0 (1 + s/w1)/(1 + s/w2) with the flat level
    r0 = margin * max(spread) (T(0) = 0 for this plant because of its zero at
    s = 0, so a lower DC level would buy nothing), HF level
    r_inf = unmodelled_gain, w2 = w1 r_inf/r0, and w1 chosen so that
    |W_T(j unmodelled_frequency)| = 1.  |W_T| is increasing in omega, hence
    |W_T| >= r0 >= margin * spread everywhere on the grid (checked).
    """
    spread = np.asarray(spread, float)
    need = margin * spread
    r0 = max(float(np.max(need)), 1e-6)
    r_inf = float(unmodelled_gain)
    if not r0 < 1.0 < r_inf:
        raise AssumptionError(f"W_T fit: expected margin*max spread < 1 < unmodelled_gain but found "
                              f"{r0:.4g} and {r_inf:.4g} (a relative uncertainty >= 1 at every frequency "
                              f"cannot be robustly stabilised)")
    # |W_T(jw_u)|^2 = r0^2 (1 + x^2)/(1 + (x r0/r_inf)^2) = 1 with x = w_u/w1
    x = math.sqrt((1.0 - r0 ** 2) / (r0 ** 2 - (r0 / r_inf) ** 2))
    w1 = unmodelled_frequency / x
    W_T = _lead_lag(r0, w1, w1 * r_inf / r0)
    mag = np.abs(W_T.frequency_response(omega).complex.reshape(-1))
    if np.any(mag < need * (1 - 1e-9)):
        raise AssumptionError("W_T fit: the weight does not cover the load-case spread")
    return W_T


def _effort_weight(knobs, u_max):
    """W_KS of :func:`make_weights`: tilt_scale/U_max with a noise roll-off and a drift gain."""
    tilt = _positive("tilt_scale", knobs.tilt_scale)
    wn = _positive("noise_rolloff_frequency", knobs.noise_rolloff_frequency)
    gn = _positive("noise_rolloff_gain", knobs.noise_rolloff_gain)
    wd = _positive("drift_frequency", knobs.drift_frequency)
    gd = _positive("drift_gain", knobs.drift_gain)
    if not wd < wn:
        raise InputError(f"weight knobs: expected drift_frequency < noise_rolloff_frequency but found "
                         f"{wd:g} >= {wn:g}")
    # (s + gd wd)/(s + wd): gain gd at DC, 1 above wd
    return ct.ss(_lead_lag(tilt / u_max, wn, wn * gn) * _lead_lag(gd, gd * wd, wd))


def make_weights(plants, knobs=None, u_max=15.0, omega=FREQUENCY_GRID):
    """weights = make_weights([G0, G1, ...], knobs, u_max)

    Build :class:`MixedSensitivityWeights` from :class:`WeightKnobs` and the
    nominal plant ``plants[0]`` followed by the load-case plants (used only
    for the W_T fit).  Checks the weights against the performance limits of
    ``plants[0]`` (:func:`check_weights_feasible`).
    """
    knobs = knobs or WeightKnobs()
    if not isinstance(knobs, WeightKnobs):
        raise SystemTypeError(f"expected WeightKnobs but found {type(knobs).__name__}")
    Ms = _positive("peak_sensitivity", knobs.peak_sensitivity)
    try:
        w_lo, w_hi = (float(v) for v in knobs.sensitivity_band)
    except (TypeError, ValueError):
        raise InputError(f"weight knob sensitivity_band: expected (w_lo, w_hi) but found "
                         f"{knobs.sensitivity_band!r}") from None
    _positive("sensitivity_band[0]", w_lo)
    _positive("sensitivity_band[1]", w_hi)
    A = _positive("disturbance_attenuation", knobs.disturbance_attenuation)
    if not A * w_lo < w_hi:
        raise InputError(f"weight knobs: expected disturbance_attenuation*w_lo < w_hi but found "
                         f"{A:g}*{w_lo:g} >= {w_hi:g}")
    u_max = _positive("u_max", knobs.u_max if knobs.u_max is not None else u_max)
    margin = _positive("uncertainty_margin", knobs.uncertainty_margin)
    wu = _positive("unmodelled_frequency", knobs.unmodelled_frequency)
    gu = _positive("unmodelled_gain", knobs.unmodelled_gain)

    W_S = ct.ss(_lead_lag(1.0 / Ms, w_lo, A * w_lo) * _lead_lag(1.0, A * w_hi, w_hi))
    W_KS = _effort_weight(knobs, u_max)
    spread = multiplicative_spread(plants, omega)
    W_T = fit_uncertainty_weight(spread, omega, margin, wu, gu)
    weights = MixedSensitivityWeights(W_S=W_S, W_KS=W_KS, W_T=W_T, knobs=knobs, u_max=u_max,
                                      spread=tuple(float(v) for v in spread))
    check_weights_feasible(plants[0], weights)
    return weights


def default_weights(parameter_set, knobs=None):
    """weights = default_weights(load_parameters())

    Weights for a :class:`derive.params.ParameterSet`: its nominal case
    defines G_0 and U_max, all its load cases the uncertainty weight W_T.
    """
    cases = getattr(parameter_set, "cases", None)
    if not cases:
        raise SystemTypeError(f"expected a ParameterSet with load cases but found "
                              f"{type(parameter_set).__name__}")
    plants = [linear_plant(c.parameters, c.name).ss for c in cases]
    u_max = float(cases[0].parameters.U_max)
    try:
        return make_weights(plants, knobs, u_max=u_max)
    except AssumptionError as exc:
        hint = _flywheel_inertia_hint(cases[0].parameters, knobs, str(exc))
        if not hint:
            raise
        raise AssumptionError(f"{exc}; {hint}") from None


def _effort_ratio(params, W_KS):
    """max over the unstable poles p of |W_KS(p)| / |G_s(p)| for the plant of ``params``."""
    lim = performance_limits(linear_plant(params).ss)
    return max((abs(complex(W_KS(p))) / abs(gs) for p, gs in zip(lim.unstable_poles, lim.stable_version_at_poles)),
               default=0.0)


def _flywheel_inertia_hint(nominal, knobs, message):
    """The flywheel inertia I_f that would bring the effort bound below 1 ("" when none does, or not the cause).

    As I_f -> 0 the flywheel stores no momentum: its motor pole k T_m T_e E/(I_f R (E - I_f))
    moves out, |G_s(p)| at the unstable pole falls like I_f and the minimal effort
    ||KS||inf >= 1/|G_s(p)| grows without bound.  Found by bisection in log I_f, with the
    weights of the file's vehicle and its other parameters unchanged.
    """
    if "W_KS(" not in message:
        return ""
    knobs = knobs or WeightKnobs()
    W_KS = _effort_weight(knobs, knobs.u_max if knobs.u_max is not None else float(nominal.U_max))
    # up to a flywheel 1000 times the rest of the vehicle's inertia E - I_f about the wheel axis
    lo, hi = math.log10(nominal.I_f), math.log10(nominal.E - nominal.I_f) + 3
    if hi <= lo:
        return ""
    try:
        if _effort_ratio(nominal.replace(I_f=10 ** hi), W_KS) >= 1.0:
            return ""
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _effort_ratio(nominal.replace(I_f=10 ** mid), W_KS) >= 1.0:
                lo = mid
            else:
                hi = mid
    except (ValueError, ArithmeticError):
        return ""
    return (f"or, with the other parameters as given, a flywheel inertia I_f >= {10 ** hi:.3g} kg m^2 (parameter "
            f"I_f = {nominal.I_f:.3g} kg m^2: a small flywheel stores little momentum, its motor pole "
            f"k T_m T_e E/(I_f R (E - I_f)) moves out and |G_s(p)| falls)")


def gamma_lower_bounds(G, weights):
    """bounds = gamma_lower_bounds(G, weights): dict name -> lower bound on gamma.

    Every stabilising K has gamma >= each entry:
    |W_S(0)| (if G(0) = 0, S(0) = 1), |W_S(inf)| (strictly proper G),
    |W_T(p)| (T(p) = 1), |W_KS(p)| / |G_s(p)| (minimal effort).
    """
    lim = performance_limits(G)
    out = {}
    if lim.sensitivity_at_zero_frequency is not None:
        out["W_S(0) * S(0)"] = abs(complex(weights.W_S(0.0)))
    if abs(float(np.asarray(G.D)[0, 0])) == 0.0:
        out["W_S(inf) * S(inf)"] = abs(float(np.asarray(weights.W_S.D)[0, 0]))
    for p, gs in zip(lim.unstable_poles, lim.stable_version_at_poles):
        out[f"W_T(p={p.real:.4g}) * T(p)"] = abs(complex(weights.W_T(p)))
        out[f"W_KS(p={p.real:.4g}) / |G_s(p)|"] = abs(complex(weights.W_KS(p))) / abs(gs)
    return out


def check_weights_feasible(G, weights, gamma_max=1.0):
    """check_weights_feasible(G, weights)

    Raise :class:`AssumptionError` (with the numbers) when a performance limit
    forces gamma >= ``gamma_max`` for every stabilising controller, e.g. a W_S
    with DC gain >= 1 although S(0) = 1.
    """
    bad = {k: v for k, v in gamma_lower_bounds(G, weights).items() if v >= gamma_max}
    if bad:
        txt = "; ".join(f"{k} = {v:.4g}" for k, v in bad.items())
        hint = ""
        if any(k.startswith("W_KS") for k in bad):
            hint = (f"; the effort bound comes from U_max = {weights.u_max:.4g} V (parameter U_max: W_KS ~ "
                    f"tilt_scale/U_max), so a larger U_max, or a smaller tilt_scale, is needed")
        raise AssumptionError(f"weights infeasible: every stabilising controller has gamma >= "
                              f"{max(bad.values()):.4g} >= {gamma_max:g} because {txt} "
                              f"(S(0) = 1 from the zero at s = 0, T(p) = 1 at the unstable pole, "
                              f"||KS|| >= 1/|G_s(p)|); expected each below {gamma_max:g}{hint}")


def generalized_plant(G, weights):
    """P = generalized_plant(G, weights)

    Generalised plant of the S/KS/T problem (python-control ``augw``):
    inputs [w, u] (exogenous w first, control u last), outputs
    [z_S, z_KS, z_T, y] with e = y = w - G u, z_S = W_S e, z_KS = W_KS u,
    z_T = W_T G u.  With u = K y this is exactly U = K (r - alpha) for w = r,
    and the lower LFT is [W_S S; W_KS K S; W_T T] (see
    :func:`weighted_objective`).  States (``augw``'s order): W_S, W_KS, W_T,
    then the plant.
    """
    as_siso(G, "G")
    if not isinstance(weights, MixedSensitivityWeights):
        raise SystemTypeError(f"expected MixedSensitivityWeights but found {type(weights).__name__}")
    with warnings.catch_warnings():
        # python-control 0.10 implements augw with its own deprecated connect(); nothing to act on.
        warnings.filterwarnings("ignore", message="connect\\(\\) is deprecated", category=FutureWarning)
        P = ct.augw(G, weights.W_S, weights.W_KS, weights.W_T)
    return ct.ss(P.A, P.B, P.C, P.D, inputs=["w", "u"], outputs=["z_S", "z_KS", "z_T", "y"],
                 name="generalized_plant")


def lower_lft_matrix(P, K, nmeas=1, ncon=1):
    """A_cl = lower_lft_matrix(P, K): state matrix of the lower LFT u = K y of a generalised plant.

    The measurement y (the last ``nmeas`` outputs) and control u (the last
    ``ncon`` inputs) of P close the loop u = K y, which is the loop
    U = K_neg (0 - y) of :func:`derive.lti.closed_loop_matrix` with
    K_neg = (A_k, -B_k, C_k, -D_k); states [P, K], hidden modes included.
    Raises :class:`derive.errors.InputError` if I - D22 D_K is singular.
    """
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    Ak, Bk, Ck, Dk = (np.asarray(m, float).reshape(s) for m, s in
                      ((K.A, (K.nstates, K.nstates)), (K.B, (K.nstates, nmeas)),
                       (K.C, (ncon, K.nstates)), (K.D, (ncon, nmeas))))
    return closed_loop_matrix(A, B[:, -ncon:], C[-nmeas:, :], D[-nmeas:, -ncon:], Ak, -Bk, Ck, -Dk)


def _weight_ss(W):
    """A weight as a StateSpace: a system as it is, a number as a gain, None as 0."""
    if W is None:
        return ct.ss([], [], [], [[0.0]])
    if isinstance(W, (int, float, np.floating, np.integer)):
        return ct.ss([], [], [], [[float(W)]])
    return ct.ss(W)


def weighted_objective(G, K, weights):
    """CL = weighted_objective(G, K, weights)

    Closed-loop transfer w -> [z_S, z_KS, z_T] = [W_S S; W_KS K S; W_T T] as
    a StateSpace: the loop of :func:`derive.lti.closed_loop_system` (states
    plant, controller; outputs e = S w, U = K S w, alpha = T w) in series with
    diag(W_S, W_KS, W_T) (systems, numbers, or None for 0), for independent
    H-inf re-checks: ``hinf_norm(weighted_objective(G, K, w))``.  It is the
    lower LFT of :func:`generalized_plant` with u = K y.
    """
    for attr in ("W_S", "W_KS", "W_T"):
        if not hasattr(weights, attr):
            raise SystemTypeError(f"weights: expected MixedSensitivityWeights (W_S, W_KS, W_T) but "
                                  f"{type(weights).__name__} has no {attr}")
    cl = closed_loop_system(G, K)
    rows = [1, 2, 0]
    M = ct.ss(cl.A, cl.B, np.asarray(cl.C)[rows], np.asarray(cl.D)[rows])
    Wd = ct.append(_weight_ss(weights.W_S), _weight_ss(weights.W_KS), _weight_ss(weights.W_T))
    T = ct.series(M, Wd)
    return ct.ss(T.A, T.B, T.C, T.D, inputs=["w"], outputs=["z_S", "z_KS", "z_T"], name="weighted_closed_loop")
