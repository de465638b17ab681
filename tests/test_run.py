"""``flywheel-bike run``: the whole pipeline, its report, the claims ledger, atomic output.

The pipeline runs once per test session (``pipeline_report`` in conftest.py, about a
minute); the CLI tests reuse its result, and so do the sampled design's tests
(test_synth_sampled.py, in the same worker process).
"""

import json

import control as ct
import numpy as np
import pytest

import validate.cli.run_cmd as run_cli
from derive import linear_plant, load_parameters
from derive.controllers import controller_from_dict
from derive.io import OWNER_MARKER
from derive.lti import is_stable
from validate.report.claims import CONFIRMED, PARTLY, REFUTED
from validate.cli import main
from validate.report.writer import results_dict, write_run_outputs

from conftest import PAPER_PIPELINE

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group(PAPER_PIPELINE)]


@pytest.fixture()
def report(pipeline_report):
    return pipeline_report


@pytest.fixture()
def claims(pipeline_claims):
    return pipeline_claims


@pytest.fixture()
def cached_run(monkeypatch, report):
    monkeypatch.setattr(run_cli, "run_pipeline", lambda ps, progress=None: report)


def _closed_loop_max_real(G, K):
    """Independent of validate.closed_loop: the interconnection matrix written out here."""
    A, B, C = (np.asarray(m, float) for m in (G.A, G.B, G.C))
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(m, float)) for m in (K.A, K.B, K.C, K.D))
    if K.nstates == 0:
        return float(np.max(np.linalg.eigvals(A - B @ Dk @ C).real))
    Acl = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])
    return float(np.max(np.linalg.eigvals(Acl).real))


def test_every_controller_stability_is_rechecked_independently(report):
    ps = load_parameters()
    data = results_dict(report, ())
    assert len(data["controllers"]) == 21
    for key, entry in data["controllers"].items():
        K = controller_from_dict(entry["controller"], key).ss
        for case in ps.cases:
            mr = _closed_loop_max_real(linear_plant(case.parameters).ss, K)
            reported = entry["cases"][case.name]
            assert reported["max_real_pole"] == pytest.approx(mr, abs=1e-6), (key, case.name)
            if reported["stable"]:
                assert mr < 0, (key, case.name)


def test_claims_ledger_verdicts(claims):
    # the decisive physics: zhou2 is a stable controller (parity interlacing), ncfmr2 stabilises
    assert claims[10].verdict == REFUTED and claims[11].verdict == REFUTED
    assert "parity interlacing" in claims[10].evidence
    assert claims[9].verdict == CONFIRMED
    assert claims[2].verdict == REFUTED            # eq. (13)
    assert claims[1].verdict == PARTLY             # eqs. (36)-(40): cases 2 and 4 do not reproduce
    assert claims[3].verdict == PARTLY             # R15: marginal, pole at s = 0
    assert claims[12].verdict == CONFIRMED         # unstable part of order 3
    assert claims[13].verdict == REFUTED           # zhou2 at 10 ms on the Arduino
    for c in claims.values():
        assert c.verdict in (CONFIRMED, REFUTED, PARTLY) and c.evidence


def test_deployment_of_fixed2_at_10ms(report):
    """The exported 2nd-order controller keeps every load case upright from 2 deg, sampled at 10 ms."""
    study = dict(report.deployment)["fixed:2"]
    assert study.sampling.all_stable
    assert not study.float32.problems
    assert len(study.upright) == 5
    for case, continuous, sampled in study.upright:
        assert sampled.kind == "sampled" and sampled.upright, case
        assert sampled.max_abs_alpha <= np.radians(2.0) * (1 + 1e-9)  # never beyond the initial tilt
        assert sampled.final_abs_alpha < np.radians(0.1)


def test_fixed_order2_is_the_best_stable_second_order_design(report):
    fixed2 = report.verdict("fixed:2")
    ncfmr2 = report.verdict("paper:ncfmr2")
    assert fixed2.stable_all and fixed2.box.robustly_stable
    assert fixed2.worst_gamma < ncfmr2.worst_gamma
    assert fixed2.min_recovery_fraction() > ncfmr2.min_recovery_fraction()


def test_fixed_targets_are_reported_with_numbers(report):
    """The two unmet targets are pinned (known mismatches, measured values asserted) in tests/test_synth_fixed.py."""
    rows = report.fixed_targets(2)
    assert len(rows) == 4 and all(bar and measured for _, bar, measured, _ in rows)


