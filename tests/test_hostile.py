"""Hostile but fair input: special files, odd paths, absurd numbers, signals.

Every case ends in exit status 2 with a message naming the input and the
problem (or in a correct result), and leaves no file replaced, no directory
behind and no process running.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from derive.controllers import controller_from_dict
from derive.errors import ControllerSpecError, ParameterError
from derive.io import OWNER_MARKER, Heartbeat, atomic_replace_dir, atomic_write_text, clean_stale_siblings
from derive.params import load_parameters, parameters_from_dict
from validate.cli import main

from conftest import ONE_CASE_RUN
from one_case_run import NOMINAL    # paper Table 1

ROOT = Path(__file__).resolve().parents[1]

# the signals during the write phase and the progress lines are those of the one-case vehicle's run,
# which test_faults.py reads too
pytestmark = pytest.mark.xdist_group(ONE_CASE_RUN)


def _toml(path, load_cases=0, **changes):
    values = {**NOMINAL, **changes}
    lines = ["[parameters]"] + [f"{k} = {v!r}" for k, v in values.items()]
    for i in range(load_cases):
        lines += ["[[load_case]]", f'name = "c{i}"', f"m_b = {10.024 + 0.01 * i!r}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def _err(capsys, argv):
    status = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return status, captured.err


# ----------------------------------------------------------------------------- output paths

@pytest.fixture
def odd_paths(tmp_path):
    regular = tmp_path / "regular.json"
    regular.write_text("keep me\n")
    link = tmp_path / "link.json"
    link.symlink_to(regular)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine\n")
    return {"regular": regular, "link": link, "fifo": fifo, "busy": busy, "dir": tmp_path}


@pytest.mark.parametrize("argv", [
    ["reduce", "--controller", "paper:zhou2", "--method", "balancmr", "--order", "1"],
    ["synth", "--method", "lmi"],
    ["synth", "--method", "fixed", "--order", "1"],
])
@pytest.mark.parametrize("target, what", [("link", "symbolic link"), ("fifo", "FIFO"), ("dir", "directory"),
                                          ("/proc/flywheel-bike-x", "/proc"), ("/dev/null", "/dev"),
                                          ("/sys/flywheel-bike-x", "/sys")])
def test_file_outputs_refused_before_computation(capsys, odd_paths, argv, target, what):
    out = str(odd_paths[target]) if target in odd_paths else target
    t0 = time.perf_counter()
    status, err = _err(capsys, argv + ["--out", out])
    assert status == 2
    assert out.rstrip("/").split("/")[-1] in err and what in err
    assert time.perf_counter() - t0 < 5.0          # checked before any synthesis or reduction
    assert odd_paths["regular"].read_text() == "keep me\n"
    assert odd_paths["link"].is_symlink()
    assert Path(odd_paths["fifo"]).is_fifo()


@pytest.mark.parametrize("target, what", [("regular", "regular file"), ("busy", "did not write"),
                                          ("link", "symbolic link"), ("fifo", "FIFO")])
def test_run_out_refused_before_computation(capsys, odd_paths, target, what):
    t0 = time.perf_counter()
    status, err = _err(capsys, ["run", "--out", str(odd_paths[target])])
    assert status == 2 and what in err and str(odd_paths[target]) in err
    assert time.perf_counter() - t0 < 5.0
    assert odd_paths["regular"].read_text() == "keep me\n"
    assert (odd_paths["busy"] / "notes.txt").read_text() == "mine\n"
    assert not [p for p in odd_paths["dir"].iterdir() if ".old-" in p.name or ".build-" in p.name]


def test_export_out_refused(capsys, odd_paths):
    status, err = _err(capsys, ["export", "--controller", "paper:ncfmr2", "--out", str(odd_paths["regular"])])
    assert status == 2 and "regular file" in err and "expected a directory" in err
    d = odd_paths["dir"] / "code"
    d.mkdir()
    os.mkfifo(d / "flywheel_bike_controller.h")
    status, err = _err(capsys, ["export", "--controller", "paper:ncfmr2", "--out", str(d)])
    assert status == 2 and "flywheel_bike_controller.h" in err and "FIFO" in err


def test_atomic_writes_never_replace_special_files(odd_paths):
    with pytest.raises(ValueError, match="symbolic link"):
        atomic_write_text(odd_paths["link"], "x")
    with pytest.raises(ValueError, match="FIFO"):
        atomic_write_text(odd_paths["fifo"], "x")
    assert odd_paths["link"].is_symlink() and odd_paths["regular"].read_text() == "keep me\n"
    build = odd_paths["dir"] / "build"
    build.mkdir()
    with pytest.raises(ValueError, match="regular file"):
        atomic_replace_dir(build, odd_paths["regular"])
    with pytest.raises(ValueError, match="did not write"):
        atomic_replace_dir(build, odd_paths["busy"])
    assert odd_paths["regular"].read_text() == "keep me\n" and (odd_paths["busy"] / "notes.txt").exists()


def test_own_report_directory_is_replaced(tmp_path):
    target = tmp_path / "report"
    for text in ("first", "second"):
        build = tmp_path / f"build-{text}"
        build.mkdir()
        (build / "report.md").write_text(text)
        atomic_replace_dir(build, target)
        assert (target / "report.md").read_text() == text and (target / OWNER_MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_stale_build_directories_cleaned_by_next_run(capsys, tmp_path):
    dead = 2 ** 22 + 12345                          # above the default pid_max: no such process
    stale = [tmp_path / f".rep.build-{dead}-abc", tmp_path / f".rep.old-{dead}"]
    alive = tmp_path / f".rep.build-{os.getppid()}-xyz"
    for d in stale + [alive]:
        d.mkdir()
        (d / "report.md").write_text("partial")
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters\n")
    status, err = _err(capsys, ["run", "--out", str(tmp_path / "rep"), "--params", str(bad)])
    assert status == 2 and "not valid TOML" in err
    assert not any(d.exists() for d in stale) and "removed" in err
    assert alive.exists() and "still running" in err
    assert clean_stale_siblings(tmp_path / "rep") == [f"left in place {alive}: process {os.getppid()} is still running"]


# ----------------------------------------------------------------------------- input files

def test_special_files_as_inputs(capsys, odd_paths):
    fifo = str(odd_paths["fifo"])
    t0 = time.perf_counter()
    status, err = _err(capsys, ["derive", "--params", fifo])       # must not block on open
    assert status == 2 and "FIFO" in err and fifo in err
    status, err = _err(capsys, ["validate", "--controller", fifo])
    assert status == 2 and "FIFO" in err and "not found" not in err
    status, err = _err(capsys, ["validate", "--controller", str(odd_paths["dir"])])
    assert status == 2 and "is a directory" in err and "not found" not in err
    assert time.perf_counter() - t0 < 10.0


def test_non_utf8_parameter_file_named_with_position(capsys, tmp_path):
    f = _toml(tmp_path / "p.toml")
    f.write_bytes(f.read_bytes() + b'[[load_case]]\nname = "c1"\ndescription = "caf\xe9"\n')
    status, err = _err(capsys, ["derive", "--params", str(f)])
    assert status == 2 and "not UTF-8" in err and "line 16" in err and "0xe9" in err
    f.write_bytes(bytes(range(256)))
    status, err = _err(capsys, ["derive", "--params", str(f)])
    assert status == 2 and "not UTF-8" in err


def test_huge_integers(capsys, tmp_path):
    f = _toml(tmp_path / "p.toml", m_b=10 ** 400)
    f.write_text(f.read_text() + "[[load_case]]\nname = \"c1\"\nh_b = " + "9" * 500 + "\n")
    status, err = _err(capsys, ["derive", "--params", str(f)])
    assert status == 2 and "parameters.m_b" in err and "401 digits" in err and "load_case[0] (c1).h_b" in err
    with pytest.raises(ControllerSpecError, match=r"den\[1\]: expected a number within the float range"):
        controller_from_dict({"num": [1], "den": [1, 10 ** 400]})


def test_deep_json(capsys, tmp_path):
    f = tmp_path / "deep.json"
    f.write_text("[" * 200000 + "]" * 200000)
    status, err = _err(capsys, ["validate", "--controller", str(f)])
    assert status == 2 and "nested too deeply" in err
    g = tmp_path / "deepmeta.json"
    g.write_text('{"num": [1], "den": [1, 1], "metadata": ' + "[" * 980 + "]" * 980 + "}")
    status, err = _err(capsys, ["reduce", "--controller", str(g), "--method", "balancmr", "--order", "1"])
    assert status == 2 and "nested too deeply" in err


def test_bad_controller_and_bad_parameters_reported_together(capsys, tmp_path):
    c = tmp_path / "c.json"
    c.write_text(json.dumps({"num": [1], "den": [1, "x"]}))
    p = _toml(tmp_path / "p.toml", h_b=-1.0)
    for argv in (["validate"], ["export"]):
        status, err = _err(capsys, argv + ["--controller", str(c), "--params", str(p)])
        assert status == 2 and "den[1]" in err and "parameters.h_b" in err


# ----------------------------------------------------------------------------- conditioning

@pytest.mark.parametrize("changes, names", [
    ({"I_f": 1e-12}, ["I_f = 1e-12", "B[2]"]),
    ({"g": 1e300}, ["g = 1e+300", "A[1][0]"]),
    ({"I_f": 1e300}, ["I_f = 1e+300", "near-singular"]),
    ({"h_b": 1e-160, "h_f": 1e-160, "I_b": 1e-310}, ["underflows", "I_b = 1e-310"]),
    ({"m_b": 1e300, "h_b": 1e10}, ["overflows", "m_b = 1e+300"]),
    ({"h_b": 1e-200, "h_f": 1e-200, "I_b": 1e-300, "I_f": 1e-300}, ["A[1][2]", "3.89e+297"]),
])
def test_conditioning_names_parameters(capsys, tmp_path, changes, names):
    status, err = _err(capsys, ["derive", "--json", "--params", str(_toml(tmp_path / "p.toml", **changes))])
    assert status == 2
    for n in names:
        assert n in err


def test_conditioning_in_load_cases_and_replace(tmp_path):
    data = {"parameters": dict(NOMINAL), "load_case": [{"name": "tiny", "I_f": 1e-12}]}
    with pytest.raises(ParameterError, match=r"load_case\[0\] \(tiny\): linear model entry B\[2\]"):
        parameters_from_dict(data)
    with pytest.raises(ParameterError, match=r"I_f = 1e-12"):
        load_parameters().nominal.replace(I_f=1e-12)
    assert load_parameters().nominal.replace(I_f=1e-3).I_f == 1e-3


def test_documented_check_is_the_real_one():
    guide = (ROOT / "docs" / "howto" / "parameter-file.md").read_text()
    assert "E − I_f ≤ 0" not in guide and "(E − I_f)/E" in guide


def test_voltage_floor(capsys, tmp_path):
    p = str(_toml(tmp_path / "p.toml", U_max=1e-6))
    for argv in (["validate", "--controller", "paper:ncfmr2"], ["export", "--controller", "paper:ncfmr2",
                                                                  "--out", str(tmp_path / "code")]):
        status, err = _err(capsys, argv + ["--params", p])
        assert status == 2 and "U_max = 1e-06 V is below the floor 0.185 V" in err
    assert not (tmp_path / "code").exists()
    status, err = _err(capsys, ["export", "--controller", "paper:ncfmr2", "--u-max", "0.01",
                                "--out", str(tmp_path / "code")])
    assert status == 2 and "--u-max = 0.01 V" in err


def test_synth_weights_message_names_u_max(capsys, tmp_path):
    status, err = _err(capsys, ["synth", "--method", "lmi", "--params", str(_toml(tmp_path / "p.toml", U_max=1e-6))])
    assert status == 2 and "weights infeasible" in err and "U_max = 1e-06 V" in err


# ----------------------------------------------------------------------------- realisation

@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # slycot casts the -1e300 pole's Hankel data
def test_tiny_leading_coefficient_realised_exactly():
    K = controller_from_dict({"num": [1.0], "den": [1e-300, 1.0, 1.0]})
    poles = np.sort(np.linalg.eigvals(K.ss.A).real)
    assert poles[1] == pytest.approx(-1.0, rel=1e-12)       # not 0
    assert poles[0] == pytest.approx(-1e300, rel=1e-12)
    from reduce import reduce
    Kr, res = reduce(K.ss, 1, method="balancmr")
    assert np.linalg.eigvals(Kr.A)[0].real == pytest.approx(-1.0, rel=1e-9)
    dc = (Kr.C @ np.linalg.solve(-Kr.A, Kr.B) + Kr.D)[0, 0]
    assert dc == pytest.approx(1.0, rel=1e-9)                 # K(0) = 1/(0 + 1)
    with pytest.raises(ControllerSpecError, match=r"den: the leading coefficient 1e-320 is too small"):
        controller_from_dict({"num": [1.0], "den": [1e-320, 1.0, 1.0]})


# ----------------------------------------------------------------------------- progress

def test_heartbeat_reports_count_and_estimate():
    lines = []
    done = [0]
    with Heartbeat(lines.append, every=0.05) as hb:
        hb.track("validation", lambda: (done[0], 4))
        time.sleep(0.12)
        done[0] = 2
        time.sleep(0.12)
    assert any("0/4 jobs done, no estimate yet" in ln for ln in lines)
    assert any(re.search(r"2/4 jobs done, about \d+ s left", ln) for ln in lines)


# ----------------------------------------------------------------------------- signals

def _proc_state(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2:].split()


def _alive(pid):
    state = _proc_state(pid)
    return state is not None and state[0] not in "ZX"


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _proc_state(int(d.name))
            if st is not None and int(st[1]) == pid and st[0] not in "ZX":
                out.append(int(d.name))
    return out


def _interactive_signals():
    """In the child before exec: SIGINT at its default, as a terminal's foreground job has it.

    A command started in the background by a non-interactive shell (``cmd &`` in a script) inherits
    SIGINT ignored, and Python then installs no KeyboardInterrupt handler: such a run keeps
    running on SIGINT, as Unix programs do.  The suite may itself be started that way.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_run(tmp_path, wait_for, kept=None):
    """The one-case vehicle's run in a subprocess, once ``wait_for`` is on its stderr and it has a child;
    with ``kept`` (a pickled pipeline result) a run whose pipeline has computed already."""
    import one_case_run as one
    params = one.write_vehicle(tmp_path / "small.toml")
    argv = ["run", "--params", str(params), "--out", str(tmp_path / "rep")]
    err = open(tmp_path / "stderr.txt", "w")
    command = [sys.executable, "-m", "validate.cli"] + argv if kept is None else one.command("written", argv, str(kept))
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, preexec_fn=_interactive_signals)
    deadline = time.monotonic() + 400
    while time.monotonic() < deadline:
        text = (tmp_path / "stderr.txt").read_text()
        workers = _children(proc.pid)
        if wait_for in text and len(workers) >= 1:
            return proc, workers
        assert proc.poll() is None, text
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the run never reached " + wait_for)


