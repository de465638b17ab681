"""Worker processes for the independent jobs of ``flywheel-bike run``.

``with executor(workers) as pool: pool.submit(fn, *args)`` is a
``concurrent.futures.ProcessPoolExecutor`` (fork) for ``workers > 1`` and an
in-process stand-in with the same interface for ``workers = 1``.  Every job
is deterministic, so results do not depend on the number of workers.

Stopping: leaving the ``with`` block by an exception (``KeyboardInterrupt``
on SIGINT, ``SystemExit`` on SIGTERM, see :func:`stop_on_signals`) cancels
the pending jobs and kills the workers at once instead of waiting for the
running ones.  Each worker also dies with its parent, even when the parent
is killed with SIGKILL: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` on Linux, and on
every system a thread that exits the worker within 0.5 s of its parent
process changing (:func:`os.getppid`).

BLAS runs single-threaded in every worker (:mod:`derive.lti.threads`: the
jobs' matrices are small).
"""

from __future__ import annotations

import contextlib
import copyreg
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import control as ct

from derive.lti.threads import limit_blas_threads

__all__ = ["executor", "default_workers", "stop_on_signals", "tick", "ticks"]


class _SerialExecutor:
    """The ``concurrent.futures`` interface, run in this process (``workers=1``)."""

    class _Done:
        def __init__(self, value):
            self._value = value

        def result(self):
            return self._value

        def done(self):
            return True

    def submit(self, fn, *args, **kwargs):
        return self._Done(fn(*args, **kwargs))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _make_statespace(A, B, C, D, dt, inputs, outputs, states, name=None):
    return ct.ss(A, B, C, D, dt, inputs=inputs, outputs=outputs, states=states, name=name)


def _reduce_statespace(sys):
    # control.StateSpace holds a lambda and cannot be pickled as is; the matrices, dt,
    # signal names and the system's name are all that the worker processes exchange.
    return (_make_statespace, (sys.A, sys.B, sys.C, sys.D, sys.dt, sys.input_labels, sys.output_labels,
                               sys.state_labels, sys.name))


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _watch_parent(parent_pid):
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(0.5)


def _worker_init(parent_pid):
    """Run in each worker first: one BLAS thread, ignore SIGINT (the parent stops the pool), die with the parent."""
    limit_blas_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread below still works
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                     name="flywheel-bike-parent-watch").start()


class _Pool(ProcessPoolExecutor):
    """A process pool whose workers are killed, not awaited, when its block fails."""

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.shutdown(wait=True)
        else:
            self.terminate()
        return False

    def terminate(self):
        """Cancel every pending job and kill every worker now."""
        procs = list((self._processes or {}).values())
        self.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.kill()
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(1.0)


def _raise_terminated(signum, _frame):
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def stop_on_signals():
    """``with stop_on_signals(): ...``: SIGTERM raises ``SystemExit(143)`` in the main thread.

    So that SIGTERM unwinds like SIGINT (``KeyboardInterrupt``): pools kill
    their workers (:func:`executor`) and half-written output is removed by
    the ``finally``/``except`` clauses on the way out.  The previous handler
    is restored on leaving; outside the main thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


_TICKS = None


def tick(_message=None):
    """Count one step of a job (a ``progress`` callback for the jobs); read with :func:`ticks`."""
    if _TICKS is not None:
        with _TICKS.get_lock():
            _TICKS.value += 1


def ticks():
    """Steps counted by :func:`tick` in this process and the workers of the pools made since."""
    return _TICKS.value if _TICKS is not None else 0


def executor(workers):
    global _TICKS
    if _TICKS is None:  # shared with the workers, which inherit it by fork
        _TICKS = multiprocessing.get_context("fork").Value("q", 0)
    if workers <= 1:
        return _SerialExecutor()
    copyreg.pickle(ct.StateSpace, _reduce_statespace)
    return _Pool(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                 initializer=_worker_init, initargs=(os.getpid(),))


def default_workers():
    """Worker processes for :func:`run_pipeline`: the machine's cores, at most 4 (2 on this project's machines)."""
    return max(1, min(4, os.cpu_count() or 1))
