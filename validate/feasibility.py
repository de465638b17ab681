"""Limits of the vehicle below which no design or generated code means anything.

``problems = voltage_floor_problems(parameter_set, u_max=None)``

The motor's stall torque at the supply limit, k T_m U_max / R (the flywheel
at rest: no back-EMF), is the largest torque the flywheel can put on the
body; gravity pulls with F g sin(alpha).  So no input with |U| <= U_max
holds the vehicle beyond the *static tilt limit*

    alpha_s = asin(min(1, k T_m U_max / (R F g)))

(4.1 deg for the paper's vehicle at 15 V).  A controller is meaningless when
alpha_s is below the tilt sensor's noise: the vehicle would fall from a tilt
the sensor cannot tell from noise, and C code saturating there computes
nothing but noise.  The floor is the deployment's sensor model,
:data:`validate.simulator.BOARD_SENSOR` (0.05 deg rms, a complementary-filtered
MPU-6050 tilt); for the paper's vehicle it is U_max >= 0.18 V.

References
----------
D. T. Vu and T. H. Nguyen, "Design Low-Order Robust Controller for
Self-Balancing Two-Wheel Vehicle", Math. Probl. Eng. 2021, 6693807,
section 2.1 (15 V motor), Table 1.
"""

from __future__ import annotations

import math

__all__ = ["static_tilt_limit", "voltage_floor_problems"]


def static_tilt_limit(params, u_max=None):
    """``alpha_s = static_tilt_limit(params)``: asin(min(1, k T_m U_max/(R F g))) in rad."""
    u = params.U_max if u_max is None else float(u_max)
    ratio = params.k * params.T_m * u / (params.R * params.F * params.g)
    return math.asin(min(1.0, ratio))


def voltage_floor_problems(parameter_set, u_max=None, what="U_max"):
    """Every load case whose static tilt limit is below the tilt sensor's noise (see module docstring).

    Parameters
    ----------
    parameter_set : derive.params.ParameterSet
    u_max : float, optional
        A voltage limit replacing each case's ``U_max`` (e.g. ``--u-max``).
    what : str
        The name of the limit in the messages.

    Returns
    -------
    list of str
        Each naming the limit, its value, the case and the floor; empty when fine.
    """
    from validate.simulator import BOARD_SENSOR

    noise = BOARD_SENSOR.noise_std
    problems = []
    for case in parameter_set.cases:
        p = case.parameters
        u = p.U_max if u_max is None else float(u_max)
        alpha = static_tilt_limit(p, u)
        if alpha < noise:
            floor = math.sin(noise) * p.R * p.F * p.g / (p.k * p.T_m)
            problems.append(
                f"{what} = {u:.3g} V is below the floor {floor:.3g} V of load case {case.name}: its stall "
                f"torque k T_m U_max/R holds the vehicle only up to {math.degrees(alpha):.3g} deg of tilt, "
                f"below the tilt sensor's noise {math.degrees(noise):.3g} deg rms (validate.simulator.BOARD_SENSOR), "
                f"so no controller can act on what it measures")
    return problems
