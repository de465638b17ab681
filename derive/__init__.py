"""derive: the vehicle's parameters and its symbolic model (the base package).

Pipeline: :func:`load_parameters` → :func:`equations_of_motion` (sympy,
Lagrange) → :func:`linearization` (symbolic A, B) → :func:`linear_plant`
(numeric ``control.StateSpace`` for any parameter set) and
:func:`dynamics_function` (CasADi, nonlinear); :func:`load_controller` reads the controller
file format shared by every stage; :func:`derive_report` gathers every load case's model and
the comparison with the paper.

Those names are imported on first use (:mod:`derive.lazy`), so that ``import derive``, and
with it ``import synth`` or ``import validate``, stays cheap; the errors of
:mod:`derive.errors` are imported at once.
"""

from .errors import *  # noqa: F401,F403
from .lazy import lazy_exports as _lazy_exports

__getattr__, __dir__, __all__ = _lazy_exports(__name__, {
    "derive.params": ("DYNAMIC_PARAMETER_NAMES", "PARAMETER_NAMES", "LoadCase", "ParameterSet",
                      "VehicleParameters", "default_parameters_path", "load_parameters", "parameters_from_dict"),
    "derive.mechanics": ("EquationsOfMotion", "equations_of_motion"),
    "derive.linearize": ("LinearPlant", "linear_plant", "linearization", "tf_coefficients"),
    "derive.casadi_model": ("dynamics_function", "disturbed_dynamics_function"),
    "derive.controllers": ("Controller", "controller_from_dict", "controller_to_dict", "load_controller",
                           "paper_controller", "save_controller"),
    "derive.summary": ("derive_report",),
})
