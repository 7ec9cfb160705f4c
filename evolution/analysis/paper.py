"""The paper's published figures (``data/paper/gecco2022.toml``) beside the measured ones.

``load_paper()`` reads the file once into typed figures. The report asks three
things of it: the paper's value for a measured one (a milestone of a
condition the paper ran, or a Table 3 entry), the settings in which a
campaign differs from the paper's (so a reader knows how far a comparison
goes), and a figure of the paper's coverage milestones over the measured
coverage curves. Fitness is converted to metres here, once, with the file's
stated factor.
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami import data_file
from evorobogami.evolution.analysis.tables import markdown_table, pyplot, save_figure
from evorobogami.evolution.errors import AnalysisError

PAPER_FILE = ("paper", "gecco2022.toml")
PAPER_FORMAT = "evorobogami-paper-figures"
MILESTONE_KINDS = ("coverage", "fitness")


@dataclass(frozen=True)
class PaperSettings:
    iterations: int
    batch_size: int
    initial_population: int
    simulated_seconds: float
    repeats: int
    conditions: tuple[str, ...]


@dataclass(frozen=True)
class PaperFigures:
    citation: str
    doi: str
    fitness_to_metres: float
    settings: PaperSettings
    # milestones[kind][env][condition][level] = mean iteration
    milestones: Mapping[str, Mapping[str, Mapping[str, Mapping[float, float]]]]
    # table3[env][row][column], row "mean" or "best", fitness columns already in metres
    table3: Mapping[str, Mapping[str, Mapping[str, float]]]
    unique_designs: Mapping[str, int]
    collected_per_environment: int

    def milestone(self, kind: str, env: str, condition: str, level: float) -> float | None:
        """The paper's mean iteration for a milestone, or None if the paper has no such figure."""
        levels = self.milestones.get(kind, {}).get(env, {}).get(condition, {})
        for paper_level, value in levels.items():
            if math.isclose(paper_level, level):
                return value
        return None

    def table3_value(self, env: str, row: str, column: str) -> float | None:
        """A Table 3 entry in metres ("mean"/"best" x "H0_initial", "H0_final", "H25_final", ...)."""
        return self.table3.get(env, {}).get(row, {}).get(column)


def _float_map(table: Mapping[str, Any], scale: float = 1.0) -> dict[str, float]:
    return {key: float(value) * scale for key, value in table.items()}


