"""`evorobogami analyze RUNS_DIR --out REPORT_DIR`: the paper's Results outputs for a folder of runs.

Writes, per environment: ``figures/ENV-curves.png`` (mean, elite mean and best
fitness, QD-score and coverage over iterations, mean and +-1 std over repeats
per condition), ``figures/ENV-boxes.png`` (final QD-score, global performance,
reliability, precision), ``figures/ENV-archives.png`` (the archive of each
condition's median-QD-score run, and the best per cell over all runs);
``tables/ENV-final.csv`` (every run's final measures), ``ENV-summary.csv``,
``ENV-coverage-milestones.csv`` and ``ENV-fitness-milestones.csv`` (per run;
the report shows the means), ``ENV-mannwhitney-fitness.csv`` (A: final mean
fitness, B: final best fitness) and ``ENV-mannwhitney-coverage.csv`` (50% and
90% coverage milestones); ``best-elites/ENV-CONDITION.json`` (the best elite's
design, to simulate or render again) and, unless ``gifs=False``,
``gifs/ENV-CONDITION.gif`` (that elite re-simulated and animated by render/);
for conditions the paper ran, its published value and the ratio beside each
measured milestone, a "Beside the paper" table (Table 3) and
``figures/ENV-coverage-vs-paper.png`` (analysis/paper.py); and ``report.md``
tying them together. Where an environment has H0 and seeded conditions, "Human
seeds against H0" (analysis/seeding_effect.py: each condition's coverage
milestones against H0's with a Mann-Whitney test and the direction of the
effect beside the paper's, the early fitness, what the seeds are;
``tables/ENV-seeding-effect.csv``, ``ENV-early-fitness.csv``,
``ENV-seeds.csv``). With ``study_dir`` (``analyze --data STUDY``: a study's
data folder, or a design dataset such as the campaign's),
``design-space.md``: where the participants' designs and the final archives
go on the feature map (analysis/design_space.py), linked from the report.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.evolution.analysis import paper, plots
from evorobogami.evolution.analysis.lineage_report import lineage_section
from evorobogami.evolution.analysis.measures import (
    FINAL_MEASURES,
    MILESTONE_LEVELS,
    best_per_cell,
    coverage_milestones,
    default_skip,
    final_measures,
    fitness_milestones,
)
from evorobogami.evolution.analysis.runs import RunRecord, RunSet, load_runs
from evorobogami.evolution.analysis.seeding_effect import MilestoneEffect, effect_table, seeding_section
from evorobogami.evolution.analysis.skill_sweep import skill_sweep_section
from evorobogami.evolution.analysis.stats import (
    compare,
    comparison_table,
    difference_cell,
    matrix_markdown,
    symbol_cell,
)
from evorobogami.evolution.analysis.tables import markdown_table, number_cell, write_csv, write_text
from evorobogami.evolution.archive import QD_SCORE_OFFSET_M, FinalElite
from evorobogami.evolution.errors import AnalysisError

if TYPE_CHECKING:
    from evorobogami.evolution.analysis.design_space import HumanDesigns

REPORT_FILE = "report.md"


@dataclass
class Report:
    report_path: Path
    runs: int
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)




def _mean_std(values: list[float], digits: int = 3) -> str:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return "n/a"
    text = f"{np.mean(finite):.{digits}f} ± {np.std(finite):.{digits}f}"
    return text if len(finite) == len(values) else f"{text} ({len(finite)}/{len(values)})"


def _relative(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


class _EnvironmentSection:
    def __init__(self, runset: RunSet, env: str, out: Path, skip: int | None, report: Report) -> None:
        self.runs_dir = runset.runs_dir
        self.env = env
        self.out = out
        self.report = report
        self.groups = runset.by_condition(env)
        self.conditions = list(self.groups)
        self.records = [r for records in self.groups.values() for r in records]
        self.best = best_per_cell(r.grid for r in self.records)
        self.skip = skip
        self.effects: list[MilestoneEffect] = []
        self.lines: list[str] = [f"## {env.title()}", ""]

    def measures(self) -> dict[str, dict[str, list[float]]]:
        values: dict[str, dict[str, list[float]]] = {m: {c: [] for c in self.conditions} for m in FINAL_MEASURES}
        rows = []
        for condition, records in self.groups.items():
            for record in records:
                measures = final_measures(record, self.best)
                for name, value in measures.items():
                    values[name][condition].append(value)
                rows.append({"condition": condition, "seed": record.config.seed,
                             "run": _relative(record.path, self.runs_dir), **measures})
        write_csv(self.out / "tables" / f"{self.env}-final.csv", rows, self.report.files)
        return values

    def write(self, gifs: bool) -> list[str]:
        figures = self.out / "figures"
        figures.mkdir(parents=True, exist_ok=True)
        values = self.measures()
        self._curves(figures)
        self._boxes(values, figures)
        self._summary(values)
        self._milestones()
        self._paper(figures)
        self._seeding()
        self.lines += skill_sweep_section(self.env, self.groups, self.out, self.report.files)  # skill_sweep.py
        self._tests(values)
        self._maps(values, figures)
        self._best_elites(gifs)
        return self.lines

    def _figure(self, path: Path, caption: str) -> None:
        self.report.files.append(path)
        self.lines += [f"![{caption}]({_relative(path, self.out)})", "", f"*{caption}*", ""]

    def _curves(self, figures: Path) -> None:
        path = figures / f"{self.env}-curves.png"
        plots.plot_curves(self.groups, self.env, path)
        self.lines += ["### Metrics over iterations", ""]
        self._figure(path, f"{self.env.title()}: mean, elite mean and best fitness, QD-score and coverage per "
                           "iteration; line: mean over repeats, band: ±1 standard deviation.")

    def _boxes(self, values: dict[str, dict[str, list[float]]], figures: Path) -> None:
        path = figures / f"{self.env}-boxes.png"
        plots.plot_boxes(values, self.conditions, self.env, path)
        self.lines += ["### Final archives", ""]
        self._figure(path, f"{self.env.title()}: final QD-score, global performance, reliability and precision "
                           "per condition, n runs under each (red: median, +: outliers; under 5 runs a dot "
                           "per run, red their mean).")

    def _summary(self, values: dict[str, dict[str, list[float]]]) -> None:
        rows, table = [], []
        for condition in self.conditions:
            row: dict[str, Any] = {"condition": condition, "runs": len(self.groups[condition])}
            for measure in FINAL_MEASURES:
                finite = [v for v in values[measure][condition] if math.isfinite(v)]
                row[f"{measure}_mean"] = float(np.mean(finite)) if finite else math.nan
                row[f"{measure}_std"] = float(np.std(finite)) if finite else math.nan
            rows.append(row)
            table.append([condition, str(len(self.groups[condition]))]
                         + [_mean_std(values[m][condition]) for m in FINAL_MEASURES])
        write_csv(self.out / "tables" / f"{self.env}-summary.csv", rows, self.report.files)
        self.lines += [
            markdown_table(["condition", "runs", *[m.replace("_", " ") for m in FINAL_MEASURES]], table), "",
            f"Mean ± standard deviation over repeats. Fitness in metres; QD-score with offset {QD_SCORE_OFFSET_M:g} m "
            "per elite; reliability and precision against the best fitness found in each cell by any run of this "
            "environment.", "",
        ]

    def _milestone_table(self, kind: str, per_run: dict[str, list[dict[float, float]]], note: str) -> None:
        rows = []
        for condition, milestones in per_run.items():
            for record, reached in zip(self.groups[condition], milestones, strict=True):
                rows.append({"condition": condition, "seed": record.config.seed,
                             **{f"{round(level * 100)}%": value for level, value in reached.items()}})
        write_csv(self.out / "tables" / f"{self.env}-{kind}-milestones.csv", rows, self.report.files)
        header = [kind, *[f"{c} (n={len(self.groups[c])})" for c in self.conditions]]
        table = []
        for level in MILESTONE_LEVELS:
            cells = []
            for condition in self.conditions:
                at = [m[level] for m in per_run[condition] if math.isfinite(m[level])]
                total = len(per_run[condition])
                measured = float(np.mean(at)) if at else math.nan
                text = paper.beside(measured, paper.load_paper().milestone(kind, self.env, condition, level))
                cells.append(text if len(at) == total else f"{text} ({len(at)}/{total})")
            table.append([f"{round(level * 100)}%", *cells])
        self.lines += [markdown_table(header, table), "", note, ""]

    def _milestones(self) -> None:
        self.coverage_reached = {c: [coverage_milestones(r) for r in rs] for c, rs in self.groups.items()}
        self.lines += ["### Iterations to reach a coverage", ""]
        self._milestone_table("coverage", self.coverage_reached,
                              "Mean iteration at which the archive's coverage first reached the level; (k/n): only "
                              "k of the n runs reached it.")
        fitness_reached: dict[str, list[dict[float, float]]] = {}
        skips = set()
        for condition, records in self.groups.items():
            fitness_reached[condition] = []
            for record in records:
                skip = default_skip(record.config.iterations) if self.skip is None else self.skip
                skips.add(skip)
                fitness_reached[condition].append(fitness_milestones(record, skip))
        self.lines += ["### Iterations to reach a fraction of the final mean fitness", ""]
        self._milestone_table(
            "fitness", fitness_reached,
            f"Mean iteration, from iteration {', '.join(str(s) for s in sorted(skips))} on (after the initial dip), "
            "at which the archive's mean fitness first reached the level of the run's final mean fitness; n/a for "
            "runs whose final mean fitness is not positive.",
        )

    def _paper(self, figures: Path) -> None:
        path = figures / f"{self.env}-coverage-vs-paper.png"
        lines = paper.paper_section(self.env, self.groups, path, _relative(path, self.out))
        if path.exists():
            self.report.files.append(path)
        self.lines += lines

    def _seeding(self) -> None:
        lines, effects = seeding_section(self.env, self.groups, self.out / "tables", self.report.files)
        self.effects += effects
        self.lines += lines

    def _tests(self, values: dict[str, dict[str, list[float]]]) -> None:
        if len(self.conditions) < 2:
            self.lines += ["Only one condition: no pairwise tests.", ""]
            return
        fitness_rows = []
        blocks = []
        for label, measure, title in (("A", "mean_fitness", "mean fitness"),
                                      ("B", "global_performance", "best fitness")):
            comparisons = compare(values[measure], self.conditions)
            fitness_rows += [{"test": label, "measure": title, **asdict(c)} for c in comparisons]
            blocks.append(f"**{label}** ({title} of the final archive)\n\n"
                          + matrix_markdown(comparisons, self.conditions, label, symbol_cell)
                          + "\n\n" + comparison_table(comparisons, "m"))
        write_csv(self.out / "tables" / f"{self.env}-mannwhitney-fitness.csv", fitness_rows, self.report.files)
        coverage_rows = []
        for level in (0.5, 0.9):
            iterations = {c: [m[level] for m in self.coverage_reached[c]] for c in self.conditions}
            comparisons = compare(iterations, self.conditions)
            coverage_rows += [{"coverage": f"{round(level * 100)}%", **asdict(c)} for c in comparisons]
            blocks.append(f"**{round(level * 100)}% coverage** (iterations, column minus row)\n\n"
                          + matrix_markdown(comparisons, self.conditions, f"{round(level * 100)}%", difference_cell)
                          + "\n\n" + comparison_table(comparisons, "iterations", digits=1))
        write_csv(self.out / "tables" / f"{self.env}-mannwhitney-coverage.csv", coverage_rows, self.report.files)
        self.lines += [
            "### Pairwise Mann-Whitney U tests", "",
            '"+": the column\'s mean is larger than the row\'s, "-": smaller, "~": within 0.5% of the smaller; '
            "**bold**: significant (two-sided Mann-Whitney U, p < 0.05). Below each matrix, every pair with its "
            "difference (column minus row), the difference's 95% bootstrap interval, Cliff's delta and p (also in the "
            "CSV tables).", "",
            *[line for block in blocks for line in (block, "")],
        ]

    def _maps(self, values: dict[str, dict[str, list[float]]], figures: Path) -> None:
        grids, titles = {}, {}
        for condition, records in self.groups.items():
            scores = np.array(values["qd_score"][condition])
            median_run = records[int(np.argsort(scores)[(len(scores) - 1) // 2])]
            grids[condition] = median_run.grid
            rank = "median" if len(scores) % 2 else "lower" if len(scores) == 2 else "lower-middle"
            titles[condition] = f"{condition} (seed {median_run.config.seed}, {rank} QD-score of n={len(scores)})"
        grids["best of all runs"] = self.best
        titles["best of all runs"] = "best per cell, all runs"
        path = figures / f"{self.env}-archives.png"
        plots.plot_heatmaps(grids, titles, self.env, path)
        self.lines += ["### Archive maps", ""]
        self._figure(path, f"{self.env.title()}: fitness per cell of each condition's median-QD-score run, and the "
                           "best fitness per cell over all runs.")

    def _best_elites(self, gifs: bool) -> None:
        rows = []
        for condition, records in self.groups.items():
            record, elite = max(((r, e) for r in records for e in r.archive.elites), key=lambda p: p[1].fitness)
            path = self.out / "best-elites" / f"{self.env}-{condition}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_text(path, json.dumps(elite.design, indent=2) + "\n")
            self.report.files.append(path)
            row = [condition, number_cell(elite.fitness, 4), f"{record.config.seed}", str(list(elite.cell)),
                   f"[design]({_relative(path, self.out)})"]
            if gifs:
                row.append(self._gif(condition, record, elite))
            rows.append(row)
        header = ["condition", "fitness (m)", "run seed", "cell", "design"] + (["walk"] if gifs else [])
        self.lines += ["### Best elites", "", markdown_table(header, rows), "",
                       "Each condition's best elite over its runs; the walk is that design simulated again for the "
                       "run's duration (simulate the design file with `evorobogami simulate`).", ""]

    def _gif(self, condition: str, record: RunRecord, elite: FinalElite) -> str:
        from evorobogami.render.errors import RenderError
        from evorobogami.sim.design import design_from_dict
        from evorobogami.sim.simulation import simulate

        design = design_from_dict(elite.design)
        result = simulate(design, self.env, duration_s=record.config.duration_s)
        path = self.out / "gifs" / f"{self.env}-{condition}.gif"
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            from evorobogami import render

            render.save_animation(result, design, self.env, path)
        except RenderError as exc:  # OSMesa missing or unusable (render.context says which)
            note = f"{self.env} {condition}: no GIF ({exc})"
            self.report.notes.append(note)
            return "n/a"
        self.report.files.append(path)
        return f"![walk]({_relative(path, self.out)})"


def build_report(
    runs_dir: str | Path, out_dir: str | Path, *, skip_iterations: int | None = None, gifs: bool = True,
    study_dir: str | Path | None = None,
) -> Report:
    """Analyse every finished run under ``runs_dir`` into ``out_dir`` (see the module docstring)."""
    if skip_iterations is not None and skip_iterations < 0:
        raise AnalysisError(f"the iterations to skip must be at least 0, got {skip_iterations}")
    runs_dir, out = Path(runs_dir), Path(out_dir)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"report folder {out} is a file, not a folder")
    runset = load_runs(runs_dir)
    humans = None
    if study_dir is not None:  # read before the minutes of analysis, so a bad path fails at once
        from evorobogami.evolution.analysis.design_space import load_human_designs

        humans = load_human_designs(study_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"cannot make report folder {out}: {exc.strerror or exc}") from exc
    report = Report(report_path=out / REPORT_FILE, runs=len(runset.records))
    if runset.incomplete:
        report.notes.append(f"{len(runset.incomplete)} unfinished runs left out (e.g. {runset.incomplete[0]})")
    lines = ["# EvoRobogami MAP-Elites report", "", f"Runs folder: `{runs_dir}`.", "", _overview(runset), ""]
    sections: list[str] = []
    effects: list[MilestoneEffect] = []
    for env in runset.environments:
        section = _EnvironmentSection(runset, env, out, skip_iterations, report)
        sections += section.write(gifs)
        effects += section.effects
        # evolution/analysis/lineage_report.py: human-ancestry share, human ancestors, the best elite's family tree
        sections += lineage_section(section.groups, env, runs_dir, out, report.files, report.notes)
    lines += _effects_overview(effects) + sections
    if humans is not None:
        lines += _design_space(runset, humans, out, report)
    lengths: dict[tuple[str, str], set[int]] = {(r.env, r.condition): set() for r in runset.records}
    for r in runset.records:
        lengths[(r.env, r.condition)].add(len(r.metrics["iteration"]))
    uneven = [f"{env} {cond}" for (env, cond), sizes in lengths.items() if len(sizes) > 1]
    if uneven:
        report.notes.append(f"runs of unequal length (curves cut to the shortest): {', '.join(uneven)}")
    if report.notes:
        lines += ["## Notes", "", *[f"- {note}" for note in report.notes], ""]
    write_text(report.report_path, "\n".join(lines))
    report.files.append(report.report_path)
    return report


OVERVIEW_LEVELS = (0.3, 0.5, 0.7)


def _effects_overview(effects: list[MilestoneEffect]) -> list[str]:
    """Every environment's seeded conditions against H0 at three milestones, in one table (details per section)."""
    shown = [e for e in effects if any(math.isclose(e.level, level) for level in OVERVIEW_LEVELS)]
    if not shown:
        return []
    return ["## Human seeds against H0, all environments", "",
            effect_table(shown, with_env=True), "",
            "Mean iteration at which the runs first reached the coverage (n: runs; k/n reached: only k of n runs "
            "reached it), "
            "condition minus H0, the two-sided Mann-Whitney U p over the runs that reached it, the paper's mean "
            "iterations and whether the direction matches the paper's. Each environment's section has every "
            "milestone, the early fitness and what the seeds are.", ""]


