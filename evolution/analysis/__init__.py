"""Analysis of a folder of runs, as in the paper's Results: curves, final measures, tests, maps, report.

``build_report(runs_dir, out_dir)`` (``evolution.analysis.report``) writes
``report.md`` with PNG figures (matplotlib, Agg) and CSV tables.
"""