def parse_paper(data: Mapping[str, Any], source: str = "paper figures") -> PaperFigures:
    try:
        if data.get("format") != PAPER_FORMAT or data.get("format_version") != 1:
            raise AnalysisError(f"{source}: not a version 1 {PAPER_FORMAT} file")
        factor = float(data["units"]["fitness_to_metres"])
        settings = data["settings"]
        milestones: dict[str, dict[str, dict[str, dict[float, float]]]] = {}
        for kind in MILESTONE_KINDS:
            section = data[f"{kind}_milestones"]
            levels = [float(level) for level in section["levels"]]
            milestones[kind] = {
                env: {
                    condition: dict(zip(levels, (float(v) for v in values), strict=True))
                    for condition, values in by_condition.items()
                }
                for env, by_condition in section.items() if env != "levels"
            }
        table3: dict[str, dict[str, dict[str, float]]] = {}
        for env, rows in data["table3"].items():
            table3[env] = {}
            for row, columns in rows.items():
                converted = _float_map(columns, factor)
                converted["human_over_h0_final"] = float(columns["human_over_h0_final"])  # a percentage
                table3[env][row] = converted
        return PaperFigures(
            citation=str(data["citation"]["text"]),
            doi=str(data["citation"]["doi"]),
            fitness_to_metres=factor,
            settings=PaperSettings(
                iterations=int(settings["iterations"]), batch_size=int(settings["batch_size"]),
                initial_population=int(settings["initial_population"]),
                simulated_seconds=float(settings["simulated_seconds"]), repeats=int(settings["repeats"]),
                conditions=tuple(str(c) for c in settings["conditions"]),
            ),
            milestones=milestones,
            table3=table3,
            unique_designs={env: int(n) for env, n in data["designs"]["unique"].items()},
            collected_per_environment=int(data["designs"]["collected_per_environment"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise AnalysisError(f"{source}: missing or malformed entry {exc}") from exc


@functools.cache
def load_paper(path: str | None = None) -> PaperFigures:
    """The shipped figures (or those of ``path``)."""
    source = Path(path) if path is not None else data_file(*PAPER_FILE)
    try:
        data = tomllib.loads(Path(source).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise AnalysisError(f"cannot read the paper's figures {source}: {exc}") from exc
    return parse_paper(data, str(source))


def beside(measured: float, paper: float | None, digits: int = 1) -> str:
    """A measured value, then the paper's and the ratio measured / paper, as one table cell."""
    text = "n/a" if not math.isfinite(measured) else f"{measured:.{digits}f}"
    if paper is None:
        return text
    ratio = f", x{measured / paper:.2f}" if math.isfinite(measured) and paper != 0 else ""
    return f"{text} (paper {paper:.{digits}f}{ratio})"


@dataclass(frozen=True)
class RunSettings:
    """What the comparison needs of one run's configuration."""

    iterations: int
    batch_size: int
    initial_population: int
    duration_s: float


def setting_differences(
    paper: PaperFigures, runs: Sequence[RunSettings], repeats_per_condition: Mapping[str, int]
) -> list[str]:
    """One phrase per setting in which these runs differ from the paper's (empty: they match)."""
    expected = paper.settings
    differences = []
    checks = (
        ("iterations", sorted({r.iterations for r in runs}), expected.iterations),
        ("children per iteration", sorted({r.batch_size for r in runs}), expected.batch_size),
        ("initial population", sorted({r.initial_population for r in runs}), expected.initial_population),
        ("simulated seconds", sorted({r.duration_s for r in runs}), expected.simulated_seconds),
        ("repeats per condition", sorted(set(repeats_per_condition.values())), expected.repeats),
    )
    for name, values, wanted in checks:
        if values != [wanted]:
            shown = ", ".join(f"{v:g}" for v in values)
            differences.append(f"{name} {shown} (paper {wanted:g})")
    return differences


def plot_coverage_against_paper(
    curves: Mapping[str, np.ndarray], paper: PaperFigures, env: str, path: Path, *,
    spreads: Mapping[str, np.ndarray] | None = None, runs: Mapping[str, int] | None = None,
) -> bool:
    """Mean measured coverage per iteration for each condition, with the paper's milestones as points.

    ``curves[condition]`` is the mean coverage (0-1) at iterations 0, 1, ...;
    ``spreads[condition]`` (optional) its standard deviation over the runs,
    drawn as a band; ``runs[condition]`` (optional) the number of runs, named
    in the legend. Returns False (and draws nothing) when the paper has no coverage
    milestones for any of these conditions in ``env``.
    """
    paper_conditions = [c for c in curves if paper.milestones["coverage"].get(env, {}).get(c)]
    if not paper_conditions:
        return False
    plt = pyplot()

    figure, axes = plt.subplots(figsize=(7, 4.2), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    longest = max(len(curve) for curve in curves.values())
    for index, (condition, curve) in enumerate(curves.items()):
        colour = colours[index % len(colours)]
        count = f", n={runs[condition]}" if runs and condition in runs else ""
        iterations_axis = np.arange(len(curve))
        axes.plot(iterations_axis, np.asarray(curve) * 100, color=colour, label=f"{condition} (measured{count})")
        if spreads is not None and condition in spreads:
            low, high = (np.asarray(curve) + sign * np.asarray(spreads[condition]) for sign in (-1, 1))
            axes.fill_between(iterations_axis, low * 100, high * 100, color=colour, alpha=0.15, linewidth=0)
        reached = paper.milestones["coverage"].get(env, {}).get(condition, {})
        if reached:
            iterations = [it for it in reached.values()]
            axes.plot(iterations, [level * 100 for level in reached], "o", color=colour, markerfacecolor="none",
                      label=f"{condition} (paper, mean of {paper.settings.repeats} runs)")
    # The axis ends where the measured data ends; the paper's milestones beyond it are listed in words, so a short
    # run's curve is not squeezed into the left edge of a 2000-iteration axis.
    last = max(longest - 1, 1)
    axes.set_xlim(0, last * 1.05)
    axes.xaxis.get_major_locator().set_params(integer=True)  # iterations are whole numbers
    beyond = [f"{condition} {round(level * 100)}% at {it:g}" for condition in paper_conditions
              for level, it in paper.milestones["coverage"][env][condition].items() if it > last * 1.05]
    if beyond:
        axes.text(0.01, 0.98, "the paper, after the last measured iteration:\n" + "\n".join(
            ", ".join(beyond[k:k + 3]) for k in range(0, len(beyond), 3)), transform=axes.transAxes, fontsize=6.5,
            va="top", ha="left", color="0.25")
    axes.set_ylim(0, 100)
    axes.set_xlabel("iteration")
    axes.set_ylabel("coverage (%)")
    axes.set_title(f"{env.title()}: coverage, measured (lines) and the paper's milestones (circles)")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=7, loc="lower right")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(figure, path)
    plt.close(figure)
    return True


TABLE3_COLUMNS = (("initial", 0), ("final", -1))


def paper_section(
    env: str, groups: Mapping[str, Sequence[Any]], figure_path: Path, figure_link: str
) -> list[str]:
    """The report's "Beside the paper" lines for one environment (RunRecords grouped by condition).

    Empty when the paper has no figures for ``env`` or for any of these conditions.
    """
    paper = load_paper()
    compared = [c for c in groups if c in paper.settings.conditions]
    if env not in paper.table3 or not compared:
        return []
    records = [r for c in compared for r in groups[c]]
    differences = setting_differences(
        paper,
        [RunSettings(r.config.iterations, r.config.batch_size, r.config.initial_population, r.config.duration_s)
         for r in records],
        {c: len(groups[c]) for c in compared},
    )
    lines = ["### Beside the paper", "",
             f"Paper: {paper.citation} doi:{paper.doi}. Its fitness is in units ten times this tool's; shown here "
             f"in metres (x{paper.fitness_to_metres:g}). Cells read \"measured (paper value, x measured / paper)\"; "
             "the milestone tables above carry the paper's values the same way.", ""]
    if differences:
        lines += ["**Settings differ from the paper's**, so the comparison is indicative only: "
                  + "; ".join(differences) + ".", ""]
    else:
        lines += ["The runs' settings match the paper's.", ""]
    rows = []
    for condition in compared:
        if not any(paper.table3_value(env, "mean", f"{condition}_{stage}") is not None for stage, _ in TABLE3_COLUMNS):
            continue
        cells = [condition]
        for stage, index in TABLE3_COLUMNS:
            for row, column in (("mean", "mean_fitness"), ("best", "best_fitness")):
                measured = float(np.mean([float(r.metrics[column][index]) for r in groups[condition]]))
                cells.append(beside(measured, paper.table3_value(env, row, f"{condition}_{stage}"), digits=3))
        rows.append(cells)
    if rows:
        header = ["condition", "initial mean (m)", "initial best (m)", "final mean (m)", "final best (m)"]
        lines += [markdown_table(header, rows)]
        lines += ["", "Table 3 of the paper: the archive's mean fitness after the initial population and at the "
                      "end, and the best single fitness (mean over runs of each run's best).", ""]
    curves, spreads = {}, {}
    for condition in groups:
        shortest = min(len(r.metrics["coverage"]) for r in groups[condition])
        stacked = np.array([np.asarray(r.metrics["coverage"][:shortest]) for r in groups[condition]])
        curves[condition], spreads[condition] = stacked.mean(axis=0), stacked.std(axis=0)
    if plot_coverage_against_paper(curves, paper, env, figure_path, spreads=spreads,
                                   runs={c: len(groups[c]) for c in groups}):
        caption = (f"{env.title()}: mean coverage per iteration of each condition (lines; band: ±1 std over its n "
                   "runs) and the iterations at which the paper's runs reached 30-90% coverage (circles).")
        lines += [f"![{caption}]({figure_link})", "", f"*{caption}*", ""]
    return lines
