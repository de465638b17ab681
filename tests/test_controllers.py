"""derive.controllers: the shared controller file format and the paper's printed controllers."""

import json

import control as ct
import numpy as np
import pytest

from derive.controllers import (PAPER_CONTROLLER_NAMES, Controller, controller_from_dict,
                                controller_to_dict, load_controller, paper_controller,
                                paper_controller_record, printed_rounding_root_shift,
                                save_controller, zpk_to_ss)
from derive.errors import ControllerSpecError, SystemTypeError

W = np.logspace(-2, 3, 40)


def freq(sys, w=W):
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(1j * x * np.eye(n) - A, B))[0, 0] + D[0, 0] for x in w])


def printed(name):
    rec = paper_controller_record(name)
    return [float(v) for v in rec["num"]], [float(v) for v in rec["den"]]


# ------------------------------------------------------------------- paper controllers

@pytest.mark.parametrize("name", PAPER_CONTROLLER_NAMES)
def test_paper_controller_matches_printed_polynomials(name):
    # independent evaluation of the printed coefficients (numpy.polyval) on a 40-point grid
    num, den = printed(name)
    K = paper_controller(name)
    g_ss = freq(K.ss)
    g_tf = np.polyval(num, 1j * W) / np.polyval(den, 1j * W)
    rel = np.abs(g_ss - g_tf) / np.abs(g_tf)
    assert np.max(rel) < 1e-9
    assert K.order == len(den) - 1
    assert K.source == f"paper:{name}"
    assert "provenance" in K.metadata


def test_r15_double_pole_at_zero_and_unstable_pole():
    K = load_controller("paper:R15")
    poles = np.linalg.eigvals(K.ss.A)
    assert np.sum(np.abs(poles) == 0.0) == 2  # eq. (42): B(s) has no s^1, s^0 terms
    # paper eq. (42): one pole at about +0.79
    rhp = poles[poles.real > 1e-9]
    assert len(rhp) == 1 and abs(rhp[0] - 0.7906) < 1e-3
    assert K.order == 15


def test_r15_feedthrough():
    K = paper_controller("R15")
    assert K.ss.D[0, 0] == pytest.approx(-1.01 / 2.23e-5, rel=1e-12)  # eqs. (41)-(42) leading coefficients


def test_table4_layout_is_num_over_monic_den():
    # Table 4 row 1 read as (-4.531e4 s^2 - 3.001e5 s - 2.484e6) / (s^2 + 204.5 s + 898.2)
    K = paper_controller("zhou2")
    assert K.ss.D[0, 0] == pytest.approx(-4.531e4)
    assert np.sort(np.linalg.eigvals(K.ss.A).real) == pytest.approx(np.sort(np.roots([1, 204.5, 898.2]).real))


def test_paper_metadata_is_read_only():
    K = paper_controller("R15")
    with pytest.raises(TypeError):
        K.metadata["method"] = "x"
    K.ss.A[0, 0] = 1e9  # a caller mutating its copy does not change the next load
    assert paper_controller("R15").ss.A[0, 0] != 1e9


def test_unknown_paper_name_lists_known():
    with pytest.raises(ControllerSpecError, match=r"unknown paper controller 'R16'; known: R15, R15_stable"):
        load_controller("paper:R16")


def test_split_43_44_adds_up_to_r15():
    # eqs. (43)+(44) should reproduce R(s) of (41)-(42) (to the printed precision)
    Rs, Ru, R = (paper_controller(n).ss for n in ("R15_stable", "R15_unstable", "R15"))
    w = np.logspace(-1, 2, 30)
    rel = np.abs(freq(Rs, w) + freq(Ru, w) - freq(R, w)) / np.abs(freq(R, w))
    assert np.max(rel) < 1e-2  # measured 3.3e-3: the printed split agrees to its 4 digits


