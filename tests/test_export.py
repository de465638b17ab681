"""Discretisation, float32 sections and the generated C (validate.deploy, validate.deploy.codegen, export CLI)."""

from __future__ import annotations

import json
import math
import re
import subprocess

import control as ct
import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from derive.controllers import load_controller, save_controller
from derive.errors import FlywheelBikeError, InputError, SystemTypeError
from derive.linearize import linear_plant
from derive.lti import ss_zpk
from derive.params import load_parameters
from validate import deploy
from validate.deploy import codegen
from validate.cli import main

import host_c

TS = 0.01  # s, paper section 4.3
CC = host_c.CC


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def ncfmr2():
    # Table 4, row 2 (ncfmr): the only printed 2nd-order controller that stabilises the linear plant
    return load_controller("paper:ncfmr2").ss


def _compile(tmp_path, real, name="ctrl"):
    """Generate, compile (C99, pedantic, warnings as errors) and load the controller as a shared library."""
    h, c = codegen.write_c(codegen.generate_c(real, "test"), tmp_path / name)
    return host_c.load_controller(c)


def _run_c(lib, tilt):
    return np.array([lib.flywheel_bike_step(float(x)) for x in np.asarray(tilt, np.float32)], np.float32)


# ---------------------------------------------------------------- discretisation

def test_zoh_poles_are_exponentials_and_tustin_prewarp_matches_exactly(ncfmr2):
    p_c = np.linalg.eigvals(np.asarray(ncfmr2.A))
    zoh = deploy.discretize(ncfmr2, TS, "zoh")
    np.testing.assert_allclose(np.sort_complex(zoh.poles), np.sort_complex(np.exp(p_c * TS)), rtol=1e-12)
    w0 = 150.0
    tus = deploy.discretize(ncfmr2, TS, "tustin", prewarp=w0)
    h_c = complex(ct.evalfr(ncfmr2, 1j * w0))
    h_d = complex(ct.evalfr(tus.discrete, np.exp(1j * w0 * TS)))
    assert abs(h_d - h_c) / abs(h_c) < 1e-9  # prewarping: exact agreement at w0
    plain = deploy.discretize(ncfmr2, TS, "tustin")
    h_p = complex(ct.evalfr(plain.discrete, np.exp(1j * w0 * TS)))
    assert abs(h_p - h_c) / abs(h_c) > 1e-3  # ... which plain Tustin does not have


def test_sampled_loop_poles_equal_those_of_an_independent_feedback_interconnection(ncfmr2, params):
    dc = deploy.discretize(ncfmr2, TS, "tustin")
    check = deploy.sampled_closed_loop(dc, params)
    assert [c.name for c in check.cases] == list(params.names)
    for case, loop in zip(params.cases, check.cases):
        Gd = ct.sample_system(linear_plant(case.parameters).ss, TS, method="zoh")
        cl = ct.feedback(Gd, dc.discrete, sign=-1)  # alpha/r with U = K (r - alpha): all 5 states
        ref = np.linalg.eigvals(np.asarray(cl.A))
        assert loop.discrete_poles.size == 5
        assert loop.spectral_radius == pytest.approx(np.max(np.abs(ref)), rel=1e-9)
        assert loop.discrete_stable == bool(np.max(np.abs(ref)) < 1)
        assert loop.continuous_stable  # ncfmr2 stabilises every load case in continuous time


def test_ncfmr2_at_10ms_tustin_is_unstable_on_case3_and_the_error_gives_the_numbers(ncfmr2, params):
    # measured: continuous closed loop stable on all cases (max Re -0.0140 on case3), but sampled at 10 ms
    # (plain Tustin) case3's crossover near 120 rad/s is too fast: |z| = 1.0434
    dc = deploy.discretize(ncfmr2, TS, "tustin", name="ncfmr2")
    check = deploy.sampled_closed_loop(dc, params)
    bad = [c.name for c in check.cases if not c.discrete_stable]
    assert bad == ["case3"]
    assert check.cases[params.names.index("case3")].spectral_radius == pytest.approx(1.0434, abs=1e-3)
    with pytest.raises(deploy.SamplingError, match=r"case3: the discrete closed loop at Ts = 0.01 s "
                                                   r"\(tustin\) is unstable: \|z\| = 1.043"):
        deploy.require_sampled_stability(check)
    # prewarping at 150 rad/s or halving Ts restores stability on every load case
    for dc2 in (deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0), deploy.discretize(ncfmr2, 0.005)):
        assert deploy.sampled_closed_loop(dc2, params).all_stable


def test_collapsing_margin_is_a_warning_with_both_numbers(ncfmr2, params):
    dc = deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0)
    check = deploy.sampled_closed_loop(dc, params)
    case3 = check.cases[params.names.index("case3")]
    assert case3.discrete_stable and case3.discrete_stability_margin < 0.5 * case3.continuous_stability_margin
    with pytest.warns(deploy.SamplingWarning, match=r"case3: stability margin 1/\|\|S\|\|inf collapses from "
                                                   r"0.46\d* \(continuous\) to 0.03"):
        deploy.require_sampled_stability(check)


def test_continuous_design_that_is_unstable_says_no_sampling_time_helps(params):
    zhou2 = load_controller("paper:zhou2").ss  # Table 4, row 1: a stable controller, cannot stabilise W(s)
    check = deploy.sampled_closed_loop(deploy.discretize(zhou2, TS), params)
    assert not any(c.continuous_stable for c in check.cases)
    with pytest.raises(deploy.SamplingError, match="no sampling time helps"):
        deploy.require_sampled_stability(check)


