"""`evorobogami analyze-study --data DIR --out REPORT [--runs RUNS]`: the paper's "Human Data Collection" outputs.

From a study's data folder (the participants' capture logs, read through
``study.log``; the unique designs as ``study.export`` counts them) it writes:

- ``figures/ENV-progression.png``: fitness over the designs 0-10 (the first
  design and 10 updates), a line per participant (synthetic ones dashed, "*"
  in the legend) and the median over participants in black;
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
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.evolution.analysis.tables import markdown_table, save_figure, write_csv, write_text
from evorobogami.evolution.errors import AnalysisError
from evorobogami.sim.design import Design, allele_paths, design_from_dict, get_allele

if TYPE_CHECKING:
    from evorobogami.evolution.analysis.runs import RunSet

REPORT_FILE = "report.md"
VERSIONS = 11  # the first design and 10 updates, the paper's budget
ENV_ORDER = ("ground", "sine", "valley")
ENV_COLOURS = {"ground": "tab:green", "sine": "tab:blue", "valley": "tab:red"}


@dataclass(frozen=True)
class HumanSimulation:
    """One task simulation from a capture log; fitness in metres (None: failed); times in epoch seconds."""

    participant: str
    synthetic: bool
    env: str
    version: int
    fitness: float | None
    design: Design
    genome: np.ndarray = field(repr=False, compare=False)
    started_s: float = math.nan
    finished_s: float = math.nan


@dataclass
class StudyData:
    """Every task simulation of the included participants, with their time per environment."""

    data_dir: Path
    simulations: list[HumanSimulation]
    synthetic: dict[str, bool]  # participant -> synthetic
    environment_seconds: dict[tuple[str, str], float]  # (participant, env) -> start to end
    unique: dict[str, list[dict[str, Any]]]  # env -> the export's unique-design records
    warnings: list[str] = field(default_factory=list)
    durations_s: set[float] = field(default_factory=set)  # the study's simulation_duration_s, from session_start
    excluded: list[str] = field(default_factory=list)

    @property
    def environments(self) -> list[str]:
        names = {s.env for s in self.simulations} | set(self.unique)
        return sorted(names, key=lambda e: (ENV_ORDER.index(e) if e in ENV_ORDER else 99, e))

    def of(self, env: str) -> list[HumanSimulation]:
        return [s for s in self.simulations if s.env == env]

    def label(self, participant: str) -> str:
        return participant + ("*" if self.synthetic.get(participant) else "")


def _epoch(text: Any) -> float:
    from evorobogami.study.log import iso_to_epoch

    try:
        return iso_to_epoch(str(text))
    except (TypeError, ValueError):
        return math.nan


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def load_study(data_dir: str | Path, *, exclude_synthetic: bool = False) -> StudyData:
    """Read every participant's capture log (typed events; damaged lines are warnings, skipped)."""
    from evorobogami.study.errors import StudyError
    from evorobogami.study.events import (
        PRACTICE_ENVIRONMENT,
        EnvironmentEnd,
        EnvironmentStart,
        SessionStart,
        SimulationRecord,
    )
    from evorobogami.study.export import collect_dataset
    from evorobogami.study.log import read_log
    from evorobogami.study.registry import events_path, list_participants

    data_dir = Path(data_dir)
    try:
        dataset, warnings = collect_dataset(data_dir)
    except StudyError as exc:
        raise AnalysisError(str(exc)) from exc
    study = StudyData(data_dir=data_dir, simulations=[], synthetic={}, environment_seconds={}, unique={},
                      warnings=list(warnings))
    for participant in list_participants(data_dir):
        events = [event for _line, event in read_log(events_path(data_dir, participant), root=data_dir).events]
        first = next((e for e in events if isinstance(e, SessionStart) and e.environment_order is not None), None)
        synthetic = bool(first is not None and first.synthetic)
        duration = (first.config or {}).get("simulation_duration_s") if first is not None else None
        if isinstance(duration, int | float) and not isinstance(duration, bool):
            study.durations_s.add(float(duration))
        if synthetic and exclude_synthetic:
            study.excluded.append(participant)
            continue
        study.synthetic[participant] = synthetic
        starts: dict[str, float] = {}
        for event in events:
            if isinstance(event, EnvironmentStart):
                starts[event.environment] = event.epoch
            elif isinstance(event, EnvironmentEnd) and event.environment in starts:
                study.environment_seconds[(participant, event.environment)] = event.epoch - starts[event.environment]
            elif isinstance(event, SimulationRecord) and event.environment != PRACTICE_ENVIRONMENT:
                study.simulations.append(HumanSimulation(
                    participant=participant, synthetic=synthetic, env=event.environment, version=event.version,
                    fitness=_finite(event.fitness), design=event.design, genome=np.array(event.genome),
                    started_s=_epoch(event.started_at), finished_s=event.finished_epoch,
                ))
    excluded = set(study.excluded)
    study.unique = {env: [r for r in records if r["participant"] not in excluded]
                    for env, records in dataset["environments"].items()}
    if not study.simulations:
        raise AnalysisError(f"{data_dir}: no task simulations" + (" (all participants are synthetic and were "
                                                                  "excluded)" if excluded else ""))
    return study


