"""Shared fixtures: the whole pipeline runs once per test session.

``pipeline_report`` is :func:`validate.report.pipeline.run_pipeline` on the paper's parameter
file (about two minutes on two cores); every test that needs a pipeline result uses it, and
is marked ``slow``.
"""

import pytest


@pytest.fixture(scope="session")
def pipeline_report():
    from derive import load_parameters
    from validate.report.pipeline import run_pipeline

    return run_pipeline(load_parameters(), progress=None)


@pytest.fixture(scope="session")
def pipeline_claims(pipeline_report):
    from validate.report.claims import evaluate_claims

    return {c.number: c for c in evaluate_claims(pipeline_report)}