def test_rounding_sensitivity_as_documented():
    # the module docstring quotes 400 samples; 100 samples must already show O(1) movement
    shift, bound, nominal, per_root = printed_rounding_root_shift("R15", "den", samples=100)
    assert 0.5 < shift <= bound
    assert per_root[np.argmin(np.abs(nominal - 0.7906))] < 1e-3
    assert np.all(per_root[nominal == 0] == 0.0)  # the double pole at 0 is not printed: exact
    zshift, zbound, _, _ = printed_rounding_root_shift("R15", "num", samples=100)
    assert 0.5 < zshift <= zbound


# -------------------------------------------------------------------------- file format

def test_round_trip_save_load(tmp_path):
    for name in ("R15", "zhou2", "ncfmr2"):
        K = paper_controller(name)
        path = save_controller(tmp_path / f"{name}.json", K.ss, metadata={"method": "x", "gamma": 1.5},
                               name=name)
        K2 = load_controller(path)
        assert isinstance(K2, Controller)
        assert K2.name == name and K2.metadata["gamma"] == 1.5
        for m in "ABCD":
            np.testing.assert_array_equal(getattr(K2.ss, m), getattr(K.ss, m))
        data = json.loads(path.read_text())
        assert data["format"] == "flywheel-bike-controller/1"
        # the num/den written for humans agree with the state space
        g_tf = np.polyval(data["num"], 1j * W) / np.polyval(data["den"], 1j * W)
        assert np.max(np.abs(g_tf - freq(K.ss)) / np.abs(g_tf)) < 1e-6


def test_tf_only_file_is_realised_once(tmp_path):
    path = tmp_path / "k.json"
    path.write_text(json.dumps({"num": [2.0, 3.0], "den": [1.0, 0.0, -4.0]}))
    K = load_controller(path)
    assert K.order == 2 and K.name == "k"
    assert sorted(np.linalg.eigvals(K.ss.A).real) == pytest.approx([-2.0, 2.0])
    g = freq(K.ss)
    assert np.allclose(g, (2 * 1j * W + 3) / ((1j * W) ** 2 - 4))


def test_static_gain_and_controller_object_input():
    K = controller_from_dict({"A": [], "B": [], "C": [], "D": [[3.0]]})
    assert K.order == 0 and K.ss.D[0, 0] == 3.0
    d = controller_to_dict(K)
    assert d["num"] == [3.0] and d["den"] == [1.0]


def test_save_refuses_transfer_function_objects(tmp_path):
    with pytest.raises(SystemTypeError, match="expected a control.StateSpace but found TransferFunction"):
        save_controller(tmp_path / "x.json", ct.tf([1], [1, 1]))
    assert not (tmp_path / "x.json").exists()


def test_zpk_to_ss_exact_double_integrator_and_complex_zeros():
    sys = zpk_to_ss([-1 + 2j, -1 - 2j], [0, 0, -3, -4 + 1j, -4 - 1j], 5.0)
    poles = np.linalg.eigvals(sys.A)
    assert np.sum(poles == 0) == 2
    s = 1j * W
    g = 5.0 * ((s + 1) ** 2 + 4) / (s ** 2 * (s + 3) * ((s + 4) ** 2 + 1))
    assert np.max(np.abs(freq(sys) - g) / np.abs(g)) < 1e-12


