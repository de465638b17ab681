"""A computation delay in the sampled nonlinear checks of ``validate --sampled`` (validate.simulator,
validate.recoverable), and ``validate --sampled --pil`` taking the delay measured on the simulated AVR."""

from __future__ import annotations

import json
import math
import shutil

import control as ct
import numpy as np
import pytest

from derive.controllers import load_controller
from derive.linearize import linear_plant
from derive.lti import closed_loop_system
from derive.params import load_parameters
from validate import deploy
from validate.cli import main
from validate.recoverable import _sampled_gate, recoverable_tilt
from validate.simulator import ClosedLoopSimulator, DiscreteStep

TS = 0.01  # s, paper section 4.3
DEG = math.pi / 180


def _linear_tilt(A_cl, a0, n):
    """The tilt of the discrete linear loop x+ = A_cl x from x = (a0, 0, ...) at samples 0 .. n - 1."""
    x = np.zeros(A_cl.shape[0])
    x[0] = a0
    out = np.empty(n)
    for k in range(n):
        out[k] = x[0]
        x = A_cl @ x
    return out


@pytest.fixture(scope="module")
def ncfmr2():
    return load_controller("paper:ncfmr2").ss  # Table 4, row 2


@pytest.mark.parametrize("tau, case", [(0.0, "nominal"), (0.0003, "nominal"), (0.0015, "nominal"),
                                       (0.006, "case1")])  # 6 ms: longer than the 5 ms integration step
def test_delayed_sampled_simulation_matches_the_delayed_linear_discrete_loop(ncfmr2, tau, case):
    # a tiny tilt keeps U far from 15 V: the nonlinear sampled loop is the linear one with the delayed ZOH
    # plant (validate.deploy.sampled_plant, itself checked against piecewise integration in test_export);
    # measured spectral radii: nominal 0.99984 up to 1.5 ms, case1 1.004 at 6 ms (slowly unstable)
    vehicle = load_parameters().case(case).parameters
    a0 = 1e-4 * DEG
    res = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=TS, compute_delay=tau).simulate([a0, 0.0, 0.0], 3.0,
                                                                                        params=vehicle)
    assert np.max(np.abs(res.U)) < 1.0
    Gd = deploy.sampled_plant(linear_plant(vehicle).ss, TS, tau)
    Kd = ct.sample_system(ncfmr2, TS, method="tustin")
    lin = _linear_tilt(closed_loop_system(Gd, Kd).A, a0, res.alpha.shape[1])
    assert np.max(np.abs(res.alpha[0] - lin)) <= 1e-3 * a0
    assert (res.held_voltage is None) == (tau == 0.0)
    if tau:
        assert res.held_voltage[0] == pytest.approx(res.U[0, -2], rel=1e-9)  # the last computed U, still on


def test_delay_changes_the_loop_and_the_gate_agrees_with_the_export_check(ncfmr2):
    params = load_parameters()
    dc = deploy.discretize(ncfmr2, TS, "tustin")
    for tau in (0.0, 0.0005, 0.002):
        check = deploy.sampled_closed_loop(dc, params, compute_delay=tau)
        for case, loop in zip(params.cases, check.cases):
            gate, _, (_, phi), _, _ = _sampled_gate(linear_plant(case.parameters).ss, ncfmr2, TS, tau)
            rho = float(np.max(np.abs(np.linalg.eigvals(phi))))
            assert rho == pytest.approx(loop.spectral_radius, rel=1e-9)
            assert phi.shape[0] == 5 + (tau > 0)
            assert (gate == "stable") == loop.discrete_stable


def test_recoverable_tilt_with_a_delay_runs_the_tail_with_the_held_voltage(ncfmr2):
    # plain Tustin at 10 ms on the nominal vehicle: stable up to 1.5 ms of delay, unstable at 2 ms
    # (|z| = 1.00048, see the test above); measured recoverable tilt (t_sim 12 s): 1.04 deg at 0 and 1.5 ms
    nominal = load_parameters().nominal
    fast = recoverable_tilt(ncfmr2, nominal, sampled=True, t_sim=12.0, tol_deg=1.0)
    late = recoverable_tilt(ncfmr2, nominal, sampled=True, t_sim=12.0, tol_deg=1.0, compute_delay=0.0015)
    too_late = recoverable_tilt(ncfmr2, nominal, sampled=True, t_sim=12.0, tol_deg=1.0, compute_delay=0.002)
    assert fast.linear_gate == late.linear_gate == "stable" and too_late.linear_gate == "unstable"
    assert late.tilt_deg > 0 and too_late.tilt_deg == 0.0
    assert abs(late.tilt_deg - fast.tilt_deg) <= 1.0
    with pytest.raises(ValueError, match=r"expected a ClosedLoopSimulator with compute delay 0.0015 s"):
        recoverable_tilt(ncfmr2, nominal, sampled=True, compute_delay=0.0015,
                         simulator=ClosedLoopSimulator(ncfmr2, sampled=True))


