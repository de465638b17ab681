"""Robust stability over a continuous box of loads, from the derived model.

The box is the parameter file's (:mod:`derive.loadbox`, the one definition):
a load of mass m_L in a range added to the vehicle body (m_b = m_b0 + m_L),
with the loaded body's centre of gravity at height h_b in a range, and the
body inertia by the box's rule (I_b = m_b h_b^2, or the nominal I_b).  By
default it is the smallest box holding every load case of the file.  Every
other parameter is the nominal one.  The plant at each point is derive's
linearisation (:func:`derive.linear_plant`), not an interpolation of the
load cases.

At each point the full interconnection A_cl (plant + controller states) is
formed and its largest real part computed.  The worst case (largest real
part) is found by seeded scrambled-Sobol sampling of the box followed by
bounded local searches from the best samples (scipy.optimize.minimize,
L-BFGS-B with finite-difference gradients, in the box's unit square).  The
worst case of a controller usually sits at a corner of the box, where a
projected step lands exactly; where the largest real part has a kink (two
poles exchanging the lead) a search may stop short of it, and the value kept
is never below the best sample.  The fraction of the samples that are
strictly stable estimates the stable fraction of the box (its binomial
standard error is reported).

Poles on the imaginary axis that are the same everywhere in the box (a
structural hidden mode such as the printed R15's pole at s = 0) are counted
separately: ``worst_max_real_pole_off_axis`` excludes poles with |Re| below
the tolerance of :func:`derive.lti.stability_tolerance`, and
``marginal_fraction`` counts points that are marginal (:func:`derive.lti.classify_poles`).

References
----------
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, section 3.2 and Table 1.
R. H. Byrd, P. Lu, J. Nocedal, C. Zhu, "A limited memory algorithm for bound constrained
optimization", SIAM J. Sci. Comput. 16, 1995 (L-BFGS-B, scipy.optimize.minimize).
S. Joe, F. Y. Kuo, "Constructing Sobol sequences with better two-dimensional
projections", SIAM J. Sci. Comput. 30, 2008 (scipy.stats.qmc.Sobol).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize as so
from scipy.stats import qmc

from derive.errors import InputError, SystemTypeError
from derive.linearize import linear_plant, matrices
from derive.loadbox import LoadBox, box_parameters, load_box_of
from derive.params import VehicleParameters, load_parameters

from derive.lti import (abscissa_off_axis, as_siso, classify_poles, closed_loop_matrix, closed_loop_system,
                        stability_tolerance)

__all__ = ["LoadBox", "BoxResult", "box_parameters", "box_max_real_pole", "robust_stability_box"]


class _ClosedLoopSpectrum:
    """Fast ``A_cl`` spectra over many parameter sets for one controller.

    :func:`derive.lti.closed_loop_matrix` on derive's lambdified (A, B),
    without building ``control.StateSpace`` objects: the load-box search
    evaluates it a few thousand times per controller.  Each call returns
    (abscissa, abscissa off the axis, axis poles, tolerance, marginal) of
    :func:`derive.lti.classify_poles`.
    """

    def __init__(self, controller):
        self.Ak, self.Bk, self.Ck, self.Dk = as_siso(controller, "controller")
        self.C = np.array([[1.0, 0.0, 0.0]])
        self.D = np.zeros((1, 1))

    def matrix(self, params):
        A, B, _ = matrices(params)
        return closed_loop_matrix(A, B, self.C, self.D, self.Ak, self.Bk, self.Ck, self.Dk)

    def __call__(self, params):
        return self._entry(classify_poles(self.matrix(params)))

    @staticmethod
    def _entry(st):
        return st.abscissa, st.abscissa_off_boundary, st.boundary_poles, st.tolerance, st.marginal

    def many(self, parameter_sets):
        """``self(p)`` for each of ``parameter_sets``, as rows of an array: the eigenvalues of
        every A_cl from one batched ``numpy.linalg.eigvals`` (the same LAPACK call per matrix as
        one at a time, so the same values bit for bit, without its per-call overhead)."""
        mats = np.array([self.matrix(p) for p in parameter_sets])
        poles = np.linalg.eigvals(mats)
        return np.array([self._entry(classify_poles(M, poles=ev)) for M, ev in zip(mats, poles)])

    def abscissa(self, params):
        """The first entry of ``self(params)`` alone (the largest real part of the same eigenvalues)."""
        return float(np.max(np.linalg.eigvals(self.matrix(params)).real))

    def abscissa_off_axis(self, params):
        """The second entry of ``self(params)`` alone (:func:`derive.lti.abscissa_off_axis`)."""
        return abscissa_off_axis(self.matrix(params))


#: Evaluations of the abscissa allowed to each local search of the load box (finite-difference
#: gradients included; L-BFGS-B checks the count after each iteration, so a search may end a few
#: past it).  The 232 searches of the shipped files' runs took a median of 6 (paper) and 9 (the
#: own vehicle's example), at most 435; Powell's took about 290 each to the same maxima.
LOCAL_SEARCH_EVALUATIONS = 400


def _max_real(controller, params):
    return _ClosedLoopSpectrum(controller)(params)


def box_max_real_pole(controller, load_mass, h_b, nominal=None, inertia="point_mass"):
    """``re = box_max_real_pole(controller, load_mass, h_b)``: largest real part of the interconnection's poles."""
    nominal = load_parameters().nominal if nominal is None else nominal
    return _max_real(controller, box_parameters(nominal, load_mass, h_b, inertia=inertia))[0]


