"""The parameter file decides what is compared: [load_box], reference transfer functions, the preset."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from derive import linear_plant, load_parameters
from derive.errors import InputError, ParameterError
from derive.linearize import tf_coefficients
from derive.loadbox import LoadBox, box_parameters, load_box_of, parse_load_box
from derive.paper import PRINTED_PLANTS
from derive.reference import COEFFICIENT_TOLERANCE, Reference, compare_references, compare_with_reference
from validate.cli import main

SMALL = Path(__file__).parent / "data" / "small_vehicle.toml"


def _small_text():
    return SMALL.read_text()


def _write(tmp_path, text, name="vehicle.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_default_box_of_the_paper_is_the_section_3_2_box():
    # section 3.2: loads 0..10 kg, CoG heights 0.05..0.16 m, point-mass inertia (Table 1)
    box = load_box_of(load_parameters())
    assert box.load_mass == (0.0, 10.0) and box.h_b == (0.05, 0.16)
    assert box.inertia == "point_mass" and box.origin == "default"


def test_default_box_of_a_user_vehicle_holds_its_cases():
    ps = load_parameters(SMALL)
    box = load_box_of(ps)
    assert box.load_mass == pytest.approx((0.0, 2.0)) and box.h_b == pytest.approx((0.07, 0.10))
    for c in ps.cases:
        assert box.contains(c.parameters.m_b - ps.nominal.m_b, c.parameters.h_b)
        p = box.parameters(ps.nominal, c.parameters.m_b - ps.nominal.m_b, c.parameters.h_b)
        np.testing.assert_allclose(linear_plant(p).ss.A, linear_plant(c.parameters).ss.A, rtol=1e-9)


def test_declared_box_and_inertia_rules(tmp_path):
    text = _small_text() + '\n[load_box]\nload_mass = [0.0, 3.0]\nh_b = [0.06, 0.12]\ninertia = "nominal"\n'
    ps = load_parameters(_write(tmp_path, text))
    box = load_box_of(ps)
    assert (box.load_mass, box.h_b, box.inertia, box.origin) == ((0.0, 3.0), (0.06, 0.12), "nominal", "file")
    p = box.parameters(ps.nominal, 3.0, 0.12)
    assert p.I_b == ps.nominal.I_b and p.m_b == ps.nominal.m_b + 3.0 and p.h_b == 0.12
    q = box_parameters(ps.nominal, 3.0, 0.12, inertia="point_mass")
    assert q.I_b == pytest.approx(7.0 * 0.12**2, rel=1e-12)


def test_bad_load_box_names_every_problem(tmp_path):
    text = _small_text() + '\n[load_box]\nload_mass = [3.0, 1.0]\nh_b = [0.2, 0.3]\ninertia = "solid"\ncolour = 1\n'
    with pytest.raises(ParameterError) as info:
        load_parameters(_write(tmp_path, text))
    msg = str(info.value)
    assert "load_box.load_mass: expected a range [lo, hi] with lo <= hi but found [3.0, 1.0]" in msg
    assert "load_box.colour: unknown key" in msg
    assert "load_box.inertia: expected one of 'point_mass', 'nominal' but found 'solid'" in msg
    with pytest.raises(ParameterError, match=r"load_box.colour: unknown key; expected one of load_mass, h_b, inertia"):
        load_parameters(_write(tmp_path, text))


def test_box_must_hold_every_load_case(tmp_path):
    text = _small_text() + "\n[load_box]\nload_mass = [0.0, 1.0]\nh_b = [0.08, 0.2]\n"
    with pytest.raises(ParameterError, match=r"does not hold load case 'camera' \(load 2 kg, h_b = 0.07 m\)") as info:
        load_parameters(_write(tmp_path, text))
    assert "'battery'" not in str(info.value)          # 0.8 kg at 0.10 m is inside


def test_load_box_object_checks_itself():
    with pytest.raises(InputError, match=r"load_mass: expected a range \[lo, hi\] with lo <= hi"):
        LoadBox((2.0, 1.0), (0.05, 0.1))
    with pytest.raises(InputError, match="inertia: expected one of"):
        LoadBox((0.0, 1.0), (0.05, 0.1), "hollow")
    box, problems = parse_load_box([1, 2], None, [])
    assert box is None and problems == ["load_box: expected a table but found list"]


def test_paper_file_carries_the_printed_plants():
    ps = load_parameters()
    assert ps.preset == "vu-nguyen-2021"
    refs = [(c.name, c.reference) for c in ps.cases]
    assert [n for n, _ in refs] == [p.case for p in PRINTED_PLANTS]
    for (_, ref), printed in zip(refs, PRINTED_PLANTS):
        assert ref.num == printed.num and ref.den == printed.den    # eqs. (36)-(40)
    assert [c.reproduces for c in compare_references(ps)] == [True, True, False, True, False]


def test_user_file_without_references_compares_nothing():
    ps = load_parameters(SMALL)
    assert ps.preset is None and compare_references(ps) == ()
    assert ps.cases[0].description == "Nominal vehicle"


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(["b1", "a2", "a1", "a0"]), st.floats(0.02, 0.2), st.booleans())
def test_reference_comparison_measures_a_perturbation(coefficient, size, up):
    """A reference built from the derived plant reproduces; one coefficient off by `size` is that far off."""
    ps = load_parameters(SMALL)
    num, den = tf_coefficients(linear_plant(ps.nominal).ss)
    exact = Reference(tuple(num), tuple(den), "derived")
    assert compare_with_reference("nominal", ps.nominal, exact, ps.nominal, fit=False).max_relative_error < 1e-12
    factor = 1 + size if up else 1 - size
    num, den = list(num), list(den)
    if coefficient == "b1":
        num[0] *= factor
    else:
        den[{"a2": 1, "a1": 2, "a0": 3}[coefficient]] *= factor
    off = Reference(tuple(2.0 * n for n in num), tuple(2.0 * d for d in den), "perturbed")  # scale must not matter
    cmp = compare_with_reference("nominal", ps.nominal, off, ps.nominal, fit=False)
    assert cmp.coefficients == ("b1", "a2", "a1", "a0")
    assert cmp.max_relative_error == pytest.approx(abs(1 / factor - 1), rel=1e-9)
    assert not cmp.reproduces and cmp.max_relative_error > COEFFICIENT_TOLERANCE


def test_reference_fit_recovers_a_point_mass_load(tmp_path):
    """A reference made from a heavier vehicle: the point-mass fit finds its load and CoG height."""
    ps = load_parameters(SMALL)
    truth = box_parameters(ps.nominal, 1.5, 0.09)
    num, den = tf_coefficients(linear_plant(truth).ss)
    ref = Reference(tuple(num), tuple(den), "measured")
    cmp = compare_with_reference("battery", ps.case("battery").parameters, ref, ps.nominal)
    assert not cmp.reproduces
    assert cmp.fit.point_mass_load == pytest.approx(1.5, rel=1e-4)
    assert cmp.fit.point_mass_h_b == pytest.approx(0.09, rel=1e-4)
    assert cmp.fit.point_mass_residual < 1e-6


def test_reference_degree_must_fit_the_plant(tmp_path):
    text = _small_text().replace(
        'name = "battery"\n',
        'name = "battery"\nreference = { num = [1.0, 0.0, 0.0, 0.0], den = [1.0, 2.0, 3.0, 4.0, 5.0], source = "x" }\n'
    ).replace(
        'name = "camera"\n',
        'name = "camera"\nreference = { num = [1.0], den = [1.0, 2.0], colour = 1 }\n')
    with pytest.raises(ParameterError) as info:
        load_parameters(_write(tmp_path, text))
    msg = str(info.value)
    assert ("load_case[0] (battery).reference.den: expected degree 3 (the derived plant is of order 3) "
            "but found degree 4") in msg
    assert ("load_case[0] (battery).reference.num: expected degree <= 2 (the derived plant is strictly proper, "
            "of order 3) but found degree 3") in msg
    assert "load_case[1] (camera).reference.den: expected degree 3" in msg and "found degree 1" in msg
    assert "load_case[1] (camera).reference.colour: unknown key" in msg
    with pytest.raises(ParameterError, match=r"reference.den: expected degree 3 .* found degree 4"):
        load_parameters(_write(tmp_path, text))


def test_leading_zeros_and_bad_numbers_in_a_reference(tmp_path):
    ok = _small_text().replace(
        "[parameters]\n", '[parameters]\nreference = { num = [0.0, -0.5734, 0.0], den = [0, 1.0, 0.2047, -63.0, '
                          '-11.81] }\n')
    ps = load_parameters(_write(tmp_path, ok))
    assert ps.cases[0].reference.den == (1.0, 0.2047, -63.0, -11.81)
    assert compare_references(ps)[0].reproduces
    bad = _small_text().replace("[parameters]\n", '[parameters]\nreference = { num = ["a"], den = [1.0, 1e999] }\n')
    with pytest.raises(ParameterError, match=r"parameters.reference.num: expected a non-empty array of numbers") as info:
        load_parameters(_write(tmp_path, bad))
    assert "parameters.reference.den: expected finite numbers" in str(info.value)


def test_unknown_preset(tmp_path):
    text = _small_text().replace("[parameters]\n", '[parameters]\npreset = "my-bike"\n')
    with pytest.raises(ParameterError, match="parameters.preset: expected one of 'vu-nguyen-2021' but found 'my-bike'"):
        load_parameters(_write(tmp_path, text))


@pytest.mark.parametrize("command", ["derive", "run", "validate"])
def test_cli_exits_2_naming_every_problem(tmp_path, capsys, command):
    text = (_small_text().replace('name = "battery"\n', 'name = "battery"\nreference = { num = [1.0], '
                                  'den = [1.0, 2.0, 3.0, 4.0, 5.0] }\n')
            + "\n[load_box]\nload_mass = [2.0, 0.0]\nh_b = [0.05, 0.2]\nextra = true\n")
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    argv = [command, "--params", str(path)]
    argv += {"run": ["--out", str(out)], "validate": ["--controller", "paper:ncfmr2"], "derive": []}[command]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    for problem in ("load_box.load_mass: expected a range [lo, hi] with lo <= hi but found [2.0, 0.0]",
                    "load_box.extra: unknown key",
                    "load_case[0] (battery).reference.den: expected degree 3"):
        assert problem in captured.err
    assert not out.exists()


def test_cli_box_not_holding_a_case(tmp_path, capsys):
    path = _write(tmp_path, _small_text() + "\n[load_box]\nload_mass = [0.0, 1.0]\nh_b = [0.05, 0.2]\n")
    assert main(["derive", "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert "does not hold load case 'camera'" in err and "Traceback" not in err


def test_derive_of_a_user_vehicle_does_not_speak_of_the_paper(capsys):
    assert main(["derive", "--params", str(SMALL)]) == 0
    out = capsys.readouterr().out
    for word in ("paper", "eq. (", "Table", "R15", "printed", "Vu"):
        assert word not in out, word
    assert "Nominal vehicle" in out and "nothing to compare" in out
    assert math.isfinite(float(out.split("poles: ")[1].split(",")[0]))
