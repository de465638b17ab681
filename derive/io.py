"""Small I/O helpers shared by every command: atomic writes, JSON, progress.

Output files are written atomically: the text goes to a temporary file in the
same directory, which is then renamed over the target, so an interrupted run
never leaves a half-written file behind.

Faults of the machine are found and named here too: :func:`check_free_space`
(an output's file system has room for it, checked before computing and again
before writing), :func:`output_place` / :func:`check_output_place` (the
output's directory is still the one that existed when the run started) and
:func:`describe_os_error` (one line for an ``OSError``: what, errno name,
path).  They raise :class:`~derive.errors.EnvironmentFault`.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import stat
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["atomic_write_text", "atomic_write_bytes", "atomic_replace_dir", "to_jsonable", "dumps_json", "progress",
           "check_output_path", "output_path_problems", "check_input_file", "input_file_problem", "decode_utf8",
           "clean_stale_siblings", "OWNER_MARKER", "Heartbeat", "format_bytes", "free_space", "check_free_space",
           "describe_os_error", "OutputPlace", "output_place", "check_output_place"]


#: File that ``run`` puts into every report directory it writes; only a directory holding
#: it (or an empty one) is ever replaced.
OWNER_MARKER = ".flywheel-bike-output"


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` atomically (temporary file, then rename), as UTF-8.

    Only a regular file (or nothing) at ``path`` is replaced: a symbolic link,
    directory, FIFO or device there raises :class:`~derive.errors.InputError`
    (see :func:`check_output_path`), so nothing is replaced or written through.
    An ``OSError`` (a full disk) removes the temporary file and names ``path``.
    """
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path, data):
    """Write the bytes ``data`` to ``path`` atomically; otherwise as :func:`atomic_write_text`."""
    path = Path(path)
    problems = output_path_problems(path, "file", what="output")
    if problems:
        from .errors import InputError
        raise InputError("; ".join(problems))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None:  # a failed write() names no file: this one
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


