"""Symbolic equations of motion by Lagrange's method (sympy.physics.mechanics).

The model of section 2.2 of Vu & Nguyen (2021): one rigid body (the vehicle)
tilting about the ground line by α, and a flywheel on it turned by δ relative
to the body by a DC motor through a k:1 gear.  The classes below each do one
step, in the style of :mod:`sympy.physics.mechanics`:

* :class:`VehicleEnergies` builds the kinetic energy (eqs. (1)–(4)) and the
  potential energy (eq. (5));
* :class:`MotorTorque` gives the motor torque of eq. (9) and applies it, with
  its reaction, to the flywheel and the body;
* :class:`VehicleLagrangian` forms Lagrange's equations (eq. (6)), giving
  eqs. (7) and (10), and solves them for the accelerations.

Nothing here is typed in from the paper's result: the equations come from the
energies and the applied torques alone.

References
----------
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, eqs. (1)–(10).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp
from sympy.physics import mechanics as me

from .params import DYNAMIC_PARAMETER_NAMES

__all__ = ["symbols", "VehicleEnergies", "MotorTorque", "VehicleLagrangian", "EquationsOfMotion",
           "equations_of_motion"]


@dataclass(frozen=True)
class _Symbols:
    params: tuple          # sympy Symbols in DYNAMIC_PARAMETER_NAMES order
    alpha: object          # dynamicsymbol α(t), tilt
    delta: object          # dynamicsymbol δ(t), flywheel angle relative to the body
    U: object              # dynamicsymbol U(t), motor voltage (input)
    tau_d: object          # dynamicsymbol tau_d(t), disturbance torque on the body
    t: object

    def __getitem__(self, name):
        return self.params[DYNAMIC_PARAMETER_NAMES.index(name)]


@functools.lru_cache(maxsize=None)
def symbols():
    """The model's sympy symbols (parameters, coordinates, inputs); built once."""
    params = tuple(sp.Symbol(n, positive=True) for n in DYNAMIC_PARAMETER_NAMES)
    alpha, delta = me.dynamicsymbols("alpha delta")
    U, tau_d = me.dynamicsymbols("U tau_d")  # time-varying inputs (sympy's linearizer needs them so)
    return _Symbols(params, alpha, delta, U, tau_d, me.dynamicsymbols._t)


class VehicleEnergies:
    """Kinetic and potential energy of the vehicle, eqs. (1)–(5).

    The body frame B is rotated by α about the ground axis N.z; the flywheel
    frame F by δ about B.z.  Point B (vehicle CoG) is at height h_b, point F
    (flywheel centre) at h_f on the body's up axis.
    """

    def __init__(self, sym=None):
        s = sym or symbols()
        self.sym = s
        self.N = me.ReferenceFrame("N")
        self.body_frame = self.N.orientnew("B", "Axis", [s.alpha, self.N.z])
        self.flywheel_frame = self.body_frame.orientnew("F", "Axis", [s.delta, self.body_frame.z])
        origin = me.Point("O")
        origin.set_vel(self.N, 0)
        self.body_cog = origin.locatenew("P_b", s["h_b"] * self.body_frame.y)
        self.flywheel_cog = origin.locatenew("P_f", s["h_f"] * self.body_frame.y)
        self.body_cog.v2pt_theory(origin, self.N, self.body_frame)
        self.flywheel_cog.v2pt_theory(origin, self.N, self.body_frame)
        body = me.RigidBody("vehicle", self.body_cog, self.body_frame, s["m_b"],
                            (me.inertia(self.body_frame, 0, 0, s["I_b"]), self.body_cog))
        wheel = me.RigidBody("flywheel", self.flywheel_cog, self.flywheel_frame, s["m_f"],
                             (me.inertia(self.flywheel_frame, 0, 0, s["I_f"]), self.flywheel_cog))
        self.bodies = (body, wheel)
        g = s["g"]
        # Heights above the ground line: h cos α, eq. (5).
        body.potential_energy = s["m_b"] * g * self.body_cog.pos_from(origin).dot(self.N.y)
        wheel.potential_energy = s["m_f"] * g * self.flywheel_cog.pos_from(origin).dot(self.N.y)

    @property
    def kinetic(self):
        """T of eq. (4)."""
        return sp.simplify(sum(b.kinetic_energy(self.N) for b in self.bodies))

    @property
    def potential(self):
        """V of eq. (5)."""
        return sp.simplify(sum(b.potential_energy for b in self.bodies))

    def lagrangian(self):
        return me.Lagrangian(self.N, *self.bodies)