@pytest.mark.parametrize("ts", [0.0, -0.01, math.nan, math.inf, "abc", None])
def test_bad_sampling_time_is_rejected(ncfmr2, ts):
    with pytest.raises(InputError, match="sampling time Ts: expected a positive finite number of seconds but found "):
        deploy.discretize(ncfmr2, ts)


def test_bad_method_prewarp_and_system_are_rejected(ncfmr2):
    with pytest.raises(InputError, match=r"unknown discretisation method 'euler'; expected one of \['tustin', 'zoh'\]"):
        deploy.discretize(ncfmr2, TS, "euler")
    with pytest.raises(InputError, match="prewarping applies to the Tustin method only"):
        deploy.discretize(ncfmr2, TS, "zoh", prewarp=10.0)
    with pytest.raises(InputError, match=r"prewarp frequency must lie in \(0, pi/Ts\) = \(0, 314.159"):
        deploy.discretize(ncfmr2, TS, "tustin", prewarp=400.0)
    with pytest.raises(SystemTypeError, match="expected a SISO controller"):
        deploy.discretize(ct.rss(2, 2, 1), TS)
    with pytest.raises(SystemTypeError, match="expected a continuous-time controller"):
        deploy.discretize(ct.sample_system(ncfmr2, TS), TS)


# ---------------------------------------------------------------- float32 sections

@st.composite
def controllers(draw):
    """Random proper SISO controllers, stable and unstable, of order 1..6 (poles 0.1..60 rad/s), built in
    modal form (a well-conditioned realisation, as derive.controllers produces), random B, C, D."""
    n = draw(st.integers(1, 6))
    blocks, poles = [], []
    while len(poles) < n:
        mag = draw(st.floats(0.1, 60.0))
        sign = 1.0 if draw(st.booleans()) else -1.0
        if n - len(poles) >= 2 and draw(st.booleans()):
            ang = draw(st.floats(0.1, 1.4))
            sig, om = sign * mag * math.cos(ang), mag * math.sin(ang)
            blocks.append(np.array([[sig, om], [-om, sig]]))
            poles += [complex(sig, om), complex(sig, -om)]
        else:
            blocks.append(np.array([[sign * mag]]))
            poles.append(complex(sign * mag))
    A = np.zeros((n, n))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        A[i:i + k, i:i + k] = blk
        i += k
    entry = st.tuples(st.floats(0.1, 3.0), st.booleans()).map(lambda t: t[0] if t[1] else -t[0])  # 0.1 <= |v| <= 3
    vec = st.lists(entry, min_size=n, max_size=n)
    B = np.array(draw(vec)).reshape(n, 1)
    C = np.array(draw(vec)).reshape(1, n)
    D = np.array([[draw(st.sampled_from([0.0, 1.0, -50.0]))]])
    K = ct.ss(A, B, C, D) * draw(st.sampled_from([1.0, -4.5e4]))
    zeros = list(np.atleast_1d(ct.zeros(K)))
    # distinct roots (5 % apart): a cluster of repeated roots is ill-conditioned in any zero-pole form,
    # see test_clustered_poles_are_refused_not_exported
    for group in (poles, zeros):
        for j, a in enumerate(group):
            for b in group[j + 1:]:
                assume(abs(a - b) > 0.05 * max(abs(a), abs(b)))
    return K, n


@pytest.mark.slow
# random (hypothesis' database replays a failure found earlier); the cascade is compared section by section
# with the exact response of the discretised controller, within the first-order bound of its construction
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(controllers(), st.sampled_from(deploy.METHODS))
def test_sections_reproduce_random_controllers_and_float32_moves_poles_little(sample, method):
    K, n = sample
    dc = deploy.discretize(K, TS, method)
    real = deploy.sos_realization(dc)
    assert real.n_sections == (n + 1) // 2
    # the float64 cascade, run section after section, against the exact (50-digit) response of the
    # discretised controller's float64 matrices, within the first-order bound of how it was built
    # (_cascade_error_bound); an evaluation of the cascade as one coupled state space would instead carry
    # the rounding of its LU solve, which depends on the BLAS kernel (condition numbers up to 3e12,
    # test_sections_of_a_clustered_tustin_controller)
    w = np.pi / TS * np.logspace(-4, -0.01, 60)
    for wi, err, bound in _cascade_error_bound(real, dc, w):
        assert err <= bound, f"{method}, w = {wi:.4g} rad/s: relative error {err:.3g} > bound {bound:.3g}"
    # float32 rounding: the sections hold the poles themselves (a complex pair as sigma, omega; real poles on
    # the diagonal), so each pole z moves by |dz| <= u32 |z| and log(z)/Ts, which check_float32 compares, by
    # at most u32/(1 - u32)/Ts (plus the float64 rounding of the logarithms): relative to
    # max(|log z|/Ts, FLOAT32_POLE_FLOOR) that is far below the 1e-3 bar for these poles (>= 0.1 rad/s)
    chk = deploy.check_float32(real, raise_on_error=False)
    x = np.abs(np.log(chk.poles64.astype(complex))) / TS
    shift_bound = np.max((_U32 / (1 - _U32) / TS + 8 * _U * (x + 1 / TS))
                         / np.maximum(x, deploy.FLOAT32_POLE_FLOOR))
    assert chk.max_relative_shift <= shift_bound
    assert chk.unstable_poles64 == chk.unstable_poles32 == int(np.sum(np.abs(dc.poles) >= 1))


