"""The capture log's schema: every event kind round-trips, one parser for session and export, format versions,
damaged records, the practice clock over reconnects, and a registry that never hands out a number twice."""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from evorobogami.sim.design import neutral_design, set_allele
from evorobogami.sim.simulation import simulate
from evorobogami.sim.summary import EndReason, ResultSummary
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import LogFormatError, StudyError
from evorobogami.study.events import (
    EVENT_TYPES,
    Consent,
    DesignEdit,
    EnvironmentEnd,
    EnvironmentStart,
    EventError,
    PracticeEnd,
    PracticeStart,
    Registered,
    SessionClose,
    SessionEnd,
    SessionStart,
    SimulationRecord,
    TutorialEnd,
    parse_event,
)
from evorobogami.study.export import collect_dataset
from evorobogami.study.log import read_events, read_log, utc_now_iso
from evorobogami.study.order import OrderMode
from evorobogami.study.protocol import Stage, StudySession
from evorobogami.study.registry import REGISTRY_FILE, events_path, register_participant

DURATION_S = 0.3


@pytest.fixture(scope="session")
def make_config(make_config: Callable[..., StudyConfig]) -> Callable[..., StudyConfig]:
    """tests/study/conftest.py's, with no practice and the simulations of DURATION_S."""
    return functools.partial(make_config, simulation_duration_s=DURATION_S, practice_enabled=False)


def consented(config: StudyConfig, participant: str) -> StudySession:
    """A session whose participant has agreed (registered, with a log)."""
    session = StudySession.open(config, participant)
    session.accept_consent()
    return session


def summary_of(design=None, env: str = "ground") -> ResultSummary:
    return simulate(design or neutral_design(), env, duration_s=DURATION_S).summary()


def one_of_each() -> list[Any]:
    now = utc_now_iso()
    six = set_allele(neutral_design(), "num_legs", 6)
    return [
        SessionStart(time=now, participant="P01", pid=12, host="h", resumed=False, participant_number=3,
                     environment_order=("sine", "ground"), order_mode=OrderMode.RANDOM, synthetic=True,
                     config={"seed": 1}),
        SessionStart(time=now, participant="P01", pid=13, host="h", resumed=True, stage=Stage.TASK),
        Consent(time=now, consent_text="yes"),
        TutorialEnd(time=now),
        PracticeStart(time=now, time_limit_s=600.0),
        PracticeEnd(time=now, simulations=2),
        EnvironmentStart(time=now, environment="sine", index=0, budget=11),
        EnvironmentEnd(time=now, environment="sine", index=0, simulations=3, unused_budget=8),
        DesignEdit(time=now, stage=Stage.TASK, environment="sine", design=six),
        DesignEdit(time=now, stage=Stage.TUTORIAL, environment=None, design=six),
        SimulationRecord(time=now, stage=Stage.TASK, environment="sine", version=0, design=six,
                         result=summary_of(six, "sine"), started_at=now, finished_at=now),
        SessionEnd(time=now),
        SessionClose(time=now, stage=Stage.FINISHED),
        Registered(time=now, participant="P01", number=3),
        Registered(time=now, participant="P02", number=4, rebuilt=True),
    ]


def test_every_event_kind_round_trips_through_strict_json() -> None:
    events = one_of_each()
    assert {type(e) for e in events} == set(EVENT_TYPES.values())
    for event in events:
        line = json.dumps(event.to_json(), allow_nan=False)
        data = json.loads(line)
        assert list(data)[:2] == ["event", "time"] and data["event"] == event.KIND
        assert parse_event(data) == event


def test_a_failed_runs_summary_is_null_not_nan() -> None:
    failed = ResultSummary(env="ground", fitness=None, dx=None, dy=None, reason=EndReason.UNSTABLE, sim_seconds=0.4,
                           wall_seconds=0.1)
    data = json.loads(json.dumps(failed.to_json(), allow_nan=False))
    assert data["fitness"] is None and ResultSummary.from_json(data) == failed
    assert (data["failed"], data["fell_off"], data["reason"]) == (True, False, "unstable")  # the format as before


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fitness": "high"}, "result field 'fitness': 'high' is not a number"),
        ({"fitness": True}, "result field 'fitness': True is not a number"),
        ({"failed": "no"}, "result field 'failed': 'no' is not true or false"),
        ({"sim_seconds": -1}, "result field 'sim_seconds': -1 is not a number of seconds"),
        ({"reason": "bored"}, "result field 'reason': 'bored' is not one of 'completed', 'fell_off', 'unstable'"),
        ({"failed": True}, "result field 'failed': True does not agree with reason 'completed'"),
        ({"fell_off": True}, "result field 'fell_off': True does not agree with reason 'completed'"),
    ],
)
def test_a_damaged_result_names_its_field(change: dict[str, Any], message: str) -> None:
    data = summary_of().to_json() | change
    assert data["reason"] == "completed" or change.keys() == {"reason"}
    with pytest.raises(ValueError, match=message):
        ResultSummary.from_json(data)


