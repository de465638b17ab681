"""Identification of the vehicle from logged experiments (``flywheel-bike identify``).

The logs are synthetic (tests/identify_data.py): the simulator's integrator on a vehicle no
other test uses (tests/data/identify_vehicle.toml), with 100 Hz sampling, saturation, a 2 ms
input delay, 0.05 deg rms tilt noise, IMU biases and a 2048-count encoder.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from derive.identify.api import identify
from derive.identify.identifiability import (IdentifiabilityError, Observation, derived_expression,
                                             identifiability, log_sensitivity)
from derive.mechanics import symbols
from derive.params import load_parameters
from validate.cli import main

import identify_data

DATA = Path(__file__).parent / "data"
TRUTH_FILE = DATA / "identify_vehicle.toml"
FREE = ("I_b", "I_f", "T_m", "T_e")
#: First guess: each free parameter 20-40 % off the truth (the bar's range).
GUESS_FACTORS = {"I_b": 1.3, "I_f": 0.7, "T_m": 1.25, "T_e": 0.75}


def _truth():
    return load_parameters(TRUTH_FILE).nominal


def _true_value(name, truth):
    if hasattr(truth, name) and " " not in name:
        return getattr(truth, name)
    f = sp.lambdify(list(symbols().params), derived_expression(name), modules="numpy")
    return float(f(*truth.vector()))


def _write_guess(path, truth, factors=GUESS_FACTORS):
    vals = truth.as_dict()
    for n, f in factors.items():
        vals[n] *= f
    path.write_text("[parameters]\n" + "".join(f"{n} = {v!r}\n" for n, v in vals.items()), encoding="ascii")
    return path


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify")
    truth = _truth()
    logs = identify_data.bench_logs(truth, d, seed=1)
    guess = _write_guess(d / "guess.toml", truth)
    vlog = identify_data.write_log(d / "balancing_validate.csv",
                                   identify_data.balancing_log(truth, np.random.default_rng(7)))
    return {"dir": d, "truth": truth, "logs": logs, "guess": guess, "validate": [("balancing", vlog)]}


@pytest.fixture(scope="module")
def identified(bench):
    out = bench["dir"] / "IDENTIFIED.toml"
    argv = ["identify", "--params", str(bench["guess"]), "--out", str(out), "--figures", str(bench["dir"] / "figs")]
    for kind, path in bench["logs"]:
        argv += ["--log", f"{kind}={path}"]
    for kind, path in bench["validate"]:
        argv += ["--validate", f"{kind}={path}"]
    t0 = time.perf_counter()
    status = main(argv)
    seconds = time.perf_counter() - t0
    t1 = time.perf_counter()
    res = identify(bench["guess"], bench["logs"], bench["validate"], FREE)
    return {"status": status, "seconds": seconds, "out": out, "res": res, "api_seconds": time.perf_counter() - t1}


def test_bars_three_experiments(identified, bench):
    """The bar: <= 30 s; every free parameter, E - I_f, k T_m/R, k T_m T_e/R within 2 % and inside its 95 % interval."""
    assert identified["status"] == 0
    assert identified["api_seconds"] <= 30.0, identified["api_seconds"]
    res, truth = identified["res"], bench["truth"]
    for name in FREE + ("E - I_f", "k T_m/R", "k T_m T_e/R"):
        e = res.estimate(name)
        tv = _true_value(name, truth)
        assert abs(e.value / tv - 1) <= 0.02, (name, e.value, tv)
        assert e.low <= tv <= e.high, (name, e.low, tv, e.high)
        assert 0 < e.std < 0.25 * abs(e.value)


def test_output_file_accepted_by_derive(identified, capsys):
    ps = load_parameters(identified["out"])
    for e in identified["res"].estimates:
        assert getattr(ps.nominal, e.name) == pytest.approx(e.value, rel=1e-15)
        tol = {t.name: t for t in ps.tolerance.parameters}[e.name]
        assert tol.dist == "normal" and tol.width == pytest.approx(e.std / e.value, rel=1e-12)
    text = identified["out"].read_text()
    assert "clamped=" in text and "balancing=" in text and "hanging=" in text
    capsys.readouterr()
    assert main(["derive", "--params", str(identified["out"])]) == 0


def test_result_record(identified, bench):
    res = identified["res"]
    n = len(res.free)
    C = res.correlation
    assert C.shape == (n, n)
    assert np.allclose(np.diag(C), 1.0) and np.allclose(C, C.T)
    assert np.all(np.linalg.eigvalsh(C) > 0)
    for a, b, r in res.strongly_correlated:
        assert abs(r) >= 0.9 and abs(C[res.free.index(a), res.free.index(b)] - r) < 1e-12
    roles = [e.role for e in res.experiments]
    assert roles == ["estimation"] * 3 + ["validation"]
    for e in res.experiments:
        for c in e.channels:
            assert 0 < c.fit_percent <= 100
    # the tilt residuals of balancing and hanging are white noise of the sensor's 0.05 deg rms
    for e in res.experiments[1:3]:
        ch = {c.channel: c for c in e.channels}["alpha"]
        assert ch.rms == pytest.approx(math.radians(identify_data.NOISE_DEG), rel=0.1)
    figs = sorted((bench["dir"] / "figs").glob("identify_*.png"))
    assert len(figs) == 4


def test_h_b_free_refused(bench, tmp_path, capsys):
    """The bar: with h_b free as well the logs determine the parameters only up to a common scale."""
    with pytest.raises(IdentifiabilityError, match=r"common scale of \(T_m, I_f, E - I_f, F\).*T_m and R enter "
                                                   r"only as k T_m/R"):
        identify(bench["guess"], bench["logs"], free=FREE + ("h_b",))
    out = tmp_path / "x.toml"
    argv = ["identify", "--params", str(bench["guess"]), "--out", str(out), "--free", "I_b,I_f,T_m,T_e,h_b"]
    for kind, path in bench["logs"]:
        argv += ["--log", f"{kind}={path}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "common scale of (T_m, I_f, E - I_f, F)" in err and "h_b" in err
    assert not out.exists()


def _row_space_equal(J, G):
    """Whether the row spaces of J and G (log-sensitivities) coincide (projection residuals)."""
    def basis(M):
        u, s, vt = np.linalg.svd(M)
        return vt[:int(np.sum(s > 1e-10 * s[0]))]
    A, B = basis(J), basis(G)
    if A.shape[0] != B.shape[0]:
        return False
    return np.allclose(A.T @ (A @ B.T), B.T, atol=1e-9)


def test_identifiability_tilt_channel_E_minus_If_and_F():
    """From tilt alone (the transfer function), among m_b, h_b, I_b only E - I_f and F are determined
    (as derive reports for the paper's eqs. (37)-(40))."""
    v = _truth()
    free = ("m_b", "h_b", "I_b")
    rep = identifiability(v, [Observation("balancing", ("alpha",))], free)
    assert rep.rank == 2 and not rep.identifiable
    s = symbols()
    J = log_sensitivity([sp.sympify(c, locals={str(p): p for p in s.params}) for c in rep.combinations[0]], free, v)
    G = log_sensitivity((derived_expression("E - I_f"), derived_expression("F")), free, v)
    assert _row_space_equal(J, G)


def test_identifiability_clamped_channel():
    """Clamped: the flywheel equation determines k T_m/(R I_f) and k T_m T_e/(R I_f) only."""
    v = _truth()
    free = ("I_f", "T_m", "T_e", "R")
    rep = identifiability(v, [Observation("clamped", ("delta_dot",))], free)
    assert rep.rank == 2
    s = symbols()
    a = s["k"] * s["T_m"] / (s["R"] * s["I_f"])
    G = log_sensitivity((a, a * s["T_e"]), free, v)
    J = log_sensitivity([sp.sympify(c, locals={str(p): p for p in s.params}) for c in rep.combinations[0]], free, v)
    assert _row_space_equal(J, G)


def test_identifiability_motor_ratio_refused(bench):
    with pytest.raises(IdentifiabilityError, match=r"common scale of \(T_m, R\)"):
        identify(bench["guess"], bench["logs"], free=FREE + ("R",))


def _bad(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="ascii")
    return p


def _csv(cols, rows):
    return ",".join(cols) + "\n" + "".join(",".join(repr(float(x)) for x in r) + "\n" for r in rows)


@pytest.fixture(scope="module")
def good_clamped(bench):
    return identify_data.clamped_log(bench["truth"], np.random.default_rng(3))


def _bad_cases(tmp_path, log):
    t, u, dd = log["t"], log["u"], log["delta_dot"]
    rows = list(zip(t, u, dd))
    nan = [list(r) for r in rows]
    nan[9][2] = math.nan
    dup = [list(r) for r in rows]
    dup[20][0] = dup[19][0]
    quiet = identify_data.clamped_log(_truth(), np.random.default_rng(4), level=0.0)
    return {
        "missing column": (_bad(tmp_path, "missing.csv", _csv(["t", "u"], [r[:2] for r in rows])),
                           r"missing\.csv: line 1: missing column\(s\) delta_dot"),
        "time": (_bad(tmp_path, "time.csv", _csv(["t", "u", "delta_dot"], dup)),
                 r"time\.csv: line 22: time not increasing"),
        "nan": (_bad(tmp_path, "nan.csv", _csv(["t", "u", "delta_dot"], nan)),
                r"nan\.csv: line 11: column delta_dot is NaN"),
        "short": (_bad(tmp_path, "short.csv", _csv(["t", "u", "delta_dot"], rows[:200])),
                  r"short\.csv: lines 2-201: too short: the log spans 1\.99 s, less than one time constant"),
        "no excitation": (identify_data.write_log(tmp_path / "quiet.csv", quiet),
                          r"quiet\.csv: lines 2-2002: no excitation"),
    }


@pytest.mark.parametrize("case", ["missing column", "time", "nan", "short", "no excitation"])
def test_bad_logs_exit_2_nothing_written(case, bench, good_clamped, tmp_path, capsys):
    path, pattern = _bad_cases(tmp_path, good_clamped)[case]
    out = tmp_path / "IDENTIFIED.toml"
    logs = [("clamped", path)] + [x for x in bench["logs"] if x[0] != "clamped"]
    argv = ["identify", "--params", str(bench["guess"]), "--out", str(out)]
    for kind, p in logs:
        argv += ["--log", f"{kind}={p}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    import re
    assert re.search(pattern, err), err
    assert "Traceback" not in err
    assert not out.exists()


COVERAGE_NAMES = FREE + ("E - I_f", "k T_m/R", "k T_m T_e/R")


def _coverage_run(job):
    """{name: whether the 95 % interval of one seeded 5 s bench run covers the truth}."""
    guess, directory, seed = job
    truth = _truth()
    d = Path(directory)
    d.mkdir()
    res = identify(Path(guess), identify_data.bench_logs(truth, d, seed=seed, duration=5.0), free=FREE)
    estimates = {n: res.estimate(n) for n in COVERAGE_NAMES}
    return {n: bool(e.low <= _true_value(n, truth) <= e.high) for n, e in estimates.items()}


@pytest.mark.slow
def test_coverage_50_seeded_repetitions(tmp_path):
    """Over 50 independent bench runs the 95 % intervals cover the truth at a rate consistent with
    95 % (two-sided exact binomial test at the 1 % level, for every reported quantity).

    The runs use 5 s logs (a fifth of the bars' 20 s, 2.7 s a fit instead of 15 s): the coverage
    of the intervals is a property of the method at any log length, and shorter logs, with wider
    intervals and a less linear model over them, are the harder case for it."""
    import multiprocessing
    import os

    from scipy.stats import binomtest

    truth = _truth()
    guess = _write_guess(tmp_path / "guess.toml", truth)
    reps = 50
    # the runs are independent: one process per core (each run is deterministic given its seed)
    jobs = [(str(guess), str(tmp_path / f"r{seed}"), seed) for seed in range(100, 100 + reps)]
    with multiprocessing.get_context("fork").Pool(min(2, os.cpu_count() or 1)) as pool:
        covered = pool.map(_coverage_run, jobs)
    hits = {n: sum(c[n] for c in covered) for n in COVERAGE_NAMES}
    print("coverage of the 95 % intervals over", reps, "runs:", hits)
    for n in COVERAGE_NAMES:
        assert binomtest(hits[n], reps, 0.95).pvalue >= 0.01, (n, hits[n], reps)


@pytest.mark.slow
def test_round_trip_run_on_identified_file_stable_on_true_vehicle(identified, bench, tmp_path, capsys):
    """identify, then `run --params IDENTIFIED.toml`: the recommended controller (sampled, delayed loop)
    is strictly stable on the true vehicle, re-checked on python-control's loop with derive.lti.is_stable."""
    import json

    import control as ct

    from derive import linear_plant
    from derive.controllers import controller_from_dict
    from derive.lti import is_stable
    from validate.deploy.discretise import sampled_plant

    out = tmp_path / "report"
    assert main(["run", "--params", str(identified["out"]), "--out", str(out)]) == 0
    capsys.readouterr()
    rec = json.loads((out / "results.json").read_text())["recommended"]
    K = controller_from_dict(rec["controller"], rec["name"]).ss
    G = linear_plant(bench["truth"]).ss
    if K.dt:
        whole, part = divmod(float(rec.get("delay_samples") or 0.0), 1.0)
        # a fraction of a sample: the delayed ZOH plant; whole samples: python-control's ZOH times z^-1
        loop = sampled_plant(G, K.dt, part * K.dt) if part else ct.c2d(G, K.dt, "zoh")
        for _ in range(int(whole)):
            loop = ct.series(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], K.dt), loop)
        cl = ct.feedback(ct.series(K, loop), 1)
    else:
        cl = ct.feedback(ct.series(K, G), 1)
    assert is_stable(cl.A, cl.dt or 0)


