"""Tests of validate.simulator: RK4 batch integrator vs CVODES, linear limit, sampling, noise, disturbance."""

import math

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

import derive
from derive.controllers import load_controller
from derive.errors import InputError, SystemTypeError
from derive.lti import closed_loop_system
from validate.simulator import (FALL_ANGLE, RECOVERED, ClosedLoopSimulator, DiscreteStep, SensorModel, SimulationResult,
                                SuccessRule, reference_trajectory, simulate, sparse_realisation)

DEG = math.pi / 180


@pytest.fixture(scope="module")
def ncfmr2():
    return load_controller("paper:ncfmr2").ss   # Table 4, row 2


@pytest.fixture(scope="module")
def r15():
    return load_controller("paper:R15").ss      # eqs. (41)-(42)


@pytest.fixture(scope="module")
def nominal():
    return derive.load_parameters().nominal


@pytest.mark.parametrize("name,tilt_deg", [("R15", 2.0), ("R15", 4.0), ("ncfmr2", 2.0), ("ncfmr2", 4.5)])
def test_rk4_matches_cvodes(name, tilt_deg, r15, ncfmr2):
    K = r15 if name == "R15" else ncfmr2
    res = ClosedLoopSimulator(K).simulate([tilt_deg * DEG, 0, 0], 10.0, record_every=5)
    Z = reference_trajectory(K, [tilt_deg * DEG, 0, 0], res.time)
    assert np.max(np.abs(Z[:, 0] - res.alpha[0])) < 1e-5
    assert abs(Z[-1, 0] - res.alpha[0, -1]) < 1e-6          # the bench's accuracy bar
    assert np.max(np.abs(Z[:, 2] - res.delta_dot[0])) < 1e-2 * max(1, np.max(np.abs(Z[:, 2])))
    # controller state in the original coordinates
    np.testing.assert_allclose(res.controller_state[0], Z[-1, 3:], rtol=1e-3,
                               atol=1e-6 * max(1, np.max(np.abs(Z[-1, 3:]))))


def test_sparse_realisation_same_transfer_function(r15):
    Kb, T = sparse_realisation(r15)
    w = np.logspace(-2, 3, 50)
    a = r15.frequency_response(w).complex.ravel()
    b = Kb.frequency_response(w).complex.ravel()
    np.testing.assert_allclose(b, a, rtol=1e-8)
    assert np.linalg.cond(T) < 1e3


def test_small_tilt_matches_linear_closed_loop(ncfmr2, nominal):
    # 0.01 deg: no saturation, sin(alpha) = alpha to 1e-12 -> the linear interconnection A_cl
    x0 = [0.01 * DEG, 0, 0]
    res = ClosedLoopSimulator(ncfmr2, step=0.001).simulate(x0, 3.0)
    assert res.saturated_fraction[0] == 0
    Acl = closed_loop_system(derive.linear_plant(nominal).ss, ncfmr2).A
    z0 = np.concatenate([x0, np.zeros(ncfmr2.nstates)])
    lin = np.array([sla.expm(Acl * t) @ z0 for t in res.time])
    np.testing.assert_allclose(res.alpha[0], lin[:, 0], rtol=0, atol=1e-4 * x0[0])
    np.testing.assert_allclose(res.delta_dot[0], lin[:, 2], rtol=0, atol=1e-4 * np.max(np.abs(lin[:, 2])))


