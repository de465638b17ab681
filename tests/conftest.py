"""Shared fixtures: the whole pipeline runs once per test session.

``pipeline_report`` is :func:`validate.report.pipeline.run_pipeline` on the paper's parameter
file (about a minute on two cores); every test that needs a pipeline result uses it, and
is marked ``slow``.

Worker processes (pytest-xdist, ``--dist loadgroup``): the tests of one file run in one worker
process, so that the file's fixtures are computed once; files that share a session fixture
name one group (``pytestmark = pytest.mark.xdist_group(...)``) and run in one worker too:
``PAPER_PIPELINE`` for the files that read the paper's pipeline run, ``ONE_CASE_RUN`` for
those that read the one-case vehicle's ``run``.
"""

import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

#: The group of the files that read ``pipeline_report`` (one worker computes it once).
PAPER_PIPELINE = "paper_pipeline"
#: The group of the files that read ``one_case_run``.
ONE_CASE_RUN = "one_case_run"


def pytest_collection_modifyitems(config, items):
    """Every test without a group of its own is in its file's group (what ``--dist loadfile`` does)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


@pytest.fixture(scope="session")
def pipeline_report():
    from derive import load_parameters
    from validate.report.pipeline import run_pipeline

    return run_pipeline(load_parameters(), progress=None)


@pytest.fixture(scope="session")
def pipeline_claims(pipeline_report):
    from validate.report.claims import evaluate_claims

    return {c.number: c for c in evaluate_claims(pipeline_report)}


@dataclass(frozen=True)
class OneCaseRun:
    """``flywheel-bike run`` of the one-case vehicle, undisturbed: its parameter file, its output
    directory, its stderr and its pipeline result (a pickle, for runs that start from it)."""

    params: Path
    out: Path
    stderr: str
    kept: Path


@pytest.fixture(scope="session")
def one_case_run(tmp_path_factory):
    """The one-case vehicle's run in a subprocess (tests/one_case_run.py: ``plain``), once per session."""
    import one_case_run as one

    tmp = tmp_path_factory.mktemp("one_case_run")
    params = one.write_vehicle(tmp / "one.toml")
    kept = tmp / "pipeline.pickle"
    argv = ["run", "--params", str(params), "--out", str(tmp / "rep")]
    res = subprocess.run(one.command("plain", argv, str(kept)), cwd=Path(__file__).resolve().parents[1],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return OneCaseRun(params, tmp / "rep", res.stderr, kept)
