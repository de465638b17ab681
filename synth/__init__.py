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

import importlib as _importlib

#: public name -> module (imported on first use: cvxpy, slycot and the fixed-structure search
#: load only when needed)
_EXPORTS = {
    "synthesize": "synth.api", "METHODS": "synth.api",
    "SynthesisResult": "synth.result", "certify": "synth.result",
    "synthesize_youla": "synth.youla", "synthesize_lmi": "synth.lmi", "hinfsyn_lmi": "synth.lmi",
    "synthesize_riccati": "synth.riccati", "hinfsyn_riccati": "synth.riccati",
    "MixedSensitivityWeights": "synth.weights", "WeightKnobs": "synth.weights",
    "default_weights": "synth.weights", "make_weights": "synth.weights",
    "generalized_plant": "synth.weights", "weighted_objective": "synth.weights",
    "ParityInterlacing": "synth.analysis", "PerformanceLimits": "synth.analysis",
    "parity_interlacing": "synth.analysis", "performance_limits": "synth.analysis",
    "fixed_structure_search": "synth.fixed", "FixedStructureResult": "synth.fixed",
    "plant_optima": "synth.fixed", "PlantOptimum": "synth.fixed", "certify_fixed": "synth.fixed",
    "synth_report": "synth.report", "fixed_synth_report": "synth.report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'synth' has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
