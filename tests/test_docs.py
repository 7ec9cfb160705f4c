"""The documentation says what the code does: its commands parse, its runnable blocks run, its reference is complete.

- Every ``evorobogami ...`` line in a shell block of README.md or docs/ is
  parsed by the CLI's real argparse parser (nothing is run).
- Blocks marked ``<!-- runnable -->`` (the line before the fence) run the way a
  user runs them: a page's runnable blocks one after another in one bash
  session, in a temporary folder laid out as a fresh clone (the tracked files
  and the set-up's ``.venv``), with nothing on PATH that the page does not put
  there (a block must ``source .venv/bin/activate`` or use
  ``bash scripts/run.sh``). A ``python`` block runs as ``python`` in that
  session; a block marked ``<!-- runnable: NAME -->`` is saved as NAME (a file
  the page says to save); a ``text`` block after ``<!-- output -->`` is what the
  block before it prints, exactly (scripts/doc_session.py makes the session).
- The generated reference (docs/hooks/reference.py) lists every subcommand with
  every option, every study config key and every capture-log event kind.
- The front page is at most 200 lines and its links and pictures exist; no page
  reads as a work log; ``--version``, CHANGELOG.md and CITATION.cff agree.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import importlib.util
import itertools
import os
import re
import shlex
import signal
import subprocess
import sys
import tomllib
from dataclasses import fields
from pathlib import Path
from types import ModuleType

import pytest
import yaml

from evorobogami.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
SHELL_LANGUAGES = {"bash", "sh", "shell", "console", ""}
WORK_LOG = re.compile(r"\bissue \d+|\(issue|this session|measured in issue|\bPR #?\d+", re.IGNORECASE)


def _reference() -> ModuleType:
    spec = importlib.util.spec_from_file_location("docs_reference", DOCS / "hooks" / "reference.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


reference = _reference()


def _doc_session() -> ModuleType:
    """scripts/doc_session.py: the page's blocks and its runnable ones as a bash session (figures.sh uses it too)."""
    spec = importlib.util.spec_from_file_location("doc_session", ROOT / "scripts" / "doc_session.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


doc_session = _doc_session()
Block = doc_session.Block
code_blocks = doc_session.code_blocks
page_session = doc_session.page_session


def doc_files() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md"))]


def shell_commands(block: Block) -> list[list[str]]:
    """The ``evorobogami`` command lines of a shell block, as argument lists (continuations joined, comments cut).

    In a transcript (some lines start with ``$ ``) only those lines are commands; the rest is output.
    """
    commands = []
    lines = block.text.replace("\\\n", " ").splitlines()
    if any(line.startswith("$ ") for line in lines):  # a transcript: only the prompted lines are commands
        lines = [line.removeprefix("$ ") for line in lines if line.startswith("$ ")]
    for line in lines:
        words = shlex.split(line, comments=True)
        if words[:2] == ["bash", "scripts/run.sh"]:  # run.sh runs `evorobogami ARGS`, or the study with none
            words = ["evorobogami", *(words[2:] or ["study"])]
        if words and words[0] == "evorobogami":
            commands.append(words[1:])
    return commands


def all_commands() -> list[tuple[str, list[str]]]:
    found = []
    for path in doc_files():
        for block in code_blocks(path):
            if block.lang in SHELL_LANGUAGES:
                where = f"{path.relative_to(ROOT)}:{block.line}"
                found += [(where, words) for words in shell_commands(block)]
    return found


COMMANDS = all_commands()
RUNNABLE = [block for path in doc_files() for block in code_blocks(path) if block.runnable]


def test_the_docs_show_commands_of_every_subcommand() -> None:
    shown = {words[0] for _, words in COMMANDS if words and not words[0].startswith("-")}
    assert set(reference.subcommands()) <= shown, f"not shown in any example: {set(reference.subcommands()) - shown}"


@pytest.mark.parametrize(("where", "words"), COMMANDS, ids=[f"{w}:{' '.join(a)[:40]}" for w, a in COMMANDS])
def test_every_command_in_the_docs_parses(where: str, words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    try:
        args = build_parser().parse_args(words)
    except SystemExit as exc:
        if exc.code == 0 and words[-1:] in (["--help"], ["--version"]):
            return
        pytest.fail(f"{where}: `evorobogami {shlex.join(words)}` does not parse: {capsys.readouterr().err.strip()}")
    assert callable(args.handler)


def test_the_parse_check_rejects_a_wrong_command(capsys: pytest.CaptureFixture[str]) -> None:
    transcript = "$ evorobogami simulate design.json \\\n  --speed 3\nevorobogami: an output line"
    block = Block(Path("x.md"), 1, "console", transcript, False)
    (words,) = shell_commands(block)
    assert words == ["simulate", "design.json", "--speed", "3"]
    with pytest.raises(SystemExit):
        build_parser().parse_args(words)
    assert "--speed" in capsys.readouterr().err


def test_some_blocks_are_runnable() -> None:
    assert len(RUNNABLE) >= 2
    assert all(block.lang in SHELL_LANGUAGES | {"python"} for block in RUNNABLE if block.file is None)


def test_a_runnable_file_block_is_saved_where_the_page_says(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("Save this as `a.toml`:\n\n<!-- runnable: a.toml -->\n```toml\nx = 1\n```\n\n"
                    "<!-- runnable -->\n```bash\ncat a.toml\n```\n\n```bash\nfalse\n```\n", encoding="utf-8")
    blocks = [block for block in code_blocks(page) if block.runnable]
    assert [(block.lang, block.file) for block in blocks] == [("toml", "a.toml"), ("bash", None)]
    result = subprocess.run(["bash", "-euo", "pipefail", "-c", page_session(blocks)], cwd=tmp_path,
                            capture_output=True, text=True, check=True)
    assert result.stdout == "@@block 4@@\n@@block 9@@\nx = 1\n"


OUTPUT_MARKER = "<!-- output -->"


def expected_outputs(path: Path) -> dict[int, str]:
    """Runnable block's line -> the ``text`` block marked ``<!-- output -->`` right after it on the page."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks = code_blocks(path)
    found = {}
    for before, after in itertools.pairwise(blocks):
        between = [line.strip() for line in lines[before.line + before.text.count("\n") + 1:after.line - 1]]
        if before.runnable and after.lang == "text" and OUTPUT_MARKER in between:
            found[before.line] = after.text
    return found


def clone_view(folder: Path) -> Path:
    """``folder`` laid out as a fresh clone after the set-up: links to every tracked top-level entry, and .venv."""
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for name in {line.split("/", 1)[0] for line in tracked.splitlines()} | {".venv"}:
        if (ROOT / name).exists():
            (folder / name).symlink_to(ROOT / name)
    return folder


def venv_is_current() -> bool:
    """Whether ``.venv`` holds what scripts/bootstrap.sh would install now: its stamp is the hash of the
    constraints and pyproject.toml (as bootstrap writes it). A page's set-up sources bootstrap in the clone view,
    whose ``.venv`` is a link to the real one: with a stale stamp it would reinstall the real one from there."""
    stamp = ROOT / ".venv" / ".evorobogami-installed"
    wanted = hashlib.sha256((ROOT / "requirements" / "constraints.txt").read_bytes()
                            + (ROOT / "pyproject.toml").read_bytes()).hexdigest()
    return stamp.is_file() and stamp.read_text(encoding="utf-8").strip() == wanted


def user_environment() -> dict[str, str]:
    """This process's environment as a user's shell has it before any set-up: without the venv (which
    scripts/test.sh activates for pytest) on PATH, and without what the set-up exports."""
    venv_bin = str(Path(sys.executable).parent)
    env = {key: value for key, value in os.environ.items() if key not in ("VIRTUAL_ENV", "PYOPENGL_PLATFORM")}
    env["PATH"] = os.pathsep.join(entry for entry in env.get("PATH", "").split(os.pathsep) if entry != venv_bin)
    return env


RUNNABLE_PAGES = sorted({block.path for block in RUNNABLE})
RUNNABLE_PAGE_LIMIT_S = 600


def test_the_user_environment_has_no_evorobogami_command(tmp_path: Path) -> None:
    result = subprocess.run(["bash", "-c", "command -v evorobogami"], cwd=clone_view(tmp_path),
                            env=user_environment(), capture_output=True, text=True, check=False)
    assert result.returncode == 1, f"evorobogami is on PATH before any set-up: {result.stdout}"


@pytest.mark.slow
@pytest.mark.parametrize("page", RUNNABLE_PAGES, ids=[str(p.relative_to(ROOT)) for p in RUNNABLE_PAGES])
def test_runnable_blocks_run(page: Path, tmp_path: Path) -> None:
    if not venv_is_current():
        pytest.fail(".venv is older than pyproject.toml or the constraints: run `source scripts/bootstrap.sh`, "
                    "then this test (the page's set-up would reinstall the real .venv through the clone's link)")
    blocks = [block for block in RUNNABLE if block.path == page]
    # Each command traced with its start time on stderr, so a failure or a hang says which command it was.
    session = "PS4='+ $(date +%T) '\nset -x\n" + page_session(blocks)
    clone = tmp_path / "clone"
    clone.mkdir()
    stdout_path, stderr_path = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    # Output into files, not pipes: a process the page leaves running cannot hold the test up by keeping a pipe
    # open (the session fixture reports such a process). Its own session, so that a hang ends with all it started.
    with open(stdout_path, "w", encoding="utf-8") as stdout, open(stderr_path, "w", encoding="utf-8") as stderr:
        process = subprocess.Popen(["bash", "-euo", "pipefail", "-c", session], cwd=clone_view(clone),
                                   env=user_environment(), stdout=stdout, stderr=stderr, start_new_session=True)
        try:
            returncode: int | None = process.wait(timeout=RUNNABLE_PAGE_LIMIT_S)
        except subprocess.TimeoutExpired:
            returncode = None
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    printed_out = stdout_path.read_text(encoding="utf-8", errors="replace")
    printed_err = stderr_path.read_text(encoding="utf-8", errors="replace")
    assert returncode is not None, (f"{page.name}: still running after {RUNNABLE_PAGE_LIMIT_S} s (ended); the last "
                                    f"commands and their start times:\n{printed_err[-4000:]}")
    assert returncode == 0, f"{page.name} failed:\n{printed_out}\n{printed_err[-8000:]}"
    printed = dict(re.findall(r"^@@block (\d+)@@\n(.*?)(?=^@@block |\Z)", printed_out, flags=re.MULTILINE | re.S))
    for line, expected in expected_outputs(page).items():
        assert printed[str(line)].rstrip("\n") == expected.rstrip("\n"), f"{page.name}:{line} printed otherwise"


# ---------------------------------------------------------------- the generated reference


def _sections(markdown: str) -> dict[str, str]:
    parts = re.split(r"^## evorobogami (\S+)$", markdown, flags=re.MULTILINE)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_the_cli_reference_has_every_subcommand_with_every_option() -> None:
    sections = _sections(reference.cli_reference())
    parsers = reference.subcommands()
    assert list(sections) == list(parsers)
    for name, sub in parsers.items():
        for action in sub._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}`" in sections[name], f"evorobogami {name} {option} is not in the reference"
    assert "<!-- generated: cli -->" in (DOCS / "reference" / "cli.md").read_text(encoding="utf-8")


def test_the_cli_reference_follows_the_parser() -> None:
    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    extra = subparsers.add_parser("made-up", help="a subcommand only this test has")
    extra.add_argument("--made-up-option", metavar="N", help="its option (default: %(default)s)", default=7)
    section = _sections(reference.cli_reference(parser))["made-up"]
    assert "`--made-up-option` `N`" in section and "(default: 7)" in section


def test_the_config_reference_has_every_key_with_its_range_and_default() -> None:
    from evorobogami.study.config import CONFIG_KEYS, load_config
    from evorobogami.study.errors import ConfigError

    table = reference.config_reference()
    rows = {match[1]: match[0] for match in re.finditer(r"^\| `(\w+)` \|.*$", table, flags=re.MULTILINE)}
    assert list(rows) == list(CONFIG_KEYS)
    defaults = tomllib.loads((ROOT / "data" / "study.toml").read_text(encoding="utf-8"))
    for key, row in rows.items():
        bounds = re.search(r"(whole number|number) in [\[(](\S+), (\S+)\]", row)
        if not bounds:
            continue
        high = float(bounds[3])
        step = 1 if bounds[1] == "whole number" else 0.5
        top = int(high) if step == 1 else high
        assert getattr(load_config(overrides={key: top}), key) == top, f"{key}: the stated maximum is refused"
        with pytest.raises(ConfigError):
            load_config(overrides={key: top + step})
        assert f"`{defaults[key]}`" in row, f"{key}: the default is not {defaults[key]}"


def test_the_config_reference_refuses_a_parser_it_cannot_describe(monkeypatch: pytest.MonkeyPatch) -> None:
    from evorobogami.study import config

    monkeypatch.setitem(config._PARSERS, "seed", lambda value: value)
    with pytest.raises(reference.GeneratorError, match=r"lambda.*is not described"):
        reference.config_reference()


def test_the_events_reference_has_every_kind_and_field() -> None:
    from evorobogami.study.events import EVENT_TYPES, FORMAT_VERSION

    text = reference.events_reference()
    assert f"format version: **{FORMAT_VERSION}**" in text
    for kind, cls in EVENT_TYPES.items():
        section = text.split(f"#### `{kind}`", 1)[1].split("#### ", 1)[0]
        for f in fields(cls):
            if f.name != "time":
                assert f"`{f.name}`" in section, f"{kind}.{f.name} is not in the reference"


def test_the_capture_log_example_is_read_by_the_log_parser() -> None:
    import json

    from evorobogami.study.events import (
        EVENT_TYPES,
        FORMAT_VERSION,
        Consent,
        SessionStart,
        format_version_problem,
        parse_event,
    )

    lines = (DOCS / "reference" / "formats.md").read_text(encoding="utf-8").splitlines()
    start = lines.index("<!-- capture-log-example -->")
    (block,) = [b for b in code_blocks(DOCS / "reference" / "formats.md") if b.line == start + 2]
    events = [parse_event(json.loads(line)) for line in block.text.splitlines()]
    assert isinstance(events[0], Consent), "a log of the current format starts with the consent"
    start = next(event for event in events if isinstance(event, SessionStart))
    assert start.format_version == FORMAT_VERSION and format_version_problem(start) is None
    assert {event.KIND for event in events} <= set(EVENT_TYPES)
    assert [event.to_json() for event in events] == [json.loads(line) for line in block.text.splitlines()]


@pytest.mark.parametrize(("page", "kind"), [("study/config.md", "study"), ("analysis.md", "campaign"),
                                            ("tutorial.md", "campaign")])
def test_the_toml_examples_load(page: str, kind: str, tmp_path: Path) -> None:
    from evorobogami.evolution.campaign import load_campaign
    from evorobogami.study.config import load_config

    blocks = [block for block in code_blocks(DOCS / page) if block.lang == "toml"]
    assert blocks
    for number, block in enumerate(blocks):
        path = tmp_path / f"example-{number}.toml"
        path.write_text(block.text, encoding="utf-8")
        # a page's study config among its campaign files is saved as one (the Tutorial's tutorial-study.toml)
        is_study = kind == "study" or (block.file or "").endswith("study.toml")
        loaded = load_config(path) if is_study else load_campaign(path)
        assert loaded is not None


def test_every_marker_expands_and_an_unknown_one_fails() -> None:
    for path in doc_files():
        text = path.read_text(encoding="utf-8")
        expanded = reference.expand(text)
        assert "<!-- generated:" not in expanded, path
    with pytest.raises(reference.GeneratorError, match="unknown marker"):
        reference.expand("<!-- generated: nothing-like-this -->")


def test_the_campaign_tables_count_the_committed_runs() -> None:
    """Replication's ten-repeat and skill-sweep tables are built from the runs under results/seeding-power: each
    condition's run count is the number of finished run folders there (counted here from the files)."""
    sine = ROOT / reference.POWER_RESULTS / "sine"
    finished = {c.name: len(list(c.glob("rep-*/archive.json"))) for c in sine.iterdir() if c.is_dir()}
    assert finished["H0"] >= 2 and finished["H30"] >= 2
    milestones = reference.power_milestones()
    h0_cell, h30_cell = next(line for line in milestones.splitlines() if line.startswith("| 30% |")).split(" | ")[1:3]
    assert h0_cell.endswith(f" ({finished['H0']})") and h30_cell.endswith(f" ({finished['H30']})")  # all reach 30%
    sweep = reference.skill_sweep_results()
    for skill in ("novice", "intermediate", "expert"):
        row = next(line for line in sweep.splitlines() if line.startswith(f"| H30-{skill} |"))
        assert row.split(" | ")[2] == f"{finished[f'H30-{skill}']} / {finished['H0']}"


def test_every_fact_in_the_docs_is_what_the_shipped_files_say() -> None:
    """A fact's value in the page's source (what GitHub shows) is the one the build computes from the files."""
    seen = 0
    for path in [*doc_files(), *sorted((ROOT / "data" / "experiments").glob("*.toml"))]:  # their comments too
        for name, written in reference.facts_in(path.read_text(encoding="utf-8")):
            assert written == reference.fact(name), f"{path.relative_to(ROOT)}: {name} is {reference.fact(name)}"
            seen += 1
    assert seen >= 5
    assert reference.expand("<!-- fact: dataset-participants -->0<!-- /fact --> people") == (
        f"{reference.fact('dataset-participants')} people")
    with pytest.raises(reference.GeneratorError, match="unknown fact"):
        reference.expand("<!-- fact: no-such-fact -->1<!-- /fact -->")


def test_the_dataset_facts_count_the_dataset() -> None:
    import json

    dataset = json.loads((ROOT / "data" / "experiments" / "synthetic-designs.json").read_text(encoding="utf-8"))
    ground = dataset["environments"]["ground"]
    assert reference.fact("dataset-participants") == str(len({record["participant"] for record in ground}))
    assert reference.fact("dataset-unique-designs").split(" / ")[0] == str(len(ground))


def test_the_api_source_tree_is_the_package_as_it_installs(tmp_path: Path) -> None:
    import evorobogami.sim.design

    tree = reference.api_source(ROOT, tmp_path) / "evorobogami"
    assert (tree / "sim" / "design.py").resolve() == Path(evorobogami.sim.design.__file__).resolve()
    assert (tree / "__init__.py").resolve() == (ROOT / "evorobogami" / "__init__.py").resolve()
    (tree / "gone.py").symlink_to(ROOT / "README.md")  # a link the package no longer has is taken away
    reference.api_source(ROOT, tmp_path)
    assert not (tree / "gone.py").exists()


def test_docstrings_become_markdown() -> None:
    text = reference.rst_to_markdown("Keys::\n\n    a = 1\n    b = 2\n\nUse ``a``.\n")
    assert text == "Keys:\n\n```text\na = 1\nb = 2\n```\n\nUse `a`.\n"


# ---------------------------------------------------------------- the front page and the project files


def test_the_readme_is_a_short_front_page_whose_links_and_pictures_exist() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) + re.findall(r'<img src="([^"]+)"', text)
    local = [target for target in targets if not re.match(r"[a-z]+:", target)]
    assert any(target.endswith(".gif") for target in local) and any(target.endswith(".png") for target in local)
    assert sum(target.startswith("docs/") and target.endswith(".md") for target in local) >= 5
    for target in local:
        assert (ROOT / target).exists(), f"README.md links to {target}, which does not exist"


def test_every_picture_has_a_caption_with_its_command_machine_and_date() -> None:
    for path in doc_files():
        if path == README:
            continue
        paragraphs = re.split(r"\n\s*\n", path.read_text(encoding="utf-8"))
        for index, paragraph in enumerate(paragraphs):
            if paragraph.startswith("!["):
                after = paragraphs[index + 1:index + 3]
                if after and after[0].startswith("|"):  # a caption table naming the picture's panels comes first
                    after = after[1:]
                caption = after[0] if after else ""
                where = f"{path.relative_to(ROOT)}: {paragraph[:60]}"
                assert caption.startswith("*") and caption.rstrip().endswith("*"), f"{where}: no caption"
                assert "`evorobogami " in caption or "`tmux " in caption, f"{where}: the caption names no command"
                assert "2-core VM" in caption, f"{where}: the caption names no machine"
                assert re.search(r"\b20\d\d-\d\d-\d\d\b", caption), f"{where}: the caption has no date"


def test_the_readme_says_what_each_subcommand_is_for() -> None:
    rows = re.findall(r"^\| `evorobogami ([\w-]+)` \| .+ \|$", README.read_text(encoding="utf-8"), flags=re.MULTILINE)
    assert rows == list(reference.subcommands())


def test_nothing_reads_as_a_work_log() -> None:
    for path in [*doc_files(), ROOT / "CHANGELOG.md"]:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            assert not WORK_LOG.search(line), f"{path.relative_to(ROOT)}:{number}: {line.strip()}"


def test_version_matches_the_changelog_and_the_citation(capsys: pytest.CaptureFixture[str]) -> None:
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    newest = re.search(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}$", changelog, flags=re.MULTILINE)
    assert newest, "CHANGELOG.md has no released version"
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"evorobogami {newest[1]}"
    assert importlib.metadata.version("evorobogami") == newest[1]
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert str(citation["version"]) == newest[1]
    assert citation["preferred-citation"]["doi"] == "10.1145/3512290.3528867"
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")


def test_the_site_config_names_every_page_and_builds_offline() -> None:
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    assert config["theme"]["font"] is False  # no web fonts fetched at build or view time

    def pages(nav: object) -> list[str]:
        if isinstance(nav, str):
            return [nav]
        if isinstance(nav, list):
            return [page for item in nav for page in pages(item)]
        if isinstance(nav, dict):
            return [page for value in nav.values() for page in pages(value)]
        return []

    plugins = [next(iter(p)) if isinstance(p, dict) else p for p in config["plugins"]]
    assert "offline" in plugins, "search from site/index.html opened as a file needs the offline plugin"
    # The offline plugin loads a web-worker shim from unpkg.com unless a polyfill names one: ours is a local copy.
    shims = [path for path in config["extra"]["polyfills"] if "iframe-worker" in path]
    assert shims and all(not re.match(r"[a-z]+:", path) and (DOCS / path).is_file() for path in shims)
    named = set(pages(config["nav"]))
    on_disk = {str(path.relative_to(DOCS)) for path in DOCS.rglob("*.md")}
    assert named == on_disk


# ---------------------------------------------------------------- the screen captures' drawing


def _screen2png() -> ModuleType:
    spec = importlib.util.spec_from_file_location("screen2png", ROOT / "scripts" / "screen2png.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_captured_screen_is_drawn_a_cell_per_character_in_its_colours(tmp_path: Path) -> None:
    """What scripts/figures.sh draws the app's captures with: cells, colours (true colour, 16 colours, reverse),
    quadrant blocks as shapes and text as glyphs, the size COLUMNS x ROWS whatever the capture holds."""
    from PIL import Image

    screen2png = _screen2png()
    w, h = screen2png.CELL_WIDTH, screen2png.CELL_HEIGHT
    captured = ("\x1b[38;2;255;0;0m█\x1b[0m\x1b[31;42m▘\x1b[0m\x1b[7;38;2;0;0;255m \x1b[0mA\n"
                "\x1b[48;2;10;200;30mab\x1b[0m\n")
    (tmp_path / "screen.ans").write_text(captured, encoding="utf-8")
    assert screen2png.main([str(tmp_path / "screen.ans"), str(tmp_path / "screen.png"), "5", "3"]) == 0
    image = Image.open(tmp_path / "screen.png").convert("RGB")
    assert image.size == (5 * w, 3 * h)

    def at(column: int, row: int, dx: int, dy: int) -> tuple[int, int, int]:
        return image.getpixel((column * w + dx, row * h + dy))

    assert at(0, 0, 1, 1) == at(0, 0, w - 2, h - 2) == (255, 0, 0)  # a full block fills its cell
    red, green = at(1, 0, 1, 1), at(1, 0, w - 2, h - 2)  # ▘: the upper-left quadrant in red on green, the rest green
    assert red[0] > 100 > red[1] and green[1] > 100 > green[0] and at(1, 0, w - 2, 1) == green
    assert at(2, 0, w // 2, h // 2) == (0, 0, 255)  # reverse: the blue foreground is the cell's background
    glyph = [image.getpixel((3 * w + x, y)) for x in range(w) for y in range(h)]
    assert screen2png.DEFAULT_FOREGROUND in glyph and screen2png.DEFAULT_BACKGROUND in glyph  # "A" in the default
    assert at(0, 1, 0, 0) == at(1, 1, w - 1, h - 1) == (10, 200, 30)  # both cells of "ab" on their background
    assert at(4, 2, w // 2, h // 2) == screen2png.DEFAULT_BACKGROUND  # rows past the capture: empty
    # tmux carries colours over from one line to the next: a line that goes on in the last line's background
    # repeats no code, and its cells are drawn in that background, not the default one.
    (tmp_path / "carried.ans").write_text("\x1b[40ma\n  \x1b[0mb\n", encoding="utf-8")
    assert screen2png.main([str(tmp_path / "carried.ans"), str(tmp_path / "carried.png"), "3", "2"]) == 0
    carried = Image.open(tmp_path / "carried.png").convert("RGB")
    assert carried.getpixel((w // 2, h + h // 2)) == (0, 0, 0)  # ANSI black (40), carried over from line 1
    assert carried.getpixel((2 * w + w - 1, h + h - 1)) == screen2png.DEFAULT_BACKGROUND  # after the reset
    assert screen2png.main([str(tmp_path / "missing.ans"), str(tmp_path / "x.png"), "5", "3"]) == 2