# ---------------------------------------------------------------- measures


def alleles_changed(before: Design, after: Design) -> int:
    """Allele paths of either design whose values differ (a leg or link that only one has counts as changed)."""
    paths_before, paths_after = set(allele_paths(before)), set(allele_paths(after))
    changed = len(paths_before ^ paths_after)
    for path in paths_before & paths_after:
        changed += get_allele(before, path) != get_allele(after, path)
    return changed


def genome_l1(before: np.ndarray, after: np.ndarray) -> float:
    """L1 distance of two genomes (53 genes in [0, 1])."""
    return float(np.abs(np.asarray(after, dtype=float) - np.asarray(before, dtype=float)).sum())


def progressions(study: StudyData, env: str) -> dict[str, list[float | None]]:
    """participant -> fitness by version 0, 1, ... in one environment."""
    series: dict[str, list[float | None]] = {}
    for sim in sorted(study.of(env), key=lambda s: (s.participant, s.version)):
        series.setdefault(sim.participant, []).append(sim.fitness)
    return series


def design_changes(study: StudyData) -> list[dict[str, Any]]:
    """One row per update (version k-1 -> k) per participant and environment."""
    rows = []
    by_key: dict[tuple[str, str], list[HumanSimulation]] = {}
    for sim in study.simulations:
        by_key.setdefault((sim.participant, sim.env), []).append(sim)
    for (participant, env), sims in sorted(by_key.items()):
        sims.sort(key=lambda s: s.version)
        for before, after in itertools.pairwise(sims):
            rows.append({
                "participant": participant, "synthetic": study.synthetic[participant], "env": env,
                "update": after.version, "alleles_changed": alleles_changed(before.design, after.design),
                "genome_l1": genome_l1(before.genome, after.genome),
                "design_seconds": after.started_s - before.finished_s,
            })
    return rows


