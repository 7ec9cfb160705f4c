"""The online study's rules (study.online): signed links, the ID a link names, the wait estimate, and the keys."""

from __future__ import annotations

import os
import stat
from urllib.parse import parse_qsl, urlsplit

import pytest

from evorobogami.sim.simulation import simulate
from evorobogami.study.config import load_config
from evorobogami.study.errors import ConfigError, StudyError
from evorobogami.study.log import utc_now_iso
from evorobogami.study.online import (
    BAD_LINK,
    LINK_SECRET_FILE,
    NO_LINK,
    LinkError,
    estimate_wait_s,
    link_secret,
    participant_finished,
    participant_from_link,
    participant_link,
)
from evorobogami.study.protocol import StudySession


def query(link: str) -> dict[str, str]:
    return dict(parse_qsl(urlsplit(link).query))


def test_the_secret_is_made_once_private_and_kept(tmp_path):
    secret = link_secret(tmp_path)
    assert len(secret) == 32
    assert stat.S_IMODE(os.stat(tmp_path / LINK_SECRET_FILE).st_mode) == 0o600
    assert link_secret(tmp_path) == secret
    assert link_secret(tmp_path / "other") != secret


def test_a_damaged_secret_is_one_line_not_a_new_secret(tmp_path):
    (tmp_path / LINK_SECRET_FILE).write_text("not hex\n")
    with pytest.raises(StudyError, match=r"link secret .* is damaged"):
        link_secret(tmp_path)


def test_a_signed_link_opens_its_own_participant_only(tmp_path):
    config = load_config(overrides={"participant_id_from": "signed_link", "data_dir": tmp_path})
    secret = link_secret(tmp_path)
    link = participant_link("https://study.example.org/robots/", "P07", secret)
    assert link.startswith("https://study.example.org/robots/?participant=P07&key=")
    assert participant_from_link(query(link), config, secret) == "P07"
    altered = {**query(link), "participant": "P08"}
    with pytest.raises(LinkError) as refused:
        participant_from_link(altered, config, secret)
    assert str(refused.value) == BAD_LINK
    key = query(link)["key"]
    other_last = "B" if key[-1] == "A" else "A"  # always a different key (the last character was "A" 1 time in 16)
    for changed in ({**query(link), "key": key[:-1] + other_last}, {"participant": "P07"}):
        with pytest.raises(LinkError):
            participant_from_link(changed, config, secret)
    with pytest.raises(LinkError, match="personal link"):  # no ID: a typed one is never asked for
        participant_from_link({}, config, secret)
    assert NO_LINK
    # Another study's secret makes other keys.
    with pytest.raises(LinkError):
        participant_from_link(query(link), config, link_secret(tmp_path / "other"))


def test_the_panels_url_parameter_names_the_participant(tmp_path):
    config = load_config(overrides={"participant_id_from": "url_parameter",
                                    "participant_url_parameter": "PROLIFIC_PID"})
    assert participant_from_link({"PROLIFIC_PID": "5f1a2b3c4d5e6f7a8b9c0d1e"}, config, None) == \
        "5f1a2b3c4d5e6f7a8b9c0d1e"
    with pytest.raises(LinkError):
        participant_from_link({"participant": "P01"}, config, None)
    with pytest.raises(LinkError):
        participant_from_link({"PROLIFIC_PID": "../etc"}, config, None)
    assert participant_from_link({"PROLIFIC_PID": "x"}, load_config(), None) is None  # typed: the app asks


def finish(config, participant_id: str) -> None:
    """Take ``participant_id`` through a study of one environment and one simulation (a real one)."""
    session = StudySession.open(config, participant_id)
    session.accept_consent()
    session.finish_tutorial()
    started = utc_now_iso()
    result = simulate(session.current_design, session.current_environment, duration_s=0.2)
    session.record_simulation(session.current_design, result.summary(), started, utc_now_iso())
    assert not participant_finished(config.data_dir, participant_id)  # the last environment is not ended yet
    session.next_environment()
    session.close()


def test_a_participant_is_finished_once_the_last_environment_is_saved(study_config, tmp_path):
    config = study_config(tmp_path, environments=["ground"], simulations_per_environment=1, practice_enabled=False)
    assert not participant_finished(tmp_path, "P01")
    session = StudySession.open(config, "P01")
    session.accept_consent()
    session.close()
    assert not participant_finished(tmp_path, "P01")
    finish(config, "P02")
    assert participant_finished(tmp_path, "P02")


def test_the_wait_is_when_the_places_ahead_free_up():
    assert estimate_wait_s(1, [], 600, 2) == 0
    assert estimate_wait_s(1, [100, 300], 600, 2) == 100
    assert estimate_wait_s(2, [100, 300], 600, 2) == 300
    assert estimate_wait_s(3, [100, 300], 600, 2) == 700  # the first one let in leaves again after 600 s


@pytest.mark.parametrize(("key", "value", "message"), [
    ("participant_id_from", "link", "must be one of typed, signed_link, url_parameter"),
    ("participant_url_parameter", "a b", "URL parameter name"),
    ("completion_code", "x" * 65, "at most 64"),
    ("completion_url", "javascript:alert(1)", "http:// or https://"),
    ("max_participants_at_once", 0, r"\[1, 1000\]"),
])
def test_bad_online_keys_are_refused_by_name(key, value, message):
    with pytest.raises(ConfigError, match=f"key '{key}' .*{message}"):
        load_config(overrides={key: value})


def test_the_online_keys_have_defaults():
    config = load_config()
    assert (config.participant_id_from, config.completion_code, config.completion_url) == ("typed", "", "")
    assert config.max_participants_at_once >= 1