def test_fixed_met_targets(report):
    targets = {t: ok for t, _, _, ok in report.fixed_targets(2)}
    assert targets["strictly stable on all 5 load cases and the load box"]
    assert targets["recoverable tilt >= 95 % of the physical limit on every case"]


def test_run_cli_writes_report_atomically(tmp_path, capsys, cached_run):
    out = tmp_path / "report"
    out.mkdir()
    (out / OWNER_MARKER).write_text("")   # an earlier report directory, which run may replace
    (out / "stale.txt").write_text("from an earlier run")
    assert main(["run", "--out", str(out), "--json"]) == 0
    stdout = capsys.readouterr().out
    summary = json.loads(stdout)  # only JSON on stdout
    assert len(summary["summary"]) == 21 and len(summary["claims"]) == 13
    assert not (out / "stale.txt").exists()
    results = json.loads((out / "results.json").read_text())
    assert set(results["controllers"]) >= {"paper:R15", "paper:zhou2", "fixed:2", "synth:lmi"}
    md = (out / "report.md").read_text()
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert len(figures) == 10 and "pareto_front.png" in figures
    front = results["pareto_front"]
    assert len(front["points"]) >= 8 and front["monotone"] and front["certified"]
    for name in figures:
        assert f"(figures/{name})" in md
    assert "## The paper's claims" in md
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # no build directory left behind


def test_interrupted_run_leaves_the_previous_results(tmp_path, report, monkeypatch):
    import validate.report.writer as rep

    # the figures are checked by test_run_cli_writes_report_atomically; here only the atomic replace
    monkeypatch.setattr(rep, "_figures", lambda report, fig_dir, workers=None, recommendation=None: [])
    out = tmp_path / "report"
    write_run_outputs(report, (), out)
    before = (out / "results.json").read_text()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rep, "render_markdown", boom)
    with pytest.raises(KeyboardInterrupt):
        write_run_outputs(report, (), out)
    assert (out / "results.json").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def test_results_json_has_no_timings(report):
    text = json.dumps(results_dict(report, ()), default=str)
    assert "seconds" not in text and "timings" not in text