def environmentmarkdown_table(study: StudyData, changes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for env in study.environments:
        sims = study.of(env)
        unique = study.unique.get(env, [])
        fitness = [r["fitness"] for r in unique if r["fitness"] is not None]
        seconds = [v for (_p, e), v in study.environment_seconds.items() if e == env and math.isfinite(v)]
        updates = [r["design_seconds"] for r in changes if r["env"] == env and math.isfinite(r["design_seconds"])]
        participants = {s.participant for s in sims}
        rows.append({
            "env": env, "participants": len(participants),
            "synthetic_participants": sum(study.synthetic[p] for p in participants),
            "simulations": len(sims), "unique_designs": len(unique),
            "failed_simulations": sum(s.fitness is None for s in sims),
            "mean_fitness": float(np.mean(fitness)) if fitness else math.nan,
            "best_fitness": max(fitness) if fitness else math.nan,
            "mean_environment_seconds": float(np.mean(seconds)) if seconds else math.nan,
            "mean_seconds_per_update": float(np.mean(updates)) if updates else math.nan,
        })
    return rows


def change_summary(changes: list[dict[str, Any]], environments: list[str]) -> list[dict[str, Any]]:
    rows = []
    for env in environments:
        for update in sorted({r["update"] for r in changes if r["env"] == env}):
            picked = [r for r in changes if r["env"] == env and r["update"] == update]
            rows.append({
                "env": env, "update": update, "participants": len(picked),
                "mean_alleles_changed": float(np.mean([r["alleles_changed"] for r in picked])),
                "median_alleles_changed": float(np.median([r["alleles_changed"] for r in picked])),
                "mean_genome_l1": float(np.mean([r["genome_l1"] for r in picked])),
                "median_genome_l1": float(np.median([r["genome_l1"] for r in picked])),
            })
    return rows


def design_cells(designs: list[Design]) -> list[tuple[int, int]]:
    """The archive cell of each design: the evolution archive's own features and 20x20 grid."""
    from evorobogami.evolution.archive import cell_of, make_archive
    from evorobogami.sim.morphology import features

    if not designs:
        return []
    indices = make_archive().index_of(np.array([features(design) for design in designs]))
    return [cell_of(int(index)) for index in indices]


def human_cells(study: StudyData, env: str, *, unique_only: bool) -> list[tuple[tuple[int, int], float | None]]:
    """(archive cell, fitness) of each design, on the evolution archive's features and 20x20 grid."""
    if unique_only:
        designs = [(design_from_dict(r["design"]), r["fitness"]) for r in study.unique.get(env, [])]
    else:
        designs = [(s.design, s.fitness) for s in study.of(env)]
    cells = design_cells([design for design, _fitness in designs])
    return [(cell, fitness) for cell, (_design, fitness) in zip(cells, designs, strict=True)]


def human_vs_evolution(study: StudyData, runset: RunSet) -> tuple[list[dict[str, Any]], list[str], list[str]]:
    """The paper's Table 3 rows (one mean row and one best row per environment), the conditions, and notes."""
    runs_dir = runset.runs_dir
    rows, notes = [], []
    conditions: list[str] = []
    for env in study.environments:
        groups = runset.by_condition(env)
        if not groups:
            notes.append(f"{env}: no finished runs in {runs_dir}")
            continue
        conditions += [c for c in groups if c not in conditions]
        fitness = [r["fitness"] for r in study.unique.get(env, []) if r["fitness"] is not None]
        durations = sorted({r.config.duration_s for records in groups.values() for r in records})
        for kind, column, human in (("mean", "mean_fitness", float(np.mean(fitness)) if fitness else math.nan),
                                    ("best", "best_fitness", max(fitness) if fitness else math.nan)):
            row: dict[str, Any] = {"env": env, "row": kind, "human": human}
            for condition, records in groups.items():
                row[f"{condition}_initial"] = float(np.mean([r.metrics[column][0] for r in records]))
                row[f"{condition}_final"] = float(np.mean([r.metrics[column][-1] for r in records]))
                row[f"{condition}_runs"] = len(records)
            final_h0 = row.get("H0_final", math.nan)
            # A ratio to a final mean at or below zero says nothing (the paper's are all positive).
            row["human_over_final_h0"] = human / final_h0 if math.isfinite(final_h0) and final_h0 > 0 else math.nan
            row["run_duration_s"] = ", ".join(f"{d:g}" for d in durations)
            rows.append(row)
    return rows, conditions, notes


# ---------------------------------------------------------------- figures


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_progression(study: StudyData, env: str, path: Path) -> None:
    plt = _pyplot()
    series = progressions(study, env)
    figure, axis = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    palette = plt.get_cmap("tab20")
    for k, (participant, values) in enumerate(series.items()):
        y = [np.nan if v is None else v for v in values]
        axis.plot(range(len(y)), y, marker="o", markersize=3, linewidth=1, color=palette(k % 20),
                  linestyle="--" if study.synthetic[participant] else "-", label=study.label(participant))
    longest = max(len(v) for v in series.values())
    median = [np.nanmedian([v[i] if i < len(v) and v[i] is not None else np.nan for v in series.values()])
              if any(i < len(v) and v[i] is not None for v in series.values()) else np.nan for i in range(longest)]
    axis.plot(range(longest), median, color="black", linewidth=2.5, label="median")
    axis.set_xlabel("design (0: first design, 1-10: updates)")
    axis.set_ylabel("fitness (m)")
    axis.set_xticks(range(max(longest, VERSIONS)))
    axis.grid(alpha=0.3)
    axis.legend(fontsize="x-small", ncol=2, loc="best")
    axis.set_title(f"{env.title()}: fitness over the design iterations (*: synthetic, dashed)")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_design_change(summary: list[dict[str, Any]], environments: list[str], path: Path) -> None:
    plt = _pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for axis, column, label in ((axes[0], "mean_alleles_changed", "alleles changed (mean)"),
                                (axes[1], "mean_genome_l1", "genome L1 distance (mean)")):
        for env in environments:
            rows = [r for r in summary if r["env"] == env]
            axis.plot([r["update"] for r in rows], [r[column] for r in rows], marker="o",
                      color=ENV_COLOURS.get(env), label=env)
        axis.set_xlabel("update (version k-1 -> k)")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[0].legend()
    figure.suptitle("How much each update changed the design, mean over participants")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_human_archives(study: StudyData, path: Path) -> None:
    from evorobogami.evolution.archive import ARCHIVE_DIMS, FEATURE_RANGES_CM

    plt = _pyplot()
    environments = study.environments
    grids = {}
    for env in environments:
        grid = np.full(ARCHIVE_DIMS, np.nan)
        for (i, j), fitness in human_cells(study, env, unique_only=True):
            if fitness is not None and not fitness <= grid[i, j]:
                grid[i, j] = fitness
        grids[env] = grid
    finite = [g[np.isfinite(g)] for g in grids.values() if np.isfinite(g).any()]
    low = min(float(v.min()) for v in finite) if finite else 0.0
    high = max(float(v.max()) for v in finite) if finite else 1.0
    (x_lo, x_hi), (y_lo, y_hi) = FEATURE_RANGES_CM
    cell_x, cell_y = (x_hi - x_lo) / ARCHIVE_DIMS[0], (y_hi - y_lo) / ARCHIVE_DIMS[1]
    count = len(environments) + 1
    figure, axes = plt.subplots(1, count, figsize=(3.6 * count + 1, 3.8), constrained_layout=True, squeeze=False)
    image = None
    for axis, env in zip(axes[0], environments, strict=False):
        image = axis.imshow(np.ma.masked_invalid(grids[env].T), origin="lower", extent=(x_lo, x_hi, y_lo, y_hi),
                            aspect="auto", vmin=low, vmax=high, cmap="viridis", interpolation="nearest")
        axis.set_title(f"{env.title()}: best human fitness per cell", fontsize="small")
    counts_axis = axes[0][-1]
    offsets = np.linspace(-0.25, 0.25, len(environments)) if len(environments) > 1 else [0.0]
    for offset, env in zip(offsets, environments, strict=True):
        counts: dict[tuple[int, int], int] = {}
        for cell, _fitness in human_cells(study, env, unique_only=False):
            counts[cell] = counts.get(cell, 0) + 1
        if counts:
            cells = np.array(list(counts))
            sizes = np.array(list(counts.values()), dtype=float)
            counts_axis.scatter(x_lo + (cells[:, 0] + 0.5 + offset) * cell_x, y_lo + (cells[:, 1] + 0.5) * cell_y,
                                s=12 * sizes, color=ENV_COLOURS.get(env), alpha=0.6, label=env, edgecolors="none")
    counts_axis.set_xlim(x_lo, x_hi)
    counts_axis.set_ylim(y_lo, y_hi)
    counts_axis.set_title("designs per cell (marker area), by environment", fontsize="small")
    counts_axis.legend(fontsize="x-small", loc="upper right")
    for axis in axes[0]:
        axis.set_xlabel("body length (cm)")
        axis.set_ylabel("leg length std (cm)")
    if image is not None:
        figure.colorbar(image, ax=axes[0][:-1].tolist(), label="fitness (m)")
    figure.suptitle("Human designs on the evolution archive's 20x20 features")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


# ---------------------------------------------------------------- the report


@dataclass
class StudyReport:
    report_path: Path
    participants: int
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)



