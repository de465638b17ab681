"""validate: closed-loop analysis, nonlinear simulation, deployment, the run pipeline and its report.

May import every other stage; nothing imports validate.  Computation lives in
:mod:`validate.closed_loop`, :mod:`validate.simulator`, :mod:`validate.recoverable`,
:mod:`validate.robustness`, :mod:`validate.validation`, :mod:`validate.deploy` and
:mod:`validate.report`; :mod:`validate.cli` only parses and prints.

Every public function and record is also available here (``validate.validate_controller``,
``validate.run_pipeline``, ``validate.export_controller``...), imported on first use.
"""

import importlib as _importlib

#: public name -> module (imported on first use)
_EXPORTS = {
    "validate_controller": "validate.validation", "ValidationReport": "validate.validation",
    "ValidationCase": "validate.validation",
    "analyze_closed_loop": "validate.closed_loop", "analyze_cases": "validate.closed_loop",
    "ClosedLoopAnalysis": "validate.closed_loop",
    "recoverable_tilt": "validate.recoverable", "physical_limit": "validate.recoverable",
    "recovery_cases": "validate.recoverable", "RecoverableTilt": "validate.recoverable",
    "PhysicalLimit": "validate.recoverable", "RecoveryCase": "validate.recoverable",
    "robust_stability_box": "validate.robustness", "LoadBox": "validate.robustness",
    "BoxResult": "validate.robustness",
    "ClosedLoopSimulator": "validate.simulator", "simulate": "validate.simulator",
    "SimulationResult": "validate.simulator", "SensorModel": "validate.simulator",
    "BOARD_SENSOR": "validate.simulator", "NO_SENSOR_ERRORS": "validate.simulator",
    "SuccessRule": "validate.simulator", "RECOVERED": "validate.simulator",
    "RECOVERED_ON_BOARD": "validate.simulator", "DiscreteStep": "validate.simulator",
    "discretize": "validate.deploy", "sampled_closed_loop": "validate.deploy",
    "sos_realization": "validate.deploy", "check_float32": "validate.deploy",
    "deployment_study": "validate.deploy", "DeploymentStudy": "validate.deploy",
    "export_controller": "validate.deploy.export",
    "run_pipeline": "validate.report.pipeline", "RunReport": "validate.report.pipeline",
    "evaluate_claims": "validate.report.claims", "Claim": "validate.report.claims",
    "write_run_outputs": "validate.report.writer", "results_dict": "validate.report.writer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'validate' has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
