"""Seeding: human designs from a dataset, capped per participant, topped up with random genomes.

``load_designs(path)`` reads any of these, or a folder of them (every
``*.json`` directly inside it, merged):

1. The dataset ``evorobogami export`` writes::

       {"format": "evorobogami-designs", "format_version": 1,
        "environments": {"ground": [{"participant": "P01", "version": 0, "fitness": 0.081,
                                     "synthetic": false, "design": {...}, "genome": [53 floats]}, ...],
                         "sine": [...], "valley": [...]}}

   The design JSON is used when present (validated by ``sim.design``), the genome otherwise.

2. The original study's "bag" files (huangzonghao/EvolutionaryGenerator, MATLAB
   ``user_input_analyzer/save_bag.m``, read by ``evo_main.cpp``): one chosen
   initial population, ``{"x1": {"user_id", "env", "ver", "gene",
   "fitness_reference"}, ..., "xN": ..., "total_count": N, "user_seed_count": M,
   "format_ver": "1.0", "timestamp", "comments"}``. Entries whose ``user_id`` is
   ``"random"`` are the bag's random robots; they are skipped, since each
   repeat here draws its own random designs from its seed.

3. The original study's processed per-participant files
   (``process_user_inputs_main.cpp``): ``{"user_id", "env_string",
   "feature_description", "designs": {ENV: {"0": {"gene", "fitness",
   "feature"}, "1": ...}}}``.

The original environments are named ``ground``, ``Sine2.obj`` and
``Valley5.obj`` (``Training.obj`` for the tutorial); any name containing
"sine", "valley" or "training" maps to sine, valley or practice. Original
genes are the same [0, 1] encoding; vectors shorter than the 53 used here are
padded with 0.5 (the decoder ignores genes past the last leg), longer ones cut
to 53. The original fitness values are in the reference code's units (ten
times these metres); only their order is used, to pick the top designs.

Records without a finite fitness (a failed simulation) are never candidates.
``select_humans`` takes the top N by recorded fitness with at most K per
participant: the paper's H5 K=1, H15 K=2, H25 K=3, H30 K=3; other N take the K
of the next table entry up (3 past 30), unless K is given.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from evorobogami.evolution.errors import SeedDatasetError
from evorobogami.evolution.operators import random_genomes
from evorobogami.fields import Fields, FieldTypeError, flag, is_number, is_whole, list_of, number, table, text
from evorobogami.files import MIB, read_user_json
from evorobogami.sim.design import GENOME_LENGTH, design_from_dict, design_from_genome, design_to_genome
from evorobogami.sim.environments import ENVIRONMENT_NAMES
from evorobogami.sim.errors import DesignError

EXPORT_FORMAT = "evorobogami-designs"
EXPORT_FORMAT_VERSION = 1
PADDING_GENE = 0.5
PAPER_CAPS = {5: 1, 15: 2, 25: 3, 30: 3}
_GENE_TOLERANCE = 1e-9
# An export of a large study (100 participants x 3 environments x 11 designs) is a few MB.
MAX_DATASET_FILE_BYTES = 256 * MIB


@dataclass(frozen=True)
class HumanDesign:
    """One captured design that may seed a run."""

    env: str
    participant: str
    version: str
    fitness: float
    genome: np.ndarray = field(repr=False, compare=False)
    synthetic: bool = False
    source: str = ""

    def origin(self) -> SeedOrigin:
        """This design as an initial genome's origin (``seeds.json``)."""
        return SeedOrigin(origin="human", participant=self.participant, version=self.version, fitness=self.fitness,
                          synthetic=self.synthetic, source=self.source)


def default_cap(humans: int) -> int:
    """The paper's per-participant cap K for N human designs (H5: 1, H15: 2, H25 and H30: 3)."""
    for count in sorted(PAPER_CAPS):
        if humans <= count:
            return PAPER_CAPS[count]
    return PAPER_CAPS[max(PAPER_CAPS)]