@pytest.mark.slow
@pytest.mark.parametrize("sig, wait_for", [(signal.SIGINT, "fixed-structure search"),
                                           (signal.SIGTERM, "fixed-structure search"),
                                           (signal.SIGKILL, "fixed-structure search"),
                                           (signal.SIGTERM, "writing report")])
def test_signals_stop_every_process(tmp_path, sig, wait_for, request):
    # the write phase: a run whose pipeline result is the one-case run's (computed once per session),
    # so that the claims, the figures' worker processes and the atomic write are the real ones
    kept = request.getfixturevalue("one_case_run").kept if wait_for == "writing report" else None
    proc, workers = _start_run(tmp_path, wait_for, kept)
    # the search lasts long enough for its workers to start; the write phase of a one-case run takes
    # about a second, so the signal goes out as soon as it begins
    time.sleep(1.0 if wait_for == "fixed-structure search" else 0.2)
    workers = sorted(set(workers) | set(_children(proc.pid)))
    t0 = time.monotonic()
    os.kill(proc.pid, sig)
    rc = proc.wait(timeout=30)
    exit_time = time.monotonic() - t0
    deadline = time.monotonic() + 2.0
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [w for w in workers if _alive(w)] == []                # within 2 s nothing of the run lives
    if sig != signal.SIGKILL:
        assert exit_time < 2.0, (exit_time, rc, (tmp_path / "stderr.txt").read_text()[-1500:])
        assert rc == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig]
        assert not [p.name for p in tmp_path.iterdir() if ".build-" in p.name or ".old-" in p.name]
        assert "Traceback" not in (tmp_path / "stderr.txt").read_text()
    assert not (tmp_path / "rep").exists()


