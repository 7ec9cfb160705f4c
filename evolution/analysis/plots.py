"""The report's figures (matplotlib, Agg backend): curves, box plots and archive heatmaps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from evorobogami.evolution.analysis.runs import RunRecord
from evorobogami.evolution.analysis.tables import pyplot, save_figure
from evorobogami.evolution.archive import FEATURE_RANGES_CM

plt = pyplot()

CURVES = (
    ("mean_fitness", "mean fitness (m)"),
    ("elite_mean_fitness", "elite (top 10%) mean fitness (m)"),
    ("best_fitness", "best fitness (m)"),
    ("qd_score", "QD-score (offset -2 m)"),
    ("coverage", "coverage"),
)
BOXES = (
    ("qd_score", "QD-score"),
    ("global_performance", "global performance (m)"),
    ("reliability", "reliability"),
    ("precision", "precision"),
)
DPI = 110
FEW_RUNS = 5  # below this many runs a condition's box plot is drawn as its runs' dots


def _colours(conditions: Sequence[str]) -> dict[str, tuple[float, ...]]:
    palette = plt.get_cmap("tab10")
    return {name: palette(k % 10) for k, name in enumerate(conditions)}


def plot_curves(groups: dict[str, list[RunRecord]], env: str, path: Path) -> None:
    """Each metric over iterations: the mean over repeats, shaded +- one standard deviation."""
    colours = _colours(list(groups))
    figure, axes = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
    for axis, (column, label) in zip(axes.flat, CURVES, strict=False):
        for condition, records in groups.items():
            length = min(len(r.metrics[column]) for r in records)
            values = np.array([r.metrics[column][:length] for r in records])
            iterations = records[0].metrics["iteration"][:length]
            mean, spread = values.mean(axis=0), values.std(axis=0)
            axis.plot(iterations, mean, color=colours[condition], label=f"{condition} (n={len(records)})")
            axis.fill_between(iterations, mean - spread, mean + spread, color=colours[condition], alpha=0.2,
                              linewidth=0)
        axis.set_xlabel("iteration")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes.flat[0].legend(loc="best", fontsize="small")
    axes.flat[-1].axis("off")
    figure.suptitle(f"{env.title()}: archive metrics over iterations (mean and +-1 std over repeats)")
    save_figure(figure, path, dpi=DPI)
    plt.close(figure)


def plot_boxes(values: dict[str, dict[str, list[float]]], conditions: Sequence[str], env: str, path: Path) -> None:
    """Box plots of the final archives' measures per condition; ``values[measure][condition]``."""
    figure, axes = plt.subplots(1, len(BOXES), figsize=(4 * len(BOXES), 4), constrained_layout=True)
    for axis, (measure, label) in zip(axes, BOXES, strict=True):
        data = [[v for v in values[measure][c] if np.isfinite(v)] for c in conditions]
        labels = [f"{c}\nn={len(d)}" for c, d in zip(conditions, data, strict=True)]
        if min(len(d) for d in data) >= FEW_RUNS:
            axis.boxplot(data, tick_labels=labels, medianprops={"color": "red"}, sym="+")
        else:  # a box and a median of 2 or 3 runs say less than the runs themselves: draw each run, and the mean
            for k, d in enumerate(data, 1):
                axis.scatter([k] * len(d), d, color="black", s=16, zorder=2)
                if d:
                    axis.hlines(np.mean(d), k - 0.25, k + 0.25, color="red", zorder=3)
            axis.set_xticks(range(1, len(data) + 1), labels)
            axis.set_xlim(0.5, len(data) + 0.5)
        axis.set_title(label)
        axis.grid(alpha=0.3, axis="y")
    fewest = min((len([v for v in values[m][c] if np.isfinite(v)]) for m, _ in BOXES for c in conditions), default=0)
    how = ("box: quartiles, red: median" if fewest >= FEW_RUNS else
           "a dot per run, red: their mean (too few runs for a box)")
    figure.suptitle(f"{env.title()}: final archives ({how}; n runs per condition)")
    save_figure(figure, path, dpi=DPI)
    plt.close(figure)


