"""The protocol state machine over the capture log: stages, budget, resume at every stage, order, locks."""

from __future__ import annotations

import itertools
import json
import os
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest

from evorobogami.sim.design import design_from_dict, load_design, neutral_design, set_allele
from evorobogami.sim.simulation import simulate
from evorobogami.study.errors import ProtocolError, SessionLockedError, StudyCompleteError, StudyError
from evorobogami.study.log import read_events, utc_now_iso
from evorobogami.study.order import balanced_latin_square, random_order
from evorobogami.study.protocol import (
    PRACTICE_ENVIRONMENT,
    TUTORIAL_DESIGN_PATH,
    Stage,
    StudySession,
    session_lock_holder,
)

DURATION_S = 0.5  # the fast study's (tests/conftest.py)


def simulate_now(session: StudySession, design=None):
    design = design or session.current_design
    started = utc_now_iso()
    result = simulate(design, session.current_environment, duration_s=DURATION_S)
    return session.record_simulation(design, result.summary(), started, utc_now_iso())


def snapshot(session: StudySession) -> dict[str, Any]:
    envs = (*session.environment_order, PRACTICE_ENVIRONMENT)
    return {
        "stage": session.stage, "order": session.environment_order, "env": session.current_environment,
        "index": session.environment_index, "remaining": session.remaining_simulations,
        "design": session.current_design, "can_simulate": session.can_simulate,
        "history": {env: [(r.version, r.design, r.result, r.started_at) for r in session.history(env)] for env in envs},
    }


