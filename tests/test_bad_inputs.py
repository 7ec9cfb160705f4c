"""Every file and folder a user hands over: one line on stderr, exit 2, and nothing saved changes.

One table per command family (simulate, render, study/replay, export,
evolve/experiment) over a corpus of bad inputs generated here (no checked-in
binaries): not UTF-8, UTF-16 with its BOM, nested tens of thousands deep, over
the size limit (a sparse file, so nothing big is written), not JSON/TOML, a
folder, a FIFO, a device, missing; values out of range; run folders that would
be truncated. Each case asserts exit status 2, exactly one line on stderr
naming the problem, no traceback, and that every file in the data and run
folders has the same sha256 afterwards. Most cases call ``main([...])`` in this
process; a few go through a real subprocess, as a user's shell would.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from evorobogami import data_file
from evorobogami.cli import main
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import (
    ARCHIVE_FILE,
    CHECKPOINT_FILE,
    LINEAGE_FILE,
    METRICS_FILE,
    PICKLE_CHECKPOINT_FILE,
    PREVIOUS_CHECKPOINT_FILE,
    RUN_FILE,
    SEEDS_FILE,
)
from evorobogami.study.config import load_config
from evorobogami.study.protocol import StudySession
from evorobogami.study.registry import (
    ERRORS_LOG,
    PARTICIPANTS_DIR,
    REGISTRY_FILE,
    REGISTRY_LOCK,
    SESSION_LOCK,
    events_path,
)

DEMO_SCRIPT = data_file("replays", "demo.json")
HUGE_BYTES = 600 * 1024 * 1024  # over every reading limit (design 1 MB ... run files 512 MB); sparse, so free

# kind -> (what the file holds or is, a fragment the one-line message must contain)
JSON_CORPUS: dict[str, str] = {
    "random bytes": "not UTF-8",
    "utf-16 with BOM": "UTF-16 text, not UTF-8",
    "nested 50000 deep": "nested too deeply",
    "over the size limit": "over the limit",
    "empty": "not valid JSON",
    "not JSON": "not valid JSON",
    "NaN": "NaN is not a JSON number",
    "a 5000-digit number": "not valid JSON",
    "a folder": "it is a folder",
    "a FIFO": "it is a FIFO",
    "a device": "it is a device",
    "missing": "No such file or directory",
}
TOML_CORPUS: dict[str, str] = {
    "random bytes": "not UTF-8",
    "utf-16 with BOM": "UTF-16 text, not UTF-8",
    "nested 50000 deep": "nested too deeply",
    "over the size limit": "over the limit",
    "not TOML": "not valid TOML",
    "a folder": "it is a folder",
    "a FIFO": "it is a FIFO",
    "a device": "it is a device",
    "missing": "No such file or directory",
}


def bad_file(folder: Path, kind: str, suffix: str) -> Path:
    """A file (or not-a-file) of the given kind in ``folder``."""
    path = folder / f"bad{suffix}"
    toml = suffix == ".toml"
    if kind == "random bytes":
        path.write_bytes(bytes([0x80, 0xFF, 0xFE, 0x00, 0xC3, 0x28]) * 20)
    elif kind == "utf-16 with BOM":
        path.write_bytes(("seed = 1\n" if toml else '{"schema_version": 1}').encode("utf-16"))
    elif kind == "nested 50000 deep":
        path.write_text(("x = " + "[" * 50_000) if toml else "[" * 50_000)
    elif kind == "over the size limit":
        with open(path, "wb") as handle:
            handle.truncate(HUGE_BYTES)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind in ("not JSON", "not TOML"):
        path.write_text("seed = = 3\n[[[" if toml else "{'single': 'quotes'}")
    elif kind == "NaN":
        path.write_text('{"schema_version": NaN}')
    elif kind == "a 5000-digit number":
        path.write_text("1" * 5000)
    elif kind == "a folder":
        path.mkdir()
    elif kind == "a FIFO":
        os.mkfifo(path)
    elif kind == "a device":
        return Path("/dev/null")
    elif kind != "missing":
        raise AssertionError(kind)
    return path


def snapshot(*folders: Path) -> dict[str, str]:
    """relative path -> sha256 (a link: its target; else the kind) of everything under the folders.

    Links are not followed (``rglob`` does not descend into them): what they point at is watched as its own
    folder (``outside``), so a write through a link shows up there.
    """
    seen: dict[str, str] = {}
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            key = str(path.relative_to(folder.parent))
            if path.is_symlink():
                seen[key] = f"link to {os.readlink(path)}"
            elif not path.is_file():
                seen[key] = "folder" if path.is_dir() else "other"
            else:
                seen[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return seen


def assert_one_line_exit_2(run: Callable[[], tuple[int, str]], message: str, *watched: Path) -> str:
    before = snapshot(*watched)
    status, err = run()
    assert "Traceback" not in err
    assert status == 2, err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("evorobogami "), err
    assert message in lines[0], lines[0]
    assert snapshot(*watched) == before, "a file in the data or run folder changed"
    return lines[0]


def in_process(capsys: pytest.CaptureFixture[str], args: list[str]) -> Callable[[], tuple[int, str]]:
    def run() -> tuple[int, str]:
        capsys.readouterr()
        try:
            status = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's errors
            status = int(exc.code or 0)
        return status, capsys.readouterr().err

    return run


def in_subprocess(args: list[str], cwd: Path) -> Callable[[], tuple[int, str]]:
    def run() -> tuple[int, str]:
        done = subprocess.run([sys.executable, "-m", "evorobogami.cli", *map(str, args)], cwd=cwd,
                              stdin=subprocess.DEVNULL, capture_output=True,
                              text=True, timeout=120)
        return done.returncode, done.stderr

    return run


# ---------------------------------------------------------------- fixtures


@pytest.fixture()
def inputs(tmp_path: Path) -> Path:
    folder = tmp_path / "inputs"
    folder.mkdir()
    return folder


@pytest.fixture(scope="module")
def study_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder with one participant who accepted consent (a registry and a capture log)."""
    data = tmp_path_factory.mktemp("study") / "data"
    config = load_config(overrides={"data_dir": data})
    with StudySession.open(config, "P01") as session:
        session.accept_consent()
    return data