def test_batch_equals_single_runs(ncfmr2, nominal):
    case4 = derive.load_parameters().case("case4").parameters
    sim = ClosedLoopSimulator(ncfmr2)
    x0 = np.array([[1 * DEG, 0, 0], [3 * DEG, 0.1, 0], [-2 * DEG, 0, 5.0]])
    batch = sim.simulate(x0, 2.0, params=[nominal, case4, nominal], tau_d=[0.0, 0.0, 0.05])
    for i, (p, tau) in enumerate(((nominal, 0.0), (case4, 0.0), (nominal, 0.05))):
        one = sim.simulate(x0[i], 2.0, params=p, tau_d=tau)
        np.testing.assert_allclose(batch.alpha[i], one.alpha[0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(batch.U[i], one.U[0], rtol=1e-12, atol=1e-12)


def test_saturation_and_falling(ncfmr2):
    res = ClosedLoopSimulator(ncfmr2).simulate([[2 * DEG, 0, 0], [8 * DEG, 0, 0]], 10.0)
    assert np.all(np.abs(res.U) <= 15.0 + 1e-12)             # U_max = 15 V, section 2.1
    assert 0 < res.saturated_fraction[0] < 0.05
    assert res.saturated_fraction[1] > 0.5
    assert abs(res.alpha[0, -1]) < 0.1 * DEG                 # recovered
    assert abs(res.alpha[1, -1]) > 1.0                       # fallen (no ground in the model)
    low = ClosedLoopSimulator(ncfmr2).simulate([2 * DEG, 0, 0], 1.0, U_max=5.0)
    assert np.max(np.abs(low.U)) == pytest.approx(5.0)


def test_constant_disturbance_steady_state(ncfmr2, nominal):
    # small torque: nonlinear steady state = linear prediction -A_cl^-1 B_d tau
    tau = 0.01
    plant = derive.linear_plant(nominal)
    Acl = closed_loop_system(plant.ss, ncfmr2).A
    Bd = np.concatenate([np.asarray(plant.ss_disturbance.B)[:, 1], np.zeros(ncfmr2.nstates)])
    z_ss = -np.linalg.solve(Acl, Bd * tau)
    # slowest closed-loop mode about -0.016 1/s: 600 s is ~10 time constants
    res = ClosedLoopSimulator(ncfmr2).simulate([0, 0, 0], 600.0, tau_d=tau, record_every=100)
    assert res.alpha[0, -1] == pytest.approx(z_ss[0], rel=1e-3)
    assert res.delta_dot[0, -1] == pytest.approx(z_ss[2], rel=1e-3)


def test_sampled_controller_converges_to_continuous(ncfmr2):
    # Tustin + ZOH at Ts -> 0 approaches the continuous controller
    x0 = [1 * DEG, 0, 0]
    cont = ClosedLoopSimulator(ncfmr2, Ts=0.001).simulate(x0, 2.0)
    fine = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=0.0002).simulate(x0, 2.0, record_every=5)
    assert np.max(np.abs(fine.alpha[0] - cont.alpha[0])) < 2e-3 * DEG * 10


def test_paper_ncfmr2_falls_with_sensor_noise(ncfmr2):
    # section 4.3: Arduino at Ts = 10 ms with an MPU-6050.  Noise-free, the Tustin-sampled
    # ncfmr2 recovers from 2 deg; with 0.05 deg rms tilt noise its feedthrough of
    # -4.531e4 V/rad (Table 4) saturates U almost all the time and the vehicle falls.
    sim = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=0.01)
    clean = sim.simulate([2 * DEG, 0, 0], 20.0)
    noisy = sim.simulate([[2 * DEG, 0, 0]] * 4, 20.0, sensor=SensorModel(noise_std=0.05 * DEG, seed=1))
    assert abs(clean.alpha[0, -1]) < 0.1 * DEG
    assert np.all(np.abs(noisy.alpha[:, -1]) > 10 * DEG)
    assert np.all(noisy.saturated_fraction > 0.9)


def test_noise_is_seeded(ncfmr2):
    sim = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=0.002)
    a = sim.simulate([0, 0, 0], 1.0, sensor=SensorModel(noise_std=0.05 * DEG, seed=3))
    b = sim.simulate([0, 0, 0], 1.0, sensor=SensorModel(noise_std=0.05 * DEG, seed=3))
    c = sim.simulate([0, 0, 0], 1.0, sensor=SensorModel(noise_std=0.05 * DEG, seed=4))
    z = sim.simulate([0, 0, 0], 1.0)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    assert np.max(np.abs(a.alpha - c.alpha)) > 0
    assert np.all(z.alpha == 0)
    assert np.max(np.abs(a.U)) > 0
    # a bias alone (noise-free) acts like a constant tilt offset: U follows -K(0) * bias at first
    bias = sim.simulate([0, 0, 0], 0.004, sensor=SensorModel(bias=0.001 * DEG))
    assert bias.U[0, 0] != 0


