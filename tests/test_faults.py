"""Faults of the machine: a full disk, a killed worker, an output directory removed mid-run.

Each ends in one message on stderr naming what failed and where, exit status 3 (2 stays
"bad input"), no traceback (unless ``--debug`` or FLYWHEEL_BIKE_DEBUG=1), nothing
half-written and an earlier report untouched; a worker killed once costs one job, not the run.

The faults are injected: a small tmpfs mounted here (as root, where ``mount`` works;
unmounted by the fixture) or RLIMIT_FSIZE in a subprocess; jobs that SIGKILL their own
worker; a stand-in pipeline (the fast form of ``run``) that removes the output directory or
fills the disk while it "computes".  The full ``run`` is exercised by the tests marked slow.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from derive.errors import EnvironmentFault, OutOfSpaceError
from derive.io import (OWNER_MARKER, atomic_replace_dir, atomic_write_text, check_free_space, check_output_place, describe_os_error,
                       output_place)
from validate.parallel import WorkerDiedError, death_cause, describe_job, executor
from validate.report.space import REPORT_BYTES, REPORT_SPACE_NEEDED, check_report_space

from conftest import ONE_CASE_RUN

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

# the killed run is compared with the one-case vehicle's undisturbed run, which test_hostile.py reads too
pytestmark = pytest.mark.xdist_group(ONE_CASE_RUN)

# ----------------------------------------------------------------------------- helpers

def _tree(path):
    """{relative path: bytes} of every file under ``path`` (its state, to compare before and after)."""
    path = Path(path)
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _earlier_report(out):
    """A report directory as an earlier run leaves it (marker, results.json, report.md)."""
    out.mkdir(parents=True)
    (out / OWNER_MARKER).write_text("written by flywheel-bike run\n")
    (out / "results.json").write_text('{"earlier": true}\n')
    (out / "report.md").write_text("# the earlier report\n")
    return _tree(out)


def _leftovers(directory):
    return [p.name for p in Path(directory).iterdir() if ".build-" in p.name or ".old-" in p.name]


def _mount_tmpfs(path, options):
    """Mount a tmpfs on ``path``; None when done, else why not."""
    if not sys.platform.startswith("linux") or os.geteuid() != 0:
        return "not root on Linux: cannot mount a small tmpfs"
    if shutil.which("mount") is None:
        return "no mount command"
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True,
                         text=True, timeout=30)
    return None if res.returncode == 0 else f"mount -t tmpfs failed: {res.stderr.strip() or res.returncode}"


@pytest.fixture
def small_fs(tmp_path):
    """``directory, why_not = small_fs(bytes)``: a tmpfs of that size, unmounted after the test."""
    mounted = []

    def make(size, nr_inodes=None):
        d = tmp_path / f"fs{len(mounted)}"
        d.mkdir()
        why = _mount_tmpfs(d, f"size={int(size)}" + (f",nr_inodes={nr_inodes}" if nr_inodes else ""))
        if why is None:
            mounted.append(d)
            return d, None
        return None, why

    yield make
    for d in mounted:
        if subprocess.run(["umount", str(d)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _free(path):
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def _ballast(directory, leave):
    """Fill ``directory``'s file system until ``leave`` bytes are free (a file of zeros)."""
    with open(Path(directory) / "ballast", "wb") as f:
        while _free(directory) > leave:
            try:
                f.write(b"\0" * min(65536, max(4096, _free(directory) - leave)))
                f.flush()
            except OSError:
                break


# ------------------------------------------------------------------------ the stand-in run

