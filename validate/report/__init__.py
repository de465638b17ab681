"""The ``run`` pipeline and its report.

Modules:

- :mod:`validate.report.pipeline` -- :func:`run_pipeline`, every number of the report.
- :mod:`validate.report.claims` -- the paper's claims, one verdict each.
- :mod:`validate.report.writer` -- ``results.json``, ``report.md`` and figures, written atomically.
- :mod:`validate.report.figures` -- the figures.
"""
