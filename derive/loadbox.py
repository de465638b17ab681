"""The load box: the continuous family of loaded vehicles a controller must serve.

A load of mass ``m_L`` is added to the vehicle body (m_b = m_b(nominal) + m_L),
the loaded body's centre of gravity sits at height ``h_b``, and the body
inertia follows one of two rules:

``"point_mass"``
    I_b = m_b h_b^2 (the whole body as a point mass at its CoG, the rule of the
    paper's Table 1, whose I_b = 0.1105 kg m^2 equals 10.024 * 0.105^2 to 4 digits);
``"nominal"``
    I_b unchanged from the nominal vehicle.

Every other parameter is the nominal one.  A parameter file may declare the
box in an optional ``[load_box]`` table::

    [load_box]
    load_mass = [0.0, 10.0]    # kg added to the body
    h_b = [0.05, 0.16]         # m, CoG height of the loaded body
    inertia = "point_mass"     # or "nominal"

Without it the box is the smallest one holding every load case of the file
(the nominal vehicle included), with the point-mass rule when every case
follows it (I_b = m_b h_b^2 within 1 %) and the nominal inertia otherwise.
A declared box must hold every load case (its load mass and h_b).

This module is the one definition of the box: the fixed-structure design
(:mod:`synth.fixed`) samples it, the validation (:mod:`validate.robustness`)
searches it for the worst case.

References
----------
D. T. Vu and T. H. Nguyen, "Design Low-Order Robust Controller for
Self-Balancing Two-Wheel Vehicle", Math. Probl. Eng. 2021, 6693807, Table 1
and section 3.2 (the point-mass rule and the four load cases that span the
paper's box).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["INERTIA_RULES", "LOAD_BOX_KEYS", "LoadBox", "box_parameters", "smallest_box", "parse_load_box", "load_box_of",
           "case_coordinates", "POINT_MASS_TOLERANCE"]

INERTIA_RULES = ("point_mass", "nominal")
#: Relative tolerance of "I_b = m_b h_b^2" when the default box picks its inertia rule.
POINT_MASS_TOLERANCE = 1e-2
#: The keys of ``[load_box]``: the loader checks against them, the documentation lists them.
LOAD_BOX_KEYS = {
    "load_mass": "range [lo, hi] of the mass added to the body (kg): m_b = m_b(nominal) + load (may be < 0)",
    "h_b": "range [lo, hi] of the loaded body's centre-of-gravity height (m), positive",
    "inertia": "how the body inertia follows the load: 'point_mass' (I_b = m_b h_b^2) or 'nominal' (I_b unchanged)",
}
_KEYS = tuple(LOAD_BOX_KEYS)
# Relative slack of "the box holds a load case" (the case's numbers are printed to a few digits).
_CONTAIN_RTOL = 1e-9


def _range_problems(name, value):
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        return [f"{name}: expected a range [lo, hi] of two numbers but found {value!r}"]
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [f"{name}: expected finite numbers but found {list(value)!r}"]
    if lo > hi:
        return [f"{name}: expected a range [lo, hi] with lo <= hi but found {list(value)!r}"]
    return []


@dataclass(frozen=True)
class LoadBox:
    """The continuous load box: load mass (kg) and loaded CoG height h_b (m) ranges, inertia rule.

    Attributes
    ----------
    load_mass : (float, float)
        kg added to the nominal m_b (may be negative for a lighter vehicle).
    h_b : (float, float)
        m, CoG height of the loaded body.
    inertia : {"point_mass", "nominal"}
        I_b = m_b h_b^2, or the nominal I_b.
    origin : str
        ``"file"`` (declared in ``[load_box]``) or ``"default"`` (the smallest
        box holding every load case).
    """

    load_mass: tuple
    h_b: tuple
    inertia: str = "point_mass"
    origin: str = "file"

    def __post_init__(self):
        problems = _range_problems("load_mass", self.load_mass) + _range_problems("h_b", self.h_b)
        if self.inertia not in INERTIA_RULES:
            problems.append(f"inertia: expected one of {', '.join(map(repr, INERTIA_RULES))} "
                            f"but found {self.inertia!r}")
        if not problems and self.h_b[0] <= 0:
            problems.append(f"h_b: expected a positive CoG height but found {list(self.h_b)!r}")
        if problems:
            raise InputError("; ".join(problems))
        object.__setattr__(self, "load_mass", tuple(float(v) for v in self.load_mass))
        object.__setattr__(self, "h_b", tuple(float(v) for v in self.h_b))

    @property
    def bounds(self):
        """((load lo, load hi), (h_b lo, h_b hi))."""
        return (self.load_mass, self.h_b)

    @property
    def inertia_rule(self):
        """The inertia rule as a formula (for reports)."""
        return "I_b = m_b * h_b^2 (point mass)" if self.inertia == "point_mass" else "I_b = nominal I_b"

    def parameters(self, nominal, load_mass, h_b, validate=True):
        """``p = box.parameters(nominal, load_mass, h_b)``: the vehicle at one point of the box."""
        return box_parameters(nominal, load_mass, h_b, validate=validate, inertia=self.inertia)

    def grid(self, n_mass, n_height):
        """Points ``(load_mass, h_b)`` of an ``n_mass`` x ``n_height`` grid (mass-major order).

        A side of zero width (a vehicle with one load case: the box is its point) has one value:
        the grid repeats no point."""
        def side(lo, hi, n):
            return np.linspace(lo, hi, n) if hi > lo else np.array([lo])
        return [(float(m), float(h)) for m in side(*self.load_mass, n_mass) for h in side(*self.h_b, n_height)]

    def contains(self, load_mass, h_b):
        """Whether the point ``(load_mass, h_b)`` lies in the box (up to rounding)."""
        def inside(v, lo, hi):
            slack = _CONTAIN_RTOL * max(1.0, abs(lo), abs(hi))
            return lo - slack <= v <= hi + slack
        return inside(load_mass, *self.load_mass) and inside(h_b, *self.h_b)

    def as_dict(self):
        return {"load_mass_kg": list(self.load_mass), "h_b_m": list(self.h_b), "inertia": self.inertia,
                "inertia_rule": self.inertia_rule, "origin": self.origin}


def box_parameters(nominal, load_mass, h_b, validate=True, inertia="point_mass"):
    """``p = box_parameters(nominal, load_mass, h_b)``: the vehicle with a load.

    m_b = nominal m_b + ``load_mass``, the CoG at ``h_b``, I_b by the
    ``inertia`` rule (see the module docstring).  ``validate=False`` skips the
    parameter checks (for points inside a box already checked).
    """
    m_b = nominal.m_b + float(load_mass)
    changes = dict(m_b=m_b, h_b=float(h_b))
    if inertia == "point_mass":
        changes["I_b"] = m_b * float(h_b) ** 2
    elif inertia != "nominal":
        raise InputError(f"inertia: expected one of {', '.join(map(repr, INERTIA_RULES))} but found {inertia!r}")
    return nominal.replace(**changes) if validate else dataclasses.replace(nominal, **changes)


def case_coordinates(nominal, params):
    """``(load_mass, h_b)`` of a load case's parameters relative to the nominal vehicle.

    The load is rounded to 12 significant digits (20.024 - 10.024 is 10 kg, not 10.000000000000002).
    """
    return float(f"{params.m_b - nominal.m_b:.12g}"), params.h_b


def _follows_point_mass(p):
    return abs(p.I_b - p.m_b * p.h_b ** 2) <= POINT_MASS_TOLERANCE * p.m_b * p.h_b ** 2


def smallest_box(nominal, case_parameters):
    """``box = smallest_box(nominal, [p, ...])``: the smallest box holding every parameter set."""
    coords = [case_coordinates(nominal, p) for p in case_parameters] or [(0.0, nominal.h_b)]
    masses, heights = zip(*coords)
    rule = "point_mass" if all(_follows_point_mass(p) for p in case_parameters) else "nominal"
    return LoadBox((min(masses), max(masses)), (min(heights), max(heights)), rule, origin="default")


def parse_load_box(table, nominal, cases, where="load_box"):
    """``box, problems = parse_load_box(table, nominal, cases)``: a ``[load_box]`` table, checked.

    Parameters
    ----------
    table : dict
        The parsed TOML table.
    nominal : VehicleParameters or None
        The nominal vehicle (None when ``[parameters]`` has problems: then only
        the table's own form is checked).
    cases : sequence of (name, VehicleParameters)
        Every load case, the nominal one included.

    Returns
    -------
    (LoadBox or None, list of str)
        Every problem, each naming its key.
    """
    if not isinstance(table, dict):
        return None, [f"{where}: expected a table but found {type(table).__name__}"]
    problems = [f"{where}.{k}: unknown key; expected one of {', '.join(_KEYS)}" for k in table if k not in _KEYS]
    default = smallest_box(nominal, [p for _, p in cases]) if nominal is not None else None
    values = {}
    for key in ("load_mass", "h_b"):
        if key in table:
            ps = _range_problems(f"{where}.{key}", table[key])
            problems += ps
            if not ps:
                values[key] = tuple(table[key])
        elif default is not None:
            values[key] = getattr(default, key)
    inertia = table.get("inertia", default.inertia if default is not None else "point_mass")
    if inertia not in INERTIA_RULES:
        problems.append(f"{where}.inertia: expected one of {', '.join(map(repr, INERTIA_RULES))} "
                        f"but found {inertia!r}")
    if "h_b" in values and values["h_b"][0] <= 0:
        problems.append(f"{where}.h_b: expected a positive CoG height but found {list(values['h_b'])!r}")
    if nominal is not None and "load_mass" in values and nominal.m_b + values["load_mass"][0] <= 0:
        problems.append(f"{where}.load_mass: the lightest vehicle has m_b = {nominal.m_b:g} + "
                        f"{values['load_mass'][0]:g} <= 0 kg")
    if problems or nominal is None or len(values) < 2:
        return None, problems
    box = LoadBox(values["load_mass"], values["h_b"], inertia, origin="file")
    for name, p in cases:
        m, h = case_coordinates(nominal, p)
        if not box.contains(m, h):
            problems.append(f"{where}: does not hold load case {name!r} (load {m:g} kg, h_b = {h:g} m); "
                            f"expected load_mass {list(box.load_mass)} kg and h_b {list(box.h_b)} m to hold "
                            f"every load case")
    return (None, problems) if problems else (box, [])


def load_box_of(parameter_set):
    """``box = load_box_of(ps)``: the parameter file's load box, or the smallest one holding its cases."""
    box = getattr(parameter_set, "load_box", None)
    if box is not None:
        return box
    return smallest_box(parameter_set.nominal, [c.parameters for c in parameter_set.cases])
