"""Fixed-structure low-order controllers designed for every load case at once.

Modules:

- :mod:`synth.fixed.search` -- :func:`fixed_structure_search`, :func:`plant_optima`, the result record.
- :mod:`synth.fixed.core` -- parametrisation of the controller, the design plant set, frequency data.
- :mod:`synth.fixed.convex` -- convex-concave SOCP rounds (cvxpy + Clarabel).
- :mod:`synth.fixed.local` -- local polishing (SLSQP).
- :mod:`synth.fixed.seeds` -- stabilising seeds.
- :mod:`synth.fixed.certify` -- independent certification of a designed controller.
"""

from synth.fixed.search import *  # noqa: F401,F403
from synth.fixed.search import __all__  # noqa: F401
