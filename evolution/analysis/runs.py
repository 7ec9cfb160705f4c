"""Finding and loading finished runs under a folder, grouped by environment and condition."""

from __future__ import annotations

import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evorobogami.evolution.archive import FinalArchive, fitness_grid
from evorobogami.evolution.errors import AnalysisError, EvolutionError, RunDirectoryError
from evorobogami.evolution.run import RunConfig, read_run_config
from evorobogami.evolution.run_folder import ARCHIVE_FILE, CAMPAIGN_FILE, RUN_FILE, RunFolder
from evorobogami.files import MIB, read_user_json, refuse_links


@dataclass
class RunRecord:
    path: Path
    config: RunConfig
    metrics: dict[str, np.ndarray]
    archive: FinalArchive
    grid: np.ndarray  # (20, 20) fitness per cell, NaN where empty

    @property
    def env(self) -> str:
        return self.config.env

    @property
    def condition(self) -> str:
        return self.config.label

    def final(self, column: str) -> float:
        return float(self.metrics[column][-1])


@dataclass
class RunSet:
    runs_dir: Path
    records: list[RunRecord]
    incomplete: list[Path]
    condition_order: list[str]

    @property
    def environments(self) -> list[str]:
        order = ["ground", "sine", "valley", "practice"]
        return sorted({r.env for r in self.records}, key=lambda e: (order.index(e) if e in order else 99, e))

    def by_condition(self, env: str) -> dict[str, list[RunRecord]]:
        groups: dict[str, list[RunRecord]] = defaultdict(list)
        for record in self.records:
            if record.env == env:
                groups[record.condition].append(record)
        return {name: sorted(groups[name], key=lambda r: r.config.seed) for name in self.condition_order
                if name in groups}


def _reached(archive: FinalArchive, iterations: int) -> bool:
    return archive.iteration is not None and archive.iteration >= iterations


def _load_record(path: Path) -> RunRecord:
    folder = RunFolder(path)
    archive = folder.read_archive()
    return RunRecord(path=path, config=read_run_config(path), metrics=folder.read_metrics(), archive=archive,
                     grid=fitness_grid(archive))


def _condition_order(runs_dir: Path, records: list[RunRecord]) -> list[str]:
    names = {r.condition for r in records}
    order: list[str] = []
    campaign = runs_dir / CAMPAIGN_FILE
    if campaign.exists():
        try:
            document = read_user_json(campaign, what="campaign file", max_bytes=MIB, error=AnalysisError,
                                      root=runs_dir)
            order = [c["name"] for c in document["conditions"]]
        except (AnalysisError, KeyError, TypeError):
            order = []  # the order is a nicety: without it, conditions sort by their number of humans
    humans = {r.condition: r.config.humans for r in records}
    rest = sorted(names - set(order), key=lambda name: (humans[name], name))
    return [name for name in order if name in names] + rest


def load_runs(runs_dir: str | Path) -> RunSet:
    """Every finished run (``run.json`` and a final ``archive.json``) anywhere under ``runs_dir``."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        problem = "is not a folder" if runs_dir.exists() else "does not exist"
        raise AnalysisError(f"runs folder {runs_dir} {problem}")
    records, incomplete = [], []
    for run_file in sorted(runs_dir.rglob(RUN_FILE)):
        folder = run_file.parent
        # A link among a run's files, or on the way to it, is refused by name: it is never read, nor skipped.
        refuse_links(folder, root=runs_dir, what="a run folder", error=RunDirectoryError)
        RunFolder(folder).refuse_links()
        try:
            config = read_run_config(folder)
        except EvolutionError:
            incomplete.append(folder)
            continue
        # A final archive that does not read is a damaged run, named, not a run still in progress.
        if os.path.lexists(folder / ARCHIVE_FILE) and _reached(RunFolder(folder).read_archive(), config.iterations):
            records.append(_load_record(folder))
            continue
        incomplete.append(folder)
    if not records:
        raise AnalysisError(f"{runs_dir} holds no finished runs (a run folder has {RUN_FILE} and a final "
                            f"{ARCHIVE_FILE})")
    return RunSet(runs_dir=runs_dir, records=records, incomplete=incomplete,
                  condition_order=_condition_order(runs_dir, records))