@pytest.mark.parametrize("method", deploy.METHODS)
def test_clustered_roots_are_realised_accurately(params, method):
    # a 5-fold pole and a triple zero (realised by python-control in companion form): Tustin maps the
    # continuous roots exactly and the 2 zeros at infinity to z = -1; ZOH poles are exp(p Ts)
    K = ct.ss(ct.zpk([-2.0] * 3, [-1.0] * 5, 3.0))
    real = deploy.sos_realization(deploy.discretize(K, TS, method, name="cluster"))
    chk = deploy.check_float32(real, params, raise_on_error=False)
    assert chk.realization_error < 1e-9 and chk.max_relative_shift < 1e-4
    assert not [p for p in chk.problems if "reproduce" in p]


def test_a_wrong_cascade_is_caught_by_the_float32_check(ncfmr2, params):
    import dataclasses
    real = deploy.sos_realization(deploy.discretize(ncfmr2, TS, prewarp=150.0, name="ncfmr2"))
    bad = real.sections64.copy()
    bad[0, 6] *= 1.001  # c1 of the only section, 0.1 % off
    broken = dataclasses.replace(real, sections64=bad)
    with pytest.raises(deploy.Float32Error, match=r"the section cascade does not reproduce the discretised "
                                                  r"controller: largest relative frequency-response error"):
        deploy.check_float32(broken, params)


def test_rounding_that_destabilises_is_an_error_with_numbers(ncfmr2, params):
    # an extra slow lag (pole at s = -2e-6 rad/s): Tustin puts it at z = 1 - 2e-8, which float32 cannot hold
    K = ct.series(ct.ss(ct.tf([1.0, 1e-5], [1.0, 2e-6])), ncfmr2)
    dc = deploy.discretize(K, TS, "tustin", prewarp=150.0, name="fragile")
    assert deploy.sampled_closed_loop(dc, params).all_stable  # fine in float64
    real = deploy.sos_realization(dc, anti_windup="none")
    with pytest.raises(deploy.Float32Error,
                       match=r"controller 'fragile' is not safe in float32: .*number of controller poles "
                             r"on/outside the unit circle \(|z| >= 1 - [0-9.e-]+\) from 1 to 2.*nominal: float32 rounding makes the "
                             r"discrete closed loop unstable: spectral radius 0.99999999\d+ -> 1(\.0+\d*)?;"):
        deploy.check_float32(real, params)


def test_conditioning_needs_minimum_phase_and_observer_stabilises_saturated_dynamics(ncfmr2):
    dc = deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0)
    for scheme in ("conditioning", "observer"):
        real = deploy.sos_realization(dc, anti_windup=scheme)
        assert np.max(np.abs(np.linalg.eigvals(real.antiwindup_matrix()))) < 1
    none = deploy.sos_realization(dc, anti_windup="none")
    assert np.max(np.abs(np.linalg.eigvals(none.antiwindup_matrix()))) > 1  # the controller itself
    nmp = ct.ss(ct.zpk([3.0], [-2.0, 4.0], -100.0))  # zero at s = +3: conditioning is not applicable
    with pytest.raises(InputError, match=r"'conditioning' needs the discrete controller's zeros strictly inside "
                                         r"the unit circle but the largest has \|z\| = 1.03.*, outside"):
        deploy.sos_realization(deploy.discretize(nmp, TS), anti_windup="conditioning")
    # strictly proper K(s): Tustin puts its zero at infinity exactly at z = -1, on the circle
    # whatever the rounding of the recomputed zeros (|z| = 1 +- 1e-16 on different machines)
    sp = ct.ss(ct.zpk([-3.0], [-2.0, 4.0, -20.0], 100.0))
    dsp = deploy.discretize(sp, TS)
    with pytest.raises(InputError, match=r"the largest has \|z\| = 1, on the unit circle .*z = -1\)"):
        deploy.sos_realization(dsp, anti_windup="conditioning")
    assert deploy.sos_realization(dsp, anti_windup="auto").anti_windup == "observer"
    assert deploy.sos_realization(dc, anti_windup="auto").anti_windup == "conditioning"
    with pytest.raises(InputError, match="unknown anti-windup scheme 'clamp'"):
        deploy.sos_realization(dc, anti_windup="clamp")
    with pytest.raises(InputError, match=r"U_max: expected a positive finite number of volts but found -1\.0"):
        deploy.sos_realization(dc, u_max=-1.0)


# ---------------------------------------------------------------- the generated C

@pytest.mark.parametrize("scheme", deploy.ANTI_WINDUP)
def test_generated_c_matches_python_float32_simulation_with_saturation(tmp_path, ncfmr2, scheme):
    dc = deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0, name="ncfmr2")
    real = deploy.sos_realization(dc, u_max=15.0, anti_windup=scheme)
    lib = _compile(tmp_path, real)
    rng = np.random.default_rng(7)
    tilt = np.concatenate([2e-4 * rng.standard_normal(300), 0.02 * rng.standard_normal(700)])
    u_c = _run_c(lib, tilt)
    u_py, _ = deploy.simulate_float32(real, tilt)
    assert np.max(np.abs(u_c.astype(float) - u_py.astype(float))) <= 1e-4  # V: the C and its Python emulation agree
    assert np.max(np.abs(u_c)) == pytest.approx(15.0)  # saturation is exercised
    assert np.any(np.abs(u_c) < 14.0)                  # ... and the linear range too
    # reset brings back the response from zero state; a NaN tilt gives 0 V and leaves the state alone
    lib.flywheel_bike_reset()
    again = _run_c(lib, tilt[:50])
    np.testing.assert_array_equal(again, u_c[:50])
    lib.flywheel_bike_reset()
    with_nan = _run_c(lib, np.concatenate([tilt[:10], [np.nan], tilt[10:20]]))
    assert with_nan[10] == 0.0
    np.testing.assert_array_equal(np.delete(with_nan, 10), u_c[:20])


