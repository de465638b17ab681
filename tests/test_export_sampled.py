"""Sampled-data closed loop of the exported controller with the nonlinear CasADi vehicle (validate.deploy)."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from derive.casadi_model import dynamics_function, rk4_hold_function
from derive.controllers import load_controller
from derive.errors import SystemTypeError
from derive.linearize import linear_plant
from derive.lti import closed_loop_system
from derive.params import load_parameters
from validate import deploy
from validate.simulator import NO_SENSOR_ERRORS

TS = 0.01                      # s, paper section 4.3
ALPHA0 = math.radians(2.0)     # the paper's initial off-angle (section 4.2, Figure 13)


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def ncfmr2_150():
    # Table 4, row 2; Tustin prewarped at 150 rad/s: the plain-Tustin 10 ms loop is unstable on case3
    return deploy.discretize(load_controller("paper:ncfmr2").ss, TS, "tustin", prewarp=150.0, name="ncfmr2")


def test_rk4_hold_step_matches_an_adaptive_integrator(params):
    f = dynamics_function()
    p = np.array(params.nominal.vector())
    x0, u = np.array([math.radians(2.0), 0.1, -3.0]), 7.5
    F = rk4_hold_function(TS, 10)
    x1 = np.asarray(F(x0, u, p)).reshape(-1)
    ref = solve_ivp(lambda t, x: np.asarray(f(x, u, p)).reshape(-1), (0, TS), x0, rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(x1, ref, rtol=0, atol=1e-10)


def test_sampled_nonlinear_loop_matches_the_linear_discrete_loop_for_a_small_tilt(params, ncfmr2_150):
    # tiny tilt, no sensor errors, no saturation reached: the nonlinear sampled loop is the linear one
    real = deploy.sos_realization(ncfmr2_150, u_max=15.0, anti_windup="conditioning")
    a0 = math.radians(1e-4)
    run = deploy.simulate_sampled(real, params.nominal, alpha0=a0, t_final=3.0, sensor=NO_SENSOR_ERRORS)
    assert np.max(np.abs(run.u)) < 15.0
    Gd = ct.sample_system(linear_plant(params.nominal).ss, TS, method="zoh")
    A_cl = closed_loop_system(Gd, ncfmr2_150.discrete).A
    z = np.concatenate([[a0, 0.0, 0.0], np.zeros(ncfmr2_150.discrete.nstates)])
    lin = []
    for _ in range(run.alpha.size):
        lin.append(z[0])
        z = A_cl @ z
    lin = np.array(lin)
    assert np.max(np.abs(run.alpha - lin)) <= 1e-3 * a0 + 1e-9 * np.max(np.abs(lin))


@pytest.mark.slow
def test_exported_ncfmr2_keeps_every_load_case_upright_at_10ms_with_noise(params, ncfmr2_150):
    """Paper section 4.3: 10 ms, sensor noise (0.05 deg rms) and quantisation (16-bit accelerometer), 8-bit PWM,
    15 V, 2 deg initial tilt, 30 s; continuous and sampled results side by side."""
    real = deploy.sos_realization(ncfmr2_150, u_max=params.nominal.U_max, anti_windup="conditioning")
    rows = deploy.upright_table(real, params, t_final=30.0)
    assert [r[0] for r in rows] == list(params.names)
    for name, cont, samp in rows:
        assert samp.upright, (name, samp.max_abs_alpha, samp.final_abs_alpha)
        assert samp.max_abs_alpha <= ALPHA0 + math.radians(0.5)
        assert np.max(np.abs(samp.u)) <= 15.0 + 1e-6
        assert samp.saturated_fraction > 0.5  # 45 kV/rad of feedthrough turns 0.05 deg of noise into +-15 V
    # the continuous design (15 V, no anti-windup, no noise) falls on case2 and case4 (measured)
    assert [name for name, cont, _ in rows if not cont.upright] == ["case2", "case4"]
    text = deploy.format_upright_table(rows)
    assert "case4" in text and "sampled" in text and "continuous" in text


@pytest.mark.slow
def test_anti_windup_is_what_keeps_it_upright(params, ncfmr2_150):
    rows = deploy.anti_windup_comparison(ncfmr2_150, params, schemes=("none", "conditioning"), t_final=20.0)
    upright = {(scheme, case): run.upright for scheme, case, run in rows}
    assert not any(upright[("none", c)] for c in params.names)      # falls on every load case
    assert all(upright[("conditioning", c)] for c in params.names)  # upright on every load case


def test_plain_tustin_at_10ms_limit_cycles_on_case3_as_the_linear_check_predicts(params):
    K = load_controller("paper:ncfmr2").ss
    case3 = params.case("case3").parameters
    tails = {}
    for prewarp in (None, 150.0):
        real = deploy.sos_realization(deploy.discretize(K, TS, "tustin", prewarp=prewarp), anti_windup="conditioning")
        run = deploy.simulate_sampled(real, case3, t_final=20.0, sensor=NO_SENSOR_ERRORS)
        tails[prewarp] = (run, np.ptp(run.alpha[-500:]), np.mean(np.abs(run.u[-500:])))
    # |z| = 1.043 in the linear check: the saturated loop oscillates (bang-bang) instead of settling
    plain, ptp_plain, u_plain = tails[None]
    warped, ptp_warped, u_warped = tails[150.0]
    assert plain.saturated_fraction > 0.9 and u_plain > 14.0            # measured 98 %, 14.8 V
    assert ptp_plain > math.radians(1.0)                                 # measured 1.49 deg peak to peak
    assert ptp_warped < math.radians(0.01) and u_warped < 0.1            # settled: 8.5e-5 deg, 0.016 V


@pytest.mark.slow
def test_zhou2_looks_fine_for_10s_but_its_unstable_mode_runs_the_flywheel_away(params):
    # Table 4, row 1: closed-loop pole at +0.0180 1/s on case4 (continuous, linear)
    zhou2 = load_controller("paper:zhou2").ss
    case4 = params.case("case4")
    G = linear_plant(case4.parameters).ss
    assert np.max(np.linalg.eigvals(closed_loop_system(G, zhou2).A).real) == pytest.approx(0.0180, abs=5e-4)
    short = deploy.simulate_continuous(zhou2, case4.parameters, t_final=10.0)
    assert short.upright  # what a 10 s plot shows (paper Figure 17)
    long = deploy.simulate_continuous(zhou2, case4.parameters, t_final=300.0)
    assert not long.upright
    no_load_speed = case4.parameters.U_max / case4.parameters.T_e  # rad/s, back-EMF limit (333 rad/s)
    assert short.max_abs_delta_dot < 0.1 * no_load_speed   # measured 14 rad/s after 10 s
    assert long.max_abs_delta_dot > 0.8 * no_load_speed    # measured 294 rad/s (0.88) when it falls


def test_sampled_run_rejects_bad_parameters(ncfmr2_150):
    real = deploy.sos_realization(ncfmr2_150)
    with pytest.raises(SystemTypeError, match="expected VehicleParameters"):
        deploy.simulate_sampled(real, {"m_b": 1.0})


def test_compute_delay_in_the_nonlinear_loop_agrees_with_the_linear_check(params, ncfmr2_150):
    # linear check: 0.5 ms of delay makes case3 unstable (|z| = 1.0106); the saturated nonlinear loop then
    # oscillates at the 15 V limit instead of settling, as without delay it does not
    real = deploy.sos_realization(ncfmr2_150, anti_windup="conditioning")
    case3 = params.case("case3").parameters
    on_time = deploy.simulate_sampled(real, case3, t_final=20.0, sensor=NO_SENSOR_ERRORS)
    late = deploy.simulate_sampled(real, case3, t_final=20.0, sensor=NO_SENSOR_ERRORS, compute_delay=0.0005)
    assert on_time.saturated_fraction < 0.3 and np.mean(np.abs(on_time.u[-500:])) < 0.1
    assert late.saturated_fraction > 0.9 and np.mean(np.abs(late.u[-500:])) > 14.0
