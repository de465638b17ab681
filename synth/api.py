"""One entry point for the synthesis routes: ``res = synthesize(method, G, weights)``.

:data:`METHODS` maps a route name to a callable ``(G, weights, plant_name=...) ->
SynthesisResult``.  The three routes of this package are registered here; the
fixed-structure search (:func:`synth.fixed.fixed_structure_search`) is called on its own,
because its input differs (a parameter set, not one plant); on the command line it is
``flywheel-bike synth --method fixed`` (:mod:`validate.cli.synth_fixed`).
"""

from __future__ import annotations

from derive.errors import InputError

from .lmi import synthesize_lmi
from .riccati import synthesize_riccati
from .youla import synthesize_youla

__all__ = ["METHODS", "synthesize"]

METHODS = {
    "youla": synthesize_youla,
    "lmi": synthesize_lmi,
    "riccati": synthesize_riccati,
}


def synthesize(method, G, weights, plant_name="plant", **options):
    """res = synthesize("lmi", G, weights): run one route by name."""
    try:
        fn = METHODS[method]
    except KeyError:
        raise InputError(f"unknown synthesis method {method!r}; expected one of {sorted(METHODS)}") from None
    return fn(G, weights, plant_name=plant_name, **options)