def install_fake_run(setattr_, during=None, figures=None):
    """Make ``flywheel-bike run`` fast: a stand-in pipeline and report contents, the real checks and writer.

    ``during(ps)`` runs where the pipeline computes; ``figures(fig_dir)`` where the figures
    are written.  ``setattr_`` is ``monkeypatch.setattr`` (or ``setattr`` in a subprocess).
    """
    import validate.cli.run_cmd as run_cmd
    import validate.report.writer as writer

    def pipeline(ps, progress=None, **_):
        if during is not None:
            during(ps)
        return SimpleNamespace(timings=(), is_paper=False)

    def fake_figures(report, fig_dir, workers=None, recommendation=None):
        fig_dir.mkdir(parents=True, exist_ok=True)
        if figures is not None:
            figures(fig_dir)
        return []

    setattr_(run_cmd, "run_pipeline", pipeline)
    setattr_(run_cmd, "evaluate_claims", lambda report: ())
    setattr_(run_cmd, "recommend", lambda report: SimpleNamespace(name=None, why="stand-in"))
    setattr_(run_cmd, "summary_rows", lambda report: [])
    setattr_(run_cmd, "summary_header", lambda report: ("controller",))
    setattr_(writer, "_figures", fake_figures)
    setattr_(writer, "_write_controller", lambda build, report, rec: None)
    setattr_(writer, "results_dict", lambda report, claims, rec: {"stand-in": True})
    setattr_(writer, "render_markdown", lambda *args, **kwargs: "# stand-in report\n")


def _write_bytes(n):
    """A stand-in figure of ``n`` bytes, written as the report's files are (atomically)."""
    def figures(fig_dir):
        atomic_write_text(fig_dir / "big.png", "\x89" * n)
    return figures


def _fake_run_in_subprocess(out, figure_bytes, fsize_limit):
    """Entry of the RLIMIT_FSIZE subprocess: the stand-in run, files limited to ``fsize_limit`` bytes."""
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
    install_fake_run(setattr, figures=_write_bytes(figure_bytes))
    from validate.cli import main
    return main(["run", "--out", str(out)])


def _main(capsys, argv):
    from validate.cli import main
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.err


def _error_lines(err):
    return [ln for ln in err.splitlines() if ": error: " in ln]


# ----------------------------------------------------------------------------- a full disk

@pytest.mark.parametrize("size", [64 << 10, 1200 << 10])  # room for a twentieth of a report, and for 3/4 of one
def test_run_on_a_small_file_system_fails_at_once(tmp_path, small_fs, size):
    fs, why = small_fs(size)
    code = None
    if fs is None:  # no tmpfs here: the same check against a file system that reports `size` free
        fs = tmp_path / "fs"
        fs.mkdir()
        code = ("import os, sys\nreal = os.statvfs\n"
                "class V:\n    def __init__(s, r):\n        s.__dict__.update({k: getattr(r, k) for k in dir(r) "
                "if k.startswith('f_')})\n        s.f_bavail = " + str(size) + " // r.f_frsize\n"
                "os.statvfs = lambda p: V(real(p))\nfrom validate.cli import main\n"
                f"sys.exit(main(['run', '--out', {str(fs / 'rep')!r}]))\n")
    before = _earlier_report(fs / "rep")
    argv = [sys.executable, "-c", code] if code else [sys.executable, "-m", "validate.cli", "run", "--out",
                                                     str(fs / "rep")]
    t0 = time.monotonic()
    res = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - t0
    assert res.returncode == 3, res.stderr
    assert elapsed < 5.0                       # before any computation
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert str(fs / "rep") in lines[0] and "3.0 MiB" in lines[0] and "free" in lines[0]
    assert lines[0].startswith("flywheel-bike run: error: --out ")
    assert _tree(fs / "rep") == before         # the earlier report untouched
    assert _leftovers(fs) == [] and res.stdout == ""