def _num(value: float, digits: int = 3) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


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
    table = environmentmarkdown_table(study, changes)
    write_csv(out / "tables" / "environments.csv", table, report.files)
    lines += ["## Designs per environment", "", markdown_table(
        ["env", "participants", "simulations", "unique designs", "failed", "mean fitness (m)", "best fitness (m)",
         "time in env (s)", "design time per update (s)"],
        [[r["env"], f"{r['participants']}" + (f" ({r['synthetic_participants']}*)" if r["synthetic_participants"]
                                              else ""),
          str(r["simulations"]), str(r["unique_designs"]), str(r["failed_simulations"]), _num(r["mean_fitness"]),
          _num(r["best_fitness"]), _num(r["mean_environment_seconds"], 1), _num(r["mean_seconds_per_update"], 1)]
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
        path = out / "figures" / f"{env}-progression.png"
        plot_progression(study, env, path)
        report.files.append(path)
        lines += [f"![{env} progression](figures/{path.name})", "",
                  f"*{env.title()}: fitness of designs 0-10 per participant (dashed, *: synthetic) and the median "
                  "(black).*", ""]

    summary = change_summary(changes, environments)
    write_csv(out / "tables" / "design-change.csv", changes, report.files)
    write_csv(out / "tables" / "design-change-summary.csv", summary, report.files)
    path = out / "figures" / "design-change.png"
    plot_design_change(summary, environments, path)
    report.files.append(path)
    updates = sorted({r["update"] for r in summary})
    lines += ["## How much each update changed the design", "", f"![design change](figures/{path.name})", "",
              markdown_table(["update", *[f"{env} alleles / L1" for env in environments]],
                     [[str(u), *[next((f"{r['mean_alleles_changed']:.1f} / {r['mean_genome_l1']:.2f}"
                                       for r in summary if r["env"] == env and r["update"] == u), "n/a")
                                 for env in environments]] for u in updates]), "",
              "Mean over participants of the alleles changed (allele paths of either design whose values differ) "
              "and of the L1 distance between the two 53-gene genomes, per update (version k-1 -> k).", ""]

    path = out / "figures" / "human-archives.png"
    plot_human_archives(study, path)
    report.files.append(path)
    lines += ["## Archive maps of the human designs", "", f"![human archives](figures/{path.name})", "",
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
            write_csv(out / "tables" / "human-vs-evolution.csv", rows, report.files)
            header = ["env", "human", *[f"{c} {k}" for c in conditions for k in ("I", "F")], "human / final H0"]
            body = []
            for row in rows:
                label = row["env"][:1].upper() + ("(B)" if row["row"] == "best" else "")
                body.append([label, _num(row["human"]),
                             *[_num(row.get(f"{c}_{k}", math.nan)) for c in conditions for k in ("initial", "final")],
                             "n/a" if not math.isfinite(row["human_over_final_h0"])
                             else f"{100 * row['human_over_final_h0']:.2f}%"])
            lines += ["## Human designs against evolution", "", markdown_table(header, body), "",
                      f"Runs: `{runs_dir}`. Mean fitness (m) of the unique human designs, and of each condition's "
                      "archive after the initial population (I, iteration 0) and at the end (F), mean over repeats; "
                      "(B) rows: the best human design, and the mean over repeats of the archive's best. Human / "
                      "final H0: the human value over H0's final one (n/a when that is not positive). The runs "
                      f"simulated {rows[0]['run_duration_s']} s per evaluation, the study "
                      f"{', '.join(f'{d:g}' for d in sorted(study.durations_s)) or 'an unrecorded'} s: fitness "
                      "grows with the simulated time, so compare like with like.", ""]
        lines += design_space_section(from_study(study), runset, out, report.files, report.notes)
    if report.notes:
        lines += ["## Notes", "", *[f"- {note}" for note in report.notes], ""]
    write_text(report.report_path, "\n".join(lines))
    report.files.append(report.report_path)
    return report