@pytest.mark.slow
def test_run_progress_and_explicit_names(one_case_run):
    # the run's progress lines come every 0.5 s there instead of every 10 s, so that the validation
    # step is seen however fast it is
    assert re.search(r"\[progress\] validation of \d+ controllers on 1 load cases: \d+ s elapsed, \d+/\d+ "
                     r"controller-case checks done", one_case_run.stderr)
    report = (one_case_run.out / "report.md").read_text()
    assert not re.search(r"sys\[\d+\]", report)                # python-control's per-process counter
    assert (one_case_run.out / OWNER_MARKER).is_file()


def test_deep_toml(capsys, tmp_path):
    f = _toml(tmp_path / "p.toml")
    f.write_text("x = " + "[" * 100000 + "]" * 100000 + "\n" + f.read_text())
    status, err = _err(capsys, ["derive", "--params", str(f)])
    assert status == 2 and "nested too deeply" in err


def test_numerical_failure_names_the_inputs(capsys, monkeypatch, tmp_path):
    import validate.cli.validate_cmd as vc

    def overflow(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(vc, "validate_controller", overflow)
    p = str(_toml(tmp_path / "p.toml"))
    status, err = _err(capsys, ["validate", "--controller", "paper:ncfmr2", "--params", p])
    assert status == 2 and "failed numerically" in err and p in err and "paper:ncfmr2" in err
    assert "LinAlgError: Singular matrix" in err