def test_full_disk_is_found_before_computing(capsys, monkeypatch, tmp_path):
    def computed(*args, **kwargs):
        raise AssertionError("the pipeline ran")

    import validate.cli.run_cmd as run_cmd
    monkeypatch.setattr(run_cmd, "run_pipeline", computed)
    real = os.statvfs
    monkeypatch.setattr(os, "statvfs", lambda p: os.statvfs_result(
        tuple(real(p))[:4] + (REPORT_SPACE_NEEDED // real(p).f_frsize - 1,) + tuple(real(p))[5:]))
    status, err = _main(capsys, ["run", "--out", str(tmp_path / "rep")])
    assert status == 3 and "not enough free space" in err and str(tmp_path / "rep") in err
    assert not (tmp_path / "rep").exists()


def test_free_space_check_names_the_space_and_the_inodes(small_fs):
    fs, why = small_fs(8 << 20, nr_inodes=12)
    if fs is None:
        pytest.skip(why)
    assert check_free_space(fs, 1 << 20, 5) >= 1 << 20
    with pytest.raises(OutOfSpaceError, match=r"needs 16\.0 MiB but only 8\.0 MiB is free") as info:
        check_free_space(fs / "a" / "b", 16 << 20, what="--out")
    assert info.value.path == str(fs) and info.value.needed == 16 << 20
    with pytest.raises(OutOfSpaceError, match=r"not enough free inodes .* creates up to 38 files"):
        check_report_space(fs / "rep")
    assert REPORT_SPACE_NEEDED == 2 * REPORT_BYTES == 3 << 20


@pytest.mark.parametrize("how", ["tmpfs", "rlimit"])
def test_disk_full_while_writing_removes_the_partial_report(tmp_path, small_fs, capsys, monkeypatch, how):
    # the early checks pass; the figures then need more than there is: ENOSPC (tmpfs) or EFBIG (ulimit -f)
    if how == "tmpfs":
        fs, why = small_fs(REPORT_SPACE_NEEDED + (512 << 10))
        if fs is None:
            pytest.skip(why)
        before = _earlier_report(fs / "rep")
        free = _free(fs)
        install_fake_run(monkeypatch.setattr, figures=_write_bytes(REPORT_SPACE_NEEDED + (1 << 20)))
        status, err = _main(capsys, ["run", "--out", str(fs / "rep")])
        assert _free(fs) == free               # everything written was removed again
        assert "No space left on device (ENOSPC)" in err
    else:
        fs = tmp_path
        before = _earlier_report(fs / "rep")
        code = (f"import sys; sys.path.insert(0, {str(TESTS)!r}); import test_faults; "
                f"sys.exit(test_faults._fake_run_in_subprocess({str(fs / 'rep')!r}, {2 << 20}, {1 << 20}))")
        res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
        status, err = res.returncode, res.stderr
        assert "File too large (EFBIG)" in err
    lines = _error_lines(err)
    assert status == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert f"output {fs / 'rep'}: writing the report failed" in lines[0]
    assert "a report needs about 3.0 MiB" in lines[0] and "big.png" in lines[0]
    assert f"the partial report was removed and the previous report {fs / 'rep'} is untouched" in lines[0]
    assert _tree(fs / "rep") == before and _leftovers(fs) == []


def test_disk_filled_during_the_computation_is_found_before_writing(small_fs, capsys, monkeypatch):
    fs, why = small_fs(REPORT_SPACE_NEEDED + (1 << 20))
    if fs is None:
        pytest.skip(why)
    before = _earlier_report(fs / "rep")
    install_fake_run(monkeypatch.setattr, during=lambda ps: _ballast(fs, 256 << 10))
    status, err = _main(capsys, ["run", "--out", str(fs / "rep")])
    lines = _error_lines(err)
    assert status == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert "not enough free space" in lines[0] and "computed but not written" in lines[0]
    assert _tree(fs / "rep") == before and _leftovers(fs) == []


def test_stand_in_run_writes_a_report(tmp_path, capsys, monkeypatch):
    """The stand-in itself: with room and nothing removed the run succeeds (so the faults above are the cause)."""
    before = _earlier_report(tmp_path / "rep")
    install_fake_run(monkeypatch.setattr, figures=_write_bytes(1000))
    status, err = _main(capsys, ["run", "--out", str(tmp_path / "rep")])
    assert status == 0, err
    after = _tree(tmp_path / "rep")
    assert after != before and json.loads(after["results.json"]) == {"stand-in": True}
    assert _leftovers(tmp_path) == []


def test_file_output_on_a_full_disk_exits_3_and_keeps_the_old_file(small_fs, capsys):
    fs, why = small_fs(256 << 10)
    if fs is None:
        pytest.skip(why)
    old = fs / "zhou2_1.json"
    old.write_text('{"earlier": true}\n')
    _ballast(fs, 0)
    status, err = _main(capsys, ["reduce", "--controller", "paper:zhou2", "--method", "balancmr", "--order", "1",
                                 "--out", str(old)])
    assert status == 3 and "Traceback" not in err
    assert _error_lines(err) == [f"flywheel-bike reduce: error: No space left on device (ENOSPC): {old}"]
    assert old.read_text() == '{"earlier": true}\n'
    assert sorted(p.name for p in fs.iterdir()) == ["ballast", "zhou2_1.json"]   # no temporary file left


# ------------------------------------------------------------- output directory removed mid-run

def test_output_directory_removed_mid_run(tmp_path, capsys, monkeypatch):
    parent = tmp_path / "job"
    _earlier_report(parent / "rep")
    install_fake_run(monkeypatch.setattr, during=lambda ps: shutil.rmtree(parent))
    status, err = _main(capsys, ["run", "--out", str(parent / "rep")])
    lines = _error_lines(err)
    assert status == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert f"the directory {parent} that holds it was removed during the run" in lines[0]
    assert "nothing was written" in lines[0]
    assert not parent.exists()                 # not recreated behind the user's back
    assert _leftovers(tmp_path) == []


def test_output_directory_replaced_mid_run(tmp_path, capsys, monkeypatch):
    parent = tmp_path / "job"
    parent.mkdir()

    def replace(ps):  # another directory put in its place (made first: it cannot reuse the inode)
        (tmp_path / "other").mkdir()
        shutil.rmtree(parent)
        os.rename(tmp_path / "other", parent)

    install_fake_run(monkeypatch.setattr, during=replace)
    status, err = _main(capsys, ["run", "--out", str(parent / "rep")])
    assert status == 3 and "was replaced during the run" in err and "Traceback" not in err
    assert list(parent.iterdir()) == []


def test_report_directory_removed_mid_run_is_written_anew(tmp_path, capsys, monkeypatch):
    # the report directory itself is what the run replaces: removing it loses nothing
    _earlier_report(tmp_path / "rep")
    install_fake_run(monkeypatch.setattr, during=lambda ps: shutil.rmtree(tmp_path / "rep"))
    status, err = _main(capsys, ["run", "--out", str(tmp_path / "rep")])
    assert status == 0, err
    assert json.loads((tmp_path / "rep" / "results.json").read_text()) == {"stand-in": True}


def test_build_directory_removed_while_writing(tmp_path, capsys, monkeypatch):
    before = _earlier_report(tmp_path / "rep")
    install_fake_run(monkeypatch.setattr, figures=lambda fig_dir: shutil.rmtree(fig_dir.parent))
    status, err = _main(capsys, ["run", "--out", str(tmp_path / "rep")])
    lines = _error_lines(err)
    assert status == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert "the temporary directory" in lines[0] and ".rep.build-" in lines[0]
    assert "was removed while the report was written into it" in lines[0]
    assert _tree(tmp_path / "rep") == before and _leftovers(tmp_path) == []


def test_output_place_sees_removal_and_replacement(tmp_path):
    place = output_place(tmp_path / "a" / "b" / "rep")   # a/b do not exist yet: tmp_path holds it
    assert place.anchor == tmp_path
    check_output_place(place)
    (tmp_path / "a").mkdir()
    check_output_place(place)                  # what the run itself may create is no change
    other = output_place(tmp_path / "a" / "rep")
    shutil.rmtree(tmp_path / "a")
    with pytest.raises(EnvironmentFault, match="was removed during the run"):
        check_output_place(other)


def test_failed_rename_puts_the_previous_report_back(tmp_path, monkeypatch):
    before = _earlier_report(tmp_path / "rep")
    build = tmp_path / ".rep.build-1-x"
    build.mkdir()
    (build / "results.json").write_text("{}\n")
    real, calls = os.replace, []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:                    # moving the new report into place
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="Input/output error"):
        atomic_replace_dir(build, tmp_path / "rep")
    monkeypatch.setattr(os, "replace", real)
    assert _tree(tmp_path / "rep") == before


# ----------------------------------------------------------------------------- killed workers

def _count(marker):
    with open(marker, "a") as f:
        f.write("x")


def _runs(marker):
    return len(Path(marker).read_text()) if Path(marker).exists() else 0


def kill_first_time(marker, x):
    """A deterministic job that SIGKILLs its worker the first time it runs (tracked by ``marker``)."""
    _count(marker)
    if _runs(marker) == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"x": x, "square": x * x}


def kill_always(marker):
    _count(marker)
    os.kill(os.getpid(), signal.SIGKILL)


def counted_square(marker, x, delay=0.0):
    _count(marker)
    time.sleep(delay)
    return x * x


def raise_value_error(x):
    raise ValueError(f"bad value {x}")


def sleep_and_pid(seconds):
    time.sleep(seconds)
    return os.getpid()


def test_killed_worker_costs_one_job(tmp_path, capfd):
    with executor(2) as pool:
        others = [pool.submit(counted_square, tmp_path / f"job{i}", i, 0.2) for i in range(6)]
        victim = pool.submit(kill_first_time, tmp_path / "victim", 7)
        (tmp_path / "direct").write_text("x")  # run once already: this call does not kill the test's process
        assert victim.result(timeout=60) == kill_first_time(tmp_path / "direct", 7)  # as undisturbed
        assert [f.result(timeout=60) for f in others] == [i * i for i in range(6)]
    assert _runs(tmp_path / "victim") == 2                    # retried once
    assert [_runs(tmp_path / f"job{i}") for i in range(6)] == [1] * 6   # the other jobs ran once each
    err = capfd.readouterr().err
    assert "killed by signal 9 (SIGKILL): out of memory?" in err
    assert "while running job test_faults.kill_first_time(" in err and "retrying the job once on a fresh worker" in err


def test_job_that_kills_its_worker_twice_fails_naming_job_and_signal(tmp_path):
    with executor(2) as pool:
        doomed = pool.submit(kill_always, tmp_path / "doomed")
        with pytest.raises(WorkerDiedError) as info:
            doomed.result(timeout=60)
        assert pool.submit(counted_square, tmp_path / "after", 3).result(timeout=60) == 9   # the pool goes on
    text = str(info.value)
    assert text.startswith("job test_faults.kill_always(")
    assert "died twice" in text and "were both killed by signal 9 (SIGKILL): out of memory?" in text
    assert _runs(tmp_path / "doomed") == 2 and len(info.value.deaths) == 2
    assert isinstance(info.value, EnvironmentFault)


def test_cli_reports_a_job_that_kills_its_worker_twice(tmp_path, capsys, monkeypatch):
    def pipeline(ps):
        with executor(2) as pool:
            pool.submit(kill_always, tmp_path / "doomed").result()

    install_fake_run(monkeypatch.setattr, during=pipeline)
    status, err = _main(capsys, ["run", "--out", str(tmp_path / "rep")])
    lines = _error_lines(err)
    assert status == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("flywheel-bike run: error: job test_faults.kill_always(")
    assert "killed by signal 9 (SIGKILL): out of memory?" in lines[0]
    assert not (tmp_path / "rep").exists() and _leftovers(tmp_path) == []


def test_idle_worker_killed_is_replaced(tmp_path):
    with executor(2) as pool:
        assert pool.submit(counted_square, tmp_path / "a", 2).result(timeout=60) == 4
        pids = pool.pids
        os.kill(pids[0], signal.SIGKILL)
        deadline = time.monotonic() + 10
        while pids[0] in pool.pids and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pids[0] not in pool.pids and len(pool.pids) == 2
        assert [pool.submit(counted_square, tmp_path / "b", i).result(timeout=60) for i in range(4)] == [0, 1, 4, 9]


def test_job_errors_keep_their_type_and_remote_traceback():
    with executor(2) as pool:
        with pytest.raises(ValueError, match="bad value 3") as info:
            pool.submit(raise_value_error, 3).result(timeout=60)
    assert "raise_value_error" in str(info.value.__cause__)


def test_statespace_jobs_round_trip():
    import control as ct
    import numpy as np

    G = ct.ss([[-1.0, 2.0], [0.0, -3.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.5]], name="G")
    with executor(2) as pool:
        H = pool.submit(ct.ss, G.A, G.B, G.C, G.D, name="H").result(timeout=60)
        assert pool.submit(np.linalg.eigvals, G.A).result(timeout=60).tolist() == [-1.0, -3.0]
    assert np.array_equal(H.A, G.A) and np.array_equal(H.D, G.D) and H.name == "H"


def test_interrupt_kills_the_workers_at_once():
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with executor(2) as pool:
            jobs = [pool.submit(sleep_and_pid, 60) for _ in range(3)]
            time.sleep(0.3)
            pids = pool.pids
            raise KeyboardInterrupt
    assert time.monotonic() - t0 < 3.0
    time.sleep(0.2)
    assert not [p for p in pids if Path(f"/proc/{p}").exists() and
                Path(f"/proc/{p}/stat").read_text().split(") ")[1][0] not in "ZX"]
    assert all(j.cancelled() or j.exception(timeout=0) is not None for j in jobs)


def test_death_causes_and_job_names():
    assert death_cause(-9).startswith("killed by signal 9 (SIGKILL): out of memory?")
    assert death_cause(-11) == "killed by signal 11 (SIGSEGV): a crash in native code"
    assert death_cause(1) == "exited with status 1"
    assert describe_job(counted_square, ("m", 3), {"delay": 0.5}) == "test_faults.counted_square('m', 3, delay=0.5)"
    key = SimpleNamespace(key="fixed:2")
    assert describe_job(counted_square, (key, [1, 2])) == "test_faults.counted_square(fixed:2, <list of 2>)"


# ----------------------------------------------------------------------------- messages, --debug

def _io_error(ps):
    raise OSError(errno.EIO, "Input/output error", "/srv/disk/results.json")


@pytest.mark.parametrize("argv, env, shown", [
    (["run"], None, False),
    (["--debug", "run"], None, True),
    (["run", "--debug"], None, True),
    (["run"], "1", True),
    (["run"], "0", False),
])
def test_debug_shows_the_traceback(tmp_path, capsys, monkeypatch, argv, env, shown):
    if env is None:
        monkeypatch.delenv("FLYWHEEL_BIKE_DEBUG", raising=False)
    else:
        monkeypatch.setenv("FLYWHEEL_BIKE_DEBUG", env)
    install_fake_run(monkeypatch.setattr, during=_io_error)
    status, err = _main(capsys, argv + ["--out", str(tmp_path / "rep")])
    assert status == 3
    assert ("Traceback (most recent call last)" in err) == shown
    assert err.strip().splitlines()[-1] == ("flywheel-bike run: error: Input/output error (EIO): "
                                            "/srv/disk/results.json")


def test_bad_input_keeps_status_2_and_names_it(tmp_path, capsys):
    status, err = _main(capsys, ["run", "--params", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "r")])
    assert status == 2 and "missing.toml" in err and "Traceback" not in err


