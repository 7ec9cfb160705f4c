"""sim: everything EvoRobogami knows about a robot before and while it walks.

Owns the design schema (JSON form, genome vector form, validation), the
morphology (parts, masses, joints, the two MAP-Elites features), the
environments (their geometry is data under ``data/environments`` that the
renderer reads too), the gait controller and ``simulate(design, env) -> Result``.
It imports no other EvoRobogami package.
"""

from __future__ import annotations

from evorobogami import lazy_getattr

# Loaded when first used (PEP 562), so that importing one module of sim (the
# design schema, the errors) does not load DART and trimesh: every command's
# start, and its refusal of a bad argument, would wait seconds for them.
_PUBLIC = {
    **dict.fromkeys(
        ("GENOME_LENGTH", "SCHEMA_VERSION", "Design", "Leg", "Link", "design_from_dict", "design_from_genome",
         "design_to_dict", "design_to_genome", "load_design", "neutral_design", "save_design"),
        "evorobogami.sim.design",
    ),
    **dict.fromkeys(("ENVIRONMENT_NAMES", "Environment", "load_environment"), "evorobogami.sim.environments"),
    **dict.fromkeys(("DesignError", "SimulationError", "UnknownEnvironmentError"), "evorobogami.sim.errors"),
    **dict.fromkeys(("Morphology", "build_morphology", "features"), "evorobogami.sim.morphology"),
    **dict.fromkeys(("Result", "simulate"), "evorobogami.sim.simulation"),
    "ResultSummary": "evorobogami.sim.summary",
}


__getattr__ = lazy_getattr(__name__, _PUBLIC)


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
