"""The study report's figures: fitness over the design iterations, how much each update changed the design, and
the human designs on the evolution archive's features."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evorobogami.evolution.analysis.study_data import StudyData
from evorobogami.evolution.analysis.study_measures import ChangeSummary, human_cells, progressions
from evorobogami.evolution.analysis.tables import pyplot, save_figure

VERSIONS = 11  # the first design and 10 updates, the paper's budget
MEDIAN_FROM = 5  # participants; with fewer the median is one of their own lines and would cover it
ENV_COLOURS = {"ground": "tab:green", "sine": "tab:blue", "valley": "tab:red"}


def median_words(participants: int) -> str:
    """What the progression figure shows of the median, for its caption."""
    if participants >= MEDIAN_FROM:
        return f"their median (n={participants}) as a pale band behind them"
    return f"no median under {MEDIAN_FROM} participants (n={participants}: it would be one of their own lines)"


def plot_progression(study: StudyData, env: str, path: Path) -> None:
    """A line per participant; their median only from ``MEDIAN_FROM`` participants on, drawn behind them all.

    With fewer participants the median is one of their own lines (or the mean of two) and would cover it, so it is
    left out and the title says so; n is in the title and, where a median is drawn, in its legend entry.
    """
    series = progressions(study, env)
    if not series:
        raise ValueError(f"no task simulation in {env} yet: nothing to plot")  # the report leaves the figure out
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    palette = plt.get_cmap("tab20")
    for k, (participant, values) in enumerate(series.items()):
        y = [np.nan if v is None else v for v in values]
        axis.plot(range(len(y)), y, marker="o", markersize=3, linewidth=1, color=palette(k % 20), zorder=3,
                  linestyle="--" if study.synthetic[participant] else "-", label=study.label(participant))
    longest = max(len(v) for v in series.values())
    n = len(series)
    if n >= MEDIAN_FROM:  # then design 0 has n values: every participant has made a first design
        columns = [[value for v in series.values() if i < len(v) and (value := v[i]) is not None]
                   for i in range(longest)]
        # a design fewer than MEDIAN_FROM participants have made so far gets no median point either
        median = [float(np.median(c)) if len(c) >= MEDIAN_FROM else np.nan for c in columns]
        counts = sorted({len(c) for c in columns if len(c) >= MEDIAN_FROM})
        shown = f"n={counts[0]}" if len(counts) == 1 else f"n={counts[0]}-{counts[-1]} per design"
        # wide, pale and under the participants' lines (zorder 3), so it never hides one of them
        axis.plot(range(longest), median, color="black", alpha=0.35, linewidth=4, solid_capstyle="round",
                  zorder=2, label=f"median ({shown})")
        note = f"n={n} participants"
    else:
        note = f"n={n} participant{'s' if n != 1 else ''}, no median under {MEDIAN_FROM}"
    axis.set_xlabel("design (0: first design, 1-10: updates)")
    axis.set_ylabel("fitness (m)")
    axis.set_xticks(range(max(longest, VERSIONS)))
    axis.grid(alpha=0.3)
    axis.legend(fontsize="x-small", ncol=2, loc="best")
    axis.set_title(f"{env.title()}: fitness over the design iterations ({note})\n*: synthetic, dashed",
                   fontsize="medium")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_design_change(summary: list[ChangeSummary], environments: list[str], path: Path) -> None:
    plt = pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for axis, column, label in ((axes[0], "mean_alleles_changed", "alleles changed (mean)"),
                                (axes[1], "mean_genome_l1", "genome L1 distance (mean)")):
        for env in environments:
            rows = [r for r in summary if r.env == env]
            if not rows:  # no update there (yet): no line, and no legend entry for one
                continue
            axis.plot([r.update for r in rows], [getattr(r, column) for r in rows], marker="o",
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

    plt = pyplot()
    # A panel per environment with a task simulation: one a study has not reached yet, or does not have (a study
    # of Ground only), would be an empty map (the report's text says which are missing).
    environments = study.simulated_environments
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
