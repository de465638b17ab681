"""Shared fixtures: the whole pipeline runs once per test session.

``pipeline_report`` is :func:`validate.report.pipeline.run_pipeline` on the paper's parameter
file (about a minute on two cores); every test that needs a pipeline result uses it, and
is marked ``slow``.

Worker processes (pytest-xdist, ``--dist loadgroup``): the tests of one file run in one worker
process, so that the file's fixtures are computed once; files that share a session fixture
name one group (``pytestmark = pytest.mark.xdist_group(...)``) and run in one worker too:
``PAPER_PIPELINE`` for the files that read the paper's pipeline run.
"""

import pytest

#: The group of the files that read ``pipeline_report`` (one worker computes it once).
PAPER_PIPELINE = "paper_pipeline"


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
