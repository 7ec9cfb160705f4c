"""sim: everything EvoRobogami knows about a robot before and while it walks.

Owns the design schema (JSON form, genome vector form, validation), the
morphology (parts, masses, joints, the two MAP-Elites features), the
environments (their geometry is data under ``data/environments`` that the
renderer reads too), the gait controller and ``simulate(design, env) -> Result``.
It imports no other EvoRobogami package.
"""

from evorobogami.sim.design import (
    GENOME_LENGTH,
    SCHEMA_VERSION,
    Design,
    Leg,
    Link,
    design_from_dict,
    design_from_genome,
    design_to_dict,
    design_to_genome,
    load_design,
    neutral_design,
    save_design,
)
from evorobogami.sim.environments import ENVIRONMENT_NAMES, Environment, load_environment
from evorobogami.sim.errors import DesignError, SimulationError, UnknownEnvironmentError
from evorobogami.sim.morphology import Morphology, build_morphology, features
from evorobogami.sim.simulate import Result, simulate
from evorobogami.sim.summary import ResultSummary

__all__ = [
    "ENVIRONMENT_NAMES",
    "GENOME_LENGTH",
    "SCHEMA_VERSION",
    "Design",
    "DesignError",
    "Environment",
    "Leg",
    "Link",
    "Morphology",
    "Result",
    "ResultSummary",
    "SimulationError",
    "UnknownEnvironmentError",
    "build_morphology",
    "design_from_dict",
    "design_from_genome",
    "design_to_dict",
    "design_to_genome",
    "features",
    "load_design",
    "load_environment",
    "neutral_design",
    "save_design",
    "simulate",
]
