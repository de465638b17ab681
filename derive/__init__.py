"""derive: the vehicle's parameters and its symbolic model (the base package).

Pipeline: :func:`load_parameters` → :func:`equations_of_motion` (sympy,
Lagrange) → :func:`linearization` (symbolic A, B) → :func:`linear_plant`
(numeric ``control.StateSpace`` for any parameter set) and
:func:`dynamics_function` (CasADi, nonlinear); :func:`load_controller` reads the controller
file format shared by every stage; :func:`derive_report` gathers every load case's model and
the comparison with the paper.
"""

from .errors import *  # noqa: F401,F403
from .params import (DYNAMIC_PARAMETER_NAMES, PARAMETER_NAMES, LoadCase, ParameterSet,
                     VehicleParameters, default_parameters_path, load_parameters,
                     parameters_from_dict)
from .mechanics import EquationsOfMotion, equations_of_motion
from .linearize import LinearPlant, linear_plant, linearization, tf_coefficients
from .casadi_model import disturbed_dynamics_function, dynamics_function
from .controllers import (Controller, controller_from_dict, controller_to_dict, load_controller, paper_controller,
                          save_controller)
from .summary import derive_report

__all__ = [
    "DYNAMIC_PARAMETER_NAMES", "PARAMETER_NAMES", "LoadCase", "ParameterSet", "VehicleParameters",
    "default_parameters_path", "load_parameters", "parameters_from_dict", "EquationsOfMotion",
    "equations_of_motion", "LinearPlant", "linear_plant", "linearization", "tf_coefficients",
    "dynamics_function", "disturbed_dynamics_function", "Controller", "controller_from_dict",
    "controller_to_dict", "load_controller", "paper_controller", "save_controller", "derive_report",
]