@pytest.mark.slow
def test_balancing_log_from_the_exported_c_in_the_loop(bench, tmp_path, capsys):
    """Software in the loop: a controller designed and exported for the true vehicle (order 2,
    Ts = 10 ms, 2 ms computation delay), its generated C compiled for the host, balances the
    vehicle with the sketch's LOG=2 excitation (a +-2 V PRBS on its output, then +-U_max and the
    8-bit PWM).  Identified from that log with the clamped and hanging ones, every free parameter
    and combination is within 2 % of the truth and inside its 95 % interval."""
    import host_c

    truth = bench["truth"]
    K, ctrl = tmp_path / "K.json", tmp_path / "controller"
    common = ["--params", str(TRUTH_FILE), "--ts", str(identify_data.TS), "--compute-delay", "0.002"]
    assert main(["synth", "--method", "fixed", "--order", "2", *common, "--out", str(K)]) == 0
    assert main(["export", "--controller", str(K), *common, "--out", str(ctrl)]) == 0
    capsys.readouterr()
    lib = host_c.load_controller(ctrl / "flywheel_bike_controller.c")
    log = identify_data.sil_balancing_log(truth, lib.flywheel_bike_step, np.random.default_rng(3))
    # the C kept the vehicle up through the excitation, and the log holds PWM levels
    assert np.max(np.abs(log["alpha"])) < math.radians(5.0)
    levels = log["u"] / (truth.U_max / 255.0)
    assert np.allclose(levels, np.round(levels), rtol=0, atol=1e-9) and np.max(np.abs(log["u"])) <= truth.U_max
    sil = identify_data.write_log(tmp_path / "balancing_sil.csv", log)
    logs = [(k, p) for k, p in bench["logs"] if k != "balancing"] + [("balancing", sil)]
    assert [k for k, _ in logs] == ["clamped", "hanging", "balancing"]
    res = identify(bench["guess"], logs, free=FREE)
    for name in FREE + ("E - I_f", "k T_m/R", "k T_m T_e/R"):
        e = res.estimate(name)
        tv = _true_value(name, truth)
        assert abs(e.value / tv - 1) <= 0.02, (name, e.value, tv)
        assert e.low <= tv <= e.high, (name, e.low, tv, e.high)