@dataclass(frozen=True)
class BoxResult:
    """Result of :func:`robust_stability_box`.

    Attributes
    ----------
    worst_max_real_pole : float
        Largest real part of any interconnection pole found in the box.
    worst_load_mass, worst_h_b : float
        Where it is attained (kg, m).
    worst_max_real_pole_off_axis : float
        The same over poles off the imaginary axis, and where:
        ``worst_off_axis_load_mass``, ``worst_off_axis_h_b``.
    stable_fraction : float
        Fraction of the samples that are strictly stable; ``stable_fraction_se``
        its binomial standard error.
    marginal_fraction : float
        Fraction stable apart from poles on the axis.
    robustly_stable : bool
        Every sample and the worst case found are strictly stable.
    samples, seed, local_searches : int
    box : LoadBox
    """

    worst_max_real_pole: float
    worst_load_mass: float
    worst_h_b: float
    worst_max_real_pole_off_axis: float
    worst_off_axis_load_mass: float
    worst_off_axis_h_b: float
    stable_fraction: float
    stable_fraction_se: float
    marginal_fraction: float
    robustly_stable: bool
    samples: int
    seed: int
    local_searches: int
    box: LoadBox

    def as_dict(self):
        """JSON-ready fields (the ``box`` entry of ``flywheel-bike validate --json``)."""
        return {
            "load_mass_kg": list(self.box.load_mass), "h_b_m": list(self.box.h_b),
            "inertia": self.box.inertia, "inertia_rule": self.box.inertia_rule,
            "worst_max_real_pole": self.worst_max_real_pole,
            "worst_load_mass_kg": self.worst_load_mass, "worst_h_b_m": self.worst_h_b,
            "worst_max_real_pole_off_axis": self.worst_max_real_pole_off_axis,
            "worst_off_axis_load_mass_kg": self.worst_off_axis_load_mass,
            "worst_off_axis_h_b_m": self.worst_off_axis_h_b,
            "stable_fraction": self.stable_fraction, "stable_fraction_se": self.stable_fraction_se,
            "marginal_fraction": self.marginal_fraction, "robustly_stable": self.robustly_stable,
            "samples": self.samples, "seed": self.seed, "local_searches": self.local_searches,
        }