class MotorTorque:
    """Motor torque of eq. (9) and the external disturbance torque.

    C_m = k T_m (U − T_e δ̇)/R acts on the flywheel about B.z and, as a
    reaction, on the body; ``tau_d`` acts on the body about N.z.
    """

    def __init__(self, energies):
        s = energies.sym
        self.C_m = s["k"] * s["T_m"] * (s.U - s["T_e"] * s.delta.diff(s.t)) / s["R"]
        z = energies.N.z
        self.forcelist = [
            (energies.flywheel_frame, self.C_m * z),
            (energies.body_frame, (-self.C_m + s.tau_d) * z),
        ]


@dataclass(frozen=True)
class EquationsOfMotion:
    """Result of :class:`VehicleLagrangian`: symbolic, built once.

    Attributes
    ----------
    lagrange_equations : tuple of sympy.Expr
        Lagrange's equations ``d/dt ∂L/∂q̇ − ∂L/∂q − Q = 0`` for q = (α, δ),
        i.e. eqs. (7) and (10).
    kinetic, potential : sympy.Expr
        T and V, eqs. (4)–(5).
    state : tuple
        Plain symbols (alpha, alpha_dot, delta_dot) standing for x = [α, α̇, δ̇].
    rhs : sympy.Matrix
        ẋ = f(x, U, τ_d, p), 3×1, with sin α kept (nonlinear).
    """

    lagrange_equations: tuple
    kinetic: object
    potential: object
    state: tuple
    inputs: tuple
    params: tuple
    rhs: object
    accelerations: tuple


class VehicleLagrangian:
    """Form Lagrange's equations with :class:`sympy.physics.mechanics.LagrangesMethod`."""

    def __init__(self, energies=None):
        self.energies = energies or VehicleEnergies()
        self.torque = MotorTorque(self.energies)
        s = self.energies.sym
        self.method = me.LagrangesMethod(self.energies.lagrangian(), [s.alpha, s.delta],
                                         forcelist=self.torque.forcelist, frame=self.energies.N)

    def form(self):
        """Return the :class:`EquationsOfMotion`."""
        s = self.energies.sym
        eqs = self.method.form_lagranges_equations()
        t = s.t
        ad, dd = s.alpha.diff(t), s.delta.diff(t)
        add, ddd = ad.diff(t), dd.diff(t)
        # The equations are linear in the accelerations: sympy's linear solver, then one fraction
        # each (sympy.together).  That is sympy.solve + sympy.simplify's result, term for term
        # (tested), in 0.15 s instead of 1.2 s; the simulator evaluates these very expressions.
        (sol,) = sp.linsolve(list(eqs), [add, ddd])
        x1, x2, x3 = sp.symbols("alpha alpha_dot delta_dot", real=True)
        u, tau = sp.symbols("U tau_d", real=True)
        to_state = [(ad, x2), (dd, x3), (s.alpha, x1), (s.U, u), (s.tau_d, tau)]
        acc_a, acc_d = (sp.together(a.subs(to_state)) for a in sol)
        rhs = sp.Matrix([x2, acc_a, acc_d])
        return EquationsOfMotion(
            lagrange_equations=tuple(sp.simplify(e) for e in eqs),
            kinetic=self.energies.kinetic,
            potential=self.energies.potential,
            state=(x1, x2, x3),
            inputs=(u, tau),
            params=s.params,
            rhs=rhs,
            accelerations=(acc_a, acc_d),
        )


@functools.lru_cache(maxsize=None)
def equations_of_motion():
    """The vehicle's :class:`EquationsOfMotion`, derived once per process."""
    return VehicleLagrangian().form()