@pytest.mark.parametrize("kw, match", [
    ({"sampled": True, "compute_delay": 0.0101}, r"compute delay must lie in \[0, Ts\] = \[0, 0.01\] s"),
    ({"sampled": True, "compute_delay": -1e-3}, r"compute delay must lie in \[0, Ts\]"),
    ({"sampled": True, "compute_delay": "1e-3"}, r"compute_delay: expected a number of seconds"),
    ({"compute_delay": 1e-3}, r"a computation delay needs the sampled controller"),
])
def test_simulator_rejects_bad_delays(ncfmr2, kw, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoopSimulator(ncfmr2, **kw)


@pytest.mark.parametrize("argv, message", [
    (["--compute-delay", "0.001"], r"--compute-delay and --pil apply to the sampled controller: add --sampled"),
    (["--pil"], r"--compute-delay and --pil apply to the sampled controller: add --sampled"),
    (["--sampled", "--compute-delay", "0.011"], r"compute delay must lie in [0, Ts] = [0, 0.01] s but found 0.011"),
    (["--sampled", "--compute-delay", "nan"], r"compute delay must lie in [0, Ts]"),
])
def test_cli_validate_bad_delay_exit_2(capsys, argv, message):
    assert main(["validate", "--controller", "paper:ncfmr2"] + argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("flywheel-bike validate: error: ") and message.replace("\\", "") in err.replace("\\", "")


def test_cli_validate_pil_without_toolchain_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["validate", "--controller", "paper:ncfmr2", "--sampled", "--pil"]) == 2
    err = capsys.readouterr().err
    assert "processor in the loop needs avr-gcc, avr-size, simavr on PATH" in err and "Traceback" not in err


@pytest.mark.skipif(not all(shutil.which(t) for t in ("avr-gcc", "avr-size", "simavr")),
                    reason="needs avr-gcc, avr-size and simavr on PATH (apt-get install gcc-avr avr-libc simavr)")
@pytest.mark.slow
def test_cli_validate_sampled_pil_uses_the_measured_delay(capsys):
    assert main(["validate", "--controller", "paper:ncfmr2", "--sampled", "--pil", "--compute-delay", "0.0001",
                 "--box-samples", "16", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    p = report["pil"]
    assert p["anti_windup"] == "conditioning" and p["steps"] >= 500 and p["max_ulps"] <= 1
    assert p["compute_delay_measured"] == p["cycles_worst"] / 16e6 < 0.1 * TS
    assert report["compute_delay"] == pytest.approx(0.0001 + p["compute_delay_measured"], rel=1e-12)
    assert report["sampled"] and all(c["recoverable_tilt_deg"] >= 0 for c in report["cases"].values())


def test_a_delay_of_one_whole_sample_is_the_zoh_plant_times_one_sample():
    # tau = Ts: the new duty lands at the next sample instant, i.e. z^-1 G_zoh(z) exactly
    G = linear_plant(load_parameters().nominal).ss
    Gd = deploy.sampled_plant(G, TS, TS)
    ref = ct.sample_system(G, TS, method="zoh") * ct.tf([1], [1, 0], TS)
    z = np.exp(1j * np.linspace(1e-3, np.pi, 200))
    assert np.allclose(Gd(z), ref(z), rtol=1e-9, atol=0)
    assert np.allclose(Gd(z), deploy.sampled_plant(G, TS, TS * (1 - 1e-9))(z), rtol=1e-6)  # continuous in tau


@pytest.mark.parametrize("engine", ["casadi", "steps"])
def test_one_whole_sample_of_delay_in_both_simulator_engines_matches_the_linear_loop(ncfmr2, engine):
    # the delayed linear loop with ncfmr2 at 10 ms is unstable (|z| > 1, the reason a design for the
    # delayed loop is needed), so a short run from a tiny tilt is compared sample by sample
    vehicle = load_parameters().nominal
    a0 = 1e-5 * DEG
    Kd = ct.sample_system(ncfmr2, TS, method="tustin")
    if engine == "casadi":
        sim = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=TS, compute_delay=TS)
    else:
        sim = ClosedLoopSimulator(DiscreteStep(Kd, u_max=vehicle.U_max), compute_delay=TS)
    res = sim.simulate([a0, 0.0, 0.0], 0.3, params=vehicle)
    lin = _linear_tilt(closed_loop_system(deploy.sampled_plant(linear_plant(vehicle).ss, TS, TS), Kd).A, a0,
                       res.alpha.shape[1])
    assert np.max(np.abs(res.U)) < 1.0
    assert np.max(np.abs(res.alpha[0] - lin)) <= 1e-3 * np.max(np.abs(lin))
    assert res.alpha[0, 1] == pytest.approx(lin[1], rel=1e-6)  # nothing applied during the first sample
