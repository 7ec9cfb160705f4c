"""`evorobogami analyze-study --data DIR --out REPORT [--runs RUNS]`: the paper's "Human Data Collection" outputs.

From a study's data folder (the participants' capture logs, read through
``study.log``; the unique designs as ``study.export`` counts them) it writes:

- ``figures/ENV-progression.png``: fitness over the designs 0-10 (the first
  design and 10 updates), a line per participant (synthetic ones dashed, "*"
  in the legend) and, from 5 participants on, their median as a pale band
  behind them, at each design at least 5 have made (with fewer it would be
  one of their lines and hide it); n in the title;
- ``figures/design-change.png`` and ``tables/design-change*.csv``: for update k
  (version k-1 -> k) the number of alleles changed (allele paths of either
  design whose values differ, a leg or link present in only one counting as
  changed) and the L1 distance of the two 53-gene genomes, per update index
  and environment (mean over participants);
- ``figures/human-archives.png``: the human designs of each environment on the
  evolution archive's 20x20 features, each cell coloured by its best fitness,
  and a last panel with the number of designs per cell, one colour per
  environment (every simulation, duplicates included, as the paper's (iv));
- ``tables/environments.csv``: per environment the participants, simulations,
  unique designs after duplicate removal (``study.export``'s rule), mean and
  best fitness of the unique designs, mean time in the environment
  (``environment_start`` to ``environment_end``) and mean design time per
  update (end of one simulation to the start of the next);
- with ``runs``: ``tables/human-vs-evolution.csv``, the paper's Table "Mean
  fitness for the human designs, Initial (I) and final (F) population of H0
  and H25" for every condition of the runs: the archive's mean fitness after
  the initial population (iteration 0) and at the end, mean over repeats, the
  best-fitness (B) rows (human best; mean over repeats of the archive's best),
  and "Human / Final H0"; and "Where humans and evolution go"
  (``analysis/design_space.py``): per environment and condition the cells
  only the participants' designs reached, only the final archives, and both,
  the fitness in the shared cells (``tables/design-space.csv``, one row per
  cell in ``tables/design-space-cells.csv``) and ``figures/design-space.png``.

Synthetic participants are marked everywhere and left out with
``exclude_synthetic``. ``report.md`` ties it together.

The work is split as ``analysis/`` splits a runs report: ``study_data``
(loading the logs), ``study_measures`` (the tables' rows), ``study_plots``
(the figures) and this module (writing the report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from evorobogami.evolution.analysis.study_data import StudyData, load_study
from evorobogami.evolution.analysis.study_measures import (
    alleles_changed,
    change_summary,
    design_changes,
    environment_table,
    human_vs_evolution,
    progressions,
)
from evorobogami.evolution.analysis.study_plots import (
    median_words,
    plot_design_change,
    plot_human_archives,
    plot_progression,
)
from evorobogami.evolution.analysis.tables import markdown_table, number_cell, write_csv, write_text

REPORT_FILE = "report.md"

__all__ = ["REPORT_FILE", "StudyReport", "alleles_changed", "build_study_report"]


@dataclass
class StudyReport:
    report_path: Path
    participants: int
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)



def _in_progress(study: StudyData, simulated: list[str]) -> list[str]:
    """What a study in progress does not have yet, as a section (nothing for a study every participant finished)."""
    missing = []
    if not study.simulations:
        missing.append("no participant has made a task simulation yet: the tables are empty and there are no "
                       "figures")
    for env in study.environments:
        if env not in simulated and study.simulations:
            missing.append(f"no task simulation in {env} yet")
    unfinished = sorted(study.unfinished)
    if unfinished:
        missing.append(f"{len(unfinished)} of {len(study.synthetic)} participants have not finished the study "
                       f"({', '.join(unfinished)}): the figures and tables show what they did so far")
    if not missing:
        return []
    return ["## Not there yet", "", "This study is in progress (or some participants stopped early):", "",
            *[f"- {item}" for item in missing], ""]


def build_study_report(
    data_dir: str | Path, out_dir: str | Path, *, runs_dir: str | Path | None = None, exclude_synthetic: bool = False
) -> StudyReport:
    """Analyse a study's data folder into ``out_dir`` (see the module docstring)."""
    study = load_study(data_dir, exclude_synthetic=exclude_synthetic)
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    report = StudyReport(report_path=out / REPORT_FILE, participants=len(study.synthetic))
    report.notes += study.warnings
    synthetic = sorted(p for p, s in study.synthetic.items() if s)
    lines = ["# EvoRobogami human-study report", "", f"Data folder: `{study.data_dir}`.", "",
             f"{len(study.synthetic)} participants" + (f", of which {len(synthetic)} SYNTHETIC (marked *: scripted, "
                                                       f"not people): {', '.join(synthetic)}" if synthetic else ""),
             ""]
    if study.excluded:
        lines += [f"Excluded as synthetic (`--exclude-synthetic`): {', '.join(study.excluded)}.", ""]

    changes = design_changes(study)
    environments = study.environments
    simulated = study.simulated_environments
    lines += _in_progress(study, simulated)
    table = environment_table(study, changes)
    write_csv(out / "tables" / "environments.csv", table, report.files)
    lines += ["## Designs per environment", "", markdown_table(
        ["env", "participants", "simulations", "unique designs", "failed", "mean fitness (m)", "best fitness (m)",
         "time in env (s)", "design time per update (s)"],
        [[r.env, f"{r.participants}" + (f" ({r.synthetic_participants}*)" if r.synthetic_participants else ""),
          str(r.simulations), str(r.unique_designs), str(r.failed_simulations), number_cell(r.mean_fitness),
          number_cell(r.best_fitness), number_cell(r.mean_environment_seconds, 1),
          number_cell(r.mean_seconds_per_update, 1)]
         for r in table]), "",
        "Unique designs: a design simulated again unchanged by the same participant in the same environment counts "
        "once (as `evorobogami export` and the paper count them); mean and best fitness over the unique designs. "
        "Time in env: environment start to end (a resumed session's gap included); design time per update: from "
        "the end of one simulation to the start of the next.", ""]

    progression_rows = [{"participant": s.participant, "synthetic": s.synthetic, "env": s.env,
                         "version": s.version, "fitness": s.fitness}
                        for s in sorted(study.simulations, key=lambda s: (s.env, s.participant, s.version))]
    write_csv(out / "tables" / "progression.csv", progression_rows, report.files)
    lines += ["## Fitness over the design iterations", ""]
    for env in environments:
        if env not in simulated:
            lines += [f"*{env.title()}: no task simulation yet, so no figure.*", ""]
            continue
        path = out / "figures" / f"{env}-progression.png"
        plot_progression(study, env, path)
        report.files.append(path)
        lines += [f"![{env} progression](figures/{path.name})", "",
                  f"*{env.title()}: fitness of designs 0-10 per participant (dashed, *: synthetic), "
                  f"{median_words(len(progressions(study, env)))}.*", ""]

    summary = change_summary(changes, environments)
    write_csv(out / "tables" / "design-change.csv", changes, report.files)
    write_csv(out / "tables" / "design-change-summary.csv", summary, report.files)
    path = out / "figures" / "design-change.png"
    updates = sorted({r.update for r in summary})
    if updates:
        plot_design_change(summary, environments, path)
        report.files.append(path)
    if not updates:
        lines += ["## How much each update changed the design", "", "*No update yet (no participant has simulated "
                  "a second design in an environment), so no figure.*", ""]
    lines += [] if not updates else ["## How much each update changed the design", "",
              f"![design change](figures/{path.name})", "",
              markdown_table(["update", *[f"{env} alleles / L1" for env in environments]],
                     [[str(u), *[next((f"{r.mean_alleles_changed:.1f} / {r.mean_genome_l1:.2f}"
                                       for r in summary if r.env == env and r.update == u), "n/a")
                                 for env in environments]] for u in updates]), "",
              "Mean over participants of the alleles changed (allele paths of either design whose values differ) "
              "and of the L1 distance between the two 53-gene genomes, per update (version k-1 -> k).", ""]

    path = out / "figures" / "human-archives.png"
    if not simulated:
        lines += ["## Archive maps of the human designs", "", "*No task simulation yet, so no map.*", ""]
    else:
        plot_human_archives(study, path)
        report.files.append(path)
    lines += [] if not simulated else ["## Archive maps of the human designs", "",
              f"![human archives](figures/{path.name})", "",
              "*The unique human designs of each environment on the evolution archive's 20x20 features (body length, "
              "leg-length std), coloured by the best fitness per cell; last panel: the number of designs per cell "
              "(every simulation), one colour per environment.*", ""]

    if runs_dir is not None:
        from evorobogami.evolution.analysis.design_space import design_space_section, from_study
        from evorobogami.evolution.analysis.runs import load_runs

        runset = load_runs(runs_dir)
        rows, conditions, notes = human_vs_evolution(study, runset)
        report.notes += notes
        if rows:
            write_csv(out / "tables" / "human-vs-evolution.csv", [row.to_dict() for row in rows], report.files)
            header = ["env", "human", *[f"{c} {k}" for c in conditions for k in ("I", "F")], "human / final H0"]
            body = []
            for row in rows:
                label = row.env[:1].upper() + ("(B)" if row.row == "best" else "")
                body.append([label, number_cell(row.human),
                             *[number_cell(side.get(c, math.nan))
                               for c in conditions for side in (row.initial, row.final)],
                             "n/a" if not math.isfinite(row.human_over_final_h0)
                             else f"{100 * row.human_over_final_h0:.2f}%"])
            lines += ["## Human designs against evolution", "", markdown_table(header, body), "",
                      f"Runs: `{runs_dir}`. Mean fitness (m) of the unique human designs, and of each condition's "
                      "archive after the initial population (I, iteration 0) and at the end (F), mean over repeats; "
                      "(B) rows: the best human design, and the mean over repeats of the archive's best. Human / "
                      "final H0: the human value over H0's final one (n/a when that is not positive). The runs "
                      f"simulated {rows[0].run_duration_s} s per evaluation, the study "
                      f"{', '.join(f'{d:g}' for d in sorted(study.durations_s)) or 'an unrecorded'} s: fitness "
                      "grows with the simulated time, so compare like with like.", ""]
        lines += design_space_section(from_study(study), runset, out, report.files, report.notes)
    if report.notes:
        lines += ["## Notes", "", *[f"- {note}" for note in report.notes], ""]
    write_text(report.report_path, "\n".join(lines))
    report.files.append(report.report_path)
    return report
