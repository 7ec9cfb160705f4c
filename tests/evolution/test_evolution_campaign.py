"""Campaign configs and runs: conditions x repeats x environments, finished runs skipped on restart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evorobogami.cli import main as cli_main
from evorobogami.evolution.campaign import load_campaign, run_campaign
from evorobogami.evolution.errors import CampaignConfigError
from evorobogami.evolution.evaluation import SerialEvaluator
from evorobogami.evolution.run_folder import ARCHIVE_FILE

REPO = Path(__file__).resolve().parents[2]


TINY = """
name = "tiny"
designs = "designs.json"
environments = ["ground"]
conditions = ["H0", {name = "H2", humans = 2}]
repeats = 2
seed = 7
iterations = 2
batch_size = 4
initial_population = 6
duration_s = 0.5
workers = 1
"""


def test_shipped_configs_load():
    default = load_campaign(REPO / "data/experiments/default.toml")
    paper = load_campaign(REPO / "data/experiments/paper.toml")
    assert [c.name for c in paper.conditions] == ["H0", "H5", "H15", "H25", "H30"]
    assert (paper.repeats, paper.iterations, paper.batch_size, paper.initial_population, paper.duration_s) == (
        10, 2000, 30, 30, 30.0)
    assert paper.environments == ("ground", "sine", "valley")
    assert default.iterations < paper.iterations and default.duration_s < paper.duration_s
    assert Path(default.designs).exists()


def test_run_seeds_are_stable_and_distinct(tmp_path: Path, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    config = load_campaign(write_config(tmp_path, TINY))
    seeds = [run.seed for run, _ in config.runs(tmp_path)]
    assert len(set(seeds)) == len(seeds) == 4
    assert config.run_seed("ground", "H0", 1) == seeds[0]
    more = load_campaign(write_config(tmp_path, TINY.replace('["ground"]', '["sine", "ground"]')))
    assert set(seeds) <= {run.seed for run, _ in more.runs(tmp_path)}


def test_campaign_runs_then_skips_finished_runs_and_resumes_unfinished(tmp_path: Path, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    config = load_campaign(write_config(tmp_path, TINY))
    out = tmp_path / "runs"
    summary = run_campaign(config, out, evaluator=SerialEvaluator(), progress=False)
    assert (summary.started, summary.resumed, summary.skipped) == (4, 0, 0)
    assert sorted(p.relative_to(out).as_posix() for p in summary.run_dirs) == [
        "ground/H0/rep-01", "ground/H0/rep-02", "ground/H2/rep-01", "ground/H2/rep-02"]
    seeds = json.loads((out / "ground/H2/rep-01/seeds.json").read_text())
    assert [p["origin"] for p in seeds["population"]] == ["human"] * 2 + ["random"] * 4
    before = {p: (p / ARCHIVE_FILE).read_bytes() for p in summary.run_dirs}

    again = run_campaign(config, out, evaluator=SerialEvaluator(), progress=False)
    assert (again.started, again.resumed, again.skipped) == (0, 0, 4)

    unfinished = out / "ground/H0/rep-02"
    (unfinished / ARCHIVE_FILE).unlink()
    third = run_campaign(config, out, evaluator=SerialEvaluator(), progress=False)
    assert (third.started, third.resumed, third.skipped) == (0, 1, 3)
    assert {p: (p / ARCHIVE_FILE).read_bytes() for p in summary.run_dirs} == before


def test_experiment_cli(tmp_path: Path, capsys, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    config = write_config(tmp_path, TINY.replace("repeats = 2", "repeats = 1"))
    assert cli_main(["experiment", str(config), "--out", str(tmp_path / "runs"), "--no-progress"]) == 0
    assert "2 runs started, 0 resumed, 0 already finished" in capsys.readouterr().out
    assert cli_main(["experiment", str(config), "--out", str(tmp_path / "runs"), "--no-progress"]) == 0
    assert "0 runs started, 0 resumed, 2 already finished" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("conditions = [\"H0\", {name = \"H2\", humans = 2}]", "conditions = [\"X5\"]"), "not of the form H<number>"),
        (("conditions = [\"H0\", {name = \"H2\", humans = 2}]", "conditions = []"), "'conditions' must be a non-empty"),
        (("repeats = 2", "repeats = 0"), "'repeats' must be a whole number of at least 1"),
        (("repeats = 2", "repeats = 1000000000"), "'repeats' must be a whole number of at most 1000"),
        (("batch_size = 4", "batch_size = 1000000000"), "'batch_size' must be a whole number of at most"),
        (("repeats = 2", "repeats = 2\ncolour = 3"), "'colour' is not a campaign key"),
        (("environments = [\"ground\"]", "environments = [\"moon\"]"), "unknown environment 'moon'"),
        (("designs = \"designs.json\"", ""), "'designs' is needed"),
        (("workers = 1", "workers = 1\ndask = \"tcp://127.0.0.1:8786\""), "cannot both be set"),
        (("duration_s = 0.5", "duration_s = -1"), "'duration_s' must be in"),
        (("initial_population = 6", "initial_population = 1"), "more than the initial population"),
        (("workers = 1", "workers = 1\n[variation]\ncrossover_probability = 2.0"), "must be in [0, 1]"),
        (("workers = 1", "workers = 1\n[variation]\nspeed = 2.0"), "'variation.speed' is not a variation key"),
        (("name = \"tiny\"", "name = [1"), "not valid TOML"),
    ],
)
def test_bad_configs_name_the_key(tmp_path: Path, capsys, change, message, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    path = write_config(tmp_path, TINY.replace(*change))
    with pytest.raises(CampaignConfigError) as caught:
        load_campaign(path)
    assert message in str(caught.value)
    assert cli_main(["experiment", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("evorobogami experiment: error:") and "\n" not in err


def test_the_seeding_conditions_campaign_reuses_the_replications_h0_runs_and_can_seed_every_condition():
    from evorobogami.evolution.seeding import load_designs, select_humans

    conditions = load_campaign(REPO / "data/experiments/conditions.toml")
    replication = load_campaign(REPO / "data/experiments/replication.toml")
    assert [(c.name, c.humans, c.max_per_participant) for c in conditions.conditions] == [
        ("H0", 0, None), ("H15", 15, 2), ("H30", 30, 3)]
    assert (conditions.repeats, conditions.iterations, conditions.batch_size, conditions.initial_population,
            conditions.duration_s, conditions.seed) == (2, 40, 30, 30, 30.0, 2022)
    assert conditions.environments == ("ground", "sine", "valley")
    for env in conditions.environments:
        for repeat in (1, 2):  # the same H0 runs as the replication's repeats 1-2
            assert conditions.run_seed(env, "H0", repeat) == replication.run_seed(env, "H0", repeat)
    designs = load_designs(conditions.designs)
    for env in conditions.environments:
        for condition in conditions.conditions[1:]:
            chosen = select_humans(designs, env, condition.humans, condition.max_per_participant)
            assert len(chosen) == condition.humans
            assert max(sum(d.participant == p for d in chosen) for p in {d.participant for d in chosen}) <= (
                condition.max_per_participant)


SWEEP = """
name = "sweep"
environments = ["ground"]
conditions = [{name = "H2-other", humans = 2, designs = "other.json"}]
repeats = 1
seed = 7
iterations = 2
batch_size = 4
initial_population = 6
duration_s = 0.5
workers = 1
"""


def test_a_condition_seeds_from_its_own_dataset_and_keeps_its_seed(tmp_path: Path, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    write_dataset(tmp_path / "other.json", participants=4)
    both = TINY.replace('{name = "H2", humans = 2}', '{name = "H2", humans = 2}, '
                        '{name = "H2-other", humans = 2, designs = "other.json"}')
    config = load_campaign(write_config(tmp_path, both))
    runs = {run.condition: run for run, _ in config.runs(tmp_path)}
    assert runs["H2"].designs == str((tmp_path / "designs.json").resolve())
    assert runs["H2-other"].designs == str((tmp_path / "other.json").resolve())
    assert runs["H0"].designs is None
    # the seed is (seed, environment, condition name, repeat) alone: naming a dataset does not change it
    assert config.run_seed("ground", "H2-other", 1) == load_campaign(write_config(tmp_path, TINY)).run_seed(
        "ground", "H2-other", 1)
    alone = load_campaign(write_config(tmp_path, SWEEP))  # no campaign-wide dataset needed
    assert alone.designs is None and alone.conditions[0].designs == str((tmp_path / "other.json").resolve())
    out = tmp_path / "runs"
    run_campaign(alone, out, evaluator=SerialEvaluator(), progress=False)
    seeds = json.loads((out / "ground/H2-other/rep-01/seeds.json").read_text())
    humans = [p for p in seeds["population"] if p["origin"] == "human"]
    assert len(humans) == 2 and {p["participant"] for p in humans} <= {f"P{i:02d}" for i in range(4)}


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ('{name = "H2", humans = 2, designs = 3}', "'designs' must be a path"),
        ('{name = "H0x", humans = 0, designs = "designs.json"}', "seeds no human designs"),
    ],
)
def test_bad_condition_datasets_name_the_condition(tmp_path: Path, entry, message, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    path = write_config(tmp_path, TINY.replace('{name = "H2", humans = 2}', entry))
    with pytest.raises(CampaignConfigError, match=message):
        load_campaign(path)


def test_campaigns_sharing_a_folder_with_other_repeats_keep_each_others_conditions(tmp_path: Path, write_dataset,
                                                                                  write_config):
    from evorobogami.evolution.analysis.runs import load_runs

    write_dataset(tmp_path / "designs.json")
    write_dataset(tmp_path / "other.json", participants=4)
    out = tmp_path / "runs"
    first = load_campaign(write_config(tmp_path, TINY))  # H0 and H2, 2 repeats
    run_campaign(first, out, evaluator=SerialEvaluator(), progress=False)
    second = load_campaign(write_config(tmp_path, SWEEP))  # H2-other, 1 repeat, the same folder
    summary = run_campaign(second, out, evaluator=SerialEvaluator(), progress=False)
    assert (summary.started, summary.skipped) == (1, 0)
    record = json.loads((out / "campaign.json").read_text())
    assert [c["name"] for c in record["conditions"]] == ["H0", "H2", "H2-other"]
    assert record["campaigns"] == [{"name": "tiny", "conditions": ["H0", "H2"], "repeats": 2},
                                   {"name": "sweep", "conditions": ["H2-other"], "repeats": 1}]
    runset = load_runs(out)
    assert runset.condition_order == ["H0", "H2", "H2-other"]
    assert {c: len(r) for c, r in runset.by_condition("ground").items()} == {"H0": 2, "H2": 2, "H2-other": 1}
    run_campaign(first, out, evaluator=SerialEvaluator(), progress=False)  # the first again: nothing forgotten
    record = json.loads((out / "campaign.json").read_text())
    assert [c["name"] for c in record["conditions"]] == ["H2-other", "H0", "H2"]
    assert [c["name"] for c in record["campaigns"]] == ["sweep", "tiny"]


def test_the_skill_sweep_shares_the_seeding_power_settings_and_every_cohort_seeds_h30():
    from evorobogami.evolution.seeding import load_designs, select_humans

    sweep = load_campaign(REPO / "data/experiments/skill-sweep.toml")
    power = load_campaign(REPO / "data/experiments/seeding-power.toml")
    assert (sweep.seed, sweep.environments, sweep.iterations, sweep.batch_size, sweep.initial_population,
            sweep.duration_s, sweep.out) == (power.seed, power.environments, power.iterations, power.batch_size,
                                             power.initial_population, power.duration_s, power.out)
    assert sweep.repeats == 5 and "H0" not in [c.name for c in sweep.conditions]  # H0 is seeding-power's
    assert [c.name for c in sweep.conditions] == ["H30-novice", "H30-intermediate", "H30-expert"]
    seeds = set()
    for condition in sweep.conditions:
        assert (condition.humans, condition.max_per_participant) == (30, 3)
        dataset = json.loads(Path(condition.designs).read_text())
        records = [r for env in dataset["environments"].values() for r in env]
        assert records and all(r["synthetic"] for r in records)  # every cohort is labelled synthetic
        assert len({r["participant"] for r in records}) == 13
        chosen = select_humans(load_designs(condition.designs), "sine", 30, 3)
        assert len(chosen) == 30
        seeds |= {sweep.run_seed("sine", condition.name, r) for r in range(1, 6)}
    assert len(seeds) == 15
