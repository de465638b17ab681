"""Tests of ``flywheel-bike validate`` (validate.cli.validate_cmd) through validate.cli.main."""

import json

import pytest

from derive.controllers import load_controller, save_controller
from validate.cli import main

KEYS = {"poles", "max_real_pole", "stable", "gain_margin_db", "phase_margin_deg", "disk_margin", "S_inf", "T_inf",
        "KS_inf", "recoverable_tilt_deg", "physical_limit_deg"}


def _num(x):
    return float(x) if not isinstance(x, str) else float(x)  # "inf"/"nan" strings of strict JSON


def test_validate_json_ncfmr2(capsys):
    status = main(["validate", "--controller", "paper:ncfmr2", "--json", "--box-samples", "16"])
    captured = capsys.readouterr()
    assert status == 0
    data = json.loads(captured.out)          # only JSON on stdout
    assert data["controller"] == "ncfmr2" and data["order"] == 2
    assert list(data["cases"]) == ["nominal", "case1", "case2", "case3", "case4"]
    for name, c in data["cases"].items():
        assert KEYS <= set(c)
        assert len(c["poles"]) == 3 + 2      # plant + controller states
        assert c["stable"] is True           # Table 4 row 2: ncfmr2 stabilises every case
        assert c["max_real_pole"] == pytest.approx(max(p[0] for p in c["poles"]))
        # no stabilising controller has less effort than the bound 1/|G_s(p)| (synth.analysis)
        assert _num(c["KS_inf"]) >= c["KS_inf_min"] * (1 - 1e-9)
        assert _num(c["S_inf"]) >= 1 - 1e-9
        assert 0 < c["recoverable_tilt_deg"] <= c["physical_limit_deg"]
    assert data["box"]["robustly_stable"] is True and data["box"]["stable_fraction"] == 1.0
    assert "recoverable tilt" in captured.err  # progress goes to stderr


def test_validate_table_unstable_controller(capsys, tmp_path):
    # zhou2 through a controller file (the shared format): unstable everywhere, so no norms
    K = load_controller("paper:zhou2")
    path = tmp_path / "zhou2.json"
    save_controller(path, K.ss, {"method": "zhou"}, name="zhou2")
    status = main(["validate", "--controller", str(path), "--box-samples", "8"])
    out = capsys.readouterr().out
    assert status == 0
    assert "zhou2" in out and "nominal" in out and "case4" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("nominal")]
    assert lines and " no " in lines[0] and "inf" in lines[0]
    assert "robustly stable: no" in out


def test_validate_json_unstable_fields(capsys):
    status = main(["validate", "--controller", "paper:zilouchian2", "--json", "--box-samples", "8"])
    data = json.loads(capsys.readouterr().out)
    assert status == 0
    nom = data["cases"]["nominal"]
    assert nom["stable"] is False and nom["KS_inf"] == "inf" and nom["recoverable_tilt_deg"] == 0.0
    assert data["cases"]["case3"]["stable"] is True   # zilouchian2 happens to stabilise case 3 only
    assert 0 < data["box"]["stable_fraction"] < 1


@pytest.mark.parametrize("argv,message", [
    (["--controller", "paper:nosuch"], "nosuch"),
    (["--controller", "paper:ncfmr2", "--params", "/nonexistent.toml"], "cannot read"),
    (["--controller", "paper:ncfmr2", "--box-samples", "0"], "--box-samples: expected an integer >= 1"),
])
def test_validate_errors_exit_2(capsys, argv, message):
    status = main(["validate", *argv])
    captured = capsys.readouterr()
    assert status == 2
    assert captured.out == ""
    assert message in captured.err and "Traceback" not in captured.err


@pytest.mark.slow
@pytest.mark.parametrize("flag", ["--ts", "--Ts"])
def test_validate_sampled_uses_the_given_sampling_period(capsys, flag):
    # ncfmr2 sampled at 50 ms (Tustin, ZOH plant): the discrete loop has a pole outside the unit
    # circle on every load case (spectral radius of the sampled interconnection), so nothing is
    # recoverable; at the default 10 ms four cases are recoverable.  The tilt must be that of Ts.
    status = main(["validate", "--controller", "paper:ncfmr2", "--sampled", flag, "0.05", "--json",
                   "--box-samples", "8"])
    data = json.loads(capsys.readouterr().out)
    assert status == 0 and data["sampled"] is True and data["Ts"] == 0.05
    for name, c in data["cases"].items():
        assert c["linear_gate"] == "unstable", name
        assert c["recoverable_tilt_deg"] == 0.0, name


def test_recovery_rejects_a_simulator_of_another_sampling_period():
    from derive import load_parameters
    from validate.recoverable import recoverable_tilt
    from validate.simulator import ClosedLoopSimulator
    from derive.errors import InputError

    K = load_controller("paper:ncfmr2").ss
    sim = ClosedLoopSimulator(K, sampled=True, Ts=0.01)
    with pytest.raises(InputError, match=r"sampled at Ts = 0.02 s but found Ts = 0.01 s"):
        recoverable_tilt(K, load_parameters().nominal, sampled=True, Ts=0.02, simulator=sim)