BAD = [
    ({}, r"empty controller"),
    ([], r"expected a JSON object"),
    ({"num": [1.0]}, r"incomplete transfer function: found \['num'\] but \['den'\] missing"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]]}, r"incomplete state space.*\['D'\] missing"),
    ({"num": [1.0, 2.0, 3.0], "den": [1.0, 1.0]}, r"non-proper transfer function: numerator degree 2 > denominator degree 1"),
    ({"num": [], "den": [1.0]}, r"num: empty coefficient list"),
    ({"num": [1.0], "den": [0.0, 1.0]}, r"den: leading coefficient is 0"),
    ({"num": [float("nan")], "den": [1.0, 1.0]}, r"num\[0\]: expected a finite number but found nan"),
    ({"num": ["1"], "den": [1.0, 1.0]}, r"num\[0\]: expected a finite number but found '1'"),
    ({"A": [[0.0, 1.0], [2.0, 3.0]], "B": [[1.0, 0.0]], "C": [[1.0, 0.0]], "D": [[0.0]]},
     r"B: expected shape \(2, 1\) but found \(1, 2\)"),
    ({"A": [[0.0, 1.0], [2.0, 3.0]], "B": [[1.0, 0.0], [0.0, 1.0]], "C": [[1.0, 0.0]], "D": [[0.0]]},
     r"SISO only: B has 2 columns"),
    ({"A": [[0.0, 1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}, r"A: expected a square matrix \(n, n\) but found \(1, 2\)"),
    ({"A": [[float("inf")]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}, r"A\[0\]\[0\]: expected a finite number but found inf"),
    ({"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "num": [2.0], "den": [1.0, 1.0]},
     r"num/den disagree with the state space"),
    ({"num": [1.0], "den": [1.0, 1.0], "nmu": 3}, r"unknown key\(s\) \['nmu'\]"),
    ({"num": [1.0], "den": [1.0, 1.0], "format": "v2"}, r"format: expected 'flywheel-bike-controller/1' but found 'v2'"),
    ({"num": [1.0], "den": [1.0, 1.0], "metadata": [1]}, r"metadata: expected a JSON object but found list"),
]


@pytest.mark.parametrize("data, message", BAD)
def test_bad_controller_dicts(data, message):
    with pytest.raises(ControllerSpecError, match=message):
        controller_from_dict(data, source="k.json")


def test_bad_files(tmp_path):
    with pytest.raises(ControllerSpecError, match=r"controller file not found: .*nope.json"):
        load_controller(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ControllerSpecError, match=r"bad.json: invalid JSON"):
        load_controller(p)
    p.write_text('{"num": [1, 2], "den": [1, NaN]}')  # Python's json accepts NaN: we must not
    with pytest.raises(ControllerSpecError, match=r"den\[1\]: expected a finite number but found nan"):
        load_controller(p)


def test_ss_and_tf_that_agree_load(tmp_path):
    K = controller_from_dict({"A": [[-1.0]], "B": [[1.0]], "C": [[2.0]], "D": [[0.0]],
                              "num": [2.0], "den": [1.0, 1.0]})
    assert K.order == 1


# ------------------------------------------------------------- round trip (hypothesis)

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 8), unstable=st.integers(0, 3))
def test_random_controllers_round_trip(tmp_path_factory, seed, n, unstable):
    rng = np.random.default_rng(seed)
    re = -rng.uniform(0.1, 50.0, n)
    re[:min(unstable, n)] *= -1
    A0 = np.diag(re)
    T = rng.normal(size=(n, n)) + 3 * np.eye(n)
    sys = ct.ss(T @ A0 @ np.linalg.inv(T), rng.normal(size=(n, 1)), rng.normal(size=(1, n)),
                [[rng.normal()]])
    path = tmp_path_factory.mktemp("rt") / "k.json"
    save_controller(path, sys, metadata={"seed": seed})
    K = load_controller(path)
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(K.ss, m), getattr(sys, m))
    data = json.loads(path.read_text())
    # the tf-only half of the file realises to the same controller
    K2 = controller_from_dict({"num": data["num"], "den": data["den"]})
    g1, g2 = freq(sys), freq(K2.ss)
    assert np.max(np.abs(g1 - g2) / np.maximum(np.abs(g1), 1e-12)) < 1e-6


def test_numpy_arrays_and_axis_poles_at_check_frequencies():
    # an undamped oscillator at exactly 1 rad/s (one of the agreement-check frequencies is 1.0)
    K = controller_from_dict({"A": np.array([[0.0, 1.0], [-1.0, 0.0]]), "B": np.array([[0.0], [1.0]]),
                              "C": np.array([[1.0, 0.0]]), "D": np.array([[0.0]]),
                              "num": [1.0], "den": [1.0, 0.0, 1.0]})
    assert K.order == 2
    with pytest.raises(ControllerSpecError, match="num/den disagree"):
        controller_from_dict({"A": [[0.0, 1.0], [-1.0, 0.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
                              "D": [[0.0]], "num": [2.0], "den": [1.0, 0.0, 1.0]})
