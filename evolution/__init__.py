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

Public API::

    from evorobogami.evolution.run import RunConfig, run_map_elites       # one run into a folder
    from evorobogami.evolution.campaign import load_campaign, run_campaign  # a campaign
    from evorobogami.evolution.analysis.report import build_report        # a report on a runs folder
    from evorobogami.evolution.seeding import load_designs, select_humans   # seed datasets

The modules import pyribs and DEAP when they are first used, not here, so the
CLI's ``--help`` stays fast.
"""
