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
- :mod:`synth.api` -- ``synthesize(method, G, weights)``; :mod:`validate.cli.synth_cmd` -- ``flywheel-bike synth``.
- :mod:`synth.fixed` -- fixed-structure search (separate issue).
"""
