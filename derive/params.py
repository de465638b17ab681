"""The vehicle's parameter table: loading, validation, frozen records.

A parameter file is TOML with a ``[parameters]`` table (the nominal vehicle)
and any number of ``[[load_case]]`` tables, each with a ``name``, a
``description`` and overrides of parameter values, and an optional
``[tolerance]`` table (:mod:`derive.tolerance`).  The default file,
shipped inside the package, holds Table 1 of Vu & Nguyen (2021) and the
four load cases of its section 3.2.

Validation collects every problem and raises one :class:`ParameterError`.

References
----------
D. T. Vu and T. H. Nguyen, "Design Low-Order Robust Controller for
Self-Balancing Two-Wheel Vehicle", Math. Probl. Eng. 2021, 6693807, Table 1.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .errors import ParameterError
from .tolerance import NO_TOLERANCES, tolerances_from_dict

__all__ = [
    "PARAMETER_NAMES",
    "DYNAMIC_PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "VehicleParameters",
    "LoadCase",
    "ParameterSet",
    "load_parameters",
    "parameters_from_dict",
    "default_parameters_path",
    "PRESETS",
]

#: Parameters that enter the equations of motion, in the order of the
#: parameter vector ``p`` used by the numeric and CasADi models.
DYNAMIC_PARAMETER_NAMES = ("I_b", "h_b", "I_f", "h_f", "m_b", "m_f", "T_e", "T_m", "R", "k", "g")
#: Every key of ``[parameters]``.
PARAMETER_NAMES = DYNAMIC_PARAMETER_NAMES + ("U_max",)

PARAMETER_UNITS = {
    "I_b": "kg m^2", "h_b": "m", "I_f": "kg m^2", "h_f": "m", "m_b": "kg", "m_f": "kg",
    "T_e": "V s/rad", "T_m": "N m/A", "R": "ohm", "k": "-", "g": "m/s^2", "U_max": "V",
}

_WHAT = {
    "I_b": "an inertia", "I_f": "an inertia", "h_b": "a length", "h_f": "a length",
    "m_b": "a mass", "m_f": "a mass", "T_e": "a motor constant", "T_m": "a motor constant",
    "R": "a resistance", "k": "a gear ratio", "g": "the gravitational acceleration",
    "U_max": "a voltage limit",
}

#: Presets a file may declare with ``preset = "..."`` in ``[parameters]``: the file describes that
#: published vehicle, and the run adds the publication's comparisons (claims, printed controllers).
PRESETS = ("vu-nguyen-2021",)
#: Keys of ``[parameters]`` that are not parameter values.
_NOMINAL_EXTRA = ("preset", "description", "reference")
#: Keys of ``[[load_case]]`` that are not parameter overrides.
_CASE_EXTRA = ("name", "description", "reference")
#: Description of the nominal case when ``[parameters]`` has none.
NOMINAL_DESCRIPTION = "Nominal vehicle"

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class VehicleParameters:
    """One parameter set of the vehicle (SI units), as in Table 1."""

    I_b: float
    h_b: float
    I_f: float
    h_f: float
    m_b: float
    m_f: float
    T_e: float
    T_m: float
    R: float
    k: float
    g: float
    U_max: float = 15.0

    @property
    def E(self):
        """E = m_b h_b² + m_f h_f² + I_b + I_f (section 2.2)."""
        return self.m_b * self.h_b**2 + self.m_f * self.h_f**2 + self.I_b + self.I_f

    @property
    def F(self):
        """F = m_b h_b + m_f h_f (section 2.2)."""
        return self.m_b * self.h_b + self.m_f * self.h_f

    def vector(self):
        """The dynamic parameters as a tuple in :data:`DYNAMIC_PARAMETER_NAMES` order."""
        return tuple(getattr(self, n) for n in DYNAMIC_PARAMETER_NAMES)

    def as_dict(self):
        return {n: getattr(self, n) for n in PARAMETER_NAMES}

    def replace(self, **changes):
        """A copy with ``changes`` applied and validated."""
        data = self.as_dict()
        data.update(changes)
        problems = _check_values(data, "parameters")
        if problems:
            raise ParameterError(problems, "<replace>")
        return VehicleParameters(**{k: float(v) for k, v in data.items()})


@dataclass(frozen=True)
class LoadCase:
    """A named parameter set: the nominal vehicle or one load case."""

    name: str
    description: str
    parameters: VehicleParameters
    overrides: tuple = ()
    reference: object = None    # derive.reference.Reference or None


@dataclass(frozen=True)
class ParameterSet:
    """Everything a parameter file defines.

    ``cases`` starts with the nominal vehicle (named ``"nominal"``), followed
    by the ``[[load_case]]`` entries in file order.  ``load_box`` is the
    ``[load_box]`` table (:class:`derive.loadbox.LoadBox`) or None (then
    :func:`derive.loadbox.load_box_of` gives the smallest box holding every
    case); ``preset`` names the published vehicle the file describes, if any.
    """

    source: str
    nominal: VehicleParameters
    cases: tuple
    #: The ``[tolerance]`` table (:class:`derive.tolerance.Tolerances`); exact when absent.
    tolerance: object = NO_TOLERANCES
    #: The ``[requirements]`` table (:class:`derive.requirements.Requirements`, defaults when absent).
    requirements: object = None
    load_box: object = None
    preset: str = None

    def case(self, name):
        """The :class:`LoadCase` called ``name``."""
        for c in self.cases:
            if c.name == name:
                return c
        raise ParameterError(
            [f"no load case named {name!r}; expected one of {[c.name for c in self.cases]}"],
            self.source,
        )

    @property
    def names(self):
        return tuple(c.name for c in self.cases)


def default_parameters_path():
    """Path of the parameter file shipped with the package (the paper's values)."""
    return Path(str(resources.files("derive.data").joinpath("paper.toml")))


def load_parameters(path=None):
    """Load and validate a parameter file.

    Parameters
    ----------
    path : str or Path, optional
        TOML file; the paper's parameters shipped with the package by default.

    Returns
    -------
    ParameterSet

    Raises
    ------
    ParameterError
        With every problem found, each naming its key.
    """
    path = default_parameters_path() if path is None else Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError([f"cannot read the file: {exc.strerror or exc}"], source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError([f"not valid TOML: {exc}"], source) from None
    return parameters_from_dict(data, source)


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_values(values, where, required=True):
    """Problems with a mapping of parameter values (all keys named)."""
    problems = []
    for key in values:
        if key not in PARAMETER_NAMES:
            problems.append(f"{where}.{key}: unknown key; expected one of {', '.join(PARAMETER_NAMES)}")
    if required:
        for key in PARAMETER_NAMES:
            if key not in values:
                problems.append(f"{where}.{key}: missing ({_WHAT[key]} in {PARAMETER_UNITS[key]})")
    for key in PARAMETER_NAMES:
        if key not in values:
            continue
        v = values[key]
        if not _is_number(v):
            problems.append(f"{where}.{key}: expected a number but found {type(v).__name__} {v!r}")
        elif not math.isfinite(v):
            problems.append(f"{where}.{key}: expected a finite number but found {v!r}")
        elif v <= 0:
            problems.append(f"{where}.{key}: {_WHAT[key]} must be positive but found {v!r}")
    return problems


def _physical_problems(values, where):
    """E - I_f > 0 (the inertia about the ground contact seen by the tilt)."""
    if not all(_is_number(values.get(k)) and math.isfinite(values[k]) for k in DYNAMIC_PARAMETER_NAMES):
        return []
    e_minus_if = values["m_b"] * values["h_b"] ** 2 + values["m_f"] * values["h_f"] ** 2 + values["I_b"]
    if e_minus_if <= 0:
        return [f"{where}: physically impossible, E - I_f = m_b h_b^2 + m_f h_f^2 + I_b must be positive "
                f"but found {e_minus_if!r}"]
    return []


def parameters_from_dict(data, source="<dict>"):
    """Validate a parsed parameter file (a dict) and build a :class:`ParameterSet`.

    See :func:`load_parameters`.
    """
    problems = []
    if not isinstance(data, dict):
        raise ParameterError([f"expected a table at top level but found {type(data).__name__}"], source)
    from .loadbox import parse_load_box
    from .reference import parse_reference

    for key in data:
        if key not in ("parameters", "load_case", "tolerance", "requirements", "load_box"):
            problems.append(f"{key}: unknown top-level key; expected 'parameters', 'load_case', 'tolerance', "
                            f"'requirements' and 'load_box'")
    from .requirements import requirements_from_dict
    requirements, req_problems = requirements_from_dict(data.get("requirements"))
    problems += req_problems
    base = data.get("parameters")
    if base is None:
        problems.append("parameters: missing table [parameters]")
        base = {}
    elif not isinstance(base, dict):
        problems.append(f"parameters: expected a table but found {type(base).__name__}")
        base = {}
    extra, base = ({k: v for k, v in base.items() if k in _NOMINAL_EXTRA},
                   {k: v for k, v in base.items() if k not in _NOMINAL_EXTRA})
    preset = extra.get("preset")
    if preset is not None and preset not in PRESETS:
        problems.append(f"parameters.preset: expected one of {', '.join(map(repr, PRESETS))} but found {preset!r}")
    nominal_desc = extra.get("description", NOMINAL_DESCRIPTION)
    if not isinstance(nominal_desc, str):
        problems.append(f"parameters.description: expected a string but found {type(nominal_desc).__name__}")
    nominal_ref = None
    if "reference" in extra:
        nominal_ref, ps = parse_reference(extra["reference"], "parameters.reference")
        problems += ps
    problems += _check_values(base, "parameters")
    problems += _physical_problems(base, "parameters")

    raw_cases = data.get("load_case", [])
    if not isinstance(raw_cases, list):
        problems.append(f"load_case: expected an array of tables [[load_case]] but found {type(raw_cases).__name__}")
        raw_cases = []
    seen = {"nominal"}
    parsed_cases = []
    for i, case in enumerate(raw_cases):
        where = f"load_case[{i}]"
        if not isinstance(case, dict):
            problems.append(f"{where}: expected a table but found {type(case).__name__}")
            continue
        name = case.get("name")
        if name is None:
            problems.append(f"{where}.name: missing")
        elif not isinstance(name, str) or not _NAME_RE.match(name):
            problems.append(f"{where}.name: expected an identifier (letters, digits, '_', '-') but found {name!r}")
        elif name in seen:
            problems.append(f"{where}.name: duplicate name {name!r}" + (" (reserved for [parameters])" if name == "nominal" else ""))
        else:
            seen.add(name)
            where = f"load_case[{i}] ({name})"
        desc = case.get("description", "")
        if not isinstance(desc, str):
            problems.append(f"{where}.description: expected a string but found {type(desc).__name__}")
        overrides = {k: v for k, v in case.items() if k not in _CASE_EXTRA}
        problems += _check_values(overrides, where, required=False)
        merged = {**base, **overrides}
        if not _check_values(base, "parameters"):
            problems += _physical_problems(merged, where)
        ref = None
        if "reference" in case:
            ref, ps = parse_reference(case["reference"], f"{where}.reference")
            problems += ps
        parsed_cases.append((name, desc, overrides, ref))
    tolerance, tol_problems = tolerances_from_dict(data.get("tolerance"), PARAMETER_NAMES)
    problems += tol_problems

    nominal = None
    if not problems:
        nominal = VehicleParameters(**{k: float(base[k]) for k in PARAMETER_NAMES})
    cases = []
    if nominal is not None:
        cases = [LoadCase("nominal", nominal_desc, nominal, (), nominal_ref)]
        for name, desc, overrides, ref in parsed_cases:
            params = dataclasses.replace(nominal, **{k: float(v) for k, v in overrides.items()})
            cases.append(LoadCase(name, desc, params, tuple(sorted((k, float(v)) for k, v in overrides.items())),
                                  ref))
    load_box = None
    if "load_box" in data:
        load_box, ps = parse_load_box(data["load_box"], nominal, [(c.name, c.parameters) for c in cases])
        problems += ps

    if problems:
        raise ParameterError(problems, source)
    return ParameterSet(source, nominal, tuple(cases), tolerance=tolerance, requirements=requirements,
                        load_box=load_box, preset=preset)