def test_generated_c_matches_the_float64_discrete_controller_unsaturated(tmp_path, ncfmr2, params):
    dc = deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0, name="ncfmr2")
    real = deploy.sos_realization(dc, u_max=1e4, anti_windup="none")
    lib = _compile(tmp_path, real)
    rng = np.random.default_rng(3)
    # open loop: 1 s (the controller's own unstable pole z = 1.028 amplifies any rounding by 1.028^k)
    tilt = 1e-4 * rng.standard_normal(100)
    u_c = _run_c(lib, tilt).astype(float)
    u_ref = deploy.simulate_float64(real, tilt)
    assert np.max(np.abs(u_ref)) > 1.0
    assert np.max(np.abs(u_c - u_ref)) <= 1e-4  # V
    # closed loop with the ZOH-discretised linear plant (nominal), 20 s, random disturbance on the tilt
    Gd = ct.sample_system(linear_plant(params.nominal).ss, TS, method="zoh")
    A, B, C = (np.asarray(m, float) for m in (Gd.A, Gd.B, Gd.C))
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (dc.discrete.A, dc.discrete.B, dc.discrete.C, dc.discrete.D))
    lib.flywheel_bike_reset()
    x, xk = np.array([math.radians(0.01), 0.0, 0.0]), np.zeros(2)
    x_c = x.copy()
    worst = 0.0
    noise = 1e-5 * rng.standard_normal(2000)
    for k in range(2000):
        y = (C @ x)[0] + noise[k]
        u_ref = (Ck @ xk)[0] - Dk[0, 0] * y
        xk = Ak @ xk - Bk[:, 0] * y
        x = A @ x + B[:, 0] * u_ref
        y_c = (C @ x_c)[0] + noise[k]
        u_c = float(lib.flywheel_bike_step(y_c))
        x_c = A @ x_c + B[:, 0] * u_c
        worst = max(worst, abs(u_c - u_ref))
    assert worst <= 1e-4  # V


def test_generated_files_are_self_contained_c99(tmp_path, ncfmr2):
    real = deploy.sos_realization(deploy.discretize(ncfmr2, TS, prewarp=150.0), anti_windup="conditioning")
    code = codegen.generate_c(real, "paper:ncfmr2 */ injected")
    for text in (code.header, code.source):
        code_only = re.sub(r"/\*.*?\*/", "", text, flags=re.S)  # comments may mention the AVR's double
        assert "malloc" not in code_only and "double" not in code_only and "float" in code_only
    assert "void flywheel_bike_init(void);" in code.header
    assert "void flywheel_bike_reset(void);" in code.header
    assert "float flywheel_bike_step(float tilt_rad);" in code.header
    assert "injected" in code.source and "*/ injected" not in code.source
    # every coefficient literal round-trips the float32 value exactly
    for v in real.sections.reshape(-1):
        assert float(np.float32(float(codegen.c_float(v)[:-1]))) == v
    # a program that includes the header links against the source (no other file needed)
    (tmp_path / "main.c").write_text('#include "flywheel_bike_controller.h"\n#include <stdio.h>\n'
                                     'int main(void){flywheel_bike_init();'
                                     'printf("%.9g\\n",(double)flywheel_bike_step(0.001f));return 0;}\n')
    h, c = codegen.write_c(code, tmp_path)
    exe = tmp_path / "prog"
    subprocess.run([CC, *host_c.CFLAGS, "-o", str(exe),
                    str(tmp_path / "main.c"), str(c), "-lm"], check=True, capture_output=True)
    out = float(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout)
    expected, _ = deploy.simulate_float32(real, [0.001])
    assert out == pytest.approx(float(expected[0]), abs=1e-4)


def test_write_c_writes_both_or_neither(tmp_path, ncfmr2, monkeypatch):
    real = deploy.sos_realization(deploy.discretize(ncfmr2, TS, prewarp=150.0))
    code = codegen.generate_c(real)
    calls = []
    real_write = codegen.atomic_write_text

    def failing(path, text):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        real_write(path, text)

    monkeypatch.setattr(codegen, "atomic_write_text", failing)
    with pytest.raises(OSError, match="disk full"):
        codegen.write_c(code, tmp_path / "out")
    assert not (tmp_path / "out" / codegen.HEADER_NAME).exists()
    assert not (tmp_path / "out" / codegen.SOURCE_NAME).exists()


# ---------------------------------------------------------------- CLI