def test_os_error_text():
    assert describe_os_error(OSError(errno.ENOSPC, "No space left on device", "/x")) == \
        "No space left on device (ENOSPC): /x"
    assert "removed during the run?" in describe_os_error(FileNotFoundError(errno.ENOENT, "No such file", "/y"))


# ----------------------------------------------------------------------------- a compiler that fails

@pytest.mark.parametrize("script, found", [
    ("echo 'internal compiler error: Segmentation fault' >&2; exit 1", "exit status 1"),
    ("kill -9 $$", "killed by signal 9 (SIGKILL)"),
])
def test_compiler_that_fails_is_a_fault_of_the_machine(tmp_path, script, found):
    from validate.deploy import pil

    gcc = tmp_path / "avr-gcc"
    gcc.write_text(f"#!/bin/sh\n{script}\n")
    gcc.chmod(0o755)
    src = tmp_path / "x.c"
    src.write_text("int x;\n")
    with pytest.raises(pil.ToolchainFault, match="avr-gcc failed on x.c") as info:
        pil._compile({"avr-gcc": str(gcc)}, src, tmp_path / "x.o", tmp_path)
    assert found in str(info.value) and isinstance(info.value, EnvironmentFault)
    assert not isinstance(info.value, pil.PILError)        # not "bad input"