def test_bad_inputs(ncfmr2):
    sim = ClosedLoopSimulator(ncfmr2)
    with pytest.raises(InputError, match=r"x0: expected shape \(3,\) or \(n_batch, 3\) but found \(1, 2\)"):
        sim.simulate([0.1, 0], 1.0)
    with pytest.raises(InputError, match="t_final: expected a positive horizon"):
        sim.simulate([0.1, 0, 0], -1.0)
    with pytest.raises(InputError, match="params: expected 1 or 2 parameter sets"):
        sim.simulate([[0.1, 0, 0]] * 2, 1.0, params=[derive.load_parameters().nominal] * 3)
    with pytest.raises(SystemTypeError, match="sensor: expected SensorModel"):
        sim.simulate([0.1, 0, 0], 1.0, sensor=0.05)
    with pytest.raises(InputError, match=r"sensor model: noise_std: .*; pwm_levels: expected an integer >= 0"):
        SensorModel(noise_std=-1, pwm_levels=-1)
    with pytest.raises(InputError, match="quantisation .* is simulated with a ControllerStep"):
        sim.simulate([0.1, 0, 0], 1.0, sensor=SensorModel(quantum=1e-4))
    with pytest.raises(InputError, match="step: expected a divisor of Ts"):
        ClosedLoopSimulator(ncfmr2, step=0.003)
    with pytest.raises(SystemTypeError, match="controller: expected a control.StateSpace"):
        simulate(ct.tf([1], [1, 1]), [0, 0, 0], 1.0)