def test_damaged_event_fields_are_named() -> None:
    record = one_of_each()[10].to_json()
    for change, message in [
        ({"version": "1"}, "field 'version': '1' is not a whole number"),
        ({"genome": [0.5] * 3}, "field 'genome': not a list of 53 numbers"),
        ({"started_at": "yesterday"}, "field 'started_at': 'yesterday' is not an ISO 8601 time"),
        ({"event": "simulatoin"}, "unknown event kind 'simulatoin'"),
    ]:
        with pytest.raises(EventError, match=message):
            parse_event(record | change)


def test_a_session_starts_order_mode_is_read_as_the_enum_and_an_unknown_one_is_named() -> None:
    (start,) = [event for event in one_of_each() if isinstance(event, SessionStart) and not event.resumed]
    record = start.to_json()
    assert record["order_mode"] == "random" and parse_event(record).order_mode is OrderMode.RANDOM
    assert parse_event(record | {"order_mode": None}).order_mode is None  # logs from before it was logged
    with pytest.raises(EventError, match="field 'order_mode': 'alphabetical' is not one of random, latin_square"):
        parse_event(record | {"order_mode": "alphabetical"})


# ---------------------------------------------------------------- one parser, one rule


def finished_participant(config: StudyConfig, participant: str) -> Path:
    """A participant who did two simulations in each environment (no practice); returns their log."""
    with StudySession.open(config, participant) as session:
        session.accept_consent()
        session.finish_tutorial()
        while session.stage is Stage.TASK:
            for design in (neutral_design(), set_allele(neutral_design(), "body_shape", 1)):
                started = utc_now_iso()
                session.record_simulation(design, summary_of(design, session.current_environment), started,
                                          utc_now_iso())
            if session.environment_index == len(session.environment_order) - 1:
                break
            session.next_environment()
        return session.log_path


def edit_line(path: Path, change: Any) -> int:
    """Apply ``change`` to the first simulation event of a log; returns its line number."""
    lines = path.read_text().splitlines()
    number = next(n for n, line in enumerate(lines) if '"event": "simulation"' in line)
    event = json.loads(lines[number])
    change(event)
    lines[number] = json.dumps(event)
    path.write_text("\n".join(lines) + "\n")
    return number + 1


def test_a_fitness_that_is_not_a_number_is_a_damaged_line_for_session_and_export(tmp_path: Path, make_config) -> None:
    log = finished_participant(make_config(tmp_path), "P01")
    line = edit_line(log, lambda e: e["result"].update(fitness="high"))
    dataset, warnings = collect_dataset(tmp_path)
    assert warnings == [f"{log} line {line} (simulation event): result field 'fitness': 'high' is not a number "
                        "(or null for a failed run), skipped"]
    first_env = json.loads(log.read_text().splitlines()[1])["environment_order"][0]
    assert [r["version"] for r in dataset["environments"][first_env]] == [1]  # skipped, not exported as null
    assert all(r["fitness"] is not None for records in dataset["environments"].values() for r in records)
    with StudySession.open(make_config(tmp_path), "P01") as session:
        assert session.warnings == warnings
        assert [r.version for r in session.history(first_env)] == [1]


def test_a_missing_genome_is_recomputed_by_session_and_export_alike(tmp_path: Path, make_config) -> None:
    log = finished_participant(make_config(tmp_path), "P01")
    edit_line(log, lambda e: e.pop("genome"))
    first_env = json.loads(log.read_text().splitlines()[1])["environment_order"][0]
    dataset, warnings = collect_dataset(tmp_path)
    assert warnings == []
    assert dataset["summary"][first_env]["simulations"] == 2
    assert dataset["environments"][first_env][0]["genome"] == [0.5] * 53
    with StudySession.open(make_config(tmp_path), "P01") as session:
        assert session.warnings == []
        assert len(session.history(first_env)) == 2  # charged to the budget, as the export counts it
        assert session.history(first_env)[0].genome == (0.5,) * 53


def test_logs_of_versions_1_and_2_are_read_and_a_newer_one_is_refused(tmp_path: Path, make_config) -> None:
    log = finished_participant(make_config(tmp_path), "P01")
    lines = log.read_text().splitlines()
    consent, start = json.loads(lines[0]), json.loads(lines[1])
    assert (consent["event"], consent["consent_version"], start["event"], start["format_version"]) == (
        "consent", "1", "session_start", 2)
    # As version 1 wrote it: session_start first (at the ID), then the consent with no version; and before
    # format_version existed, no version at all.
    del consent["consent_version"]
    events = [start, consent, *(json.loads(line) for line in lines[2:])]
    for event in events:
        event.pop("format_version", None)
    old = [json.dumps(event) for event in events]
    log.write_text("\n".join(old) + "\n")
    assert read_log(log).warnings == []
    assert collect_dataset(tmp_path)[1] == []
    with StudySession.open(make_config(tmp_path), "P01") as session:
        assert session.stage is Stage.TASK and session.warnings == [] and session.participant_number == 1

    newer = json.loads(old[0]) | {"format_version": 3}
    log.write_text("\n".join([json.dumps(newer), *old[1:]]) + "\n")
    before = log.read_bytes()
    message = (f"capture log {log} line 1: it is capture-log format version 3, and this evorobogami reads "
               "version 1, 2 only: use a newer evorobogami")
    with pytest.raises(LogFormatError) as caught:
        StudySession.open(make_config(tmp_path), "P01")
    assert str(caught.value) == message
    with pytest.raises(LogFormatError, match="format version 3"):
        collect_dataset(tmp_path)
    assert log.read_bytes() == before  # refused, not appended to


