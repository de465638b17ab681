"""The cache directory (derive.cache): the symbolic linearisation and the nonlinear CasADi model are
derived once and loaded afterwards, the same expressions and the same numbers; a damaged entry is
derived again, and a cache that cannot be written only costs time."""

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from derive import casadi_model, linearize
from derive.cache import cache_dir, cache_entry, cached_derivation
from derive.params import load_parameters


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """An empty cache directory and no model in this process's memory (restored afterwards)."""
    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(tmp_path / "cache"))
    caches = (linearize.linearization, linearize._numeric_functions, casadi_model.disturbed_dynamics_function,
              casadi_model.dynamics_function)
    for f in caches:
        f.cache_clear()
    yield tmp_path / "cache"
    for f in caches:
        f.cache_clear()


def _numeric(model):
    v = load_parameters().nominal.vector()
    return [np.asarray(sp.lambdify(list(model.params), M, modules="numpy")(*v), float)
            for M in (model.A, model.B, model.B_d)]


def test_cache_directory_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path
    monkeypatch.delenv("FLYWHEEL_BIKE_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "flywheel-bike"
    # the name hashes every part, in order and with its length: no two part lists share a name
    names = {cache_entry("x", ".y", *parts).name for parts in (("ab", "c"), ("a", "bc"), ("c", "ab"), ("abc",))}
    assert len(names) == 4


def test_cached_derivation_derives_once_and_checks_what_it_loads(fresh):
    calls = []

    def derive():
        calls.append(1)
        return ("expressions", sp.Symbol("m_b", positive=True) * 2)

    first = cached_derivation("t", ("a", b"b"), derive, tuple)
    assert cached_derivation("t", ("a", b"b"), derive, tuple) == first and len(calls) == 1
    # other parts: another entry, derived
    cached_derivation("t", ("a", b"c"), derive, tuple)
    assert len(calls) == 2
    # an entry holding something other than the kind asked for is derived again
    assert cached_derivation("t", ("a", b"b"), lambda: {"a dict": 1}, dict) == {"a dict": 1}
    assert cached_derivation("t", ("a", b"b"), derive, dict) == {"a dict": 1} and len(calls) == 2


def test_linearization_is_derived_once_then_loaded(fresh, monkeypatch):
    derived = linearize.linearization()
    (entry,) = fresh.glob("linearization_*.pickle")
    linearize.linearization.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(linearize.Linearization, "linearize", lambda self: pytest.fail("derived again"))
        loaded = linearize.linearization()
    assert loaded == derived
    for a, b in zip(_numeric(loaded), _numeric(derived)):
        assert np.array_equal(a, b)
    # a damaged entry is derived again, and replaced by a good one
    entry.write_bytes(b"\x80\x05 not a pickle")
    linearize.linearization.cache_clear()
    assert linearize.linearization() == derived
    linearize.linearization.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(linearize.Linearization, "linearize", lambda self: pytest.fail("derived again"))
        assert linearize.linearization() == derived


def test_dynamics_function_is_derived_once_then_loaded(fresh, monkeypatch):
    derived = casadi_model.disturbed_dynamics_function()
    (entry,) = fresh.glob("dynamics_*.casadi")
    casadi_model.disturbed_dynamics_function.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(casadi_model, "_derive_disturbed_dynamics", lambda: pytest.fail("derived again"))
        loaded = casadi_model.disturbed_dynamics_function()
    x, p = [0.05, -0.1, 3.0], load_parameters().nominal.vector()
    assert np.array_equal(np.asarray(loaded(x, 1.5, 0.2, p)), np.asarray(derived(x, 1.5, 0.2, p)))
    entry.write_text("not a serialised function", encoding="ascii")
    casadi_model.disturbed_dynamics_function.cache_clear()
    assert isinstance(casadi_model.disturbed_dynamics_function(), ca.Function)


def test_a_cache_that_cannot_be_written_only_costs_time(fresh, monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache directory would be\n")
    monkeypatch.setenv("FLYWHEEL_BIKE_CACHE", str(blocker / "cache"))
    model = linearize.linearization()
    assert isinstance(model, linearize.LinearModel)
    assert isinstance(casadi_model.disturbed_dynamics_function(), ca.Function)
    assert blocker.read_text() == "a file where the cache directory would be\n"
