"""study: the study config, protocol state machine, crash-safe capture log, export and replay scripts (no UI).

Modules: ``config`` (StudyConfig, load_config, data/study.toml), ``participant``
(ID validation), ``order`` (random / balanced Latin-square environment order),
``registry`` (data-folder layout, participant numbers), ``events`` (one frozen
dataclass per capture-log event kind, the ``Stage`` enum and the one parser of a log line),
``log`` (the append-only, fsynced JSONL capture log, read through ``events``),
``lock`` (the participant's session lock and who holds it), ``protocol``
(StudySession and its stages, take-over), ``export`` (the seed dataset for
evolution), ``replay`` (a package: replay scripts, the one replay driver and its
no-UI actions), ``monitor`` (a read-only view of a running study) and
``synthetic`` (generating synthetic participants' scripts with the real
simulator). It knows nothing about screens.
"""

from __future__ import annotations

from evorobogami import lazy_getattr

# Loaded when first used (PEP 562): the error classes and the config stay cheap to import (see sim/__init__.py).
_PUBLIC = {
    **dict.fromkeys(("DEFAULT_CONFIG_PATH", "StudyConfig", "load_config"), "evorobogami.study.config"),
    "StudyError": "evorobogami.study.errors",
    "validate_participant_id": "evorobogami.study.participant",
    **dict.fromkeys(("PRACTICE_ENVIRONMENT", "SimulationRecord", "Stage"), "evorobogami.study.events"),
    "StudySession": "evorobogami.study.protocol",
}


__getattr__ = lazy_getattr(__name__, _PUBLIC)


__all__ = [
    "DEFAULT_CONFIG_PATH",
    "PRACTICE_ENVIRONMENT",
    "SimulationRecord",
    "Stage",
    "StudyConfig",
    "StudyError",
    "StudySession",
    "load_config",
    "validate_participant_id",
]