def robust_stability_box(controller, nominal=None, box=None, samples=512, seed=0, local_searches=4):
    """``res = robust_stability_box(controller, nominal=None, box=None, samples=512, seed=0)``.

    Parameters
    ----------
    controller : control.StateSpace
    nominal : VehicleParameters, optional
        The unloaded vehicle (the shipped parameter file's by default).
    box : derive.loadbox.LoadBox, optional
        The load box (:func:`derive.loadbox.load_box_of` of the shipped
        parameter file by default; pass ``load_box_of(parameter_set)``).
    samples : int
        Scrambled Sobol points (rounded up to a power of 2), plus the 4 corners.
    seed : int
        Seed of the Sobol scrambling (deterministic results).
    local_searches : int
        Bounded local searches (L-BFGS-B, about :data:`LOCAL_SEARCH_EVALUATIONS` evaluations
        each at most) started from the samples with the largest real parts.

    Returns
    -------
    BoxResult
    """
    as_siso(controller, "controller")
    nominal = load_parameters().nominal if nominal is None else nominal
    if not isinstance(nominal, VehicleParameters):
        raise SystemTypeError(f"nominal: expected VehicleParameters but found {type(nominal).__name__}")
    box = load_box_of(load_parameters()) if box is None else box
    if not isinstance(box, LoadBox):
        raise SystemTypeError(f"box: expected LoadBox but found {type(box).__name__}")
    if not (isinstance(samples, int) and samples >= 1 and isinstance(local_searches, int) and local_searches >= 0):
        raise InputError(f"samples, local_searches: expected integers >= 1 and >= 0 but found "
                         f"{samples!r}, {local_searches!r}")
    m = int(math.ceil(math.log2(samples)))
    unit = qmc.Sobol(d=2, scramble=True, seed=seed).random_base2(m)
    lo = np.array([box.load_mass[0], box.h_b[0]])
    hi = np.array([box.load_mass[1], box.h_b[1]])
    pts = qmc.scale(unit, lo, hi) if np.all(hi > lo) else lo + unit * (hi - lo)
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    pts = np.vstack([pts, corners])
    spectrum = _ClosedLoopSpectrum(controller)
    # each distinct point once (a box of zero width, one load case, maps every sample to one point)
    distinct, where = np.unique(pts, axis=0, return_inverse=True)
    vals = spectrum.many([box.parameters(nominal, *q, validate=False) for q in distinct])[where.reshape(-1)]
    mr, mr_off, n_on, tol = vals[:, 0], vals[:, 1], vals[:, 2], vals[:, 3]
    stable = mr < -tol
    marginal = vals[:, 4] > 0

    span = hi - lo

    def search(values, index):
        best_q = pts[int(np.argmax(values))]
        best = float(np.max(values))
        starts = pts[np.argsort(-values)[:local_searches]]

        def point(u):      # the box's unit square -> (load_mass, h_b): the search's steps are scaled alike
            return lo + np.clip(u, 0.0, 1.0) * span

        def neg(u):
            p = box.parameters(nominal, *point(u), validate=False)
            return -(spectrum.abscissa(p) if index == 0 else spectrum.abscissa_off_axis(p))

        for q0 in starts:
            if not np.all(hi > lo):
                break
            r = so.minimize(neg, (q0 - lo) / span, method="L-BFGS-B", bounds=[(0.0, 1.0)] * 2,
                            options={"ftol": 1e-15, "gtol": 1e-12, "maxfun": LOCAL_SEARCH_EVALUATIONS})
            if np.isfinite(r.fun) and -r.fun > best:
                best, best_q = float(-r.fun), point(r.x)
        return best, best_q

    worst, wq = search(mr, 0)
    if np.any(n_on > 0):
        finite_off = np.where(np.isfinite(mr_off), mr_off, -1e300)
        worst_off, wq_off = search(finite_off, 1)
    else:  # no axis poles anywhere: the same search
        worst_off, wq_off = worst, wq
    n = len(pts)
    frac = float(np.mean(stable))
    wp = box.parameters(nominal, *wq)
    robust = bool(np.all(stable) and worst < -stability_tolerance(closed_loop_system(linear_plant(wp).ss, controller).A))
    return BoxResult(worst, float(wq[0]), float(wq[1]), worst_off, float(wq_off[0]), float(wq_off[1]),
                     frac, float(math.sqrt(frac * (1 - frac) / n)), float(np.mean(stable | marginal)), robust,
                     n, int(seed), int(local_searches), box)