def test_controller_step_loop_matches_the_batch_sampled_loop(ncfmr2, nominal):
    # the same Tustin controller at 10 ms, the same RK4 step (1 ms) with U held: once as a
    # float64 DiscreteStep called sample by sample, once inside the CasADi batch integrator
    Kd = ct.sample_system(ncfmr2, 0.01, method="tustin")
    steps = ClosedLoopSimulator(DiscreteStep(Kd, u_max=nominal.U_max), step=0.001)
    batch = ClosedLoopSimulator(ncfmr2, sampled=True, Ts=0.01, step=0.001)
    a = steps.simulate([2 * DEG, 0, 0], 5.0)
    b = batch.simulate([2 * DEG, 0, 0], 5.0)
    assert steps.engine == "steps" and batch.engine == "casadi"
    assert a.alpha.shape == b.alpha.shape
    assert np.max(np.abs(b.U[0, :-1])) == pytest.approx(nominal.U_max)    # saturates at first
    np.testing.assert_allclose(a.alpha[0], b.alpha[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.U[0, :-1], b.U[0, :-1], rtol=0, atol=1e-6)


def test_sensor_quantisation_and_pwm_in_the_step_loop(ncfmr2, nominal):
    Kd = ct.sample_system(ncfmr2, 0.01, method="tustin")
    sensor = SensorModel(quantum=1e-3, pwm_levels=15)          # 1 mrad steps, 1 V steps
    res = ClosedLoopSimulator(DiscreteStep(Kd, u_max=nominal.U_max)).simulate([0.3 * DEG, 0, 0], 0.5,
                                                                                 sensor=sensor)
    u = res.U[0]
    np.testing.assert_allclose(u, np.round(u), atol=1e-12)      # whole volts
    assert sensor.measure(0.0014, 0.0) == pytest.approx(0.001) and sensor.measure(0.0016, 0.0) == pytest.approx(0.002)


def _result(alpha, dt=0.1, diverged=False):
    alpha = np.atleast_2d(np.asarray(alpha, float))
    t = np.arange(alpha.shape[1]) * dt
    z = np.zeros_like(alpha)
    return SimulationResult(time=t, alpha=alpha, alpha_dot=z, delta_dot=z, U=z,
                            controller_state=np.zeros((alpha.shape[0], 0)),
                            saturated_fraction=np.zeros(alpha.shape[0]),
                            diverged=np.array([diverged] * alpha.shape[0]), step=dt, sampled=False)


def test_success_rule_band_window_fall_and_statistic():
    band = 0.1 * DEG
    settled = np.r_[np.linspace(2, 0, 60) * DEG, np.zeros(60)]       # 12 s, the last 6 s at 0
    late = settled.copy()
    late[-20] = 1.5 * band                                           # one excursion 2 s before the end
    fell = settled.copy()
    fell[10] = 20 * DEG
    res = _result([settled, late, fell])
    assert RECOVERED.holds(res).tolist() == [True, False, True]      # no fall bound
    board = SuccessRule(band_deg=0.5, settle_window=1.0, fall_deg=10.0, statistic="mean")
    assert board.holds(res).tolist() == [True, True, False]          # excursion outside the last second
    mean = SuccessRule(settle_window=5.0, statistic="mean")
    assert mean.holds(res)[1] and not RECOVERED.holds(res)[1]        # 1.5 band once: mean below, max above
    assert not RECOVERED.holds(_result([settled], diverged=True))[0]
    with pytest.raises(InputError, match="statistic: expected 'max' or 'mean' but found 'median'"):
        SuccessRule(statistic="median")


def test_fall_freezes_the_record():
    a = np.r_[0.0, 1.0, 2.0, 3.5, 7.0, np.nan]
    frozen = _result([a]).frozen_after_fall()
    np.testing.assert_array_equal(frozen.alpha[0], [0.0, 1.0, 2.0, 3.5, 3.5, 3.5])


def test_a_batch_maps_the_one_compiled_trajectory(ncfmr2, nominal, tmp_path, monkeypatch):
    # one C compilation per controller and horizon: batches of any size map the compiled trajectory,
    # and give each trajectory exactly as simulated alone (the virtual machine agrees to rounding)
    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(tmp_path))
    K = ct.ss(ct.series(ncfmr2, ct.tf([1.0], [1 / 3000.0, 1.0])))      # a fast lag: many RK4 substeps
    sim = ClosedLoopSimulator(K)
    x0 = np.array([[t * DEG, 0.0, 0.0] for t in (1.0, 2.0, 3.0, 4.0, 5.0)])
    batch = sim.simulate(x0, 12.0, params=nominal, record_every=5)
    alone = [sim.simulate(x, 12.0, params=nominal, record_every=5) for x in x0[[0, 3]]]
    pair = sim.simulate(x0[[0, 3]], 12.0, params=nominal, record_every=5)
    assert len(list(tmp_path.glob("sim_*.so"))) == 1
    for i, k in enumerate((0, 3)):
        assert np.array_equal(batch.alpha[k], alone[i].alpha[0]) and np.array_equal(pair.alpha[i], alone[i].alpha[0])
        # (the last voltage is formed after the run, by numpy: a batch's matrix product may round differently)
        assert np.array_equal(batch.U[k, :-1], alone[i].U[0, :-1])
        assert batch.U[k, -1] == pytest.approx(alone[i].U[0, -1], rel=1e-12, abs=1e-15)
    vm = ClosedLoopSimulator(K, jit=False).simulate(x0[:1], 12.0, params=nominal, record_every=5)
    assert np.allclose(vm.alpha[0], alone[0].alpha[0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("fast_lag,jit", [(False, True), (True, True), (True, False)])
def test_stop_fallen_freezes_the_fallen_and_keeps_the_others_bit_for_bit(ncfmr2, nominal, fast_lag, jit, tmp_path,
                                                                         monkeypatch):
    # the pieces of the horizon run the same steps as one call (compiled, or CasADi's virtual machine
    # for a batch small enough), so a trajectory that stays up is identical; one that falls is held
    # at its first record beyond FALL_ANGLE, as the ControllerStep loop holds it
    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(tmp_path))
    K = ct.ss(ct.series(ncfmr2, ct.tf([1.0], [1 / 3000.0, 1.0]))) if fast_lag else ncfmr2
    sim = ClosedLoopSimulator(K, jit=jit)
    x0 = np.array([[t * DEG, 0.0, 0.0] for t in (2.0, 8.0, -1.5, 12.0, -9.0)])
    whole = sim.simulate(x0, 6.0, params=nominal, record_every=5)
    cut = sim.simulate(x0, 6.0, params=nominal, record_every=5, stop_fallen=True)
    fell = np.any(np.abs(whole.alpha) > FALL_ANGLE, axis=1)
    assert list(fell) == [False, True, False, True, True]
    for b in range(len(x0)):
        if not fell[b]:
            for name in ("alpha", "alpha_dot", "delta_dot", "U", "controller_state"):
                assert np.array_equal(getattr(cut, name)[b], getattr(whole, name)[b]), (b, name)
            assert cut.saturated_fraction[b] == pytest.approx(whole.saturated_fraction[b], rel=1e-12)
            continue
        k = int(np.flatnonzero(np.abs(whole.alpha[b]) > FALL_ANGLE)[0])
        assert np.array_equal(cut.alpha[b, :k + 1], whole.alpha[b, :k + 1])
        assert np.all(cut.alpha[b, k:] == whole.alpha[b, k]) and np.all(cut.delta_dot[b, k:] == whole.delta_dot[b, k])
        assert np.all(cut.U[b, k:] == whole.U[b, k - 1])
        # the held U is at the limit, so every sample after the fall counts as saturated
        n_rec = len(whole.time) - 1
        assert abs(cut.U[b, k - 1]) == pytest.approx(nominal.U_max)
        assert (n_rec - k) / n_rec <= cut.saturated_fraction[b] <= 1.0
        assert not RECOVERED.holds(cut)[b] and not cut.diverged[b]
    assert list(RECOVERED.holds(cut)) == list(RECOVERED.holds(whole))


def test_the_cache_rebuilds_a_damaged_or_foreign_library(ncfmr2, nominal, tmp_path, monkeypatch):
    # a library cut short (a crash or full disk between the compiler's write and the disk), or one
    # whose record names another compiler or CPU, is rebuilt, never loaded: loading a truncated
    # shared object dies with SIGBUS, and code built for another CPU with SIGILL
    import json

    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(tmp_path))
    K = ct.ss(ct.series(ncfmr2, ct.tf([1.0], [1 / 3000.0, 1.0])))      # enough steps to compile
    x0 = np.array([2.0 * DEG, 0.0, 0.0])
    clean = ClosedLoopSimulator(K).simulate(x0, 12.0, params=nominal)
    (lib,) = tmp_path.glob("sim_*.so")
    record = lib.with_suffix(".json")
    meta = json.loads(record.read_text())
    assert meta["sha256"] and meta["flags"] and meta["machine"]
    with open(lib, "r+b") as f:          # truncated to 1 kB
        f.truncate(1024)
    again = ClosedLoopSimulator(K).simulate(x0, 12.0, params=nominal)
    assert np.array_equal(again.alpha, clean.alpha) and lib.stat().st_size > 1024
    record.write_text(json.dumps({**meta, "machine": "another-cpu"}))   # foreign record
    lib_bytes = lib.read_bytes()
    third = ClosedLoopSimulator(K).simulate(x0, 12.0, params=nominal)
    assert np.array_equal(third.alpha, clean.alpha)
    assert json.loads(record.read_text())["machine"] == meta["machine"] and lib.read_bytes() == lib_bytes
    assert not list(tmp_path.glob("*.tmp"))
