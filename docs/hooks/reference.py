"""The documentation's generated reference: a mkdocs hook that fills in markers from the code itself.

A page holds a marker such as ``<!-- generated: cli -->`` on a line of its own;
at build time ``on_page_markdown`` replaces it with the Markdown that the
matching function below makes from the installed package: the argparse parser
(the CLI reference), the study config's parsers and defaults, the capture log's
event dataclasses and the formats' module docstrings. The reference therefore
cannot drift from the code: a new subcommand, config key or event kind appears
by itself, and one the generator cannot describe fails the build.

It also lays out the installed package's source for the Python API page
(``api_source``): the product's folders install under one package through
``package-dir`` (sim/ -> evorobogami.sim), a layout that mkdocstrings' static
reader cannot follow, so ``build/api-source/evorobogami`` mirrors it with
symbolic links and mkdocs.yml points mkdocstrings there.

mkdocs.yml names this file under ``hooks:``; tests/test_docs.py imports it.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import inspect
import re
import textwrap
import tomllib
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mkdocs.plugins import event_priority

MARKER = re.compile(r"^<!-- generated: ([a-z-]+) -->$", re.MULTILINE)
# A fact inline: <!-- fact: NAME -->VALUE<!-- /fact --> (VALUE may be a `code span`, the comments outside it). The
# page's source keeps VALUE (so it reads right on GitHub too); the build puts in the value computed from the shipped
# files, and tests/test_docs.py fails when they differ.
FACT = re.compile(r"<!-- fact: ([a-z-]+) -->(.*?)<!-- /fact -->")
USAGE_WIDTH = 88
ROOT = Path(__file__).resolve().parents[2]


class GeneratorError(Exception):
    """A marker or a piece of code the generator cannot turn into Markdown (fails the build)."""


# ---------------------------------------------------------------- the source tree the API page reads

API_SOURCE = ROOT / "build" / "api-source"


def api_source(root: Path = ROOT, target: Path = API_SOURCE) -> Path:
    """``target/evorobogami`` laid out as the package installs (pyproject's ``package-dir``), in symbolic links."""
    pyproject = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    folders = pyproject["tool"]["setuptools"]["package-dir"]
    package = target / "evorobogami"
    package.mkdir(parents=True, exist_ok=True)
    wanted = {path.name: path for path in (root / "evorobogami").glob("*.py")}
    wanted |= {name.removeprefix("evorobogami."): root / folder for name, folder in folders.items()}
    for stale in package.iterdir():
        if stale.name not in wanted or not stale.is_symlink() or stale.resolve() != wanted[stale.name].resolve():
            stale.unlink()
    for name, source in wanted.items():
        link = package / name
        if not link.is_symlink():
            link.symlink_to(source)
    return target


@event_priority(100)  # before mkdocstrings' on_config, which drops a search path that does not exist yet
def on_config(config: Any, **_: Any) -> Any:
    """mkdocs hook: lay out the API page's source tree before mkdocstrings first reads the code (at build time only,
    so importing this module, as tests/test_docs.py does, writes nothing)."""
    api_source()
    return config


# ---------------------------------------------------------------- docstrings (reST-ish) to Markdown


def rst_to_markdown(text: str) -> str:
    """The project's docstrings as Markdown: ``code`` to `code`, and ``::`` literal blocks to fenced blocks."""
    lines = textwrap.dedent(text).strip("\n").splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.rstrip().endswith("::"):
            stripped = line.rstrip()[:-2].rstrip()
            if stripped:
                out.append(_inline(stripped) + ":")
            i += 1
            block: list[str] = []
            while i < len(lines) and (not lines[i].strip() or lines[i].startswith((" ", "\t"))):
                block.append(lines[i])
                i += 1
            while block and not block[-1].strip():
                block.pop()
            out += ["", "```text", *textwrap.dedent("\n".join(block)).strip("\n").splitlines(), "```", ""]
            continue
        out.append(_inline(line))
        i += 1
    return "\n".join(out).strip() + "\n"


def _inline(line: str) -> str:
    return re.sub(r"``(.+?)``", r"`\1`", line)


def module_doc(module: Any) -> str:
    return rst_to_markdown(inspect.getdoc(module) or "")


# ---------------------------------------------------------------- CLI reference


def subcommands(parser: argparse.ArgumentParser | None = None) -> dict[str, argparse.ArgumentParser]:
    """Every subcommand of ``evorobogami``, name -> its parser, in ``--help`` order."""
    from evorobogami.cli import build_parser

    parser = parser or build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise GeneratorError("the evorobogami parser has no subcommands")


def _summaries(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {choice.dest: choice.help or "" for choice in action._choices_actions}
    return {}


def _options(parser: argparse.ArgumentParser) -> Iterator[argparse.Action]:
    for action in parser._actions:
        if not isinstance(action, argparse._HelpAction):
            yield action


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    return parser.formatter_class(prog=parser.prog, width=USAGE_WIDTH)


def _sentence(text: str) -> str:
    text = " ".join(text.split())
    return text[:1].upper() + text[1:] + ("" if text.endswith(".") else ".")


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """A section per subcommand of ``parser`` (default: the installed ``evorobogami``): usage and every argument."""
    from evorobogami.cli import build_parser

    parser = parser or build_parser()
    summaries = _summaries(parser)
    parts = []
    for name, sub in subcommands(parser).items():
        formatter = _formatter(sub)
        usage = formatter._format_usage(sub.usage, sub._actions, sub._mutually_exclusive_groups, "").strip()
        rows = []
        for action in _options(sub):
            if action.option_strings:
                flag = ", ".join(f"`{option}`" for option in action.option_strings)
                if action.nargs != 0:
                    flag += f" `{formatter._format_args(action, formatter._get_default_metavar_for_optional(action))}`"
            else:
                flag = f"`{formatter._format_args(action, formatter._get_default_metavar_for_positional(action))}`"
            help_text = formatter._expand_help(action) if action.help else ""
            if action.required and action.option_strings:
                help_text = f"(required) {help_text}"
            if action.choices is not None and action.option_strings:
                help_text += f" (one of: {', '.join(map(str, action.choices))})"
            rows.append(f"| {flag} | {_cell(help_text)} |")
        parts.append("\n".join([
            f"## evorobogami {name}",
            "",
            _sentence(summaries.get(name, "")),
            "",
            "```text",
            usage,
            "```",
            "",
            _cell(sub.description or ""),
            "",
            "| argument | meaning |",
            "|---|---|",
            *rows,
        ]))
    return "\n\n".join(parts) + "\n"


# ---------------------------------------------------------------- study config


# Keys whose line in data/study.toml carries no comment: what they mean.
CONFIG_MEANINGS = {
    "consent_text": "shown on the consent screen until the participant agrees; recorded in the `consent` event",
    "practice_enabled": "practice on the Practice environment (unlimited simulations) before the tasks",
    "simulation_duration_s": "simulated seconds per simulation",
    "seed": "seeds the `random` environment order (with the participant ID)",
    "data_dir": "the data folder; relative to the current folder; `--data` overrides it",
}


def _config_comments() -> dict[str, str]:
    """The comment lines right above each key of the embedded data/study.toml."""
    from evorobogami import data_file

    comments: dict[str, str] = {}
    pending: list[str] = []
    for line in data_file("study.toml").read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            pending.append(line.lstrip("#").strip())
            continue
        match = re.match(r"^([a-z_]+)\s*=", line)
        if match and pending:
            comments[match.group(1)] = " ".join(pending)
        pending = []
    return comments


def _closure(fn: Callable[..., Any]) -> dict[str, Any]:
    return dict(zip(fn.__code__.co_freevars, (cell.cell_contents for cell in fn.__closure__ or ()), strict=True))


def _allowed(parser: Callable[..., Any]) -> str:
    from evorobogami.sim.environments import TASK_ENVIRONMENTS
    from evorobogami.study import config

    name = parser.__qualname__.split(".")[0]
    if name in ("_integer", "_number"):
        bounds = _closure(parser)
        low, high = bounds["low"], bounds["high"]
        kind = "whole number" if name == "_integer" else "number"
        opening = "(" if bounds.get("low_open") else "["
        return f"{kind} in {opening}{_number_text(low)}, {_number_text(high)}]"
    named = {
        "_boolean": "`true` or `false`",
        "_consent": "non-empty text",
        "_consent_version": "a label on one line, 1-64 characters",
        "_order_mode": "one of " + ", ".join(f'`"{mode}"`' for mode in config.ORDER_MODES),
        "_environments": "a non-empty list of distinct names from " + ", ".join(f"`{e}`" for e in TASK_ENVIRONMENTS),
        "_data_dir": "a non-empty path",
        "_participant_id_from": "one of " + ", ".join(f'`"{mode}"`' for mode in config.PARTICIPANT_ID_SOURCES),
        "_url_parameter": "1-64 ASCII letters, digits, `-` and `_`",
        "_completion_code": "text on one line, at most 64 characters (empty: none)",
        "_completion_url": "an `http://` or `https://` address (empty: none)",
    }
    if name not in named:
        raise GeneratorError(f"study config parser {parser.__qualname__} is not described in docs/hooks/reference.py")
    return named[name]


def _number_text(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def config_keys() -> tuple[str, ...]:
    from evorobogami.study.config import CONFIG_KEYS

    return CONFIG_KEYS


def config_reference() -> str:
    from evorobogami import data_file
    from evorobogami.study import config

    defaults = tomllib.loads(data_file("study.toml").read_text(encoding="utf-8"))
    comments = _config_comments()
    hints = typing.get_type_hints(config.StudyConfig)
    rows = ["| key | type | allowed | default | meaning |", "|---|---|---|---|---|"]
    for key in config.CONFIG_KEYS:
        meaning = comments.get(key) or CONFIG_MEANINGS.get(key)
        if not meaning:
            raise GeneratorError(f"study config key '{key}' has no comment in data/study.toml and no meaning here")
        type_name = getattr(hints[key], "__name__", str(hints[key]))
        if key == "environments":
            type_name = "list of text"
        type_name = {"str": "text", "int": "whole number", "float": "number", "bool": "boolean",
                     "Path": "path"}.get(type_name, type_name)
        value = defaults[key]
        default = "the text in `data/study.toml`" if isinstance(value, str) and "\n" in value else (
            f"`{_cell(_toml_value(value))}`")
        allowed = _cell(_allowed(config._PARSERS[key]))
        rows.append(f"| `{key}` | {type_name} | {allowed} | {default} | {_cell(meaning)} |")
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------- formats


def _type_name(annotation: Any) -> str:
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", repr(annotation))
    return text.replace("typing.", "").replace("collections.abc.", "")


def _field_rows(cls: type, *, skip: tuple[str, ...] = ()) -> list[str]:
    rows = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        if f.default is not dataclasses.MISSING:
            default = f"`{f.default!r}`" if f.default != () else "derived"
        elif f.default_factory is not dataclasses.MISSING:
            default = "derived" if f.name == "genome" else "(default)"
        else:
            default = "required"
        rows.append(f"| `{f.name}` | `{_type_name(f.type)}` | {default} |")
    return rows


def events_reference() -> str:
    from evorobogami.study import events

    parts = [f"Current capture-log format version: **{events.FORMAT_VERSION}** "
             f"(readable here: {', '.join(map(str, events.READABLE_FORMAT_VERSIONS))}).", ""]
    for kind, cls in events.EVENT_TYPES.items():
        own = cls.__doc__ or ""
        doc = None if own.startswith(cls.__name__ + "(") else inspect.cleandoc(own)  # dataclass's own signature
        parts += [f"#### `{kind}`", "", f"`{cls.__module__.replace('evorobogami.', '')}.{cls.__name__}`"
                  + (f": {_inline(doc)}" if doc else ""), ""]
        rows = _field_rows(cls, skip=("time",))
        if rows:
            parts += ["| field | type | default |", "|---|---|---|", *rows, ""]
        else:
            parts += ["No fields besides `event` and `time`.", ""]
    return "\n".join(parts)


def events_module() -> str:
    from evorobogami.study import events

    return module_doc(events)


def replay_module() -> str:
    from evorobogami.study import replay

    return module_doc(replay)


def export_module() -> str:
    from evorobogami.study import export

    return module_doc(export)


def run_folder_module() -> str:
    from evorobogami.evolution import run_folder

    columns = ", ".join(f"`{name}`" for name in run_folder.METRIC_COLUMNS)
    return (module_doc(run_folder) + f"\nThe run folder's format version is {run_folder.FORMAT_VERSION}, "
            f"the checkpoint's {run_folder.CHECKPOINT_VERSION}. `metrics.csv` columns: {columns}.\n")


def campaign_module() -> str:
    from evorobogami.evolution import campaign

    rows = ["| key | type | default |", "|---|---|---|", *_field_rows(campaign.CampaignConfig)]
    return module_doc(campaign) + "\n" + "\n".join(rows) + "\n"


# ---------------------------------------------------------------- the committed campaign results

POWER_RESULTS = "results/seeding-power"  # seeding-power.toml's and skill-sweep.toml's runs, committed


@functools.cache  # both tables read the same runs: load them once a build
def _power_groups() -> dict[str, list[Any]]:
    """The Sine's finished runs under ``results/seeding-power``, by condition (what ``analyze`` reads there)."""
    from evorobogami.evolution.analysis.runs import load_runs

    return load_runs(ROOT / POWER_RESULTS).by_condition("sine")


def _planned_repeats(campaign_file: str) -> int:
    return int(tomllib.loads((ROOT / "data" / "experiments" / campaign_file).read_text(encoding="utf-8"))["repeats"])


def power_milestones() -> str:
    """Replication's ten-repeat table: H30 against H0 on the Sine, iterations to each coverage milestone, from the
    runs committed under results/seeding-power (``seeding_effect.milestone_effects``, as ``analyze`` prints it)."""
    from evorobogami.evolution.analysis.paper import load_paper
    from evorobogami.evolution.analysis.seeding_effect import BASELINE, milestone_effects
    from evorobogami.evolution.analysis.tables import interval_text, p_value_text

    groups = _power_groups()
    pair = {name: groups.get(name, []) for name in (BASELINE, "H30")}
    planned = _planned_repeats("seeding-power.toml")
    runs = {name: len(records) for name, records in pair.items()}
    if not all(runs.values()):
        raise GeneratorError(f"{POWER_RESULTS}: no finished H0 or H30 run of the Sine")

    def mean(value: float, reached: int, total: int) -> str:
        if not reached:
            return f"none of {total}"
        return f"{value:.1f} ({reached})" if reached == total else f"{value:.1f} ({reached} of {total})"

    rows = ["| coverage | H0 (runs) | H30 (runs) | H30 minus H0 [95% interval] | Cliff's delta | p | paper H0 / H30 |",
            "|---|---|---|---|---|---|---|"]
    for effect in milestone_effects("sine", pair, load_paper()):
        if not (effect.baseline_reached or effect.condition_reached):
            break
        tested = ["", "", ""]  # difference [interval], Cliff's delta, p: only where both sides reached it
        if effect.symbol != "n/a":
            difference = f"{effect.difference:+.1f}"
            tested = [f"{f'**{difference}**' if effect.significant else difference} "
                      f"{interval_text(effect.ci_low, effect.ci_high, 1)}",
                      f"{effect.cliffs_delta:+.2f}", p_value_text(effect.p_value)]
        rows.append(" | ".join([
            f"| {effect.level_text}", mean(effect.baseline_mean, effect.baseline_reached, effect.baseline_runs),
            mean(effect.condition_mean, effect.condition_reached, effect.condition_runs), *tested,
            f"{effect.paper_baseline} / {effect.paper_condition} |"]))
    share = (f"the {runs[BASELINE]} H0 and {runs['H30']} H30 runs" if min(runs.values()) >= planned
             else f"the {runs[BASELINE]} H0 and {runs['H30']} H30 runs finished so far (of {planned} a side)")
    note = (f"*The Sine, mean iterations to each coverage over the runs that reached it (in brackets: how many "
            f"runs did, of how many), from {share} of `data/experiments/seeding-power.toml`, committed under "
            f"`{POWER_RESULTS}`; "
            f"computed from them when this page was built, as `evorobogami analyze {POWER_RESULTS}` prints it. "
            f"Interval: 95% bootstrap interval of the difference; bold: p < 0.05 (two-sided Mann-Whitney U). "
            f"Paper: mean of 10 runs of 2000 iterations.*")
    return note + "\n\n" + "\n".join(rows) + "\n"


def skill_sweep_results() -> str:
    """Replication's skill-sweep table: each seeded condition of the Sine against the same H0 runs
    (``skill_sweep.skill_points``, as ``analyze`` prints it), from the runs committed under results/seeding-power."""
    from evorobogami.evolution.analysis.skill_sweep import skill_points
    from evorobogami.evolution.analysis.tables import interval_text, p_value_text

    groups = _power_groups()
    points = skill_points("sine", groups)
    if not points:
        raise GeneratorError(f"{POWER_RESULTS}: no skill sweep in the Sine's runs")
    # a measure no condition could be compared on (a coverage no run of one side reached) gets no column
    measures = list(dict.fromkeys(point.measure for point in points
                                  if point.condition_reached and point.baseline_reached))
    header = ["condition", "seeds' fitness (m)", "runs / H0 runs", *[f"{m}, minus H0" for m in measures]]
    rows = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    seeds = {point.condition: point.seed_mean_fitness for point in points}
    for condition in sorted(seeds, key=seeds.__getitem__):  # by the seeds' fitness, weakest first
        mine = {point.measure: point for point in points if point.condition == condition}
        first = next(iter(mine.values()))
        cells = [condition, f"{first.seed_mean_fitness:.3f}", f"{first.runs} / {first.baseline_runs}"]
        for measure in measures:
            point = mine[measure]
            digits = 1 if measure.startswith("coverage") else 3
            if not (point.condition_reached and point.baseline_reached):
                cells.append(f"reached by {point.condition_reached} of {point.runs} (H0 {point.baseline_reached} "
                             f"of {point.baseline_runs})")
                continue
            partial = "" if point.condition_reached == point.runs else f" ({point.condition_reached} reached)"
            cells.append(f"{point.difference:+.{digits}f} {interval_text(point.ci_low, point.ci_high, digits)}, "
                         f"p {p_value_text(point.p_value)}{partial}")
        rows.append("| " + " | ".join(cells) + " |")
    planned = _planned_repeats("skill-sweep.toml")
    note = (f"*The Sine: each H30 against the same H0 runs, the difference from H0 with its 95% bootstrap interval "
            f"and the Mann-Whitney p; coverage in iterations (over the runs that reached it), fitness in metres. "
            f"From the runs committed under `{POWER_RESULTS}` ({planned} a cohort planned in "
            f"`data/experiments/skill-sweep.toml`); computed from them when this page was built, as `evorobogami "
            f"analyze {POWER_RESULTS}` prints it.*")
    return note + "\n\n" + "\n".join(rows) + "\n"


# ---------------------------------------------------------------- facts about the shipped files


def _synthetic_dataset() -> dict[str, Any]:
    import json

    from evorobogami import data_file

    return json.loads(data_file("experiments", "synthetic-designs.json").read_text(encoding="utf-8"))


def _same_in_every_environment(key: str) -> str:
    values = {summary[key] for summary in _synthetic_dataset()["summary"].values()}
    if len(values) != 1:
        raise GeneratorError(f"synthetic-designs.json: '{key}' differs between environments ({sorted(values)})")
    return str(values.pop())


def _per_environment(key: str) -> str:
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    summary = _synthetic_dataset()["summary"]
    return " / ".join(str(summary[env][key]) for env in TASK_ENVIRONMENTS)


def _synthetic_scripts() -> list[dict[str, Any]]:
    import json

    from evorobogami import data_file

    folder = data_file("replays")
    return [json.loads(path.read_text(encoding="utf-8")) for path in sorted(folder.glob("synthetic-*.json"))]


def _script_simulations() -> str:
    """Task simulations per environment in all the synthetic replay scripts together."""
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    scripts = _synthetic_scripts()
    counts = {sum(1 for script in scripts for step in script["environments"][env] if step.get("simulate"))
              for env in TASK_ENVIRONMENTS}
    if len(counts) != 1:
        raise GeneratorError(f"the synthetic replay scripts simulate {sorted(counts)} times per environment")
    return str(counts.pop())


def _task_environments() -> str:
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    return " / ".join(name.capitalize() for name in TASK_ENVIRONMENTS)


def _script_path(script: str, pattern: str) -> str:
    """A path a script under scripts/ writes, as ``$ROOT/...`` in its text, relative to the repository."""
    text = (ROOT / "scripts" / script).read_text(encoding="utf-8")
    match = re.search(pattern, text, flags=re.MULTILINE)
    if not match:
        raise GeneratorError(f"scripts/{script} no longer matches {pattern!r}: update docs/hooks/reference.py")
    return match.group(1)


FACTS: dict[str, Callable[[], str]] = {
    "venv": lambda: _script_path("bootstrap.sh", r'^VENV="\$ROOT/([^"]+)"$'),
    "install-log": lambda: _script_path("bootstrap.sh", r'^VENV="\$ROOT/([^"]+)"$') + "/" + _script_path(
        "bootstrap.sh", r'> "\$VENV/([\w.-]+)" 2>&1'),
    "site-dir": lambda: _script_path("docs.sh", r'--site-dir "\$ROOT/([^"]+)"') + "/",
    "dataset-participants": lambda: _same_in_every_environment("participants"),
    "dataset-simulations": lambda: _same_in_every_environment("simulations"),
    "dataset-unique-designs": lambda: _per_environment("unique_designs"),
    "task-environments": _task_environments,
    "synthetic-scripts": lambda: str(len(_synthetic_scripts())),
    "synthetic-scripts-simulations": _script_simulations,
}


def fact(name: str) -> str:
    if name not in FACTS:
        raise GeneratorError(f"unknown fact '{name}' (known: {', '.join(FACTS)})")
    return FACTS[name]()


def facts_in(markdown: str) -> list[tuple[str, str]]:
    """Every fact of a page as (name, the value its source says)."""
    return [(name, written.strip("`")) for name, written in FACT.findall(markdown)]


GENERATORS: dict[str, Callable[[], str]] = {
    "cli": cli_reference,
    "study-config": config_reference,
    "events": events_reference,
    "events-module": events_module,
    "replay-module": replay_module,
    "export-module": export_module,
    "run-folder-module": run_folder_module,
    "campaign-module": campaign_module,
    "power-milestones": power_milestones,
    "skill-sweep-results": skill_sweep_results,
}


def expand(markdown: str) -> str:
    """``markdown`` with every marker replaced by its generated text; an unknown marker is a GeneratorError."""

    def replace(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in GENERATORS:
            raise GeneratorError(f"unknown marker 'generated: {name}' (known: {', '.join(GENERATORS)})")
        return GENERATORS[name]().rstrip("\n")

    def put_fact(match: re.Match[str]) -> str:
        quoted = match.group(2).startswith("`") and match.group(2).endswith("`")  # a path in a code span
        return f"`{fact(match.group(1))}`" if quoted else fact(match.group(1))

    return FACT.sub(put_fact, MARKER.sub(replace, markdown))


def on_page_markdown(markdown: str, **_: Any) -> str:
    """mkdocs hook: fill in the page's generated sections."""
    try:
        return expand(markdown)
    except GeneratorError as exc:
        from mkdocs.exceptions import PluginError

        raise PluginError(str(exc)) from exc
