"""Study config (data/study.toml and overrides) and participant ID validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from evorobogami.study.config import DEFAULT_CONFIG_PATH, load_config
from evorobogami.study.errors import ConfigError, ParticipantError, StudyError
from evorobogami.study.participant import validate_participant_id


def test_embedded_default_has_the_papers_protocol() -> None:
    config = load_config()
    assert DEFAULT_CONFIG_PATH.name == "study.toml" and DEFAULT_CONFIG_PATH.parent.name == "data"
    assert config.environments == ("ground", "sine", "valley")
    assert config.order_mode == "random"
    assert config.simulations_per_environment == 11
    assert config.practice_enabled is True
    assert config.practice_time_limit_s == 600.0
    assert config.min_seconds_between_simulations == 20.0
    assert config.simulation_duration_s == 30.0
    assert config.data_dir == Path("study-data")
    assert "voluntary" in config.consent_text


def test_a_config_file_changes_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('order_mode = "latin_square"\nenvironments = ["valley", "ground"]\ndata_dir = "elsewhere"\n')
    config = load_config(path, overrides={"seed": 7, "data_dir": tmp_path / "d"})
    assert config.order_mode == "latin_square"
    assert config.environments == ("valley", "ground")
    assert config.seed == 7
    assert config.data_dir == tmp_path / "d"
    assert config.simulations_per_environment == 11


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("budget = 11\n", "unknown key 'budget'"),
        ("seed = 'abc'\n", "key 'seed' must be a whole number, got 'abc'"),
        ("seed = 1.5\n", "key 'seed' must be a whole number"),
        ("practice_enabled = 1\n", "key 'practice_enabled' must be true or false"),
        ("simulations_per_environment = 0\n", "key 'simulations_per_environment' must be a whole number in [1, 1000]"),
        ("simulations_per_environment = 99999999999999999999\n", "must be a whole number in [1, 1000], got 9999"),
        ("seed = -1\n", "key 'seed' must be a whole number in [0, 4294967295], got -1"),
        ("seed = 99999999999999999999\n", "key 'seed' must be a whole number in [0, 4294967295]"),
        ("min_seconds_between_simulations = -1\n", "key 'min_seconds_between_simulations' must be in [0, 3600]"),
        ("min_seconds_between_simulations = 1e308\n", "key 'min_seconds_between_simulations' must be in [0, 3600]"),
        ("practice_time_limit_s = 1e308\n", "key 'practice_time_limit_s' must be in [0, 14400], got 1e+308"),
        ("practice_time_limit_s = nan\n", "key 'practice_time_limit_s' must be a number, got nan"),
        ("simulation_duration_s = 0\n", "key 'simulation_duration_s' must be in (0, 600]"),
        ("order_mode = 'alphabetical'\n", "key 'order_mode' must be one of random, latin_square"),
        ("environments = ['ground', 'moon']\n", "key 'environments' has unknown task environment 'moon'"),
        ("environments = ['ground', 'ground']\n", "key 'environments' lists an environment twice"),
        ("environments = 'ground'\n", "key 'environments' must be a non-empty list"),
        ("consent_text = ''\n", "key 'consent_text' must not be empty"),
        ("seed = \n", "not valid TOML"),
    ],
)
def test_bad_config_names_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert message in str(caught.value)
    assert str(path) in str(caught.value)
    assert "\n" not in str(caught.value)


def test_bad_override_and_missing_file() -> None:
    with pytest.raises(ConfigError, match="override: unknown key 'sed'"):
        load_config(overrides={"sed": 1})
    with pytest.raises(ConfigError, match=r"cannot read study config /no/such\.toml"):
        load_config("/no/such.toml")


@pytest.mark.parametrize("good", ["P01", "p-01_a", "x", "A" * 64, "synthetic-01"])
def test_good_participant_ids(good: str) -> None:
    assert validate_participant_id(good) == good


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("../x", "contains '.'"),
        ("", "participant ID is empty"),
        ("two words", "contains ' '"),
        ("a/b", "contains '/'"),
        ("A" * 65, "65 characters long (at most 64)"),
        ("Jürgen", "contains 'ü'"),
        (".hidden", "contains '.'"),
    ],
)
def test_bad_participant_ids_get_a_clear_message(bad: str, message: str) -> None:
    with pytest.raises(ParticipantError) as caught:
        validate_participant_id(bad)
    assert message in str(caught.value)
    assert isinstance(caught.value, StudyError)