def atomic_replace_dir(build_dir, target, owner_marker=OWNER_MARKER):
    """Move a fully written directory ``build_dir`` to ``target``.

    An existing ``target`` is moved aside first and removed only once the new
    directory is in place, so that at every moment ``target`` is either the old
    complete result or the new complete one.  ``owner_marker`` (a file name)
    is written into the new directory, and an existing ``target`` is replaced
    only if it is a directory holding that marker or an empty one
    (:func:`check_output_path`); anything else raises
    :class:`~derive.errors.InputError`.
    """
    build_dir, target = Path(build_dir), Path(target)
    problems = output_path_problems(target, "dir", owner_marker, what="output directory")
    if problems:
        from .errors import InputError
        raise InputError("; ".join(problems))
    target.parent.mkdir(parents=True, exist_ok=True)
    os.chmod(build_dir, 0o777 & ~_umask())
    if owner_marker is not None:
        (build_dir / owner_marker).write_text("written by flywheel-bike run; this directory is replaced "
                                              "as a whole by the next run into it\n", encoding="utf-8")
    old = None
    if os.path.lexists(target):
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        os.replace(target, old)
    try:
        os.replace(build_dir, target)
    except BaseException:
        if old is not None:  # put the previous result back: target is never left missing
            os.replace(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def to_jsonable(obj):
    """Convert numpy scalars/arrays, complex numbers and tuples to JSON types.

    Non-finite floats become the strings ``"inf"``, ``"-inf"`` and ``"nan"``
    so that the output is strict JSON.
    """
    import numpy as np  # here: the command line checks its outputs before loading numpy

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return [to_jsonable(float(obj.real)), to_jsonable(float(obj.imag))]
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    return obj


def dumps_json(obj):
    """Strict JSON text of ``obj`` (via :func:`to_jsonable`), indented."""
    return json.dumps(to_jsonable(obj), indent=2, sort_keys=False, allow_nan=False)


def progress(message):
    """Report progress of a long step on stderr (never on stdout)."""
    print(message, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ output and input paths

_SPECIAL_ROOTS = ("/proc", "/sys", "/dev")


def _kind_of(st):
    """Plain-words name of the file type in an ``os.stat_result``."""
    mode = st.st_mode
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "a special file"


def _special_root(path):
    text = str(path)
    for root in _SPECIAL_ROOTS:
        if text == root or text.startswith(root + "/"):
            return root
    return None


def _output_problems(path, kind, owner_marker, what):
    """Problems with writing ``path`` (absolute, not resolved through a final symlink)."""
    problems = []
    root = _special_root(path) or _special_root(Path(os.path.realpath(path)))
    if root is not None:
        return [f"{what} {path}: is inside {root}, a kernel or device file system "
                f"(expected a path on an ordinary file system)"]
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        return [f"{what} {path}: cannot be examined: {exc.strerror or exc}"]
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            return [f"{what} {path}: is a symbolic link to {os.readlink(path)!r}; nothing is written "
                    f"through a link (expected the target path itself)"]
        if kind == "file" and not stat.S_ISREG(st.st_mode):
            return [f"{what} {path}: is {_kind_of(st)} (expected a regular file to replace, or a new path)"]
        if kind == "dir":
            if not stat.S_ISDIR(st.st_mode):
                return [f"{what} {path}: is {_kind_of(st)} (expected a directory, or a new path)"]
            if owner_marker is not None:
                try:
                    entries = os.listdir(path)
                except OSError as exc:
                    return [f"{what} {path}: cannot be listed: {exc.strerror or exc}"]
                if entries and owner_marker not in entries:
                    problems.append(
                        f"{what} {path}: is a directory with {len(entries)} entr{'y' if len(entries) == 1 else 'ies'} "
                        f"that this command did not write (no {owner_marker} marker); refusing to replace "
                        f"it (expected a new path, an empty directory or an earlier report directory)")
        if not os.access(path, os.W_OK):
            problems.append(f"{what} {path}: is not writable")
    # the nearest existing ancestor must be a writable directory
    parent = path.parent
    while True:
        try:
            pst = os.stat(parent)
            break
        except FileNotFoundError:
            parent = parent.parent
        except OSError as exc:
            return problems + [f"{what} {path}: parent {parent} cannot be examined: {exc.strerror or exc}"]
    if not stat.S_ISDIR(pst.st_mode):
        problems.append(f"{what} {path}: {parent} is {_kind_of(pst)}, not a directory")
    elif not os.access(parent, os.W_OK | os.X_OK):
        problems.append(f"{what} {path}: directory {parent} is not writable")
    return problems


def output_path_problems(path, kind="file", owner_marker=None, files=(), what="--out"):
    """Every problem with ``path`` as an output (see :func:`check_output_path`); [] when fine."""
    if path is None or str(path) == "":
        return [f"{what}: expected a path but found an empty string"]
    target = Path(os.path.abspath(os.fspath(path)))
    problems = _output_problems(target, kind, owner_marker, what)
    if not problems:
        for name in files:
            problems += _output_problems(target / name, "file", None, what)
    return problems


def check_output_path(path, kind="file", owner_marker=None, files=(), what="--out"):
    """``target = check_output_path(path, kind="file")``: an output path checked before any computation.

    Parameters
    ----------
    path : str or os.PathLike
    kind : {"file", "dir"}
        ``"file"``: a file replaced atomically; it must be new or a regular
        file.  ``"dir"``: a directory; it must be new or a directory.
    owner_marker : str, optional
        With ``kind="dir"``: the directory is replaced as a whole, so an
        existing one must be empty or hold this marker file (written by the
        command itself, :data:`OWNER_MARKER`).
    files : sequence of str
        With ``kind="dir"``: names written into the directory; each must be
        new or a regular file.
    what : str
        The option named in the message.

    Returns
    -------
    pathlib.Path
        The absolute target.  Nothing is ever written *through* a symbolic
        link: a link as target is refused, as are FIFOs, devices, sockets and
        anything under ``/proc``, ``/sys`` or ``/dev``.

    Raises
    ------
    InputError
        Naming the path and what it is, for every problem found.
    """
    from .errors import InputError

    problems = output_path_problems(path, kind, owner_marker, files, what)
    if problems:
        raise InputError("; ".join(problems))
    return Path(os.path.abspath(os.fspath(path)))


def input_file_problem(path):
    """What is wrong with ``path`` as an input file, or None (``os.stat`` only: never opens it)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "cannot read the file: not found"
    except OSError as exc:
        return f"cannot read the file: {exc.strerror or exc}"
    if not stat.S_ISREG(st.st_mode):
        return f"is {_kind_of(st)} (expected a regular file)"
    if not os.access(path, os.R_OK):
        return "cannot read the file: permission denied"
    return None


def check_input_file(path, what):
    """``path = check_input_file(path, "--params")``: an input that is a readable regular file.

    Checked with ``os.stat`` before opening, so that a FIFO cannot block the
    command and a directory or device is named as such.

    Raises
    ------
    InputError
        The file is missing, not a regular file, or not readable.
    """
    from .errors import InputError

    problem = input_file_problem(path)
    if problem:
        raise InputError(f"{what} {path}: {problem}")
    return Path(path)


def decode_utf8(data, source):
    """``text = decode_utf8(data, source)``: bytes as UTF-8, or an error naming line, column and byte."""
    from .errors import InputError

    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputError(f"{source}: not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column "
                         f"{col} (offset {exc.start}) cannot be decoded ({exc.reason}); save the file "
                         f"as UTF-8") from None


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_siblings(target, report=None):
    """Remove ``.NAME.build-PID-*`` / ``.NAME.old-PID`` left beside ``target`` by a killed run.

    A sibling whose process ``PID`` is still alive belongs to a run in
    progress and is kept (and reported).  Returns the list of messages
    (also passed to ``report``, e.g. :func:`progress`).
    """
    target = Path(target)
    messages = []
    try:
        names = os.listdir(target.parent)
    except OSError:
        return messages
    prefix = f".{target.name}."
    for name in sorted(names):
        if not name.startswith(prefix):
            continue
        rest = name[len(prefix):]
        for tag in ("build-", "old-"):
            if rest.startswith(tag):
                pid_text = rest[len(tag):].split("-")[0]
                break
        else:
            continue
        path = target.parent / name
        if not pid_text.isdigit():
            messages.append(f"left in place {path}: an earlier run's working directory of unknown owner")
        elif _pid_alive(int(pid_text)) and int(pid_text) != os.getpid():
            messages.append(f"left in place {path}: process {pid_text} is still running")
        elif os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
            messages.append(f"removed {path}, left behind by an interrupted run (process {pid_text})")
    for m in messages:
        if report is not None:
            report(m)
    return messages


class Heartbeat:
    """``with Heartbeat(say, "validation") as hb: ...``: a progress line at least every ``every`` s.

    A daemon thread calls ``say`` every ``every`` seconds with the current
    label, the elapsed time and, when a counter is set (``hb.track(label,
    counter)``, ``counter() -> (done, total)``), the count done and an
    estimate of the time left (elapsed time per item done, times the items
    left).  Nothing is printed for steps shorter than ``every``.
    """

    def __init__(self, say, label="", every=10.0):
        self._say = say or (lambda _msg: None)
        self.every = float(every)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self.track(label)

    def track(self, label, counter=None, unit="jobs"):
        """Start timing a new step ``label``; ``counter() -> (done, total)`` optional."""
        with self._lock:
            self._label, self._counter, self._unit = label, counter, unit
            self._t0 = time.monotonic()

    def message(self):
        with self._lock:
            label, counter, unit, t0 = self._label, self._counter, self._unit, self._t0
        elapsed = time.monotonic() - t0
        text = f"[progress] {label}: {elapsed:.0f} s elapsed"
        if counter is not None:
            done, total = counter()
            text += f", {done}/{total} {unit} done"
            if 0 < done < total:
                text += f", about {elapsed / done * (total - done):.0f} s left"
            elif done == 0:
                text += ", no estimate yet"
        return text

    def _loop(self):
        while not self._stop.wait(self.every):
            try:
                self._say(self.message())
            except Exception:  # pragma: no cover - progress must never break the run
                pass

    def __enter__(self):
        self._thread = threading.Thread(target=self._loop, daemon=True, name="flywheel-bike-heartbeat")
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        return False


# ------------------------------------------------------------------ faults of the machine

def format_bytes(n):
    """``"3.0 MiB"``: a byte count in binary units (B, KiB, MiB, GiB, TiB)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover - the loop returns


def _existing_ancestor(path):
    """The path itself or its nearest ancestor that exists (absolute)."""
    path = Path(os.path.abspath(os.fspath(path)))
    while not os.path.exists(path) and path != path.parent:
        path = path.parent
    return path


def free_space(path):
    """``free, inodes, where = free_space(path)``: bytes and inodes free on the file system of ``path``.

    ``where`` is ``path`` or its nearest existing ancestor, whose file system
    is asked (``os.statvfs``: the blocks and inodes an unprivileged process may
    use).  ``inodes`` is None on file systems that do not count them.
    """
    where = _existing_ancestor(path)
    st = os.statvfs(where)
    inodes = int(st.f_favail) if st.f_files else None
    return int(st.f_bavail) * int(st.f_frsize), inodes, where


def check_free_space(path, needed, needed_inodes=0, what="--out", needs=None, target=None):
    """``check_free_space(out.parent, 3 << 20, 40)``: room for an output, or ``OutOfSpaceError``.

    Parameters
    ----------
    path : str or os.PathLike
        The directory that receives the output, existing or not: the file
        system of its nearest existing ancestor is checked.
    needed : int
        Bytes the output needs, margin included.
    needed_inodes : int
        Files and directories the output creates.
    what : str
        The option or output named in the message.
    needs : str, optional
        What needs the space and how much, for the message (default "the
        output needs N MiB").
    target : str or os.PathLike, optional
        The output named in the message (default ``path``).

    Returns
    -------
    int
        The free bytes.

    Raises
    ------
    derive.errors.OutOfSpaceError
        One line naming the path, the space needed and the space free.
    """
    from .errors import OutOfSpaceError

    free, inodes, where = free_space(path)
    name = path if target is None else target
    if free < needed:
        needs = needs or f"the output needs {format_bytes(needed)}"
        raise OutOfSpaceError(f"{what} {name}: not enough free space on the file system of {where}: {needs} "
                              f"but only {format_bytes(free)} is free (free some space or write elsewhere)",
                              where, needed, free)
    if inodes is not None and inodes < needed_inodes:
        raise OutOfSpaceError(f"{what} {name}: not enough free inodes on the file system of {where}: the output "
                              f"creates up to {needed_inodes} files and directories but only {inodes} more can "
                              f"be created (free some or write elsewhere)", where, needed, free)
    return free


#: Plain-words additions to some errno values (the system's own text is always given first).
_ERRNO_HINTS = {
    errno.ENOENT: "the path does not exist (removed during the run?)",
    errno.EFBIG: "larger than the file system or the process's file-size limit (ulimit -f) allows",
    errno.EMFILE: "this process has too many files open",
    errno.ENFILE: "the system has too many files open",
}


def describe_os_error(exc):
    """One line for an ``OSError``: the system's text, the errno name and the path(s).

    ``describe_os_error(OSError(28, "No space left on device", "/x/y"))`` is
    ``"No space left on device (ENOSPC): /x/y"``.
    """
    text = exc.strerror or str(exc) or type(exc).__name__
    name = errno.errorcode.get(exc.errno) if exc.errno is not None else None
    if name:
        text += f" ({name})"
    paths = [os.fsdecode(p) for p in (exc.filename, exc.filename2) if p is not None]
    if paths:
        text += ": " + " -> ".join(paths)
    hint = _ERRNO_HINTS.get(exc.errno)
    if hint:
        text += f"; {hint}"
    return text


@dataclass(frozen=True)
class OutputPlace:
    """Where an output goes, and the identity of the directory that holds it when the run starts.

    ``anchor`` is the nearest existing ancestor of ``target``'s parent,
    ``device`` and ``inode`` its ``os.stat`` identity.
    """

    target: Path
    anchor: Path
    device: int
    inode: int


def output_place(target):
    """``place = output_place(out)`` before computing; :func:`check_output_place` before writing."""
    target = Path(os.path.abspath(os.fspath(target)))
    anchor = _existing_ancestor(target.parent)
    st = os.stat(anchor)
    return OutputPlace(target, anchor, st.st_dev, st.st_ino)


def check_output_place(place):
    """Raise :class:`~derive.errors.EnvironmentFault` if ``place.anchor`` vanished or was replaced.

    So that a run whose output directory was removed during the computation
    (or whose file system was unmounted) fails with a message instead of
    recreating a directory tree, or writing onto another file system.
    """
    from .errors import EnvironmentFault

    try:
        st = os.stat(place.anchor)
    except OSError as exc:
        raise EnvironmentFault(f"output {place.target}: the directory {place.anchor} that holds it was removed "
                               f"during the run ({describe_os_error(exc)}); expected it to exist as when the "
                               f"run started; nothing was written") from None
    if (st.st_dev, st.st_ino) != (place.device, place.inode):
        raise EnvironmentFault(f"output {place.target}: the directory {place.anchor} that holds it was replaced "
                               f"during the run (expected device {place.device}, inode {place.inode} as when the "
                               f"run started, found device {st.st_dev}, inode {st.st_ino}: removed and recreated, "
                               f"or a file system mounted or unmounted); nothing was written")