DESIGN_SPACE_FILE = "design-space.md"


def _design_space(runset: RunSet, humans: HumanDesigns, out: Path, report: Report) -> list[str]:
    """Write "Where humans and evolution go" beside the report; the lines linking to it."""
    from evorobogami.evolution.analysis.design_space import design_space_section

    section = design_space_section(humans, runset, out, report.files, report.notes, heading="#")
    if not section:
        return []
    path = out / DESIGN_SPACE_FILE
    write_text(path, "\n".join(section))
    report.files.append(path)
    return ["## Where humans and evolution go", "",
            f"The participants' designs ({humans.source}) against these runs' final archives, cell by cell (only "
            f"humans, only evolution, both; the fitness in the shared cells): [{DESIGN_SPACE_FILE}]"
            f"({DESIGN_SPACE_FILE}), its table `tables/design-space.csv` and figure `figures/design-space.png`.", ""]


def _overview(runset: RunSet) -> str:
    rows = []
    for env in runset.environments:
        for condition, records in runset.by_condition(env).items():
            config = records[0].config
            cap = str(config.cap) if config.humans else "-"
            iterations = ", ".join(str(i) for i in sorted({r.config.iterations for r in records}))
            rows.append([env, condition, str(len(records)), str(config.humans), cap, iterations,
                         str(config.batch_size), f"{config.duration_s:g}"])
    return markdown_table(["environment", "condition", "runs", "humans", "max per participant", "iterations",
                            "batch", "simulated s"], rows)