@pytest.fixture()
def data(study_data: Path, fresh_copy: Callable[[Path, str], Path]) -> Path:
    return fresh_copy(study_data, "data")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run of one iteration (6 very short simulations)."""
    out = tmp_path_factory.mktemp("runs") / "run"
    run_map_elites(RunConfig(env="ground", seed=3, iterations=1, batch_size=3, initial_population=3,
                             duration_s=0.2), out)
    return out


@pytest.fixture()
def run_dir(finished_run: Path, fresh_copy: Callable[[Path, str], Path]) -> Path:
    return fresh_copy(finished_run, "runs/run")


# ---------------------------------------------------------------- refused before the heavy imports


def test_parsing_any_command_loads_neither_dart_nor_trimesh_nor_textual() -> None:
    """A bad argument is refused in a fraction of a second: the parser and the error classes import nothing heavy."""
    code = (
        "import sys\n"
        "from evorobogami.cli import build_parser\n"
        "from evorobogami.sim import errors\n"
        "from evorobogami.render import errors\n"
        "from evorobogami.study import errors\n"
        "from evorobogami.evolution import errors\n"
        "build_parser()\n"
        "print(sorted(m for m in ('dartpy', 'trimesh', 'textual', 'pyrender', 'ribs', 'scipy') if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]", result.stdout


# ---------------------------------------------------------------- simulate and render


@pytest.mark.parametrize("kind", JSON_CORPUS)
def test_simulate_a_bad_design_file(kind: str, inputs: Path, capsys) -> None:
    design = bad_file(inputs, kind, ".json")
    assert_one_line_exit_2(in_process(capsys, ["simulate", design]), JSON_CORPUS[kind])


@pytest.mark.parametrize("kind", JSON_CORPUS)
def test_render_a_bad_design_file(kind: str, inputs: Path, tmp_path: Path, capsys) -> None:
    design = bad_file(inputs, kind, ".json")
    out = tmp_path / "pictures"
    out.mkdir()
    assert_one_line_exit_2(in_process(capsys, ["render", design, "--out", out / "x.png"]), JSON_CORPUS[kind], out)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "NEUTRAL", "--duration", "1e308"], "--duration must be in (0, 600]"),
        (["render", "NEUTRAL", "--out", "OUT/x.bmp"], "--out must end in"),
        (["render", "NEUTRAL", "--out", "OUT/missing/x.png"], "does not exist"),
    ],
)
def test_simulate_and_render_bad_options(args: list[str], message: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "pictures"
    out.mkdir()
    neutral = str(data_file("designs", "neutral.json"))
    args = [a.replace("NEUTRAL", neutral).replace("OUT", str(out)) for a in args]
    assert_one_line_exit_2(in_process(capsys, args), message, out)


# ---------------------------------------------------------------- study config, replay scripts, export


@pytest.mark.parametrize("kind", TOML_CORPUS)
def test_replay_with_a_bad_study_config(kind: str, inputs: Path, data: Path, capsys) -> None:
    config = bad_file(inputs, kind, ".toml")
    args = ["replay", DEMO_SCRIPT, "--data", data, "--config", config, "--no-preview"]
    assert_one_line_exit_2(in_process(capsys, args), TOML_CORPUS[kind], data)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("simulations_per_environment = 99999999999999999999\n", "must be a whole number in [1, 1000]"),
        ("seed = 99999999999999999999\n", "key 'seed' must be a whole number in [0, 4294967295]"),
        ("practice_time_limit_s = 1e308\n", "key 'practice_time_limit_s' must be in [0, 14400]"),
        ("min_seconds_between_simulations = 1e308\n", "key 'min_seconds_between_simulations' must be in [0, 3600]"),
        ("simulation_duration_s = 601\n", "key 'simulation_duration_s' must be in (0, 600]"),
    ],
)
def test_replay_with_a_study_config_value_out_of_range(text: str, message: str, inputs: Path, data: Path,
                                                       capsys) -> None:
    config = inputs / "study.toml"
    config.write_text(text)
    args = ["replay", DEMO_SCRIPT, "--data", data, "--config", config, "--no-preview"]
    assert_one_line_exit_2(in_process(capsys, args), message, data)


@pytest.mark.parametrize("kind", JSON_CORPUS)
def test_replay_a_bad_script(kind: str, inputs: Path, data: Path, capsys) -> None:
    script = bad_file(inputs, kind, ".json")
    assert_one_line_exit_2(in_process(capsys, ["replay", script, "--data", data, "--no-preview"]),
                           JSON_CORPUS[kind], data)


def test_study_with_a_config_that_is_not_utf8_in_a_real_process(inputs: Path, data: Path) -> None:
    config = bad_file(inputs, "random bytes", ".toml")
    args = ["study", "--config", config, "--data", data, "--participant", "P02"]
    assert_one_line_exit_2(in_subprocess(args, inputs), "not UTF-8", data)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("out is a folder", "is a folder, not a regular file"),
        ("out's folder is missing", "does not exist"),
        ("data is a file", "is not a folder"),
        ("data is missing", "does not exist"),
        ("a capture log is a FIFO", "it is a FIFO"),
    ],
)
def test_export_bad_folders(case: str, message: str, data: Path, inputs: Path, capsys) -> None:
    data_arg, out = data, inputs / "designs.json"
    if case == "out is a folder":
        out.mkdir()
    elif case == "out's folder is missing":
        out = inputs / "missing" / "designs.json"
    elif case == "data is a file":
        data_arg = inputs / "not-a-folder"
        data_arg.write_text("x")
    elif case == "a capture log is a FIFO":  # opening one would wait for a writer for ever
        log = events_path(data, "P01")
        log.unlink()
        os.mkfifo(log)
    else:
        data_arg = inputs / "missing"
    assert_one_line_exit_2(in_process(capsys, ["export", "--data", data_arg, "--out", out]), message, data)


# ---------------------------------------------------------------- evolve and experiment

EVOLVE = ["evolve", "--env", "ground", "--seed", "1", "--iterations", "1", "--batch", "2",
          "--initial-population", "3", "--duration", "0.2", "--workers", "1", "--no-progress"]


@pytest.mark.parametrize("kind", JSON_CORPUS)
def test_evolve_with_a_bad_design_dataset(kind: str, inputs: Path, tmp_path: Path, capsys) -> None:
    designs = bad_file(inputs, kind, ".json")
    runs = tmp_path / "runs"
    runs.mkdir()
    args = [*EVOLVE, "--humans", "1", "--designs", designs, "--out", runs / "new"]
    message = JSON_CORPUS[kind]
    if kind == "missing":
        message = "does not exist"
    elif kind == "a folder":
        message = "holds no .json design files"
    assert_one_line_exit_2(in_process(capsys, args), message, runs)
    assert not (runs / "new").exists()


def _damage(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("out is a file", "is a file, not a folder"),
        ("out's parent is a file", "is a file, not a folder"),
        ("checkpoints deleted", "has a run but no checkpoint; move it away or pass --restart"),
        ("both checkpoints damaged", "the previous one is unusable too"),
        ("metrics cut short", "is shorter than its checkpoint says"),
        ("run file not UTF-8", "run file"),
        ("run file nested deep", "nested too deeply"),
        ("run file of another format", "not an evolution run file"),
        ("run without --resume", "already holds a run; pass --resume"),
        ("negative iterations", "--iterations must be a whole number of at least 0"),
        ("restart and resume", "not allowed with argument"),
    ],
)
def test_evolve_refuses_a_run_folder_it_would_change(case: str, message: str, run_dir: Path, capsys) -> None:
    out, args = run_dir, ["evolve", "--out", str(run_dir), "--resume", "--iterations", "2", "--workers", "1",
                          "--no-progress"]
    if case == "out is a file":
        out = run_dir / RUN_FILE
    elif case == "out's parent is a file":
        out = run_dir / RUN_FILE / "inner"
    elif case == "checkpoints deleted":
        (run_dir / CHECKPOINT_FILE).unlink()
        (run_dir / PREVIOUS_CHECKPOINT_FILE).unlink()
    elif case == "both checkpoints damaged":
        _damage(run_dir / CHECKPOINT_FILE)
        _damage(run_dir / PREVIOUS_CHECKPOINT_FILE)
    elif case == "metrics cut short":
        os.truncate(run_dir / METRICS_FILE, 20)
    elif case == "run file not UTF-8":
        (run_dir / RUN_FILE).write_bytes(b"\xff" * 10)
    elif case == "run file nested deep":
        (run_dir / RUN_FILE).write_text("[" * 50_000)
    elif case == "run file of another format":
        (run_dir / RUN_FILE).write_text('{"format": "something-else"}')
    elif case == "run without --resume":
        args = [*EVOLVE, "--seed", "3", "--out", str(run_dir)]
    elif case == "negative iterations":
        args = [*EVOLVE, "--iterations", "-1", "--out", str(run_dir.parent / "new")]
    elif case == "restart and resume":
        args.append("--restart")
    if out != run_dir:
        args = [*EVOLVE, "--out", str(out)]
    assert_one_line_exit_2(in_process(capsys, args), message, run_dir.parent)


def test_evolve_out_is_a_file_in_a_real_process(run_dir: Path) -> None:
    args = [*EVOLVE, "--out", run_dir / ARCHIVE_FILE]
    assert_one_line_exit_2(in_subprocess(args, run_dir.parent), "is a file, not a folder", run_dir.parent)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("runs is a file", "runs folder"),
        ("report folder is a file", "report folder"),
        ("report folder under a file", "cannot make report folder"),
    ],
)
def test_analyze_bad_folders(case: str, message: str, run_dir: Path, inputs: Path, capsys) -> None:
    runs, out = run_dir.parent, inputs / "report"
    if case == "runs is a file":
        runs = run_dir / RUN_FILE
    elif case == "report folder is a file":
        out.write_text("x")
    else:
        (inputs / "file").write_text("x")
        out = inputs / "file" / "report"
    assert_one_line_exit_2(in_process(capsys, ["analyze", runs, "--out", out, "--no-gifs"]), message, run_dir.parent)


CAMPAIGN = """name = "bad"
environments = ["ground"]
conditions = ["H0"]
repeats = 1
seed = 1
iterations = 1
batch_size = 2
initial_population = 3
duration_s = 0.2
workers = 1
"""


@pytest.mark.parametrize("kind", TOML_CORPUS)
def test_experiment_with_a_bad_campaign_file(kind: str, inputs: Path, tmp_path: Path, capsys) -> None:
    config = bad_file(inputs, kind, ".toml")
    runs = tmp_path / "runs"
    runs.mkdir()
    args = ["experiment", config, "--out", runs / "c", "--no-progress"]
    assert_one_line_exit_2(in_process(capsys, args), TOML_CORPUS[kind], runs)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ('conditions = ["H40"]', "'humans' (40) is more than the initial population of 3"),
        ("iterations = -1", "'iterations' must be a whole number of at least 0"),
        ("OUT IS A FILE", "is a file, not a folder"),
    ],
)
def test_experiment_bad_settings_speak_in_its_keys(change: str, message: str, inputs: Path, tmp_path: Path,
                                                  capsys) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    out = runs / "c"
    text = CAMPAIGN
    if change == "OUT IS A FILE":
        out.write_text("x")
    else:
        key = change.split(" = ", 1)[0]
        text = "\n".join(change if line.startswith(f"{key} =") else line for line in CAMPAIGN.splitlines())
        if 'H40' in change:
            text += '\ndesigns = "designs.json"\n'
    config = inputs / "campaign.toml"
    config.write_text(text)
    line = assert_one_line_exit_2(in_process(capsys, ["experiment", config, "--out", out, "--no-progress"]),
                                  message, runs)
    assert "--" not in line.split("error:")[1]  # a campaign file's error names its keys, not the CLI's options


@pytest.mark.slow
def test_simulate_a_utf16_design_in_a_real_process(inputs: Path) -> None:
    design = bad_file(inputs, "utf-16 with BOM", ".json")
    assert_one_line_exit_2(in_subprocess(["simulate", design], inputs), "UTF-16 text, not UTF-8")


# ---------------------------------------------------------------- links, outputs over saved data, crafted files
#
# Each case below also watches a folder outside the data or run folder (``outside``): a link planted inside
# points there, and nothing in it may change.


@pytest.fixture()
def outside(tmp_path: Path) -> Path:
    folder = tmp_path / "outside"
    (folder / "sub").mkdir(parents=True)
    (folder / "target.txt").write_text("not the tool's\n")
    return folder


def _link(link: Path, target: Path) -> None:
    """Put a symbolic link at ``link`` (replacing a file there, or a folder moved into ``target``'s place)."""
    if link.is_dir() and not link.is_symlink():
        shutil.move(link, target)
    elif link.exists():
        link.unlink()
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target)


