"""Tests of validate.recoverable: recoverable tilt (simulation + linear tail) and the physical limit (OCP)."""

import math

import casadi as ca
import numpy as np
import pytest

import derive
from derive.casadi_model import dynamics_function
from derive.controllers import load_controller
from derive.errors import InputError, SystemTypeError
from validate.recoverable import physical_limit, recoverable_tilt
from validate.simulator import reference_trajectory

DEG = math.pi / 180


@pytest.fixture(scope="module")
def nominal():
    return derive.load_parameters().nominal


@pytest.fixture(scope="module")
def limit(nominal):
    return physical_limit(nominal)


@pytest.fixture(scope="module")
def delayed(nominal):
    """The nominal vehicle's physical limit with one sample of 10 ms delay."""
    from validate.recoverable import delayed_physical_limit
    return delayed_physical_limit(nominal, 0.01, 1)


def _integrate_open_loop(params, alpha0, U, horizon):
    """CVODES on derive's dynamics with the piecewise-constant input U (independent of the OCP's RK4)."""
    f = dynamics_function()
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    dt = horizon / len(U)
    I = ca.integrator("ol", "cvodes", {"x": x, "p": u, "ode": f(x, u, ca.DM(params.vector()))}, 0.0, dt,
                      {"reltol": 1e-11, "abstol": 1e-12})
    z = np.array([alpha0, 0.0, 0.0])
    for uk in U:
        z = np.asarray(I(x0=z, p=uk)["xf"]).ravel()
    return z


def test_physical_limit_recovery_is_real(nominal, limit):
    # the OCP's input, re-integrated by CVODES, brings the vehicle upright within |U| <= U_max
    assert 2.0 < limit.limit_deg < 6.0
    assert limit.infeasible_deg - limit.limit_deg <= 0.01 + 1e-12
    U = np.array(limit.U)
    assert np.all(np.abs(U) <= nominal.U_max * (1 + 1e-6))
    z = _integrate_open_loop(nominal, limit.limit_deg * DEG, U, limit.horizon)
    # residual = the OCP's RK4 (12.5 ms) discretisation error, amplified by the unstable pole: ~1.5e-6 rad,
    # far inside the 0.1 deg = 1.7e-3 rad band of the recoverable-tilt definition
    assert abs(z[0]) < 1e-5 and abs(z[1]) < 1e-4
    assert abs(nominal.T_e * z[2]) <= nominal.U_max * (1 + 1e-6)   # the motor can hold it upright
    # near the limit the optimal input saturates for a long stretch (bang-bang)
    assert np.mean(np.abs(U) > 0.99 * nominal.U_max) > 0.1


def test_physical_limit_independent_of_horizon_and_grid(nominal, limit):
    longer = physical_limit(nominal, horizon=4.0, intervals=80)
    assert abs(longer.limit_deg - limit.limit_deg) <= 0.02


def test_physical_limit_scales_with_voltage(nominal, limit):
    # less voltage, smaller limit
    weaker = physical_limit(nominal.replace(U_max=10.0))
    assert weaker.limit_deg < limit.limit_deg - 0.5


@pytest.mark.parametrize("name", ["ncfmr2", "R15"])
def test_recoverable_tilt_bracket_and_limit(name, nominal, limit):
    K = load_controller(f"paper:{name}").ss
    r = recoverable_tilt(K, nominal)
    assert r.linear_gate == ("stable" if name == "ncfmr2" else "marginal")
    assert 0 < r.tilt_deg < r.first_failure_deg <= r.tilt_deg + 0.01 + 1e-12
    # no controller can beat the physical limit
    assert r.tilt_deg <= limit.limit_deg
    # independent check with CVODES over the same horizon
    t = np.linspace(0, r.t_sim, 601)
    ok = reference_trajectory(K, [r.tilt_deg * DEG, 0, 0], t)
    assert np.max(np.abs(ok[t >= r.t_sim - 5, 0])) < 0.1 * DEG
    bad = reference_trajectory(K, [(r.first_failure_deg + 0.05) * DEG, 0, 0], t)
    assert np.max(np.abs(bad[t >= r.t_sim - 5, 0])) >= 0.1 * DEG


