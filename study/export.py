"""Export the captured designs as the seed dataset for evolution (``evorobogami export``).

Format (``format_version`` 1)::

    {"format": "evorobogami-designs", "format_version": 1,
     "environments": {"ground": [{"participant": "P01", "version": 0, "fitness": 0.081, "synthetic": false,
                                  "design": {...design JSON...}, "genome": [53 floats]}, ...], ...},
     "summary": {"ground": {"participants": 3, "simulations": 33, "unique_designs": 30}, ...}}

Only task simulations are exported (practice is not). The paper's
post-processing: within one participant's environment a design simulated
again unchanged is counted once, keeping its first occurrence (the raw log keeps
every record). "Unchanged" compares the whole design, so a design loaded back
later and simulated again is a duplicate too; the simulator is deterministic,
so its fitness is the same. ``fitness`` is null for a failed evaluation.
Every line is read through ``study.events`` (the session's own parser): a
damaged simulation record, such as a hand-edited ``"fitness": "high"``, is
reported with its line number and skipped, never exported as null; a
missing genome is recomputed from the design, as the session does.
Records are ordered by participant ID, then version.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, TypedDict

from evorobogami.files import atomic_write_text
from evorobogami.sim.design import design_to_dict
from evorobogami.study.errors import StudyError
from evorobogami.study.events import PRACTICE_ENVIRONMENT, Event, SessionStart, SimulationRecord
from evorobogami.study.log import iter_log
from evorobogami.study.registry import events_path, list_participants, participants_dir

DATASET_FORMAT = "evorobogami-designs"
DATASET_FORMAT_VERSION = 1


class DatasetRecord(TypedDict):
    """One exported design (a JSON object of the dataset file): fitness in metres, None for a failed evaluation."""

    participant: str
    version: int
    fitness: float | None
    synthetic: bool
    design: dict[str, Any]  # the design JSON (``sim.design.design_to_dict``)
    genome: list[float]


class EnvironmentSummary(TypedDict):
    participants: int
    simulations: int  # every task simulation, duplicates included
    unique_designs: int


class Dataset(TypedDict):
    """The dataset file's JSON object (see the module docstring)."""

    format: str
    format_version: int
    environments: dict[str, list[DatasetRecord]]
    summary: dict[str, EnvironmentSummary]


def collect_dataset(data_dir: str | Path) -> tuple[Dataset, list[str]]:
    """The dataset of every participant's task designs, and warnings about bad log lines (skipped)."""
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise StudyError(f"data folder {data_dir} does not exist (or is not a folder)")
    participants = list_participants(data_dir)
    if not participants:
        raise StudyError(f"no participant logs in {participants_dir(data_dir)}")
    warnings: list[str] = []
    environments: dict[str, list[DatasetRecord]] = {env: [] for env in TASK_ENVIRONMENTS}
    raw_counts: dict[str, int] = dict.fromkeys(TASK_ENVIRONMENTS, 0)
    people: dict[str, set[str]] = {env: set() for env in TASK_ENVIRONMENTS}
    for participant in participants:
        # One event at a time (a block of the log at a time): a long log is never held whole in memory; only
        # the task simulations and the first session start are kept.
        kept: list[Event] = []
        for _line, event in iter_log(events_path(data_dir, participant), root=data_dir, warnings=warnings):
            if isinstance(event, SessionStart) or (
                    isinstance(event, SimulationRecord) and event.environment != PRACTICE_ENVIRONMENT):
                kept.append(event)
        synthetic = _is_synthetic(kept)
        seen: dict[str, set[str]] = {}
        for event in kept:
            if not isinstance(event, SimulationRecord):
                continue
            record = _dataset_record(participant, event, synthetic)
            env = event.environment
            environments.setdefault(env, [])
            raw_counts[env] = raw_counts.get(env, 0) + 1
            people.setdefault(env, set()).add(participant)
            key = json.dumps(record["design"], sort_keys=True)
            if key in seen.setdefault(env, set()):
                continue
            seen[env].add(key)
            environments[env].append(record)
    summary = {
        env: EnvironmentSummary(participants=len(people.get(env, ())), simulations=raw_counts.get(env, 0),
                                unique_designs=len(records))
        for env, records in environments.items()
    }
    dataset = Dataset(format=DATASET_FORMAT, format_version=DATASET_FORMAT_VERSION, environments=environments,
                      summary=summary)
    return dataset, warnings


def export_dataset(data_dir: str | Path) -> Dataset:
    """The dataset (see the module docstring); bad log lines are skipped (``collect_dataset`` lists them)."""
    return collect_dataset(data_dir)[0]


def write_dataset(dataset: Dataset, path: str | Path) -> None:
    """Write the dataset atomically and durably (``evorobogami.files.atomic_write_text``)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise StudyError(f"cannot write {path}: folder {path.parent} does not exist")
    try:
        atomic_write_text(path, json.dumps(dataset, indent=1) + "\n", what="the dataset", error=StudyError)
    except OSError as exc:
        raise StudyError(f"cannot write {path}: {exc.strerror or exc}") from exc


def format_summary(dataset: Dataset) -> str:
    lines = [f"{'environment':<12} {'participants':>12} {'simulations':>12} {'unique designs':>15}"]
    for env, row in dataset["summary"].items():
        lines.append(f"{env:<12} {row['participants']:>12} {row['simulations']:>12} {row['unique_designs']:>15}")
    return "\n".join(lines)


def _is_synthetic(events: list[Event]) -> bool:
    for event in events:
        if isinstance(event, SessionStart) and not event.resumed:
            return event.synthetic
    return False


def _dataset_record(participant: str, event: SimulationRecord, synthetic: bool) -> DatasetRecord:
    return DatasetRecord(
        participant=participant,
        version=event.version,
        fitness=event.fitness,
        synthetic=synthetic,
        design=design_to_dict(event.design),
        genome=list(event.genome),
    )