DATA_LINKS = {
    # where the link is -> where it points (OUT: the outside folder)
    f"{PARTICIPANTS_DIR}/demo/events.jsonl": "OUT/target.txt",
    f"{PARTICIPANTS_DIR}/demo/{SESSION_LOCK}": "OUT/target.txt",
    f"{PARTICIPANTS_DIR}/demo": "OUT/sub",
    PARTICIPANTS_DIR: "OUT/moved",
    REGISTRY_FILE: "OUT/target.txt",
    REGISTRY_LOCK: "OUT/target.txt",
    ERRORS_LOG: "OUT/target.txt",
}


@pytest.mark.slow
@pytest.mark.parametrize("where", DATA_LINKS)
def test_replay_refuses_a_link_in_the_data_folder(where: str, data: Path, outside: Path, capsys) -> None:
    if where == f"{PARTICIPANTS_DIR}/demo/{SESSION_LOCK}":
        (data / PARTICIPANTS_DIR / "demo").mkdir()
    target = Path(DATA_LINKS[where].replace("OUT", str(outside)))
    _link(data / where, target)
    args = ["replay", DEMO_SCRIPT, "--data", data, "--no-preview"]
    assert_one_line_exit_2(in_process(capsys, args), "is a symbolic link", data, outside)


@pytest.mark.parametrize("lock", [REGISTRY_LOCK, f"{PARTICIPANTS_DIR}/demo/{SESSION_LOCK}"])
def test_replay_refuses_a_lock_path_that_is_a_folder(lock: str, data: Path, capsys) -> None:
    (data / lock).unlink(missing_ok=True)
    (data / lock).mkdir(parents=True)  # a registry.lock folder made a replay hang (the error went to errors.log)
    args = ["replay", DEMO_SCRIPT, "--data", data, "--no-preview"]
    assert_one_line_exit_2(in_process(capsys, args), "is a folder, not a file", data)