def original_env_name(name: str) -> str | None:
    """Our environment name for one of the original study's names, None for none (e.g. "N/A")."""
    lowered = str(name).strip().lower()
    if lowered in ENVIRONMENT_NAMES:
        return lowered
    for key, ours in (("sine", "sine"), ("valley", "valley"), ("training", "practice"), ("ground", "ground")):
        if key in lowered:
            return ours
    return None


def genome_from_original(gene: Any, where: str) -> np.ndarray:
    """A 53-gene vector from an original gene list (padded with 0.5 or cut), validated by decoding."""
    if not isinstance(gene, list) or not gene:
        raise SeedDatasetError(f"{where}: 'gene' must be a non-empty list of numbers")
    if not all(is_number(v, finite=False) for v in gene):
        raise SeedDatasetError(f"{where}: 'gene' must hold numbers only")
    values = np.asarray(gene, dtype=float)[:GENOME_LENGTH]
    if not np.all(np.isfinite(values)):
        raise SeedDatasetError(f"{where}: 'gene' holds a value that is not a finite number")
    if values.min() < -_GENE_TOLERANCE or values.max() > 1 + _GENE_TOLERANCE:
        raise SeedDatasetError(f"{where}: gene values must be in [0, 1], got {values.min():.4g}..{values.max():.4g}")
    genome = np.full(GENOME_LENGTH, PADDING_GENE)
    genome[: len(values)] = np.clip(values, 0.0, 1.0)
    _check_genome(genome, where)
    return genome


def _check_genome(genome: np.ndarray, where: str) -> None:
    try:
        design_from_genome(genome)
    except DesignError as exc:
        raise SeedDatasetError(f"{where}: {exc}") from exc


def _fitness(value: Any) -> float:
    if not is_number(value, finite=False):
        return math.nan
    return float(value)


def _from_export(data: dict[str, Any], source: str) -> list[HumanDesign]:
    version = data.get("format_version")
    if version != EXPORT_FORMAT_VERSION:
        raise SeedDatasetError(f"{source}: format_version {json.dumps(version)} is not supported (allowed: 1)")
    environments = data.get("environments")
    if not isinstance(environments, dict):
        raise SeedDatasetError(f"{source}: 'environments' must be an object of environment name -> list of designs")
    designs = []
    for env, records in environments.items():
        if env not in ENVIRONMENT_NAMES:
            raise SeedDatasetError(f"{source}: unknown environment '{env}' (allowed: {', '.join(ENVIRONMENT_NAMES)})")
        if not isinstance(records, list):
            raise SeedDatasetError(f"{source}: environments.{env} must be a list of designs")
        for k, record in enumerate(records):
            where = f"{source}: environments.{env}[{k}]"
            if not isinstance(record, dict):
                raise SeedDatasetError(f"{where}: expected an object")
            if "participant" not in record:
                raise SeedDatasetError(f"{where}: missing 'participant'")
            if "design" in record:
                try:
                    genome = design_to_genome(design_from_dict(record["design"]))
                except DesignError as exc:
                    raise SeedDatasetError(f"{where}: {exc}") from exc
            elif "genome" in record:
                genome = genome_from_original(record["genome"], where)
            else:
                raise SeedDatasetError(f"{where}: needs a 'design' or a 'genome'")
            designs.append(
                HumanDesign(
                    env=env,
                    participant=str(record["participant"]),
                    version=str(record.get("version", k)),
                    fitness=_fitness(record.get("fitness")),
                    genome=genome,
                    synthetic=bool(record.get("synthetic", False)),
                    source=source,
                )
            )
    return designs


def _from_bag(data: dict[str, Any], source: str) -> list[HumanDesign]:
    total = data.get("total_count")
    if not is_whole(total) or total < 0:
        raise SeedDatasetError(f"{source}: 'total_count' must be a whole number, got {json.dumps(total)}")
    designs = []
    for i in range(1, total + 1):
        key = f"x{i}"
        where = f"{source}: {key}"
        entry = data.get(key)
        if not isinstance(entry, dict):
            raise SeedDatasetError(f"{where}: missing (total_count is {total})")
        if str(entry.get("user_id", "")).lower() == "random":
            continue
        env = original_env_name(entry.get("env", ""))
        if env is None:
            raise SeedDatasetError(f"{where}: unknown environment {json.dumps(entry.get('env'))}")
        designs.append(
            HumanDesign(
                env=env,
                participant=str(entry.get("user_id", "")),
                version=str(entry.get("ver", i)),
                fitness=_fitness(entry.get("fitness_reference")),
                genome=genome_from_original(entry.get("gene"), where),
                source=source,
            )
        )
    return designs