def test_unstable_interconnection_recovers_nothing(nominal):
    # zhou2 (Table 4 row 1): a closed-loop pole at +0.0098 1/s; a 30 s simulation from 1 deg looks fine,
    # yet the recoverable tilt is 0 by the linear gate
    K = load_controller("paper:zhou2").ss
    t = np.linspace(0, 30, 301)
    z = reference_trajectory(K, [1 * DEG, 0, 0], t)
    assert abs(z[-1, 0]) < 0.1 * DEG
    r = recoverable_tilt(K, nominal)
    assert r.linear_gate == "unstable" and r.tilt_deg == 0.0


def test_bad_inputs(nominal):
    K = load_controller("paper:ncfmr2").ss
    with pytest.raises(InputError, match="t_sim: expected at least 2 \\* settle_window"):
        recoverable_tilt(K, nominal, t_sim=6.0, settle_window=5.0)
    with pytest.raises(SystemTypeError, match="params: expected VehicleParameters"):
        recoverable_tilt(K, {"m_b": 1.0})
    with pytest.raises(InputError, match="hi_deg: expected a tilt that cannot be recovered"):
        physical_limit(nominal, hi_deg=1.0)
    with pytest.raises(InputError, match="lo_deg, hi_deg"):
        physical_limit(nominal, lo_deg=5.0, hi_deg=4.0)


def test_sampled_recoverable_tilt(nominal, limit):
    # Arduino-like: Tustin at Ts = 10 ms, ZOH; the gate is the discrete interconnection
    r15 = load_controller("paper:R15").ss
    r = recoverable_tilt(r15, nominal, sampled=True, Ts=0.01)
    assert r.sampled and r.linear_gate == "marginal"
    assert 0 < r.tilt_deg <= limit.limit_deg
    z = recoverable_tilt(load_controller("paper:zhou2").ss, nominal, sampled=True, Ts=0.01)
    assert z.linear_gate == "unstable" and z.tilt_deg == 0.0


def test_case_limits_are_the_two_limits_of_each_case(nominal, limit, delayed):
    # one job for several cases: the same limits as one call each (the problems are only built once)
    from validate.recoverable import case_limits
    light = nominal.replace(m_b=nominal.m_b + 1.0)
    rows = case_limits((("nominal", nominal), ("light", light)), 0.01, 1)
    assert [r[0] for r in rows] == ["nominal", "light"]
    assert rows[0][1] == limit and rows[1][1] == physical_limit(light)
    assert rows[0][2] == delayed and rows[0][2].lead == pytest.approx(0.01)
    assert rows[0][2].limit_deg < rows[0][1].limit_deg
    assert case_limits((("nominal", nominal),), 0.01, 0) == [("nominal", limit, None)]


@pytest.mark.slow
@pytest.mark.parametrize("shift", [-0.5, 0.5])
def test_delayed_limit_from_a_poor_estimate_brackets_the_same_boundary(nominal, delayed, monkeypatch, shift):
    # the delayed estimate's bracket [est - 2 tol, est + 2 tol] wholly below the limit (its upper end
    # is recovered: the bisection goes on above it, up to hi_deg) or above it (its lower end is not)
    from validate import recoverable as rec
    good = delayed
    monkeypatch.setattr(rec, "_estimate_limit", lambda *a, **k: good.limit_deg + shift)
    lim = rec.delayed_physical_limit(nominal, 0.01, 1)
    assert 0 < lim.infeasible_deg - lim.limit_deg <= rec.TILT_TOLERANCE_DEG + 1e-12
    # both brackets hold the same boundary between recovered and unrecoverable tilts
    assert lim.limit_deg < good.infeasible_deg and good.limit_deg < lim.infeasible_deg
    assert lim.solves > good.solves
