"""Variation on the [0, 1] genome: DEAP's bounded SBX crossover and polynomial mutation, reproducibly.

As the authors' code did, a batch of children comes from parents taken in
pairs: each pair is crossed with simulated binary crossover (SBX, eta 10) with
probability 0.75, then each child gets polynomial mutation (eta 10) with
probability 0.1 per gene; both operators are bounded to [0, 1], so every child
is a valid genome and decodes to a valid design whatever its number of legs or
links (``sim.design.design_from_genome`` reads any vector in [0, 1]).

Reproducibility: DEAP's operators draw from Python's global ``random``. Each
call of ``vary`` draws one 64-bit seed from the run's numpy generator, and runs
DEAP under a private ``random.Random`` state built from it, swapped in for the
global state and swapped back afterwards, under a lock (campaign runs may share
a process through threads). So the run's numpy generator is the only state a
checkpoint has to keep, and nothing else in the process disturbs, or is
disturbed by, the operators' random numbers.
"""

from __future__ import annotations

import random
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from deap import tools

from evorobogami.evolution.errors import EvolutionError
from evorobogami.sim.design import GENOME_LENGTH

GENE_LOW, GENE_HIGH = 0.0, 1.0

_GLOBAL_RANDOM_LOCK = threading.Lock()


@dataclass(frozen=True)
class VariationParams:
    """The paper's variation settings (Table "MAP-Elites Parameters") and the reference code's etas."""

    crossover_probability: float = 0.75
    crossover_eta: float = 10.0
    mutation_probability: float = 0.1  # per gene
    mutation_eta: float = 10.0

    def __post_init__(self) -> None:
        for name in ("crossover_probability", "mutation_probability"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise EvolutionError(f"{name} must be in [0, 1], got {value}")
        for name in ("crossover_eta", "mutation_eta"):
            value = getattr(self, name)
            if not value > 0.0:
                raise EvolutionError(f"{name} must be positive, got {value}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> VariationParams:
        return VariationParams(**{key: float(value) for key, value in data.items()})


@contextmanager
def _private_global_random(seed: int) -> Iterator[None]:
    """Run the body with Python's global ``random`` seeded from ``seed``, then restore it."""
    with _GLOBAL_RANDOM_LOCK:
        saved = random.getstate()
        random.seed(seed)
        try:
            yield
        finally:
            random.setstate(saved)


def random_genomes(count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, GENOME_LENGTH) genomes drawn uniformly from [0, 1), as the reference drew random robots."""
    return rng.random((count, GENOME_LENGTH))


@dataclass
class VariationTrace:
    """What ``make_children`` did, for the lineage (``evolution.lineage``); filled in place, draws unchanged.

    ``parent_rows``: (2m,) rows of the solutions the parents were drawn from; ``crossed``: (m,) whether
    pair k was crossed; ``after_crossover``: (2m, G) the children before mutation.
    """

    parent_rows: np.ndarray | None = None
    crossed: np.ndarray | None = None
    after_crossover: np.ndarray | None = None


def vary(
    parents: np.ndarray,
    rng: np.random.Generator,
    params: VariationParams | None = None,
    *,
    trace: VariationTrace | None = None,
) -> np.ndarray:
    """Children of ``parents`` (shape (2m, G), taken as consecutive pairs); returns (2m, G) in [0, 1].

    Child ``2k`` and ``2k + 1`` come from parents ``2k`` and ``2k + 1``.
    """
    params = params or VariationParams()
    parents = np.asarray(parents, dtype=float)
    if parents.ndim != 2 or len(parents) % 2:
        raise ValueError(f"parents must be an even number of genome rows, got shape {parents.shape}")
    seed = int(rng.integers(0, 2**63))
    children = np.empty_like(parents)
    crossed = np.zeros(len(parents) // 2, dtype=bool)
    after_crossover = np.empty_like(parents) if trace is not None else None
    with _private_global_random(seed):
        for k in range(0, len(parents), 2):
            first, second = parents[k].tolist(), parents[k + 1].tolist()
            if random.random() < params.crossover_probability:
                tools.cxSimulatedBinaryBounded(first, second, eta=params.crossover_eta, low=GENE_LOW, up=GENE_HIGH)
                crossed[k // 2] = True
            if after_crossover is not None:
                after_crossover[k], after_crossover[k + 1] = first, second
            for child in (first, second):
                tools.mutPolynomialBounded(
                    child, eta=params.mutation_eta, low=GENE_LOW, up=GENE_HIGH, indpb=params.mutation_probability
                )
            children[k], children[k + 1] = first, second
    if trace is not None:
        trace.crossed, trace.after_crossover = crossed, after_crossover
    return children


def select_parents(solutions: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` rows drawn uniformly at random, with replacement, from ``solutions`` (the archive's elites)."""
    parents: np.ndarray = solutions[parent_rows(len(solutions), count, rng)]
    return parents


def parent_rows(available: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` row numbers in [0, available), uniformly with replacement (the draws ``select_parents`` makes)."""
    if available == 0:
        raise ValueError("cannot select parents from an empty archive")
    return rng.integers(0, available, size=count)


def make_children(
    solutions: np.ndarray,
    batch_size: int,
    rng: np.random.Generator,
    params: VariationParams | None = None,
    *,
    trace: VariationTrace | None = None,
) -> np.ndarray:
    """A batch of ``batch_size`` children from uniformly drawn parents (an odd batch drops the last twin).

    ``trace``, if given, is filled with the parents' rows and what the operators did (``VariationTrace``).
    """
    pairs = (batch_size + 1) // 2
    rows = parent_rows(len(solutions), 2 * pairs, rng)
    if trace is not None:
        trace.parent_rows = rows
    return vary(solutions[rows], rng, params, trace=trace)[:batch_size]