def _from_processed_user(data: dict[str, Any], source: str) -> list[HumanDesign]:
    designs_by_env = data.get("designs")
    if not isinstance(designs_by_env, dict):
        raise SeedDatasetError(f"{source}: 'designs' must be an object of environment -> versions")
    participant = str(data.get("user_id", Path(source).stem))
    designs = []
    for env_key, versions in designs_by_env.items():
        env = original_env_name(env_key)
        if env is None:
            raise SeedDatasetError(f"{source}: unknown environment '{env_key}'")
        if not isinstance(versions, dict):
            raise SeedDatasetError(f"{source}: designs.{env_key} must be an object of version -> design")
        for version, entry in versions.items():
            where = f"{source}: designs.{env_key}.{version}"
            if not isinstance(entry, dict):
                raise SeedDatasetError(f"{where}: expected an object")
            designs.append(
                HumanDesign(
                    env=env,
                    participant=participant,
                    version=str(version).removeprefix("x"),
                    fitness=_fitness(entry.get("fitness")),
                    genome=genome_from_original(entry.get("gene"), where),
                    source=source,
                )
            )
    return designs


def parse_designs(data: Any, source: str) -> list[HumanDesign]:
    """Designs from one parsed JSON document in any of the supported layouts."""
    if not isinstance(data, dict):
        raise SeedDatasetError(f"{source}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") == EXPORT_FORMAT:
        return _from_export(data, source)
    if "format" in data:
        raise SeedDatasetError(f"{source}: format {json.dumps(data['format'])} is not a design dataset")
    if "total_count" in data:
        return _from_bag(data, source)
    if "designs" in data:
        return _from_processed_user(data, source)
    raise SeedDatasetError(
        f"{source}: not a design dataset (expected 'evorobogami export' output, "
        "an original study bag file with x1..xN and total_count, or a processed user file with 'designs')"
    )


def load_designs(path: str | Path) -> list[HumanDesign]:
    """Every design in a dataset file, or in every ``*.json`` directly inside a folder."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise SeedDatasetError(f"{path}: folder holds no .json design files")
    elif path.exists():
        files = [path]
    else:
        raise SeedDatasetError(f"design dataset {path} does not exist")
    designs: list[HumanDesign] = []
    for file in files:
        data = read_user_json(file, what="design dataset", max_bytes=MAX_DATASET_FILE_BYTES, error=SeedDatasetError)
        designs.extend(parse_designs(data, str(file)))
    return designs


def select_humans(
    designs: Iterable[HumanDesign],
    env: str,
    count: int,
    max_per_participant: int | None = None,
    *,
    exclude_synthetic: bool = False,
) -> list[HumanDesign]:
    """The top ``count`` designs of ``env`` by recorded fitness, at most K per participant.

    Ties in fitness go to the participant, then the version, in sorted order, so
    the choice does not depend on the order of the dataset.
    """
    if count < 0:
        raise SeedDatasetError(f"the number of human designs must be at least 0, got {count}")
    if count == 0:
        return []
    cap = default_cap(count) if max_per_participant is None else max_per_participant
    if cap < 1:
        raise SeedDatasetError(f"the per-participant cap must be at least 1, got {cap}")
    candidates = [
        d
        for d in designs
        if d.env == env and math.isfinite(d.fitness) and not (exclude_synthetic and d.synthetic)
    ]
    candidates.sort(key=lambda d: (-d.fitness, d.participant, _version_key(d.version)))
    chosen: list[HumanDesign] = []
    taken: Counter[str] = Counter()
    for design in candidates:
        if taken[design.participant] < cap:
            chosen.append(design)
            taken[design.participant] += 1
            if len(chosen) == count:
                return chosen
    participants = len({d.participant for d in candidates})
    raise SeedDatasetError(
        f"only {len(chosen)} {env} designs can be chosen with at most {cap} per participant "
        f"({len(candidates)} designs with a fitness from {participants} participants); {count} were asked for"
    )


def _version_key(version: str) -> tuple[int, int | str]:
    return (0, int(version)) if version.isdigit() else (1, version)


@dataclass(frozen=True)
class SeedOrigin:
    """Where one initial genome came from, as the run's ``seeds.json`` records it: a human design (who, which
    version, its fitness in m, the dataset it came from) or a random genome (``origin`` alone)."""

    origin: Literal["human", "random"]
    participant: str | None = None
    version: str | None = None
    fitness: float | None = None  # NaN (null in the file): a design whose fitness the dataset did not give
    synthetic: bool | None = None
    source: str | None = None

    @property
    def human(self) -> bool:
        return self.origin == "human"

    def to_json(self) -> dict[str, Any]:
        """The keys a human's origin has always had in ``seeds.json`` (a random one: ``origin`` only)."""
        return {name: value for name, value in (
            ("origin", self.origin), ("participant", self.participant), ("version", self.version),
            ("fitness", self.fitness), ("synthetic", self.synthetic), ("source", self.source),
        ) if value is not None}