def test_a_version_1_log_stopped_at_consent_records_only_the_consent(tmp_path: Path, make_config) -> None:
    """Version 1 wrote session_start at the ID: that participant keeps their number and gets no second start."""
    config = make_config(tmp_path)
    with StudySession.open(config, "P01") as session:
        session.accept_consent()
    log = events_path(tmp_path, "P01")
    start = json.loads(log.read_text().splitlines()[1])
    log.write_text(json.dumps(start | {"format_version": 1}) + "\n")  # the ID was entered, consent not given
    with StudySession.open(config, "P01") as session:
        assert session.stage is Stage.WELCOME
        session.accept_consent()
        assert session.stage is Stage.TUTORIAL and session.participant_number == 1
    kinds = [e["event"] for e in read_events(log)[0]]
    assert kinds == ["session_start", "session_start", "consent", "session_close"]


# ---------------------------------------------------------------- the practice clock


@pytest.mark.slow
def test_practice_clock_counts_connected_time_only(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path, practice_enabled=True, practice_time_limit_s=600)
    session = StudySession.open(config, "P05")
    session.accept_consent()
    session.finish_tutorial()
    time.sleep(0.3)
    session.close()  # a clean disconnect after about 0.3 s of practice
    time.sleep(1.5)  # disconnected: not counted
    session = StudySession.open(config, "P05")
    now = time.time()
    left = session.practice_seconds_left(now=now)
    assert left is not None and 599.5 < left < 599.8
    assert session.practice_seconds_left(now=now + 100) == pytest.approx(left - 100)
    session.set_design(set_allele(neutral_design(), "num_legs", 6))  # the last sign of life
    edited = time.time()
    session._release()  # the process dies (kill -9): no session_close
    time.sleep(1.5)
    with StudySession.open(config, "P05") as session:
        # The dead connection counted up to its last event; the time since, not.
        left_now = session.practice_seconds_left(now=time.time())
        assert left_now is not None and left_now == pytest.approx(left - (edited - now), abs=0.15)


# ---------------------------------------------------------------- the registry


def numbers(data_dir: Path) -> dict[str, int]:
    found: dict[str, int] = {}
    for name in sorted((data_dir / "participants").iterdir()):
        first = read_events(events_path(data_dir, name.name))[0][1]  # the first session_start, after the consent
        found[name.name] = first["participant_number"]
    return found


def test_a_deleted_registry_is_rebuilt_from_the_logs(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path, order_mode="latin_square")
    for name in ("amy", "bob", "cat"):
        consented(config, name).close()
    (tmp_path / REGISTRY_FILE).unlink()
    with consented(config, "dan") as session:
        assert session.participant_number == 4
    assert numbers(tmp_path) == {"amy": 1, "bob": 2, "cat": 3, "dan": 4}
    registry = [e for _line, e in read_log(tmp_path / REGISTRY_FILE).events]
    assert [(e.participant, e.number, e.rebuilt) for e in registry] == [
        ("amy", 1, True), ("bob", 2, True), ("cat", 3, True), ("dan", 4, False)]
    assert register_participant(tmp_path, "bob") == 2  # a returning participant keeps their number


def test_a_damaged_registry_line_never_gives_its_number_again(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    for name in ("amy", "bob"):
        consented(config, name).close()
    register_participant(tmp_path, "cat")  # registered, then crashed before its log's first line
    registry = tmp_path / REGISTRY_FILE
    lines = registry.read_text().splitlines()
    lines[2] = lines[2][:25]  # cat's line damaged
    registry.write_text("\n".join(lines) + "\n")
    with consented(config, "dan") as session:
        assert session.participant_number == 4  # not 3: the damaged line may have held it
    with consented(config, "cat") as session:
        assert session.participant_number == 5
    assert sorted(numbers(tmp_path).values()) == [1, 2, 4, 5]


def test_an_unreadable_registry_is_one_clear_error(tmp_path: Path, make_config) -> None:
    (tmp_path / REGISTRY_FILE).mkdir(parents=True)
    # Refused when the session opens (a replay used to wait for a screen that never came), not at the consent.
    with pytest.raises(StudyError, match=r"registry .*registry\.jsonl is a folder, not a file"):
        StudySession.open(make_config(tmp_path), "P01")
