"""The record every synthesis route returns, and its independent re-check.

:func:`certify` is the single place where a controller's claims are checked,
independently of the method that produced it:

* closed-loop stability from ALL eigenvalues of the plant + controller
  interconnection (:func:`derive.lti.classify_poles` of
  :func:`derive.lti.closed_loop_system`) and of the weighted interconnection
  (plant, weights, controller);
* gamma_checked = H-inf norm (:func:`derive.lti.hinf_norm`) of the weighted
  closed loop w -> [z_S, z_KS, z_T] (:func:`synth.weights.weighted_objective`),
  not the solver's number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct

from derive.lti import classify_poles, closed_loop_system, hinf_norm, is_stable

from .weights import MixedSensitivityWeights, weighted_objective

__all__ = ["SynthesisResult", "certify"]


@dataclass(frozen=True)
class SynthesisResult:
    """Outcome of one H-inf synthesis route.

    Attributes
    ----------
    method : str
        ``"youla"``, ``"lmi"``, ``"riccati"`` (or ``"fixed"``).
    controller : control.StateSpace
        K in the convention U = K (r - alpha).
    gamma : float
        The level the method reports for this controller.
    gamma_checked : float
        Independently recomputed closed-loop H-inf norm of the weighted
        objective (inf if the loop is unstable).
    gamma_opt : float or None
        The method's estimate of the optimal level (None if it has none).
    closed_loop_poles : tuple of complex
        Eigenvalues of the plant + controller interconnection.
    closed_loop_stable : bool
        True iff every eigenvalue of both interconnections has Re < 0.
    weights : MixedSensitivityWeights or None
    order : int
        Controller order (number of states).
    plant_name : str
    details : tuple of (str, object)
        Method-specific numbers (backoff, condition numbers, timings, ...).
    """

    method: str
    controller: ct.StateSpace
    gamma: float
    gamma_checked: float
    gamma_opt: object
    closed_loop_poles: tuple
    closed_loop_stable: bool
    weights: object
    order: int
    plant_name: str = "plant"
    details: tuple = field(default_factory=tuple)

    def detail(self, key, default=None):
        return dict(self.details).get(key, default)

    @property
    def spectral_abscissa(self):
        return max(p.real for p in self.closed_loop_poles) if self.closed_loop_poles else -math.inf

    def metadata(self):
        """Metadata for :func:`derive.controllers.controller_to_dict` (JSON-ready)."""
        meta = {"method": self.method, "gamma": self.gamma, "gamma_checked": self.gamma_checked,
                "gamma_opt": self.gamma_opt, "order": self.order, "plant": self.plant_name,
                "closed_loop_stable": self.closed_loop_stable,
                "spectral_abscissa": self.spectral_abscissa,
                "sign_convention": "U = K (r - alpha), negative feedback"}
        if isinstance(self.weights, MixedSensitivityWeights):
            meta["weights"] = self.weights.to_dict()
        meta["details"] = {k: v for k, v in self.details}
        return meta


def certify(method, G, K, weights, gamma, gamma_opt=None, plant_name="plant", details=(),
            objective=None, weights_record=None):
    """res = certify(method, G, K, weights, gamma, ...)

    Build a :class:`SynthesisResult` with stability and gamma re-checked
    independently of the method (see the module docstring).  ``objective``,
    if given, is a callable ``(G, K) -> StateSpace`` whose H-inf norm is the
    method's own objective (e.g. W S for the Youla route); by default the
    weighted mixed-sensitivity closed loop of ``weights``.
    ``weights_record`` is stored in the result when ``weights`` is None.
    """
    st = classify_poles(closed_loop_system(G, K).A)
    stable = st.stable
    g_chk = math.inf
    cl = None
    if objective is not None:
        cl = objective(G, K)
    elif weights is not None:
        cl = weighted_objective(G, K, weights)
    if cl is not None:
        stable = stable and is_stable(cl.A)
        g_chk = hinf_norm(cl)[0] if stable else math.inf
    return SynthesisResult(method=method, controller=K, gamma=float(gamma), gamma_checked=float(g_chk),
                           gamma_opt=None if gamma_opt is None else float(gamma_opt),
                           closed_loop_poles=st.poles,
                           closed_loop_stable=stable,
                           weights=weights if weights is not None else weights_record,
                           order=int(K.nstates), plant_name=plant_name, details=tuple(details))
