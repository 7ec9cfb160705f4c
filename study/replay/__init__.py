"""Replay scripts (participant actions as JSON), the one replay driver and the NO-UI runner ``run_replay_headless``.

Script format (``data/replays/*.json``)::

    {"format": "evorobogami-replay", "format_version": 1,
     "participant": "synthetic-01", "synthetic": true,
     "description": "optional text",
     "practice": [{"set": {"num_legs": 6}}, {"simulate": true}],
     "environments": {"ground": [{"set": {"body_scale.x": 1.2}}, {"simulate": true}, {"load": 0}, ...],
                      "sine": [...], "valley": [...]},
     "expected": {"simulation_duration_s": 30.0, "fitness": {"ground": [0.08, ...], ...}}}

Steps (one frozen type each, ``ReplayStep`` is their union):
``{"set": {allele path: value, ...}}`` (``SetStep``) applied in order (paths as in
``sim.design.allele_paths``), ``{"load": VERSION}`` (``LoadStep``: one of my earlier designs in
this environment), ``{"simulate": true}`` (``SimulateStep``). The session decides the environment
order, so steps are keyed by environment; after an environment's steps the
driver moves on to the next one (any budget left is forfeited). ``expected``
(optional) is the fitness each simulate step gave when the script was made, at
that duration; a replay at the same duration checks it.

``load_replay_script`` checks everything that does not depend on the study
config by a dry run from the neutral design (every path, value and load
version), so a bad script fails before anything is logged.

One driver, ``drive_replay``, walks a script (the stages, the resume rule, the
report) through a small ``ReplayActions`` interface with two implementations:
``SessionActions`` calls the ``StudySession`` directly
(``run_replay_headless``: tests, data generation, benchmarks), and tui/replay.py
presses the real app's controls through Textual's Pilot. What is saved and
reported is therefore the same by construction; only the number of
``design_edit`` events differs (the app logs an edit when the participant
pauses, the session actions once per ``set`` step).

Modules: ``script`` (the step types, ``ReplayScript``, loading and checking),
``writer`` (``save_replay_script``), ``driver`` (``ReplayActions``,
``drive_replay``, ``ReplayReport``) and ``headless`` (``SessionActions``,
``run_replay_headless``). Every public name is importable from
``study.replay`` itself.
"""

from __future__ import annotations

from evorobogami.study.replay.driver import (
    ReplayActions,
    ReplayReport,
    check_expected,
    drive_replay,
    steps_after_simulations,
)
from evorobogami.study.replay.headless import (
    SessionActions,
    SimulateFn,
    replay_config,
    run_replay_headless,
    simulate_summary,
)
from evorobogami.study.replay.script import (
    REPLAY_FORMAT,
    REPLAY_FORMAT_VERSION,
    STEP_KINDS,
    LoadStep,
    ReplayScript,
    ReplayStep,
    SetStep,
    SimulateStep,
    apply_step_to_design,
    check_script_fits,
    load_replay_script,
    replay_script_from_dict,
)
from evorobogami.study.replay.writer import save_replay_script

__all__ = [
    "REPLAY_FORMAT",
    "REPLAY_FORMAT_VERSION",
    "STEP_KINDS",
    "LoadStep",
    "ReplayActions",
    "ReplayReport",
    "ReplayScript",
    "ReplayStep",
    "SessionActions",
    "SetStep",
    "SimulateFn",
    "SimulateStep",
    "apply_step_to_design",
    "check_expected",
    "check_script_fits",
    "drive_replay",
    "load_replay_script",
    "replay_config",
    "replay_script_from_dict",
    "run_replay_headless",
    "save_replay_script",
    "simulate_summary",
    "steps_after_simulations",
]