@pytest.mark.parametrize("case", ["log links outside", "log links to another participant's", "participants links"])
def test_export_refuses_a_link_in_the_data_folder(case: str, data: Path, outside: Path, inputs: Path,
                                                  capsys) -> None:
    log = events_path(data, "P01")
    if case == "log links outside":
        shutil.copy(log, outside / "events.jsonl")
        _link(log, outside / "events.jsonl")
    elif case == "log links to another participant's":  # p2 -> ../P01: P01's simulations would count twice
        (data / PARTICIPANTS_DIR / "p2").mkdir()
        (data / PARTICIPANTS_DIR / "p2" / "events.jsonl").symlink_to(Path("..") / "P01" / "events.jsonl")
    else:
        _link(data / PARTICIPANTS_DIR, outside / "moved")
    args = ["export", "--data", data, "--out", inputs / "designs.json"]
    assert_one_line_exit_2(in_process(capsys, args), "is a symbolic link", data, outside, inputs)


def test_the_monitor_warns_of_a_linked_log_and_reads_nothing_through_it(data: Path, capsys) -> None:
    (data / PARTICIPANTS_DIR / "p2").mkdir()
    (data / PARTICIPANTS_DIR / "p2" / "events.jsonl").symlink_to(Path("..") / "P01" / "events.jsonl")
    assert main(["monitor", "--data", str(data), "--json"]) == 0
    import json

    rows = {row["participant"]: row for row in json.loads(capsys.readouterr().out)["participants"]}
    assert rows["p2"]["number"] is None and rows["p2"]["stage"] == "not started"
    assert any("symbolic link" in warning for warning in rows["p2"]["warnings"])
    assert rows["P01"]["number"] == 1


def test_the_errors_log_is_never_written_through_a_link(data: Path, outside: Path) -> None:
    from evorobogami.tui.app import write_error_log

    _link(data / ERRORS_LOG, outside / "target.txt")
    before = snapshot(data, outside)
    write_error_log(load_config(overrides={"data_dir": data}), RuntimeError("boom"), "P01")
    assert snapshot(data, outside) == before


RUN_LINKS = (RUN_FILE, SEEDS_FILE, METRICS_FILE, CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE, ARCHIVE_FILE, LINEAGE_FILE)


@pytest.mark.parametrize("name", RUN_LINKS)
def test_evolve_resume_refuses_a_link_in_the_run_folder(name: str, run_dir: Path, outside: Path, capsys) -> None:
    shutil.copy(run_dir / name, outside / name)
    _link(run_dir / name, outside / name)
    args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    assert_one_line_exit_2(in_process(capsys, args), "is a symbolic link", run_dir.parent, outside)


@pytest.mark.parametrize("name", [RUN_FILE, METRICS_FILE, ARCHIVE_FILE, LINEAGE_FILE, "the run folder"])
def test_analyze_refuses_a_link_in_the_run_folder(name: str, run_dir: Path, outside: Path, inputs: Path,
                                                  capsys) -> None:
    if name == "the run folder":
        _link(run_dir, outside / "moved")
    else:
        shutil.copy(run_dir / name, outside / name)
        _link(run_dir / name, outside / name)
    args = ["analyze", run_dir.parent, "--out", inputs / "report", "--no-gifs"]
    message = "is a symbolic link" if name != "the run folder" else "holds no finished runs"
    assert_one_line_exit_2(in_process(capsys, args), message, run_dir.parent, outside, inputs)


@pytest.mark.parametrize(
    ("command", "out"),
    [
        ("export", f"DATA/{PARTICIPANTS_DIR}/P01/events.jsonl"),
        ("export", f"DATA/{REGISTRY_FILE}"),
        ("export", "DATA/designs.json"),
        ("export", f"RUN/{ARCHIVE_FILE}"),
        ("export", f"RUN/{CHECKPOINT_FILE}"),
        ("export", "COPY"),  # a capture log copied elsewhere: known by its content
        ("render", "RUN/elite.png"),
        ("render", "COPY"),
        ("analyze", "RUN/report"),
        ("analyze", "DATA/report"),
        ("analyze-study", "DATA/report"),
        ("analyze-study", "RUN"),
    ],
)
def test_an_output_aimed_at_saved_data_is_refused_without_force(command: str, out: str, data: Path, run_dir: Path,
                                                                inputs: Path, capsys) -> None:
    copy = inputs / "kept.log"
    shutil.copy(events_path(data, "P01"), copy)
    target = out.replace("DATA", str(data)).replace("RUN", str(run_dir)).replace("COPY", str(copy))
    if command == "render":
        target = target if target.endswith(".png") else str(copy.with_suffix(".png"))
        if "COPY" in out:
            shutil.copy(events_path(data, "P01"), target)
        args = ["render", data_file("designs", "neutral.json"), "--out", target]
    elif command == "export":
        args = ["export", "--data", data, "--out", target]
    elif command == "analyze":
        args = ["analyze", run_dir.parent, "--out", target, "--no-gifs"]
    else:
        args = ["analyze-study", "--data", data, "--out", target]
    message = "holds data this tool saved" if "COPY" in out else "whose files are data of record"
    line = assert_one_line_exit_2(in_process(capsys, args), message, data, run_dir.parent, inputs)
    assert "--force" in line


def test_export_with_force_writes_inside_the_data_folder(data: Path, capsys) -> None:
    assert main(["export", "--data", str(data), "--out", str(data / "designs.json"), "--force"]) == 0
    assert (data / "designs.json").is_file()


# ---------------------------------------------------------------- checkpoints that would run code


def _crafted_pickle(marker: Path) -> bytes:
    """A version-2 checkpoint, header and sha256 right, whose pickle writes ``marker`` when it is loaded."""
    import pickle

    class Exploit:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (os.system, (f"touch {marker}",))

    payload = pickle.dumps({"format": "evorobogami-checkpoint", "format_version": 2, "archive": Exploit()})
    return f"evorobogami-checkpoint 2 {len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode() + payload


@pytest.mark.slow
@pytest.mark.parametrize("where", ["as checkpoint.pkl, the only checkpoint", "as the last checkpoint",
                                   "as a bare pickle"])