def test_export_pil_with_a_failing_compiler_exits_3(tmp_path, capsys, monkeypatch):
    tools = tmp_path / "bin"
    tools.mkdir()
    for name, body in (("avr-gcc", "echo 'avr-gcc: internal compiler error: Killed (program cc1)' >&2; exit 4"),
                       ("avr-size", "exit 0"), ("simavr", "exit 0")):
        (tools / name).write_text(f"#!/bin/sh\n{body}\n")
        (tools / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{tools}{os.pathsep}{os.environ.get('PATH', '')}")
    status, err = _main(capsys, ["export", "--controller", "paper:ncfmr2", "--prewarp", "150", "--pil", "--out",
                                 str(tmp_path / "code")])
    assert status == 3 and "Traceback" not in err
    assert "flywheel-bike export: error: avr-gcc failed on flywheel_bike_controller.c" in err
    assert "exit status 4" in err and "internal compiler error" in err
    assert not (tmp_path / "code").exists()


# ----------------------------------------------------------------------------- Dask

def test_dask_task_whose_workers_died_names_the_job():
    from validate.engine import _DaskExecutor

    class KilledWorker(Exception):   # distributed.scheduler.KilledWorker, by name
        pass

    class Future:
        def result(self, timeout=None):
            raise KilledWorker("Attempted to run task counted_square on 3 different workers, but all those "
                               "workers died while running it")

    pool = _DaskExecutor("tcp://127.0.0.1:8786")
    pool.client = SimpleNamespace(submit=lambda fn, *args, pure=False, **kwargs: Future())
    with pytest.raises(WorkerDiedError, match=r"job test_faults.counted_square\('m', 2\): the worker processes "
                                              r"that ran it died \(Dask: Attempted to run task"):
        pool.submit(counted_square, "m", 2).result()


# ----------------------------------------------------------------------------- the full run (slow)

def _run_process(params, out, stderr_path):
    err = open(stderr_path, "w")
    return subprocess.Popen([sys.executable, "-m", "validate.cli", "run", "--params", str(params), "--out",
                             str(out)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)


def _workers_of(pid):
    """Worker processes of ``pid``: its children running the same command line."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            if int(stat[stat.rindex(")") + 2:].split()[1]) == pid and (d / "cmdline").read_bytes() == cmdline:
                found.append(int(d.name))
        except (OSError, ValueError, IndexError):
            continue
    return found


@pytest.mark.slow
def test_run_survives_a_worker_killed_with_sigkill(tmp_path, one_case_run):
    # the same run as the undisturbed one, with one worker killed during the fixed-structure search
    proc = _run_process(one_case_run.params, tmp_path / "killed", tmp_path / "killed.err")
    killed = None
    deadline = time.monotonic() + 600
    while killed is None and time.monotonic() < deadline:
        assert proc.poll() is None, (tmp_path / "killed.err").read_text()[-3000:]
        if "fixed-structure search" in (tmp_path / "killed.err").read_text():
            time.sleep(2.0)                    # the workers are busy with their first jobs by now
            workers = _workers_of(proc.pid)
            if workers:
                killed = workers[0]
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.2)
    assert killed is not None, "the run never started its workers"
    assert proc.wait(timeout=900) == 0, (tmp_path / "killed.err").read_text()[-3000:]
    err = (tmp_path / "killed.err").read_text()
    assert f"worker process {killed} killed by signal 9 (SIGKILL)" in err and "Traceback" not in err
    assert "retrying the job once on a fresh worker" in err
    assert (tmp_path / "killed" / "results.json").read_bytes() == (one_case_run.out / "results.json").read_bytes()
