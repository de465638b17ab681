"""The cache directory: what a process derives or compiles once and the next one loads.

The directory is ``FLYWHEEL_BIKE_CACHE`` when set, else ``$XDG_CACHE_HOME/flywheel-bike``,
else ``~/.cache/flywheel-bike``.  It holds the vehicle's symbolic linearisation
(:func:`derive.linearize.linearization`), its nonlinear CasADi model
(:func:`derive.casadi_model.disturbed_dynamics_function`), the box proof's coefficient
expressions (:mod:`synth.fixed.box_proof`) and the compiled simulators
(:mod:`validate.simulator`).  Every entry is named by a hash of everything it is derived from
(the source of the modules that derive it and the versions of the libraries that do), so an
entry of other equations or of another library version is never read; each is written
atomically (a temporary file, then a rename), and a cache that cannot be written only costs
time.  Entries are trusted as the package's own code is (shared libraries are loaded, pickles
unpickled): the directory must not be writable by other users.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path

from .errors import InputError
from .io import atomic_write_bytes

__all__ = ["cache_dir", "cache_entry", "cached_derivation"]


def cache_dir():
    """``path = cache_dir()``: the cache directory (not created here)."""
    base = os.environ.get("FLYWHEEL_BIKE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "flywheel-bike")
    return Path(base)


def cache_entry(prefix, suffix, *parts):
    """``path = cache_entry(prefix, suffix, *parts)``: ``prefix_<hash>suffix`` in the cache directory,
    the hash (SHA-256, 20 hex digits) of ``parts`` (bytes or str: sources, versions) in order."""
    h = hashlib.sha256()
    for part in parts:
        data = part.encode("utf-8") if isinstance(part, str) else bytes(part)
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return cache_dir() / f"{prefix}_{h.hexdigest()[:20]}{suffix}"


def cached_derivation(prefix, parts, derive, kind):
    """``value = cached_derivation(prefix, parts, derive, kind)``: ``derive()``, computed once per cache.

    The value is kept pickled in :func:`cache_entry` ``(prefix, ".pickle", *parts)``; an entry that
    holds an instance of ``kind`` is returned instead of calling ``derive``.  An entry that cannot
    be read (cut short, written by other classes) is derived again and replaced; a cache that
    cannot be written only costs time.  For symbolic derivations (sympy expressions pickle
    exactly, so the loaded value is the derived one).
    """
    path = cache_entry(prefix, ".pickle", *parts)
    try:
        with open(path, "rb") as fh:
            value = pickle.load(fh)
        if isinstance(value, kind):
            return value
    except Exception:  # noqa: BLE001 - whatever an unreadable entry raises, it is derived again
        pass
    value = derive()
    try:
        atomic_write_bytes(path, pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
    except (OSError, InputError):  # a read-only cache (or something odd in its place) only costs time
        pass
    return value
