"""evolution: MAP-Elites seeded with human designs, evaluation back-ends, campaigns and analysis.

Owns the variation operators (``evolution.operators``: DEAP's bounded SBX and
polynomial mutation on the [0, 1] genome, reproducible from the run's seed),
the archive (``evolution.archive``: a pyribs ``GridArchive`` of 20 x 20 cells
over the two design features, its metrics and its JSON form), the evaluation
back-ends (``evolution.evaluation``: this process, a process pool, Dask), the
seed datasets and the choice of human designs (``evolution.seeding``), one run's
configuration and loop (``evolution.run``), the run folder's files: metrics,
checkpoints, final archive (``evolution.run_folder``), campaigns from a TOML
file (``evolution.campaign``) and the paper's analysis (``evolution.analysis``).
It uses sim/, and render/ only for the report's GIFs.

The public names are importable from here, loaded when first used (pyribs
and DEAP load with the first of them, so the CLI's ``--help`` stays fast)::

    from evorobogami.evolution import RunConfig, run_map_elites       # one run into a folder
    from evorobogami.evolution import load_campaign, run_campaign     # a campaign from a TOML file
    from evorobogami.evolution import build_report                    # a report on a runs folder
    from evorobogami.evolution import load_designs, select_humans     # seed datasets
"""

from __future__ import annotations

from evorobogami import lazy_getattr

_PUBLIC = {
    **dict.fromkeys(("RunConfig", "RunResult", "read_run_config", "run_map_elites"), "evorobogami.evolution.run"),
    **dict.fromkeys(("CampaignConfig", "CampaignSummary", "Condition", "load_campaign", "run_campaign"),
                    "evorobogami.evolution.campaign"),
    **dict.fromkeys(("HumanDesign", "load_designs", "select_humans"), "evorobogami.evolution.seeding"),
    **dict.fromkeys(("ArchiveMetrics", "archive_metrics", "make_archive"), "evorobogami.evolution.archive"),
    "build_report": "evorobogami.evolution.analysis.report",
}


__getattr__ = lazy_getattr(__name__, _PUBLIC)


__all__ = [
    "ArchiveMetrics",
    "CampaignConfig",
    "CampaignSummary",
    "Condition",
    "HumanDesign",
    "RunConfig",
    "RunResult",
    "archive_metrics",
    "build_report",
    "load_campaign",
    "load_designs",
    "make_archive",
    "read_run_config",
    "run_campaign",
    "run_map_elites",
    "select_humans",
]