@pytest.mark.parametrize("flag", ["--ts", "--Ts"])
def test_cli_export_sampling_time_flag_and_its_alias(tmp_path, capsys, flag):
    status = main(["export", "--controller", "paper:ncfmr2", flag, "0.005", "--out", str(tmp_path), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0 and report["ts"] == 0.005   # plain Tustin at 5 ms is stable on every case


def test_cli_export_json_writes_both_files(tmp_path, capsys):
    status = main(["export", "--controller", "paper:ncfmr2", "--prewarp", "150", "--out", str(tmp_path),
                   "--json"])
    out, err = capsys.readouterr()
    assert status == 0
    report = json.loads(out)  # only JSON on stdout
    assert report["ts"] == 0.01 and report["method"] == "tustin" and report["anti_windup"] == "conditioning"
    assert report["u_max"] == 15.0  # parameter file, section 2.1
    assert sorted(report["files"]) == sorted(str(tmp_path / n) for n in (codegen.HEADER_NAME, codegen.SOURCE_NAME))
    assert all(c["discrete_stable"] for c in report["closed_loop"])
    assert len(report["closed_loop"][0]["discrete_poles"]) == 5
    assert report["float32"]["ok"] and report["float32"]["max_relative_pole_shift"] < 1e-6
    assert "collapses" in err  # the case3 margin warning goes to stderr
    assert (tmp_path / codegen.SOURCE_NAME).read_text().count("flywheel_bike_step") == 1


def test_cli_export_human_output(tmp_path, capsys):
    assert main(["export", "--controller", "paper:ncfmr2", "--ts", "0.005", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Discrete closed loop with the ZOH plant" in out and "case3" in out and "wrote" in out


@pytest.mark.parametrize("argv, message", [
    (["--ts", "0"], r"sampling time Ts: expected a positive finite number of seconds but found 0\.0"),
    (["--ts", "-0.01"], r"sampling time Ts: expected a positive finite number of seconds but found -0\.01"),
    (["--ts", "nan"], r"sampling time Ts: expected a positive finite number of seconds but found nan"),
    (["--ts", "inf"], r"sampling time Ts: expected a positive finite number of seconds but found inf"),
    (["--ts", "ten"], r"--ts \(sampling time in s\) must be a number but found 'ten'"),
    (["--method", "euler"], r"unknown discretisation method 'euler'; expected one of \['tustin', 'zoh'\]"),
    (["--anti-windup", "clamp"], "unknown anti-windup scheme 'clamp'"),
    (["--u-max", "0"], r"U_max: expected a positive finite number of volts but found 0\.0"),
    (["--method", "zoh", "--prewarp", "150"], "prewarping applies to the Tustin method only"),
    (["--prewarp", "1000"], r"prewarp frequency must lie in \(0, pi/Ts\)"),
    (["--controller", "paper:nope"], "unknown paper controller 'nope'"),
    ([], r"case3: the discrete closed loop at Ts = 0.01 s \(tustin\) is unstable: \|z\| = 1.043"),
])
def test_cli_export_bad_input_exit_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out_dir = tmp_path / "out"
    status = main(["export", "--controller", "paper:ncfmr2", "--out", str(out_dir)] + argv)
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("flywheel-bike export: error: ") and "Traceback" not in err
    assert re.search(message, err), err
    assert not out_dir.exists()


def test_cli_export_float32_unstable_controller_exit_2(tmp_path, capsys, ncfmr2):
    K = ct.series(ct.ss(ct.tf([1.0, 1e-5], [1.0, 2e-6])), ncfmr2)
    spec = tmp_path / "fragile.json"
    save_controller(spec, K, name="fragile")
    out_dir = tmp_path / "out"
    status = main(["export", "--controller", str(spec), "--prewarp", "150", "--anti-windup", "none",
                   "--out", str(out_dir)])
    err = capsys.readouterr().err
    assert status == 2
    assert "is not safe in float32" in err and "spectral radius" in err
    assert not out_dir.exists()


def test_cli_allow_unstable_exports_with_a_warning(tmp_path, capsys):
    status = main(["export", "--controller", "paper:zhou2", "--allow-unstable", "--out", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    assert status == 0
    report = json.loads(captured.out)
    assert not any(c["continuous_stable"] for c in report["closed_loop"])
    assert "continuous closed loop is already unstable" in captured.err
    assert issubclass(deploy.SamplingError, FlywheelBikeError)


@pytest.mark.slow
def test_cli_export_simulate_reports_continuous_and_sampled_side_by_side(tmp_path, capsys):
    status = main(["export", "--controller", "paper:ncfmr2", "--prewarp", "150", "--out", str(tmp_path),
                   "--simulate", "3", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0
    sim = report["simulation"]
    assert [c["case"] for c in sim["cases"]] == ["nominal", "case1", "case2", "case3", "case4"]
    for c in sim["cases"]:
        assert c["sampled"]["upright"]
        assert c["sampled"]["max_abs_alpha"] == pytest.approx(math.radians(2.0), abs=math.radians(0.5))
        assert set(c["continuous"]) == set(c["sampled"])


def test_cli_export_bad_simulate_exit_2(tmp_path, capsys):
    assert main(["export", "--controller", "paper:ncfmr2", "--out", str(tmp_path / "o"), "--simulate", "0"]) == 2
    assert "--simulate: expected a positive finite number of seconds but found '0'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_sampled_plant_with_compute_delay_matches_piecewise_integration(params):
    from scipy.integrate import solve_ivp
    G = linear_plant(params.nominal).ss
    A, B, C = (np.asarray(m, float) for m in (G.A, G.B, G.C))
    tau = 0.003
    Gd = deploy.sampled_plant(G, TS, tau)
    u = np.random.default_rng(5).standard_normal(30)
    x, z = np.array([0.01, 0.0, 0.0]), np.concatenate([[0.01, 0.0, 0.0], [0.0]])
    Ad, Bd, Cd = (np.asarray(m, float) for m in (Gd.A, Gd.B, Gd.C))
    u_prev = 0.0
    for k in range(u.size):
        for hold, span in ((u_prev, tau), (u[k], TS - tau)):
            x = solve_ivp(lambda t, xx: A @ xx + B[:, 0] * hold, (0, span), x, rtol=1e-12, atol=1e-15).y[:, -1]
        u_prev = u[k]
        z = Ad @ z + Bd[:, 0] * u[k]
        assert (Cd @ z)[0] == pytest.approx((C @ x)[0], rel=1e-8, abs=1e-13)
    with pytest.raises(InputError, match=r"compute delay must lie in \[0, Ts\] = \[0, 0.01\] s but found 0.02"):
        deploy.sampled_plant(G, TS, 0.02)


def test_half_a_millisecond_of_compute_delay_destabilises_case3_at_10ms(ncfmr2, params):
    # prewarped Tustin at 10 ms is stable on every case with no delay (|z| = 0.99986 on case3) but has
    # only 1/||S||inf = 0.031 there; measured: 0.2 ms still stable, 0.5 ms gives |z| = 1.0106
    dc = deploy.discretize(ncfmr2, TS, "tustin", prewarp=150.0, name="ncfmr2")
    assert deploy.sampled_closed_loop(dc, params, compute_delay=0.0002).all_stable
    check = deploy.sampled_closed_loop(dc, params, compute_delay=0.0005)
    assert [c.name for c in check.cases if not c.discrete_stable] == ["case3"]
    with pytest.raises(deploy.SamplingError, match=r"compute delay 0.0005 s\) is unstable: \|z\| = 1.010"):
        deploy.require_sampled_stability(check)
    # ... while Ts = 5 ms tolerates a 1 ms delay on every load case
    assert deploy.sampled_closed_loop(deploy.discretize(ncfmr2, 0.005), params, compute_delay=0.001).all_stable


@pytest.mark.parametrize("delay, message", [
    ("0.0005", r"case3: the discrete closed loop at Ts = 0.01 s \(tustin, compute delay 0.0005 s\) is unstable"),
    ("0.01", r"\(tustin, compute delay 0.01 s\) is unstable"),  # one whole sample: z^-1 in the loop
    ("0.0101", r"compute delay must lie in \[0, Ts\] = \[0, 0.01\] s but found 0.0101"),
    ("-1e-3", r"compute delay must lie in \[0, Ts\]"),
])
def test_cli_export_compute_delay_errors(tmp_path, capsys, delay, message):
    status = main(["export", "--controller", "paper:ncfmr2", "--prewarp", "150", f"--compute-delay={delay}",
                   "--out", str(tmp_path / "o")])
    assert status == 2
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def _found_controller():
    """The 6th-order controller hypothesis found (poles -cos 1 +- j sin 1, half of that, +1, +8 rad/s;
    gain -4.5e4): all its Tustin poles lie within 0.009 of z = 1."""
    c, s = np.cos(1.0), np.sin(1.0)
    A = np.zeros((6, 6))
    A[0:2, 0:2] = [[-c, s], [-s, -c]]
    A[2:4, 2:4] = 0.5 * np.array([[-c, s], [-s, -c]])
    A[4, 4], A[5, 5] = 1.0, 8.0
    B = -4.5e4 * np.array([[1.0, -0.25, -1.25, -1.0, 1.0, -1.75]]).T
    C = np.array([[-1.0, -1.0, 2.75, 0.25, -0.125, -2.5]])
    return ct.ss(A, B, C, [[0.0]])


_U = np.finfo(float).eps / 2  # unit roundoff of float64


def _mp_response(K):
    """s -> (K(s), K'(s)) in the current mpmath precision from K's float64 matrices (exact data)."""
    A, B, C = (mp.matrix(np.asarray(m, float).tolist()) for m in (K.A, K.B, K.C))
    d, n = mp.mpf(float(np.asarray(K.D)[0, 0])), A.rows

    def at(s):
        x = mp.lu_solve(s * mp.eye(n) - A, B)
        return (C * x)[0] + d, -(C * mp.lu_solve(s * mp.eye(n) - A, x))[0]
    return at


def _section_value(row, z):
    """Section response d + c (zI - A)^-1 b in float64 (the 2x2 resolvent by Cramer's rule)."""
    a11, a12, a21, a22, b1, b2, c1, c2, d = row
    det = (z - a11) * (z - a22) - a12 * a21
    return d + (c1 * ((z - a22) * b1 + a12 * b2) + c2 * (a21 * b1 + (z - a11) * b2)) / det


def _section_condition(row, z):
    """Condition numbers of a section's value N(z)/D(z) at z, in mpmath from its stored coefficients:
    kappa(N) + kappa(D) with kappa(p, z) = sum |p_k| |z|^k / |p(z)| (relative perturbations of the
    polynomial coefficients; Higham 2002, sec. 5.1), plus the componentwise condition number with respect
    to the nine stored modal coefficients (each derivative split into its numerator and determinant
    parts, so that separately rounded occurrences of a coefficient are covered)."""
    a11, a12, a21, a22, b1, b2, c1, c2, d = (mp.mpf(float(v)) for v in row)
    den = [mp.mpf(1), -(a11 + a22), a11 * a22 - a12 * a21]
    num = [d, d * den[1] + c1 * b1 + c2 * b2,
           d * den[2] - c1 * a22 * b1 + c1 * a12 * b2 + c2 * a21 * b1 - c2 * a11 * b2]
    poly = sum(sum(abs(p[k]) * abs(z) ** (2 - k) for k in range(3)) / abs(p[0] * z ** 2 + p[1] * z + p[2])
               for p in (num, den))
    p1, p2 = (z - a22) * b1 + a12 * b2, a21 * b1 + (z - a11) * b2
    det = (z - a11) * (z - a22) - a12 * a21
    S = c1 * p1 + c2 * p2
    by_a = ((a11, c2 * b2, z - a22), (a22, c1 * b1, z - a11), (a12, c1 * b2, a21), (a21, c2 * b1, a12))
    modal = (abs(d) + (abs(c1 * p1) + abs(c2 * p2) + abs(b1) * (abs(c1 * (z - a22)) + abs(c2 * a21))
                       + abs(b2) * (abs(c1 * a12) + abs(c2 * (z - a11)))) / abs(det)
             + sum(abs(a) * (abs(dS) / abs(det) + abs(S * dd) / abs(det) ** 2) for a, dS, dd in by_a))
    return poly + modal / abs(d + S / det)


def _realisation_condition(sys, s):
    """Relative condition number of D + C (sI - A)^-1 B at s under normwise relative perturbations of
    A, B, C, D (first order; covers the Tustin formulas' solves with I - A Ts/2 and the LU solve)."""
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    M = s * np.eye(A.shape[0]) - A
    x, y = np.linalg.solve(M, B[:, 0]), np.linalg.solve(M.T, C[0])
    two = lambda m: np.linalg.norm(m, 2)  # noqa: E731
    return (abs(D[0, 0]) + two(C) * np.linalg.norm(x) + np.linalg.norm(y) * two(B)
            + np.linalg.norm(y) * two(A) * np.linalg.norm(x)) / abs(D[0, 0] + C[0] @ x)


_U32 = float(np.finfo(np.float32).eps) / 2  # unit roundoff of float32


def _cascade_error_bound(real, dc, w, gamma=16):
    """``(w, err, bound)`` per frequency: the float64 cascade of ``real`` run section after section against the
    exact (50-digit) response H(z) of the discretised controller's float64 matrices, and its first-order
    error bound (the construction test_sections_of_a_clustered_tustin_controller explains, in z):

        bound(z) = gamma u [sum_i kappa_i(z) + max_z0 kappa_d(z0)] + sum_j r_j (1/|z - z_j| + 1/(R0 - |z_j|))

    * sections (kappa_i: _section_condition): each section formed from its roots and the gain, and evaluated,
      with relative errors of a few u in its coefficients;
    * roots z_j, the zeros and poles sos_realization uses (validate.deploy.sections: Tustin images of the
      continuous roots, ZOH poles exp(p Ts), ZOH zeros from the discrete matrices): the exact root of H lies
      within r_j = 2 |H/H'| (z_j) (Newton-Kantorovich; for a pole the step of 1/H, the same ratio).  It moves
      the response by r_j/|z - z_j| directly and by at most r_j/(R0 - |z_j|) through the gain, which
      derive.lti.zpk matches at three points z0 on the circle |z0| = R0 = 2 (1 + max |z_j|);
    * gain: H evaluated there in float64 (kappa_d: _realisation_condition, gamma u).
    """
    from validate.deploy.sections import _discrete_zeros_poles   # the roots sos_realization uses
    zeros, poles = _discrete_zeros_poles(dc)
    roots = np.concatenate([zeros, poles]).astype(complex)
    with mp.workdps(50):
        H = _mp_response(dc.discrete)

        def radius(z):
            try:
                h, dh = H(mp.mpc(complex(z)))
            except (ZeroDivisionError, TypeError):
                # z is a pole of the data to 50 digits (e.g. exp(p Ts) on A's diagonal): mpmath's LU raises
                # ZeroDivisionError for a pivot below its tolerance, and TypeError (no pivot row found) for
                # a column that is exactly zero
                return 0.0
            return 2.0 * float(abs(h / dh))
        moved = np.array([radius(z) for z in roots])
        R0 = 2.0 * (1.0 + np.max(np.abs(roots)))
        kappa_d = max(_realisation_condition(dc.discrete, R0 * np.exp(1j * np.pi * a)) for a in (0.37, 0.61, 0.83))
        through_gain = np.sum(moved / (R0 - np.abs(roots)))
        out = []
        for wi in w:
            z = np.exp(1j * wi * real.ts)
            exact = H(mp.mpc(z))[0]
            got = np.prod([_section_value(row, z) for row in real.sections64])
            err = float(abs(got - exact) / abs(exact))
            sections = sum(float(_section_condition(row, mp.mpc(z))) for row in real.sections64)
            bound = gamma * _U * (sections + kappa_d) + np.sum(moved / np.abs(z - roots)) + through_gain
            out.append((float(wi), err, float(bound)))
    return out


def test_sections_of_a_clustered_tustin_controller():
    # Hard case: all six Tustin poles lie within 0.009 of z = 1, so near z = 1 each section's denominator
    # is a difference of nearly equal numbers (its condition number reaches 1.6e5), and the zero s = 201.3
    # next to Tustin's c = 2/Ts = 200 goes to z = -299.9 with its error amplified 2c/|c - s|^2 = 220 times.
    #
    # Reference: the exact Tustin controller of the float64 data, K(c (z - 1)/(z + 1)) in 50 digits.
    # Claim: at every z the float64 cascade, run section after section, is within
    #   bound(z) = GAMMA u [sum_i kappa_i(z)  +  max_s0 kappa_d(s0)]
    #              + sum_roots r_j |tau'(s_j)| (1/|z - tau(s_j)| + 1/(R0 - |tau(s_j)|))
    # of it (relative), the first-order error budget of the construction:
    # * sections (kappa_i: _section_condition): N and D are formed from the roots with relative errors of a few u in
    #   their coefficients, weighted by kappa(N) + kappa(D) (Higham 2002, sec. 5.1); the modal coefficients
    #   follow, and the evaluation rounds, with relative errors of a few u in the nine stored coefficients,
    #   weighted by their componentwise condition number.  GAMMA = 16 covers the under eight roundings of
    #   each step (first order: relative errors <= GAMMA u move N/D by <= GAMMA u kappa);
    # * roots (the library's float64 poles and zeros of K(s), mapped by tau(s) = (c + s)/(c - s)): the exact
    #   root lies within r_j = 2 |K/K'| of the computed s_j (Newton-Kantorovich; for a pole the step of 1/K,
    #   the same |K/K'|); it moves the response directly by |dz_j|/|z - z_j| and through the gain, which
    #   ss_zpk matches on the circle |s0| = R0 = 2 (1 + max |root|) (at most |dz_j|/(R0 - |z_j|));
    # * gain: control's Tustin realisation evaluated at s0 (kappa_d, GAMMA u each).
    # The old check evaluated the cascade as one coupled 6-state system by an LU solve of zI - A, whose
    # condition number reaches 3e12 here: its 2.3e-6 (7.8e-7 with OpenBLAS's Haswell kernels, 4.8e-6 with
    # Sandybridge's) was that solve's rounding (bounded only by u kappa = 3e-4), not the cascade's, whose
    # error (2.6e-12 to 7.5e-12) is set by the zero s = 201.3, not by the pole cluster.
    GAMMA = 16
    K = _found_controller()
    dc = deploy.discretize(K, TS, "tustin")
    real = deploy.sos_realization(dc)
    c = 2.0 / TS
    zeros, poles, _ = ss_zpk(K)  # the roots sos_realization maps (derive.lti.tustin_roots)
    roots = np.concatenate([zeros, poles])
    tau = lambda s: (c + s) / (c - s)  # noqa: E731
    with mp.workdps(50):
        K_at = _mp_response(K)

        def radius(s):
            try:
                h, dh = K_at(mp.mpc(complex(s)))
            except ZeroDivisionError:  # s is a pole of the data to 50 digits (the diagonal entries 1, 8)
                return 0.0
            return 2.0 * float(abs(h / dh))
        moved = np.array([radius(s) for s in roots]) * np.abs(2 * c / (c - roots) ** 2)  # |dz_j| bound
        images = tau(roots)                     # the zero at infinity goes to z = -1 exactly (no error)
        R0 = 2.0 * (1.0 + max(1.0, np.max(np.abs(images))))
        kappa_d = max(_realisation_condition(dc.discrete, R0 * np.exp(1j * a))
                      for a in np.linspace(0.05, np.pi - 0.05, 64))
        through_gain = np.sum(moved / (R0 - np.abs(images)))
        for wi in np.pi / TS * np.logspace(-4, -0.01, 60):
            z = np.exp(1j * wi * TS)
            exact = K_at(c * (mp.mpc(z) - 1) / (mp.mpc(z) + 1))[0]
            got = np.prod([_section_value(row, z) for row in real.sections64])
            err = float(abs(got - exact) / abs(exact))
            sections = sum(float(_section_condition(row, mp.mpc(z))) for row in real.sections64)
            bound = GAMMA * _U * (sections + kappa_d) + np.sum(moved / np.abs(z - images)) + through_gain
            assert err <= bound, f"w = {wi:.4g} rad/s: relative error {err:.3g} > bound {bound:.3g}"


def test_cli_export_zoh_method_exports_the_zero_order_hold_controller(tmp_path, capsys, params):
    # fixed:2 (test_synth_sampled.FIXED2): its slow poles let the ZOH controller stabilise every case at 10 ms,
    # which ncfmr2 does not (|z| = 1.0007 to 1.14)
    from scipy.optimize import linear_sum_assignment
    from sampled_reference import U, delayed_zoh, eigenvalues_with_bounds, sampled_loop_matrix
    spec = tmp_path / "fixed2.json"
    save_controller(spec, ct.ss(ct.zpk([-0.1115, -6.093], [-16.73, 0.04253], -1581.5)), name="fixed2")
    K = load_controller(str(spec)).ss          # the data the export reads
    status = main(["export", "--controller", str(spec), "--method", "zoh", "--out", str(tmp_path / "o"), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0 and report["method"] == "zoh" and report["ts"] == TS and report["prewarp"] is None
    assert sorted(report["files"]) == sorted(str(tmp_path / "o" / n)
                                            for n in (codegen.HEADER_NAME, codegen.SOURCE_NAME))
    assert report["float32"]["ok"]
    # the controller's poles are exp(p Ts) of the continuous ones (not Tustin's (1 + p Ts/2)/(1 - p Ts/2)),
    # as the float32 sections hold them: within u32 |z| of exp(p Ts), p as computed (eigenvalue bound dp)
    p, dp = eigenvalues_with_bounds(K.A, forming=0)
    got = np.array([complex(*q) for q in report["controller_poles"]])
    i, j = linear_sum_assignment(np.abs(got[:, None] - np.exp(p[None, :] * TS)))
    e = np.exp(p[j] * TS)
    assert np.all(np.abs(got[i] - e) <= (_U32 + (TS * dp[j] + 2 * U)) * np.abs(e) * (1 + _U32)), (got, e)
    tustin = (1 + p * TS / 2) / (1 - p * TS / 2)   # apart by about (p Ts)^3/12: 3e-4 for the pole at -16.73
    assert np.max(np.min(np.abs(got[:, None] - tustin[None, :]), axis=1)) > 2 * _U32 * np.max(np.abs(e))
    # the closed loops it reports are those of the ZOH plant with the ZOH controller, built without validate
    # (tests/sampled_reference.py, matrix exponentials): pole by pole within both eigenvalue error bounds
    phi, gamma, _ = delayed_zoh(K, TS)
    Kd = ct.ss(phi, gamma, K.C, K.D, TS)
    dc = deploy.discretize(K, TS, "zoh")
    for case, row in zip(params.cases, report["closed_loop"]):
        assert row["case"] == case.name
        G = linear_plant(case.parameters).ss
        lam, d = eigenvalues_with_bounds(sampled_loop_matrix(G, Kd, TS))
        lam_e, d_e = eigenvalues_with_bounds(deploy.loop_matrix(deploy.sampled_plant(G, TS), dc.discrete))
        poles = np.array([complex(*q) for q in row["discrete_poles"]])
        assert poles.size == lam.size == 5
        i, j = linear_sum_assignment(np.abs(poles[:, None] - lam[None, :]))
        k = [int(np.argmin(np.abs(lam_e - q))) for q in poles[i]]
        assert np.all(np.abs(poles[i] - lam[j]) <= d[j] + d_e[k]), case.name
        assert row["discrete_stable"] and np.max(np.abs(lam) + d) < 1, case.name
