"""synth: H-inf controller synthesis for the flywheel-bike plant (builds on derive).

Modules (imported on demand; this package imports nothing heavy at start-up):

- :mod:`synth.analysis` -- parity interlacing, performance limits (||S||, ||T||, minimal effort).
- :mod:`synth.weights` -- mixed-sensitivity weights from physical knobs, the generalised
  plant, the weighted closed loop, closed-loop poles, H-inf norm.
- :mod:`synth.coprime` -- coprime factors over RH-inf, Bezout pair, Youla controller.
- :mod:`synth.nevanlinna_pick` -- Pick matrix, optimal level, Schur recursion, boundary values.
- :mod:`synth.youla` -- the paper's design (section 3.1), ``synthesize_youla``.
- :mod:`synth.lmi` -- LMI synthesis (cvxpy + clarabel), ``hinfsyn_lmi``, ``synthesize_lmi``.
- :mod:`synth.riccati` -- verified Riccati synthesis (SLICOT), ``hinfsyn_riccati``,
  ``synthesize_riccati``.
- :mod:`synth.result` -- ``SynthesisResult`` and the independent re-check ``certify``.
- :mod:`synth.api` -- ``synthesize(method, G, weights)``.
- :mod:`synth.fixed` -- fixed-structure search for every load case at once, ``fixed_structure_search``.
- :mod:`synth.report` -- the JSON documents of ``flywheel-bike synth`` (``synth_report``,
  ``fixed_synth_report``).

Every public function and record is also available here (``synth.synthesize``,
``synth.fixed_structure_search``, ``synth.default_weights``...), imported on first use.
"""

from derive.lazy import lazy_exports as _lazy_exports

# imported on first use: cvxpy, slycot and the fixed-structure search load only when needed
__getattr__, __dir__, __all__ = _lazy_exports(__name__, {
    "synth.api": ("synthesize", "METHODS"),
    "synth.result": ("SynthesisResult", "certify"),
    "synth.youla": ("synthesize_youla",),
    "synth.lmi": ("synthesize_lmi", "hinfsyn_lmi"),
    "synth.riccati": ("synthesize_riccati", "hinfsyn_riccati"),
    "synth.weights": ("MixedSensitivityWeights", "WeightKnobs", "default_weights", "make_weights",
                      "generalized_plant", "weighted_objective"),
    "synth.analysis": ("ParityInterlacing", "PerformanceLimits", "parity_interlacing", "performance_limits"),
    "synth.fixed": ("fixed_structure_search", "FixedStructureResult", "plant_optima", "PlantOptimum",
                    "certify_fixed"),
    "synth.report": ("synth_report", "fixed_synth_report"),
})