def test_a_crafted_pickle_checkpoint_never_runs(where: str, run_dir: Path, outside: Path, capsys) -> None:
    marker = outside / "marker"
    crafted = _crafted_pickle(marker)
    if where == "as checkpoint.pkl, the only checkpoint":
        (run_dir / CHECKPOINT_FILE).unlink()
        (run_dir / PREVIOUS_CHECKPOINT_FILE).unlink()
        (run_dir / PICKLE_CHECKPOINT_FILE).write_bytes(crafted)
    elif where == "as the last checkpoint":  # the previous one is fine: no quiet fall-back to it either
        (run_dir / CHECKPOINT_FILE).write_bytes(crafted)
    else:
        (run_dir / CHECKPOINT_FILE).write_bytes(crafted.partition(b"\n")[2])
    for args in (["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"],
                 ["analyze", run_dir.parent, "--out", outside / "report", "--no-gifs", "--force"]):
        if args[0] == "analyze":
            assert in_process(capsys, args)()[0] == 0  # analysis reads no checkpoint at all
            shutil.rmtree(outside / "report")
            continue
        line = assert_one_line_exit_2(in_process(capsys, args), "--trust-pickle", run_dir.parent, outside)
        assert "pickle" in line and "can run any code" in line
    assert not marker.exists()


# ---------------------------------------------------------------- edited run files


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("seed changed in run.json", "but the checkpoint was made with seed=3"),
        ("batch changed in run.json", "but the checkpoint was made with batch_size=3"),
        ("a metrics cell is abc", "not a number"),
        ("a metrics row has a field too many", "fields, not"),
        ("a lineage operator is unknown", "is not one of"),
        ("a lineage id is abc", "invalid literal"),
    ],
)
def test_evolve_resume_refuses_edited_run_files(case: str, message: str, run_dir: Path, capsys) -> None:
    import json

    if "run.json" in case:
        document = json.loads((run_dir / RUN_FILE).read_text())
        key, value = ("seed", 4) if "seed" in case else ("batch_size", 5)
        document["config"][key] = value
        (run_dir / RUN_FILE).write_text(json.dumps(document))
    elif "metrics" in case:
        lines = (run_dir / METRICS_FILE).read_text().split("\n")
        cells = lines[1].split(",")
        if "abc" in case:
            cells[3] = "abc"[:len(cells[3])].ljust(len(cells[3]), "c")  # as long as before: only its content is wrong
        else:
            cells.append("1")
        lines[1] = ",".join(cells)
        (run_dir / METRICS_FILE).write_text("\n".join(lines))
    else:
        lines = (run_dir / LINEAGE_FILE).read_text().split("\n")
        cells = lines[1].split(",")
        if "operator" in case:
            cells[3] = "z" * len(cells[3])  # as long as before, so the file is the length its checkpoint says
        else:
            cells[0] = "a" * len(cells[0])
        lines[1] = ",".join(cells)
        (run_dir / LINEAGE_FILE).write_text("\n".join(lines))
    args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    assert_one_line_exit_2(in_process(capsys, args), message, run_dir.parent)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("a 10 MB field in metrics.csv", "not a CSV row"),
        ("a 10 MB field in lineage.csv", "not a CSV row"),
        ("elites is a string", "'elites' is str, not a list"),
        ("an elite's cell is a string", "'cell' 'x' is not a cell"),
        ("an elite's cell is off the grid", "is not a cell of the 20x20 grid"),
        ("an elite's fitness is high", "'fitness' 'high' is not a number"),
        ("a metrics cell is abc", "not a number"),
    ],
)
def test_analyze_names_a_damaged_run_file(case: str, message: str, run_dir: Path, inputs: Path, capsys) -> None:
    import json

    if "10 MB" in case:
        name = METRICS_FILE if "metrics" in case else LINEAGE_FILE
        with open(run_dir / name, "a") as handle:
            handle.write('"' + "x" * 10_000_000 + '"\n')
    elif case == "a metrics cell is abc":
        lines = (run_dir / METRICS_FILE).read_text().split("\n")
        lines[1] = "abc" + lines[1][1:]
        (run_dir / METRICS_FILE).write_text("\n".join(lines))
    else:
        document = json.loads((run_dir / ARCHIVE_FILE).read_text())
        if "elites" in case:
            document["elites"] = "x"
        elif "string" in case:
            document["elites"][0]["cell"] = "x"
        elif "off the grid" in case:
            document["elites"][0]["cell"] = [20, 0]
        else:
            document["elites"][0]["fitness"] = "high"
        (run_dir / ARCHIVE_FILE).write_text(json.dumps(document))
    args = ["analyze", run_dir.parent, "--out", inputs / "report", "--no-gifs"]
    assert_one_line_exit_2(in_process(capsys, args), message, run_dir.parent)


# ---------------------------------------------------------------- numeric extremes of every flag

HUGE = str(10**20)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        *[(["serve", "--port", port], "--port must be in [0, 65535]") for port in ("-1", "65536", HUGE)],
        (["serve", "--host", "0.0.0.0"], "is not a loopback address"),
        (["serve", "--host", "no-such-host.invalid", "--public", "--public-url", "https://study.example.org",
          "--port", "0"],
         "cannot listen on no-such-host.invalid:0"),
        (["serve", "--data", "FILE"], "is not a folder"),
        *[([*EVOLVE, "--workers", n, "--out", "RUNS/new"], "--workers must be in [1, 4096]") for n in ("0", HUGE)],
        (["experiment", "CAMPAIGN", "--workers", HUGE, "--out", "RUNS/c"], "--workers must be in [1, 4096]"),
        *[(["monitor", "--data", "DATA", "--interval", v], "--interval must be in [0.1, 3600]")
          for v in ("1e-300", "0", "nan", "1e300", "-1")],
        *[(["bench", "--repeats", n], "--repeats must be in [1, 1000]") for n in ("0", HUGE)],
        *[(["render", "NEUTRAL", "--out", "RUNS/x.gif", "--speedup", v, "--duration", "1"], "too many")
          for v in ("1e-10", "1e-300")],
        (["render", "NEUTRAL", "--out", "RUNS/x.gif", "--fps", "1e300"], "fps must be in (0, 50]"),
        (["render", "NEUTRAL", "--out", "RUNS/x.png", "--width", HUGE], "image size must be between"),
        *[(["analyze", "RUNS", "--out", "RUNS/../report", "--skip-iterations", v], "--skip-iterations must be in")
          for v in ("-1", HUGE)],
        (["replay", DEMO_SCRIPT, "--data", "DATA", "--step-timeout", "1e308"], "--step-timeout must be in"),
        (["simulate", "NEUTRAL", "--duration", "-1"], "--duration must be in (0, 600]"),
        ([*EVOLVE, "--iterations", HUGE, "--out", "RUNS/new"], "--iterations must be a whole number of at most"),
        ([*EVOLVE, "--batch", HUGE, "--out", "RUNS/new"], "--batch must be a whole number of at most"),
        ([*EVOLVE, "--duration", "1e308", "--out", "RUNS/new"], "--duration must be in (0, 600]"),
    ],
)
def test_numeric_extremes_are_one_line(args: list[str], message: str, data: Path, tmp_path: Path,
                                       inputs: Path, capsys) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    (inputs / "campaign.toml").write_text(CAMPAIGN)
    (inputs / "file").write_text("x")
    replace = {"RUNS": str(runs), "DATA": str(data), "CAMPAIGN": str(inputs / "campaign.toml"),
               "FILE": str(inputs / "file"), "NEUTRAL": str(data_file("designs", "neutral.json"))}
    args = [replace.get(a, a) if a in replace else a for a in map(str, args)]
    args = [a.replace("RUNS/", f"{runs}/") for a in args]
    assert_one_line_exit_2(in_process(capsys, args), message, data, runs)
    assert sorted(runs.iterdir()) == []