def plot_heatmaps(grids: dict[str, np.ndarray], titles: dict[str, str], env: str, path: Path) -> None:
    """Fitness per cell, one panel per grid, on one colour scale; x body length, y leg-length spread (cm)."""
    finite = [g[np.isfinite(g)] for g in grids.values() if np.isfinite(g).any()]
    low = min(float(v.min()) for v in finite) if finite else 0.0
    high = max(float(v.max()) for v in finite) if finite else 1.0
    (x_lo, x_hi), (y_lo, y_hi) = FEATURE_RANGES_CM
    count = len(grids)
    figure, axes = plt.subplots(1, count, figsize=(3.6 * count + 1, 3.8), constrained_layout=True, squeeze=False)
    image = None
    for axis, (name, grid) in zip(axes[0], grids.items(), strict=True):
        image = axis.imshow(
            np.ma.masked_invalid(grid.T), origin="lower", extent=(x_lo, x_hi, y_lo, y_hi), aspect="auto",
            vmin=low, vmax=high, cmap="viridis", interpolation="nearest",
        )
        axis.set_title(titles.get(name, name), fontsize="small")
        axis.set_xlabel("body length (cm)")
        axis.set_ylabel("leg length std (cm)")
    if image is not None:
        figure.colorbar(image, ax=axes[0].tolist(), label="fitness (m)")
    figure.suptitle(f"{env.title()}: archive maps")
    save_figure(figure, path, dpi=DPI)
    plt.close(figure)


REGION_COLOURS = {"only humans": "tab:orange", "only evolution": "tab:blue", "both": "tab:purple"}


def plot_regions(kinds: Mapping[str, Mapping[str, Mapping[tuple[int, int], str]]], path: Path) -> None:
    """Who reached each cell: ``kinds[env][condition][cell]`` is "only humans", "only evolution" or "both".

    One row per environment, one column per condition; x body length, y leg-length spread (cm).
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from evorobogami.evolution.archive import ARCHIVE_DIMS

    envs = list(kinds)
    conditions = list(dict.fromkeys(c for env in envs for c in kinds[env]))
    (x_lo, x_hi), (y_lo, y_hi) = FEATURE_RANGES_CM
    order = list(REGION_COLOURS)
    colours = ListedColormap([REGION_COLOURS[k] for k in order])
    # At least 7 inches wide, so the two-line title fits above a single condition's column.
    figure, axes = plt.subplots(len(envs), len(conditions), figsize=(max(3.4 * len(conditions) + 0.4, 7.0),
                                                                     3.1 * len(envs)),
                                constrained_layout=True, squeeze=False)
    for row, env in enumerate(envs):
        for column, condition in enumerate(conditions):
            axis = axes[row][column]
            if condition not in kinds[env]:  # a condition with no finished run here: say so, draw no empty map
                axis.axis("off")
                axis.text(0.5, 0.5, f"{env.title()}, {condition}:\nno finished runs", ha="center", va="center",
                          transform=axis.transAxes, fontsize="small")
                continue
            grid = np.full(ARCHIVE_DIMS, np.nan)
            cells = kinds[env][condition]
            for (i, j), kind in cells.items():
                grid[i, j] = order.index(kind)
            axis.imshow(np.ma.masked_invalid(grid.T), origin="lower", extent=(x_lo, x_hi, y_lo, y_hi), aspect="auto",
                        cmap=colours, vmin=-0.5, vmax=len(order) - 0.5, interpolation="nearest")
            counts = {k: sum(v == k for v in cells.values()) for k in order}
            axis.set_title(f"{env.title()}, {condition}: " + " / ".join(str(counts[k]) for k in order),
                           fontsize="small")
            axis.set_xlabel("body length (cm)", fontsize="small")
            axis.set_ylabel("leg length std (cm)", fontsize="small")
            axis.grid(alpha=0.2)
    figure.legend(handles=[Patch(color=REGION_COLOURS[k], label=k) for k in order], loc="outside lower center",
                  ncol=3, fontsize="small")
    figure.suptitle("Cells reached by the participants' designs and by the final archives\n"
                    "(counts in each title: only humans / only evolution / both)", fontsize="medium")
    save_figure(figure, path, dpi=DPI)
    plt.close(figure)
