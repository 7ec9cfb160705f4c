"""`evorobogami export`: the seed dataset, the paper's duplicate rule, the exact format, and CLI errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from evorobogami.sim.design import design_from_dict, design_to_genome, neutral_design, set_allele
from evorobogami.sim.simulation import simulate
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import StudyError
from evorobogami.study.export import collect_dataset, export_dataset, write_dataset
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import StudySession
from evorobogami.study.replay import replay_script_from_dict, run_replay_headless

ROOT = Path(__file__).resolve().parents[2]
EVOROBOGAMI = ROOT / ".venv" / "bin" / "evorobogami"
# On one worker (pytest-xdist's --dist loadgroup): the replayed data folder is made once, not once a worker.
pytestmark = pytest.mark.xdist_group("export")


def script(participant: str, steps: list[dict[str, Any]]) -> Any:
    return replay_script_from_dict({
        "format": "evorobogami-replay", "format_version": 1, "participant": participant, "synthetic": True,
        "practice": [{"simulate": True}, {"simulate": True}],
        "environments": {env: steps for env in ("ground", "sine", "valley")},
    })


# 5 simulations: neutral, six legs, six legs again (duplicate), neutral loaded back (duplicate), wide body.
STEPS = [
    {"simulate": True},
    {"set": {"num_legs": 6}},
    {"simulate": True},
    {"simulate": True},
    {"load": 0},
    {"simulate": True},
    {"set": {"body_scale.y": 1.5}},
    {"simulate": True},
]


def human_participant(config: StudyConfig, participant: str) -> None:
    """A participant driven through the session API directly (not synthetic), who does all of ground only.

    ``config``: one with no practice and 2 simulations an environment."""
    with StudySession.open(config, participant) as session:
        session.accept_consent()
        session.finish_tutorial()
        while session.current_environment != "ground":
            session.next_environment()
        for design in (neutral_design(), set_allele(neutral_design(), "body_shape", 1)):
            started = utc_now_iso()
            result = simulate(design, "ground", duration_s=0.5)
            session.record_simulation(design, result.summary(), started, utc_now_iso())


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory, study_config) -> Path:
    folder = tmp_path_factory.mktemp("study-data")
    run_replay_headless(script("synthetic-a", STEPS), study_config(folder))
    run_replay_headless(script("synthetic-b", STEPS[:3]), study_config(folder))
    human_participant(study_config(folder, practice_enabled=False, simulations_per_environment=2), "P01")
    return folder


def test_duplicates_are_counted_once_keeping_the_first(data_dir: Path) -> None:
    dataset = export_dataset(data_dir)
    assert dataset["summary"]["ground"] == {"participants": 3, "simulations": 5 + 2 + 2, "unique_designs": 3 + 2 + 2}
    assert dataset["summary"]["sine"] == {"participants": 2, "simulations": 5 + 2, "unique_designs": 3 + 2}
    ground = [r for r in dataset["environments"]["ground"] if r["participant"] == "synthetic-a"]
    assert [r["version"] for r in ground] == [0, 1, 4]
    six = set_allele(neutral_design(), "num_legs", 6)
    assert [design_from_dict(r["design"]) for r in ground] == [
        neutral_design(), six, set_allele(neutral_design(), "body_scale.y", 1.5)
    ]
    assert [r["participant"] for r in dataset["environments"]["ground"]] == ["P01"] * 2 + ["synthetic-a"] * 3 + [
        "synthetic-b"
    ] * 2


def test_the_exact_format(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "designs.json"
    dataset, warnings = collect_dataset(data_dir)
    write_dataset(dataset, out)
    written = json.loads(out.read_text())
    assert warnings == []
    assert written == dataset
    assert set(written) == {"format", "format_version", "environments", "summary"}
    assert (written["format"], written["format_version"]) == ("evorobogami-designs", 1)
    assert list(written["environments"]) == ["ground", "sine", "valley"] == list(written["summary"])
    for env, records in written["environments"].items():
        assert set(written["summary"][env]) == {"participants", "simulations", "unique_designs"}
        for record in records:
            assert set(record) == {"participant", "version", "fitness", "synthetic", "design", "genome"}
            assert record["synthetic"] is record["participant"].startswith("synthetic")
            assert record["design"]["schema_version"] == 1
            assert record["genome"] == design_to_genome(design_from_dict(record["design"])).tolist()
            assert len(record["genome"]) == 53
            rerun = simulate(design_from_dict(record["design"]), env, duration_s=0.5)
            assert record["fitness"] == rerun.fitness
    assert not any(r["participant"] == "P01" for r in written["environments"]["valley"])


def test_a_corrupted_log_line_is_reported_and_the_rest_exported(tmp_path: Path, study_config) -> None:
    folder = tmp_path / "data"
    run_replay_headless(script("synthetic-c", STEPS[:1]), study_config(folder))
    log = folder / "participants" / "synthetic-c" / "events.jsonl"
    with log.open("a") as handle:
        handle.write('{"event": "simulation", "time": "x", "environment": "ground", "version": 9, "design": {}}\n')
        handle.write("garbage\n")
    dataset, warnings = collect_dataset(folder)
    assert dataset["summary"]["ground"] == {"participants": 1, "simulations": 1, "unique_designs": 1}
    assert len(warnings) == 2
    # in line order (the log is read a block at a time, each line's problem met as it is read)
    assert "line 19 (simulation event): design field 'body_scale': missing, skipped" in warnings[0]
    assert "line 20: not valid JSON" in warnings[1]


def test_export_errors(tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="does not exist"):
        export_dataset(tmp_path / "nowhere")
    with pytest.raises(StudyError, match="no participant logs in"):
        export_dataset(tmp_path)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(EVOROBOGAMI), *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_cli_export_prints_a_summary(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "designs.json"
    done = run_cli("export", "--data", str(data_dir), "--out", str(out))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].split() == ["environment", "participants", "simulations", "unique", "designs"]
    assert lines[1].split() == ["ground", "3", "9", "7"]
    assert lines[-1] == f"wrote {out}"
    assert json.loads(out.read_text())["summary"]["ground"]["unique_designs"] == 7


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--data", "{tmp}/nowhere", "--out", "{tmp}/d.json"], "data folder {tmp}/nowhere does not exist"),
        (["--data", "{tmp}", "--out", "{tmp}/d.json"], "no participant logs in {tmp}/participants"),
        (["--data", "{data}", "--out", "{tmp}/no/such/d.json"], "folder {tmp}/no/such does not exist"),
    ],
)
def test_cli_export_bad_arguments(data_dir: Path, tmp_path: Path, args: list[str], message: str) -> None:
    values = {"tmp": str(tmp_path), "data": str(data_dir)}
    done = run_cli("export", *[a.format(**values) for a in args])
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.count("\n") == 1
    assert done.stderr.startswith("evorobogami export: error: ")
    assert message.format(**values) in done.stderr