def test_serve_names_a_port_in_use(data: Path, capsys) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        args = ["serve", "--data", data, "--port", port]
        assert_one_line_exit_2(in_process(capsys, args), f"cannot listen on 127.0.0.1:{port}", data)


@pytest.mark.slow
def test_serve_with_port_0_prints_the_port_it_took_and_public_warns(data: Path, tmp_path: Path) -> None:
    """A real `serve` process: the port it prints is listening; --public says anyone can take part."""
    import socket

    process = subprocess.Popen([sys.executable, "-m", "evorobogami.cli", "serve", "--data", str(data), "--port", "0",
                                "--host", "0.0.0.0", "--public", "--public-url", "https://study.example.org"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, cwd=tmp_path)
    try:
        warning = process.stderr.readline()  # type: ignore[union-attr]
        line = process.stdout.readline()  # type: ignore[union-attr]
        assert "anyone who can reach this port can take part" in warning
        port = int(line.split("listening on 0.0.0.0:")[1].split(";")[0])
        assert port > 0
        with socket.create_connection(("127.0.0.1", port), timeout=10):
            pass
    finally:
        process.terminate()
        process.wait(timeout=30)


# ---------------------------------------------------------------- a full disk and a read-only folder


@pytest.fixture()
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs of its own (a real full disk, ENOSPC from the kernel); skipped where it cannot be mounted."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(disk: Path) -> Path:
    """Fill ``disk`` to the last byte with one file, returned (remove it to free the space)."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        for size in (65536, 1):  # big blocks, then byte by byte for the last one
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    return filler


def test_evolve_resume_on_a_full_disk_names_the_file_and_the_folder_still_resumes(finished_run: Path,
                                                                                  small_disk: Path, capsys) -> None:
    run = small_disk / "run"
    shutil.copytree(finished_run, run)
    filler = _fill(small_disk)
    args = ["evolve", "--out", run, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    line = assert_one_line_exit_2(in_process(capsys, args), "No space left on device", run)
    assert str(run) in line
    filler.unlink()
    assert in_process(capsys, args)()[0] == 0  # nothing was half-written: the same folder resumes


@pytest.mark.parametrize("command", ["export", "render", "analyze", "experiment"])
def test_outputs_on_a_full_disk_are_one_line_and_leave_no_partial_file(command: str, data: Path, run_dir: Path,
                                                                        inputs: Path, small_disk: Path,
                                                                        capsys) -> None:
    out = small_disk / "out"
    out.mkdir()
    (inputs / "campaign.toml").write_text(CAMPAIGN)
    args = {
        "export": ["export", "--data", data, "--out", out / "designs.json"],
        "render": ["render", data_file("designs", "neutral.json"), "--out", out / "x.png"],
        "analyze": ["analyze", run_dir.parent, "--out", out / "report", "--no-gifs"],
        "experiment": ["experiment", inputs / "campaign.toml", "--out", out / "c", "--no-progress"],
    }[command]
    _fill(small_disk)
    assert_one_line_exit_2(in_process(capsys, args), "No space left on device", data, run_dir.parent)
    # no 0-byte outputs (a writer's lock file, campaign.lock, is empty once its holder has gone: not an output)
    left = [p for p in out.rglob("*") if p.is_file() and p.suffix != ".lock"]
    assert all(p.stat().st_size > 0 for p in left), left
    if command in ("export", "render"):
        assert left == []


@pytest.mark.parametrize("again", ["--resume", "--restart"])
def test_evolve_again_in_a_read_only_folder_names_the_file(again: str, finished_run: Path, small_disk: Path,
                                                          capsys) -> None:
    run = small_disk / "run"
    shutil.copytree(finished_run, run)
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    args = ["evolve", "--out", run, again, "--iterations", "2", "--workers", "1", "--no-progress"]
    line = assert_one_line_exit_2(in_process(capsys, args), "Read-only file system", run)
    assert str(run) in line


def test_a_full_disk_mid_session_tells_the_participant_without_paths_and_the_monitor_warns(small_disk: Path,
                                                                                          capsys) -> None:
    from evorobogami.study.errors import StorageError

    data = small_disk / "data"
    config = load_config(overrides={"data_dir": data})
    with StudySession.open(config, "P01") as session:
        session.accept_consent()
        log = events_path(data, "P01")
        # Blank lines (skipped by every reader) up to a page boundary: tmpfs would still fit the next event in the
        # log's last page, and the point is the write that finds no room.
        with open(log, "ab") as handle:
            handle.write(b"\n" * (-log.stat().st_size % 4096))
        kept = log.read_bytes()
        filler = _fill(small_disk)
        with pytest.raises(StorageError) as caught:
            session.finish_tutorial()
    assert str(log) in str(caught.value) and "No space left on device" in str(caught.value)
    assert "/" not in caught.value.participant_message and "experimenter" in caught.value.participant_message
    assert log.read_bytes().startswith(kept)  # every complete line is still there
    assert main(["monitor", "--data", str(data), "--once"]) == 0
    assert "KB free" in capsys.readouterr().out
    filler.unlink()
    with StudySession.open(config, "P01") as session:  # and the participant resumes where they were
        session.finish_tutorial()


def test_a_version_3_checkpoint_holding_an_object_array_is_never_unpickled(run_dir: Path, outside: Path,
                                                                          capsys) -> None:
    """An .npz member may hold a pickle (an object array): loaded with allow_pickle=False it is refused."""
    import io

    import numpy as np

    marker = outside / "marker"

    class Exploit:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (os.system, (f"touch {marker}",))

    buffer = io.BytesIO()
    np.savez(buffer, document=np.array([Exploit()], dtype=object))
    payload = buffer.getvalue()
    assert b"system" in payload  # the member really is a pickle naming os.system
    crafted = f"evorobogami-checkpoint 3 {len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode() + payload
    for name in (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE):
        (run_dir / name).write_bytes(crafted)
    args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    assert_one_line_exit_2(in_process(capsys, args), "damaged checkpoint", run_dir.parent, outside)
    assert not marker.exists()


# ---------------------------------------------------------------- special files as outputs and locks
#
# A device or a FIFO where an output belongs is never replaced by a file nor written into (`export --out
# /dev/full` as root used to leave a JSON file where the device had been), --force or not; a lock file that is
# not a regular file is never used as a lock (a FIFO opened to take it could wait for ever).


def _special(kind: str, inputs: Path, name: str) -> Path:
    """A FIFO named ``name`` in ``inputs``, or a link named ``name`` to the device /dev/null."""
    path = inputs / name
    if kind == "FIFO":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/null")
    return path


@pytest.mark.parametrize("kind", ["FIFO", "device"])
@pytest.mark.parametrize("command", ["export", "export --force", "render", "evolve", "experiment", "analyze",
                                     "analyze-study"])
def test_an_output_that_is_a_device_or_a_fifo_is_refused(command: str, kind: str, data: Path, run_dir: Path,
                                                         inputs: Path, capsys) -> None:
    (inputs / "campaign.toml").write_text(CAMPAIGN)
    out = _special(kind, inputs, "out.png" if command == "render" else "out")
    args = {
        "export": ["export", "--data", data, "--out", out],
        "export --force": ["export", "--data", data, "--out", out, "--force"],
        "render": ["render", data_file("designs", "neutral.json"), "--out", out],
        "evolve": [*EVOLVE, "--out", out],
        "experiment": ["experiment", inputs / "campaign.toml", "--out", out, "--no-progress"],
        "analyze": ["analyze", run_dir.parent, "--out", out, "--no-gifs"],
        "analyze-study": ["analyze-study", "--data", data, "--out", out],
    }[command]
    message = "is a FIFO" if kind == "FIFO" else "is a device"
    assert_one_line_exit_2(in_process(capsys, args), message, data, run_dir.parent, inputs)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert stat.S_ISFIFO(os.lstat(out).st_mode) if kind == "FIFO" else out.is_symlink()


def test_export_to_dev_full_itself_is_refused_and_the_device_stays(data: Path, capsys) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    args = ["export", "--data", data, "--out", "/dev/full", "--force"]
    assert_one_line_exit_2(in_process(capsys, args), "is a device", data)
    assert stat.S_ISCHR(os.lstat("/dev/full").st_mode)


@pytest.mark.parametrize("where", ["run.lock", "campaign.lock"])
def test_a_writer_lock_that_is_a_fifo_is_refused(where: str, run_dir: Path, inputs: Path, tmp_path: Path,
                                                 capsys) -> None:
    if where == "run.lock":
        (run_dir / where).unlink(missing_ok=True)
        os.mkfifo(run_dir / where)
        args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
        watched = run_dir.parent
    else:
        (inputs / "campaign.toml").write_text(CAMPAIGN)
        runs = tmp_path / "campaign"
        runs.mkdir()
        os.mkfifo(runs / where)
        args = ["experiment", inputs / "campaign.toml", "--out", runs, "--no-progress"]
        watched = runs
    assert_one_line_exit_2(in_process(capsys, args), "is a FIFO (named pipe), not a file", watched)


@pytest.mark.parametrize("where", [f"{PARTICIPANTS_DIR}/demo/{SESSION_LOCK}", REGISTRY_LOCK])
def test_a_study_lock_that_is_a_fifo_is_never_used_as_a_lock(where: str, data: Path, capsys) -> None:
    (data / where).parent.mkdir(parents=True, exist_ok=True)
    (data / where).unlink(missing_ok=True)
    os.mkfifo(data / where)
    args = ["replay", DEMO_SCRIPT, "--data", data, "--no-preview"]
    assert_one_line_exit_2(in_process(capsys, args), "is a FIFO (named pipe), not a file", data)


@pytest.mark.parametrize("kind", ["a folder", "a FIFO"])
def test_replay_with_a_registry_that_is_not_a_file_is_one_line_at_once(kind: str, data: Path, capsys) -> None:
    """It used to hang past 300 s (the app waited for a screen), and its message said "capture log"."""
    (data / REGISTRY_FILE).unlink()
    if kind == "a folder":
        (data / REGISTRY_FILE).mkdir()
    else:
        os.mkfifo(data / REGISTRY_FILE)
    started = time.monotonic()
    line = assert_one_line_exit_2(in_process(capsys, ["replay", DEMO_SCRIPT, "--data", data, "--no-preview"]),
                                  f"registry {data / REGISTRY_FILE} is {kind}", data)
    assert "capture log" not in line
    assert time.monotonic() - started < 60


def test_monitor_with_participants_a_file_says_so(data: Path, capsys) -> None:
    shutil.rmtree(data / PARTICIPANTS_DIR)
    (data / PARTICIPANTS_DIR).write_text("not a folder\n")
    assert_one_line_exit_2(in_process(capsys, ["monitor", "--data", data, "--once"]),
                           "is a file, not the participants' folder", data)


# ---------------------------------------------------------------- saved data never overwritten


def _long_first_line_log(path: Path) -> Path:
    """A capture log whose first line (a session start with a long consent text) is far past 4 KB."""
    first = {"event": "session_start", "time": "2026-01-01T00:00:00+00:00", "consent_text": "I agree. " * 2000}
    second = {"event": "consent", "time": "2026-01-01T00:00:01+00:00"}
    path.write_text(json.dumps(first) + "\n" + json.dumps(second) + "\n")
    assert path.read_bytes().index(b"\n") > 4096
    return path


@pytest.mark.parametrize("saved", ["a capture log with a 17 KB first line", METRICS_FILE, SEEDS_FILE, LINEAGE_FILE])
@pytest.mark.parametrize("command", ["export", "render"])
def test_saved_data_under_another_name_is_not_overwritten(saved: str, command: str, data: Path, run_dir: Path,
                                                          inputs: Path, capsys) -> None:
    copy = inputs / ("kept.png" if command == "render" else "kept.json")
    if saved in (METRICS_FILE, SEEDS_FILE, LINEAGE_FILE):
        shutil.copy(run_dir / saved, copy)
    else:
        _long_first_line_log(copy)
    args = (["export", "--data", data, "--out", copy] if command == "export"
            else ["render", data_file("designs", "neutral.json"), "--out", copy])
    assert_one_line_exit_2(in_process(capsys, args), "holds data this tool saved", data, run_dir.parent, inputs)


@pytest.mark.parametrize(
    ("command", "out", "message"),
    [
        ("evolve", "DATA/runs/r1", "inside the study data folder"),
        ("evolve", f"DATA/{PARTICIPANTS_DIR}/P01/run", "inside the participant's folder"),
        ("evolve", "COPY/run", "inside the participant's folder"),  # a participant's folder copied elsewhere
        ("evolve", "LINK/run", "inside the study data folder"),  # through a link to the data folder
        ("experiment", "DATA/campaign", "inside the study data folder"),
        ("experiment", f"DATA/{PARTICIPANTS_DIR}/P01", "inside the participant's folder"),
        ("export", "LINK/designs.json", "inside the study data folder"),
        ("export", f"LINK/{PARTICIPANTS_DIR}/P01/x.json", "inside the participant's folder"),
        ("analyze-study", "LINK/report", "inside the study data folder"),
    ],
)
def test_outputs_never_land_in_a_study_folder_without_force(command: str, out: str, message: str, data: Path,
                                                            run_dir: Path, inputs: Path, capsys) -> None:
    copy = inputs / "copied-participant"
    copy.mkdir()
    shutil.copy(events_path(data, "P01"), copy / "events.jsonl")
    (inputs / "link").symlink_to(data)
    (inputs / "campaign.toml").write_text(CAMPAIGN)
    target = out.replace("DATA", str(data)).replace("COPY", str(copy)).replace("LINK", str(inputs / "link"))
    args = {
        "evolve": [*EVOLVE, "--out", target],
        "experiment": ["experiment", inputs / "campaign.toml", "--out", target, "--no-progress"],
        "export": ["export", "--data", data, "--out", target],
        "analyze-study": ["analyze-study", "--data", data, "--out", target],
    }[command]
    line = assert_one_line_exit_2(in_process(capsys, args), message, data, inputs)
    assert "--force" in line


@pytest.mark.parametrize("inside", ["figures", "tables"])
@pytest.mark.parametrize("command", ["analyze", "analyze-study"])
def test_a_report_is_never_written_through_a_link_inside_its_folder(command: str, inside: str, data: Path,
                                                                    run_dir: Path, inputs: Path, outside: Path,
                                                                    capsys) -> None:
    report = inputs / "report"
    report.mkdir()
    (report / inside).symlink_to(outside / "sub")
    args = (["analyze", run_dir.parent, "--out", report, "--no-gifs"] if command == "analyze"
            else ["analyze-study", "--data", data, "--out", report])
    assert_one_line_exit_2(in_process(capsys, args), "is a symbolic link", data, run_dir.parent, outside, inputs)


# ---------------------------------------------------------------- tracebacks and hangs left


def _edit_checkpoint(path: Path, change: Callable[[dict], None]) -> None:
    """Rewrite a version-3 checkpoint with ``change`` applied to its document, the checksum recomputed."""
    import io

    import numpy as np

    data = path.read_bytes()
    _header, _, payload = data.partition(b"\n")
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    document = json.loads(arrays["document"].tobytes())
    change(document)
    arrays["document"] = np.frombuffer(json.dumps(document).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    payload = buffer.getvalue()
    path.write_bytes(f"evorobogami-checkpoint 3 {len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode()
                     + payload)


def _huge_generator_state(document: dict) -> None:
    document["rng_state"]["state"]["state"] = 2**200  # numpy: OverflowError, not a ValueError


def test_an_edited_generator_state_in_both_checkpoints_is_one_line(run_dir: Path, capsys) -> None:
    for name in (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE):
        _edit_checkpoint(run_dir / name, _huge_generator_state)
    args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    assert_one_line_exit_2(in_process(capsys, args), "damaged checkpoint (bad field", run_dir.parent)


def test_an_edited_generator_state_in_the_last_checkpoint_falls_back_to_the_previous(run_dir: Path,
                                                                                    finished_run: Path,
                                                                                    tmp_path: Path, capsys) -> None:
    _edit_checkpoint(run_dir / CHECKPOINT_FILE, _huge_generator_state)
    args = ["evolve", "--out", run_dir, "--resume", "--iterations", "2", "--workers", "1", "--no-progress"]
    assert main([str(a) for a in args]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "resuming from checkpoint.previous.ckpt instead" in err
    untouched = tmp_path / "untouched"
    shutil.copytree(finished_run, untouched)
    assert main(["evolve", "--out", str(untouched), "--resume", "--iterations", "2", "--workers", "1",
                 "--no-progress"]) == 0
    assert (run_dir / ARCHIVE_FILE).read_bytes() == (untouched / ARCHIVE_FILE).read_bytes()  # redone bit for bit


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["render", "NEUTRAL", "--out", "INPUTS/x.gif", "--fps", "0.001"], "--fps must be at least 0.01"),
        (["replay", DEMO_SCRIPT, "--data", "DATA", "--step-timeout", "1e-300"], "--step-timeout must be at least 1"),
        (["replay", DEMO_SCRIPT, "--data", "DATA", "--step-timeout", "0.5"], "--step-timeout must be at least 1"),
    ],
)
def test_tiny_rates_and_timeouts_are_one_line(args: list[str], message: str, data: Path, inputs: Path,
                                              capsys) -> None:
    replace = {"NEUTRAL": str(data_file("designs", "neutral.json")), "DATA": str(data)}
    args = [replace.get(a, a).replace("INPUTS", str(inputs)) for a in map(str, args)]
    before = sorted(p.name for p in data.iterdir())
    assert_one_line_exit_2(in_process(capsys, args), message, data, inputs)
    assert sorted(p.name for p in data.iterdir()) == before  # no errors.log either
    assert sorted(inputs.iterdir()) == []


# ---------------------------------------------------------------- refused before the heavy imports


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([*EVOLVE, "--duration", "0", "--out", "RUNS/new"], "--duration must be in (0, 600]"),
        ([*EVOLVE, "--seed", "-1", "--out", "RUNS/new"], "--seed must be a whole number of at least 0"),
        (["experiment", "UTF16", "--out", "RUNS/c"], "UTF-16 text, not UTF-8"),
        (["analyze", "RUNS", "--out", "RUNS/../report", "--skip-iterations", "-1"], "--skip-iterations must be in"),
    ],
)
def test_refusals_come_before_pyribs_scikit_learn_and_dart_are_imported(args: list[str], message: str,
                                                                       inputs: Path, tmp_path: Path) -> None:
    """In a real process: the refusal's line, and none of the heavy modules in sys.modules when it is printed."""
    runs = tmp_path / "runs"
    runs.mkdir()
    (inputs / "campaign.toml").write_bytes(CAMPAIGN.encode("utf-16"))
    args = [a.replace("RUNS", str(runs)).replace("UTF16", str(inputs / "campaign.toml")) for a in map(str, args)]
    code = (
        "import sys\n"
        "from evorobogami.cli import main\n"
        f"status = main({args!r})\n"
        "heavy = sorted(m for m in ('ribs', 'sklearn', 'dartpy', 'numba', 'matplotlib') if m in sys.modules)\n"
        "print(status, heavy)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.stdout.strip() == "2 []", (done.stdout, done.stderr)
    lines = done.stderr.strip().split("\n")
    assert len(lines) == 1 and message in lines[0], done.stderr