def test_whole_protocol_end_to_end(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    session = StudySession.open(config, "P01")
    assert session.stage is Stage.WELCOME
    assert session.current_design == load_design(TUTORIAL_DESIGN_PATH)
    session.accept_consent()
    assert session.stage is Stage.TUTORIAL
    assert sorted(session.environment_order) == ["ground", "sine", "valley"]
    session.finish_tutorial()
    assert session.stage is Stage.PRACTICE and session.current_environment == "practice"
    assert session.current_design == neutral_design()
    for _ in range(4):  # practice is unlimited
        simulate_now(session)
    assert session.can_simulate and session.remaining_simulations == 0
    session.finish_practice()
    for index, env in enumerate(session.environment_order):
        assert session.stage is Stage.TASK
        assert session.current_environment == env and session.environment_index == index
        assert session.current_design == neutral_design()
        assert session.remaining_simulations == 3
        first = simulate_now(session)
        assert (first.environment, first.version) == (env, 0)
        assert first.genome == (0.5,) * 53
        session.set_design(set_allele(session.current_design, "num_legs", 6))
        second = simulate_now(session)
        assert second.version == 1 and second.design.num_legs == 6
        assert session.load_earlier_design(0) == neutral_design()
        third = simulate_now(session)
        assert third.version == 2 and third.design == neutral_design()
        assert session.remaining_simulations == 0 and not session.can_simulate
        with pytest.raises(ProtocolError, match=f"no simulations left in {env}"):
            simulate_now(session)
        assert [r.version for r in session.history(env)] == [0, 1, 2]
        session.next_environment()
    assert session.stage is Stage.FINISHED and session.current_environment is None
    session.close()

    events, warnings = read_events(session.log_path)
    assert warnings == []
    kinds = [e["event"] for e in events]
    assert kinds[:4] == ["consent", "session_start", "tutorial_end", "practice_start"]
    assert kinds.count("simulation") == 4 + 9
    assert kinds.count("environment_start") == kinds.count("environment_end") == 3
    assert kinds[-2:] == ["session_end", "session_close"]
    simulation = next(e for e in events if e["event"] == "simulation" and e["stage"] == "task")
    assert set(simulation) == {"event", "time", "stage", "environment", "version", "design", "genome", "result",
                               "started_at", "finished_at"}
    assert design_from_dict(simulation["design"]) == neutral_design()
    assert simulation["result"]["env"] == simulation["environment"]

    with pytest.raises(StudyCompleteError, match="the study is complete for participant P01"):
        StudySession.open(config, "P01")


def test_practice_off_goes_from_tutorial_to_task(tmp_path: Path, make_config) -> None:
    with StudySession.open(make_config(tmp_path, practice_enabled=False), "P02") as session:
        session.accept_consent()
        session.finish_tutorial()
        assert session.stage is Stage.TASK
        assert session.current_environment == session.environment_order[0]


def test_actions_out_of_stage_are_refused(tmp_path: Path, make_config) -> None:
    with StudySession.open(make_config(tmp_path), "P03") as session:
        with pytest.raises(ProtocolError, match="cannot finish the tutorial at the welcome stage"):
            session.finish_tutorial()
        with pytest.raises(ProtocolError, match="not at the welcome stage"):
            summary = simulate(neutral_design(), "ground", duration_s=0.1).summary()
            session.record_simulation(neutral_design(), summary, utc_now_iso(), utc_now_iso())
        with pytest.raises(ProtocolError, match="cannot edit the design at the welcome stage"):
            session.set_design(neutral_design())
        session.accept_consent()
        with pytest.raises(ProtocolError, match="only at task"):
            session.next_environment()
        session.finish_tutorial()
        with pytest.raises(ProtocolError, match=r"no design version 0 in practice \(available: none yet\)"):
            session.load_earlier_design(0)


def test_min_gap_counts_from_the_end_of_the_last_simulation(tmp_path: Path, make_config) -> None:
    with StudySession.open(make_config(tmp_path, min_seconds_between_simulations=20), "P04") as session:
        session.accept_consent()
        session.finish_tutorial()
        assert session.seconds_until_next_simulation() == 0.0
        record = simulate_now(session)
        from evorobogami.study.log import iso_to_epoch

        finished = iso_to_epoch(record.finished_at)
        assert session.seconds_until_next_simulation(now=finished + 5) == pytest.approx(15.0)
        assert session.seconds_until_next_simulation(now=finished + 25) == 0.0
        session.finish_practice()  # a new environment starts with no wait
        assert session.seconds_until_next_simulation(now=finished + 1) == 0.0


def test_practice_time_left_survives_a_reconnect(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path, practice_time_limit_s=600)
    with StudySession.open(config, "P05") as session:
        session.accept_consent()
        assert session.practice_seconds_left() is None
        session.finish_tutorial()
        left = session.practice_seconds_left()
        assert left is not None and 590 < left <= 600
    with StudySession.open(config, "P05") as session:
        later = session.practice_seconds_left(now=__import__("time").time() + 100)
        assert later is not None and 490 < later <= 500


def test_resume_restores_the_same_state_after_every_action(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    legs6 = set_allele(neutral_design(), "num_legs", 6)
    actions = [
        lambda s: s.accept_consent(),
        lambda s: s.set_design(set_allele(s.current_design, "body_scale.x", 1.4)),  # tutorial edits
        lambda s: s.finish_tutorial(),
        lambda s: s.set_design(legs6),
        simulate_now,
        lambda s: s.finish_practice(),
        simulate_now,
        lambda s: s.set_design(set_allele(s.current_design, "body_shape", 2)),
        simulate_now,
        lambda s: s.set_design(set_allele(s.current_design, "mirrored_layout", True)),
        lambda s: s.next_environment(),  # leaves one simulation unused
        simulate_now,
        lambda s: s.load_earlier_design(0),
        simulate_now,
        simulate_now,
        lambda s: s.next_environment(),
        lambda s: s.set_design(legs6),
    ]
    session = StudySession.open(config, "P06")
    for number, action in enumerate(actions, start=1):
        action(session)
        before = snapshot(session)
        session.close()
        session = StudySession.open(config, "P06")
        assert snapshot(session) == before, f"state differs after reopening at action {number}"
        assert session.warnings == []
    assert session.stage is Stage.TASK and session.environment_index == 2
    assert session.current_design == legs6
    session.next_environment()
    session.close()
    with pytest.raises(StudyCompleteError):
        StudySession.open(config, "P06")


def test_random_order_is_seeded_per_participant_and_recorded(tmp_path: Path, make_config) -> None:
    envs = ("ground", "sine", "valley")
    assert random_order(envs, seed=1, participant_id="P01") == random_order(envs, seed=1, participant_id="P01")
    orders = {random_order(envs, seed=1, participant_id=f"P{n:02d}") for n in range(40)}
    assert len(orders) == 6  # every order occurs among 40 participants
    config = make_config(tmp_path, seed=1)
    with StudySession.open(config, "P07") as session:
        session.accept_consent()
        order = session.environment_order
        assert order == random_order(envs, seed=1, participant_id="P07")
    first = read_events(session.log_path)[0][1]  # after the consent
    assert first["environment_order"] == list(order) and first["order_mode"] == "random"
    # The recorded order wins over a config changed later (the seed of a running study must not move people).
    changed = next(seed for seed in range(2, 50) if random_order(envs, seed=seed, participant_id="P07") != order)
    with StudySession.open(make_config(tmp_path, seed=changed), "P07") as session:
        assert session.environment_order == order


def test_latin_square_is_balanced_by_registration_number(tmp_path: Path, make_config) -> None:
    for count in (2, 3, 4, 5):
        rows = balanced_latin_square(count)
        assert len(rows) == (count if count % 2 == 0 else 2 * count)
        assert all(sorted(row) == list(range(count)) for row in rows)
        for column in range(count):
            assert sorted(row[column] for row in rows) == sorted(list(range(count)) * (len(rows) // count))
        neighbours = [pair for row in rows for pair in itertools.pairwise(row)]
        assert len(set(neighbours)) == count * (count - 1)
        assert len(neighbours) == len(set(neighbours)) * (len(rows) // count)

    config = make_config(tmp_path, order_mode="latin_square")
    orders = []
    for name in ["zed", "amy", "P3", "bob", "x5", "y6"]:
        with StudySession.open(config, name) as session:
            session.accept_consent()
            orders.append(session.environment_order)
            assert session.participant_number == len(orders)
    assert len(set(orders)) == 6
    with StudySession.open(config, "amy") as session:  # a returning participant keeps number and order
        assert session.participant_number == 2 and session.environment_order == orders[1]


def test_same_participant_twice_is_refused(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    with StudySession.open(config, "P08") as session:
        session.accept_consent()
        with pytest.raises(SessionLockedError, match="P08 is open in another connection since ") as caught:
            StudySession.open(config, "P08")
        assert caught.value.pid == os.getpid() and caught.value.participant_id == "P08"
        assert caught.value.since is not None and abs(caught.value.since.timestamp() - time.time()) < 60
        holder = session_lock_holder(config, "P08")
        assert holder is not None and holder.pid == os.getpid() and holder.since == caught.value.since
    assert session_lock_holder(config, "P08") is None
    with StudySession.open(config, "P08") as session:
        assert session.stage is Stage.TUTORIAL
    assert session_lock_holder(config, "nobody-yet") is None
    assert not (tmp_path / "participants" / "nobody-yet").exists()  # checking creates nothing


def test_nothing_is_written_for_a_participant_before_consent(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    with StudySession.open(config, "P20") as session:  # the ID entered, the consent text shown, then quit
        assert session.stage is Stage.WELCOME
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no participant folder, no registry line
    with StudySession.open(config, "P20") as session:
        assert not (tmp_path / "participants").exists() and not (tmp_path / "registry.jsonl").exists()
        session.accept_consent()
        assert session.stage is Stage.TUTORIAL and session.participant_number == 1
        registry = read_events(tmp_path / "registry.jsonl")[0]
        assert [(e["participant"], e["number"]) for e in registry] == [("P20", 1)]
    events, warnings = read_events(session.log_path)
    assert warnings == []
    consent, start = events[0], events[1]
    assert consent["event"] == "consent" and consent["consent_version"] == config.consent_version == "1"
    assert consent["consent_text"] == config.consent_text
    assert abs(datetime.fromisoformat(consent["time"]).timestamp() - time.time()) < 60
    assert start["event"] == "session_start" and start["resumed"] is False and start["participant_number"] == 1
    assert start["format_version"] == 2


def test_two_connections_with_a_new_id_the_first_consent_takes_it(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    first, second = StudySession.open(config, "P21"), StudySession.open(config, "P21")  # neither holds anything yet
    first.accept_consent()
    with pytest.raises(SessionLockedError, match="P21 is open in another connection"):
        second.accept_consent()
    first.close()
    second.accept_consent()  # the other connection has let go: this one continues where it left off
    assert second.stage is Stage.TUTORIAL and second.participant_number == 1
    second.close()
    kinds = [e["event"] for e in read_events(second.log_path)[0]]
    assert kinds == ["consent", "session_start", "session_close", "session_start", "session_close"]
    closed = StudySession.open(config, "P22")
    closed.close()
    with pytest.raises(StudyError, match="session for P22 is closed"):
        closed.accept_consent()
    assert not (tmp_path / "participants" / "P22").exists()


def test_corrupted_and_truncated_lines_are_reported_and_skipped(tmp_path: Path, make_config) -> None:
    config = make_config(tmp_path)
    with StudySession.open(config, "P09") as session:
        session.accept_consent()
        session.finish_tutorial()
        simulate_now(session)
        path = session.log_path
    lines = path.read_text().splitlines(keepends=True)
    lines.insert(3, "this is not json\n")
    broken = json.dumps({"event": "simulation", "time": utc_now_iso(), "environment": "practice"})
    path.write_text("".join(lines) + broken + "\n" + '{"event": "design_edit", "ti')
    with StudySession.open(config, "P09") as session:
        assert len(session.warnings) == 3
        for expected in ("line 4: not valid JSON", "line 9: truncated last line",
                         "line 8 (simulation event): missing field 'version'"):
            assert sum(expected in warning for warning in session.warnings) == 1, expected
        assert session.stage is Stage.PRACTICE
        assert len(session.history("practice")) == 1
        simulate_now(session)  # the next event starts on a line of its own
    events, warnings = read_events(path)
    assert len(warnings) == 2  # the broken-simulation line is valid JSON: only the replay skips it
    assert [e["event"] for e in events][-3:] == ["session_start", "simulation", "session_close"]


def _in_task_with_one_simulation(tmp_path: Path, make_config, participant: str):
    config = make_config(tmp_path)
    with StudySession.open(config, participant) as session:
        session.accept_consent()
        session.finish_tutorial()
        session.finish_practice()
        simulate_now(session)
        remaining = session.remaining_simulations
        return config, session.log_path, remaining


def test_a_duplicated_simulation_line_does_not_spend_the_budget_twice(tmp_path: Path, make_config) -> None:
    config, path, remaining = _in_task_with_one_simulation(tmp_path, make_config, "P30")
    lines = path.read_text().splitlines(keepends=True)
    at = max(k for k, line in enumerate(lines) if json.loads(line)["event"] == "simulation")
    lines.insert(at + 1, lines[at])  # the same line twice (a copy-paste, a restore merged twice)
    path.write_text("".join(lines))
    with StudySession.open(config, "P30") as session:
        assert session.remaining_simulations == remaining  # before: one simulation of the budget spent silently
        assert len(session.history(session.current_environment)) == 1
        assert [w for w in session.warnings if "a second record of version 0" in w and f"line {at + 2}" in w]


@pytest.mark.parametrize("change", ["reversed", "consent moved to the end", "an environment start moved back",
                                    "dated an hour before the line before"])
def test_a_log_out_of_order_is_refused_not_resumed_at_the_wrong_stage(change: str, tmp_path: Path,
                                                                      make_config) -> None:
    config, path, _remaining = _in_task_with_one_simulation(tmp_path, make_config, "P31")
    lines = path.read_text().splitlines(keepends=True)
    kinds = [json.loads(line)["event"] for line in lines]
    if change == "reversed":
        lines.reverse()
    elif change == "consent moved to the end":
        lines.append(lines.pop(kinds.index("consent")))
    elif change == "an environment start moved back":
        lines.append(lines[kinds.index("environment_start")])
    else:
        at = kinds.index("simulation")
        event = json.loads(lines[at])
        event["time"] = datetime.fromtimestamp(datetime.fromisoformat(event["time"]).timestamp() - 3600,
                                               tz=datetime.fromisoformat(event["time"]).tzinfo).isoformat()
        lines[at] = json.dumps(event) + "\n"
    path.write_text("".join(lines))
    kept = path.read_bytes()
    with pytest.raises(StudyError, match="the log is out of order; restore the log"):
        StudySession.open(config, "P31")
    assert path.read_bytes() == kept  # nothing appended to a history that never happened
    with StudySession.open(config, "P32") as other:  # the lock was released: other participants go on
        assert other.stage is Stage.WELCOME