def test_run_rejects_bad_parameters(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nm_b = -1\n")
    out = tmp_path / "out"
    assert main(["run", "--params", str(bad), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "parameters.m_b" in captured.err and "Traceback" not in captured.err
    assert not out.exists()


def test_assessment_is_deterministic(report):
    """Two assessments of the same controller give the same results.json entry (seeded sampling)."""
    from validate.report.pipeline import assess

    v = report.verdict("paper:ncfmr2")
    again = assess(v.controller, load_parameters(), report.weights)
    assert json.dumps(again.validation.as_dict(), default=str) == json.dumps(v.validation.as_dict(), default=str)
    assert again.gammas == v.gammas


def test_paper_preset_keeps_the_whole_claims_ledger(report, claims):
    """The paper's file (preset "vu-nguyen-2021") gives the complete ledger, under results.json["paper"]."""
    data = results_dict(report, tuple(claims.values()))
    assert data["schema"] == "flywheel-bike.results/3" and data["preset"] == "vu-nguyen-2021"
    assert data["parameters"] == "paper.toml" and "claims" not in data
    verdicts = [c["verdict"] for c in data["paper"]["claims"]]
    # the ledger of the paper's vehicle, claim by claim (eqs. (36)-(40) ... section 4.3)
    assert verdicts == [PARTLY, REFUTED, PARTLY, CONFIRMED, PARTLY, PARTLY, PARTLY, PARTLY, CONFIRMED,
                        REFUTED, REFUTED, CONFIRMED, REFUTED]
    assert len(data["paper"]["tables"]) == 7 and data["paper"]["printed_eq13_errata"]
    rec = data["recommended"]
    assert rec["name"] and not rec["name"].startswith("paper:")
    K = controller_from_dict(rec["controller"], rec["name"]).ss
    for case in load_parameters().cases:
        if rec["source"] == "front":   # discrete: the sampled, delayed loop
            L = ct.feedback(ct.series(K, _delayed_zoh_plant(linear_plant(case.parameters).ss, rec["ts"],
                                                            rec["delay_samples"])), 1)
            assert is_stable(np.asarray(L.A), rec["ts"]), case.name
        else:
            assert _closed_loop_max_real(linear_plant(case.parameters).ss, K) < 0, case.name


def _delayed_zoh_plant(G, ts, delay):
    """ZOH plant with ``delay`` whole samples of computation delay, from python-control only."""
    Gd = ct.c2d(G, ts, "zoh")
    for _ in range(delay):
        Gd = ct.series(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], ts), Gd)   # u reaches the plant one sample later
    return Gd


def test_recommendation_is_the_front_point_that_meets_the_requirements(report, claims):
    """The recommendation is the sampled loop's front point within ks_max (one verdict in results.json): a
    discrete K(z) whose loop (ZOH plant, the delay, K(z) as exported) is strictly stable on every load case
    and on a 21 x 21 grid of the load box (derive.lti.is_stable on python-control's loop, not the
    certificate), and whose nonlinear loop recovers 95 % of the physical limit with the delay."""
    from derive.loadbox import load_box_of
    data = results_dict(report, tuple(claims.values()))
    rec = data["recommended"]
    assert "recommendation" not in data["pareto_front"]
    spec = report.front.requirements
    assert rec["front"]["requirements"] == spec.to_dict()
    assert rec["source"] == "front" and rec["front"]["met"] and not rec["front"]["problems"]
    assert rec["worst_case"]["KS_inf"] <= spec.ks_max * (1 + 1e-6)
    assert rec["name"] == f"front:{spec.order}" and f"ks_max = {spec.ks_max:g} V/rad" in rec["why"]
    Kd = controller_from_dict(rec["controller"], "front point").ss
    assert Kd.dt == pytest.approx(spec.ts) and Kd.nstates == spec.order
    ps = load_parameters()
    box = load_box_of(ps)
    plants = [linear_plant(c.parameters).ss for c in ps.cases]
    plants += [linear_plant(box.parameters(ps.nominal, m, h)).ss for m, h in box.grid(21, 21)]
    for G in plants:
        L = ct.feedback(ct.series(Kd, _delayed_zoh_plant(G, spec.ts, spec.delay)), 1)
        assert is_stable(np.asarray(L.A), spec.ts)
    recovery = rec["recovery"]
    assert set(recovery) == {c.name for c in ps.cases}
    for name, r in recovery.items():
        assert r["delayed_fraction"] == pytest.approx(r["recovered_deg"] / r["delayed_physical_limit_deg"])
        assert r["delayed_fraction"] >= 0.95, name
        assert r["delayed_physical_limit_deg"] < r["physical_limit_deg"] == data["physical_limits_deg"][name]


def test_report_starts_with_the_front_point(report, claims):
    from validate.report.writer import render_markdown
    md = render_markdown(report, tuple(claims.values()), [])
    head = md.split("## Controllers side by side")[0]
    assert f"**front:{report.front.requirements.order}**" in head
    for words in ("worst-case ||S||inf", "disk margin", "nominal ||KS||inf", "worst-case ||T||inf",
                  "limit with the delay (deg)", "exp(-p tau)",
                  "flywheel-bike export --controller controller/recommended.json --params paper.toml --ts 0.01"):
        assert words in head, words


def test_report_names_its_systems_explicitly(report, claims):
    """report.md carries no python-control automatic name ("sys[N]" counts systems per process)."""
    import re

    from validate.report.writer import render_markdown
    md = render_markdown(report, tuple(claims.values()), [])
    assert not re.search(r"sys\[\d+\]", md)
    assert "Controller fixed_2" in md          # the deployment study of the order-2 design, by name


def test_report_md_carries_no_run_time_outside_the_timings_table(report, claims):
    """Two runs give the same report.md apart from its timings table: the run's own durations (here the
    front's, the one job whose time the record keeps) appear only there."""
    from dataclasses import replace

    from validate.report.writer import render_markdown

    slower = replace(report, front=replace(report.front, front=replace(report.front.front,
                                                                       elapsed=report.front.front.elapsed + 17.3)))
    ledger = tuple(claims.values())
    assert render_markdown(slower, ledger, (), None) == render_markdown(report, ledger, (), None)
    timed = render_markdown(slower, ledger, (), (("derive", 0.5),))
    assert timed.split("## Timings (this run)")[1].count(f"{report.front.front.elapsed + 17.3:.1f}") == 1