@dataclass(frozen=True)
class Seed:
    """One genome of a run's initial population, with where it came from."""

    origin: SeedOrigin
    genome: tuple[float, ...]


@dataclass(frozen=True)
class RunSeeds:
    """A run's ``seeds.json``: its environment, the human designs asked for, the cap, the initial population."""

    env: str
    humans: int
    max_per_participant: int
    population: tuple[Seed, ...]

    def to_json(self) -> dict[str, Any]:
        return {"env": self.env, "humans": self.humans, "max_per_participant": self.max_per_participant,
                "population": [{**seed.origin.to_json(), "genome": list(seed.genome)} for seed in self.population]}

    @staticmethod
    def from_json(document: object) -> RunSeeds:
        """The seeds a ``to_json`` wrote; FieldTypeError (or ValueError) naming the field for anything else."""
        f = Fields(table(document), ValueError)
        population = f.read("population", lambda value: list_of(value, _seed, what="a list of seeds"))
        return RunSeeds(env=f.text("env"), humans=f.whole("humans"),
                        max_per_participant=f.whole("max_per_participant"), population=population)


def _seed(value: object) -> Seed:
    f = Fields(table(value), ValueError)
    origin = f.text("origin")
    if origin not in ("human", "random"):
        raise FieldTypeError(value, "a seed of origin 'human' or 'random'")
    return Seed(
        origin=SeedOrigin(
            origin="human" if origin == "human" else "random", participant=f.optional("participant", text),
            version=f.optional("version", text), fitness=f.read("fitness", _fitness_or_null) if f.has("fitness")
            else None, synthetic=f.optional("synthetic", flag), source=f.optional("source", text)),
        genome=f.read("genome", lambda genes: list_of(genes, number, what="a list of numbers")),
    )


def _fitness_or_null(value: object) -> float:
    return math.nan if value is None else number(value)


def initial_population(
    humans: list[HumanDesign], size: int, rng: np.random.Generator
) -> tuple[np.ndarray, list[SeedOrigin]]:
    """(size, 53) genomes: the human designs first, then uniformly random genomes from ``rng``.

    Also returns, per genome, where it came from (for the run's ``seeds.json``).
    """
    if len(humans) > size:
        raise SeedDatasetError(f"{len(humans)} human designs are more than the initial population of {size}")
    randoms = random_genomes(size - len(humans), rng)
    genomes = np.vstack([np.array([h.genome for h in humans]).reshape(-1, GENOME_LENGTH), randoms])
    origins = [h.origin() for h in humans]
    origins += [SeedOrigin(origin="random") for _ in range(len(randoms))]
    return genomes, origins
