"""analyze-study on replayed participants: every number in its tables checked against the capture logs."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from evorobogami.cli import main
from evorobogami.evolution.analysis.study_report import alleles_changed, build_study_report
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import RunFolder
from evorobogami.sim.design import design_from_dict, neutral_design, set_allele
from evorobogami.study.config import load_config
from evorobogami.study.export import export_dataset, write_dataset
from evorobogami.study.log import read_events
from evorobogami.study.registry import events_path, list_participants
from evorobogami.study.replay import load_replay_script, replay_script_from_dict, run_replay_headless

REPLAYS = Path(__file__).resolve().parents[3] / "data" / "replays"


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two synthetic participants and one scripted stand-in for a person (``synthetic: false``), 0.3 s walks."""
    data = tmp_path_factory.mktemp("study") / "data"
    config = load_config(overrides={"data_dir": data, "simulation_duration_s": 0.3})
    for name in ("synthetic-01", "synthetic-02"):
        run_replay_headless(load_replay_script(REPLAYS / f"{name}.json"), config)
    demo = json.loads((REPLAYS / "demo.json").read_text(encoding="utf-8"))
    demo.update(participant="P01", synthetic=False)
    demo.pop("expected", None)
    run_replay_headless(replay_script_from_dict(demo), config)
    return data


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def _logged(data: Path) -> dict[tuple[str, str], list[dict]]:
    """(participant, env) -> the task simulation events, in order, straight from the logs."""
    found: dict[tuple[str, str], list[dict]] = {}
    for participant in list_participants(data):
        events, _warnings = read_events(events_path(data, participant))
        for event in events:
            if event["event"] == "simulation" and event["environment"] != "practice":
                found.setdefault((participant, event["environment"]), []).append(event)
    return found


def test_alleles_changed_counts_paths() -> None:
    neutral = neutral_design()
    assert alleles_changed(neutral, neutral) == 0
    two = set_allele(set_allele(neutral, "body_scale.x", 1.3), "legs[0].links[1].shape", 2)
    assert alleles_changed(neutral, two) == 2
    six_legs = set_allele(neutral, "num_legs", 6)  # 2 new legs of 3 links: 2 x (1 + 3 x 2) paths, and num_legs
    assert alleles_changed(neutral, six_legs) == 15


@pytest.mark.slow
def test_tables_match_the_capture_logs(study: Path, tmp_path: Path) -> None:
    report = build_study_report(study, tmp_path / "report")
    logged = _logged(study)
    rows = {row["env"]: row for row in _csv(tmp_path / "report" / "tables" / "environments.csv")}
    assert set(rows) == {"ground", "sine", "valley"}
    for env, row in rows.items():
        per_participant = {p: events for (p, e), events in logged.items() if e == env}
        unique_fitness = []
        for events in per_participant.values():
            seen = set()
            for event in events:
                key = json.dumps(event["design"], sort_keys=True)
                if key not in seen:
                    seen.add(key)
                    unique_fitness.append(event["result"]["fitness"])
        assert int(row["participants"]) == len(per_participant) == 3
        assert int(row["synthetic_participants"]) == 2
        assert int(row["simulations"]) == sum(len(v) for v in per_participant.values())
        assert int(row["unique_designs"]) == len(unique_fitness)
        assert float(row["mean_fitness"]) == pytest.approx(np.mean(unique_fitness), rel=1e-12)
        assert float(row["best_fitness"]) == pytest.approx(max(unique_fitness), rel=1e-12)
        assert float(row["mean_seconds_per_update"]) >= 0.0
    # The unique count is the export's.
    summary = export_dataset(study)["summary"]
    assert {env: int(r["unique_designs"]) for env, r in rows.items()} == {
        env: s["unique_designs"] for env, s in summary.items()}

    progression = _csv(tmp_path / "report" / "tables" / "progression.csv")
    for row in progression:
        event = logged[(row["participant"], row["env"])][int(row["version"])]
        assert float(row["fitness"]) == event["result"]["fitness"]
        assert row["synthetic"] == str(row["participant"] != "P01")
    assert len(progression) == sum(len(v) for v in logged.values())

    changes = _csv(tmp_path / "report" / "tables" / "design-change.csv")
    assert len(changes) == sum(len(v) - 1 for v in logged.values())
    for row in changes:
        events = logged[(row["participant"], row["env"])]
        update = int(row["update"])
        before, after = np.array(events[update - 1]["genome"]), np.array(events[update]["genome"])
        assert float(row["genome_l1"]) == pytest.approx(np.abs(after - before).sum(), rel=1e-12)
        assert (int(row["alleles_changed"]) == 0) == (events[update - 1]["design"] == events[update]["design"])
    summary_rows = _csv(tmp_path / "report" / "tables" / "design-change-summary.csv")
    for row in summary_rows:
        picked = [float(r["genome_l1"]) for r in changes if r["env"] == row["env"] and r["update"] == row["update"]]
        assert float(row["mean_genome_l1"]) == pytest.approx(np.mean(picked))

    text = report.report_path.read_text(encoding="utf-8")
    assert "2 SYNTHETIC" in text and "synthetic-01" in text
    for name in ("ground-progression.png", "sine-progression.png", "valley-progression.png", "design-change.png",
                 "human-archives.png"):
        path = tmp_path / "report" / "figures" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"figures/{name}" in text


@pytest.mark.slow
def test_exclude_synthetic_and_the_table_against_runs(study: Path, tmp_path: Path) -> None:
    designs = tmp_path / "designs.json"
    write_dataset(export_dataset(study), designs)
    runs = tmp_path / "runs"
    for humans, label in ((0, "H0"), (3, "H3")):
        config = RunConfig(env="ground", seed=1, iterations=2, batch_size=4, initial_population=6, humans=humans,
                           designs=str(designs) if humans else None, duration_s=0.3)
        run_map_elites(config, runs / f"ground-{label}")
    out = tmp_path / "report"
    assert main(["analyze-study", "--data", str(study), "--out", str(out), "--runs", str(runs),
                 "--exclude-synthetic"]) == 0
    rows = {row["env"]: row for row in _csv(out / "tables" / "environments.csv")}
    assert {int(r["participants"]) for r in rows.values()} == {1}
    assert {r["participant"] for r in _csv(out / "tables" / "progression.csv")} == {"P01"}
    table = {(r["env"], r["row"]): r for r in _csv(out / "tables" / "human-vs-evolution.csv")}
    assert set(table) == {("ground", "mean"), ("ground", "best")}
    p01 = [e["result"]["fitness"] for e in _logged(study)[("P01", "ground")]]
    unique = list(dict.fromkeys(p01))  # the demo's designs differ whenever their fitness does
    for kind, column, human in (("mean", "mean_fitness", np.mean(unique)), ("best", "best_fitness", max(p01))):
        row = table[("ground", kind)]
        assert float(row["human"]) == pytest.approx(human, rel=1e-12)
        for label in ("H0", "H3"):
            metrics = RunFolder(runs / f"ground-{label}").read_metrics()
            assert float(row[f"{label}_initial"]) == metrics[column][0]
            assert float(row[f"{label}_final"]) == metrics[column][-1]
        final_h0 = float(row["H0_final"])
        ratio = float(row["human_over_final_h0"])
        assert ratio == pytest.approx(human / final_h0) if final_h0 > 0 else math.isnan(ratio)
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "Excluded as synthetic" in text and "G(B)" in text and "H3 I" in text
    assert "the study 0.3 s" in text  # the simulated time of both, side by side
    assert main(["analyze-study", "--data", str(tmp_path / "nowhere"), "--out", str(out)]) == 2


def _hand_cell(design: dict) -> tuple[int, int]:
    """The archive cell of a design, by hand: 20 equal bins of each normalised feature (pyribs adds 1e-6)."""
    from evorobogami.sim.morphology import features

    return tuple(min(int(20 * value + 1e-6), 19) for value in features(design_from_dict(design)))  # type: ignore[return-value]


@pytest.fixture(scope="module")
def tiny_campaign(study: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ground only: H0 and H3 (seeded from the study's export), 2 iterations of 4 children, 0.3 s walks."""
    folder = tmp_path_factory.mktemp("space")
    designs = folder / "designs.json"
    write_dataset(export_dataset(study), designs)
    for humans, label in ((0, "H0"), (3, "H3")):
        for seed in (1, 2):
            config = RunConfig(env="ground", seed=seed, iterations=2, batch_size=4, initial_population=6,
                               humans=humans, designs=str(designs) if humans else None, duration_s=0.3,
                               condition=label)
            run_map_elites(config, folder / "runs" / label / f"rep-{seed}")
    return folder / "runs"


@pytest.mark.slow
def test_where_humans_and_evolution_go_matches_a_hand_count(study: Path, tiny_campaign: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    assert main(["analyze-study", "--data", str(study), "--out", str(out), "--runs", str(tiny_campaign)]) == 0
    # By hand: the cells of every logged ground design with a fitness, and of every final elite.
    human: dict[tuple[int, int], float] = {}
    for (_participant, env), events in _logged(study).items():
        for event in events:
            fitness = event["result"]["fitness"]
            if env == "ground" and fitness is not None:
                cell = _hand_cell(event["design"])
                human[cell] = max(human.get(cell, -math.inf), fitness)
    assert human
    rows = {r["condition"]: r for r in _csv(out / "tables" / "design-space.csv")}
    assert set(rows) == {"H0", "H3"}
    for label, row in rows.items():
        evolved: dict[tuple[int, int], float] = {}
        for run in sorted((tiny_campaign / label).iterdir()):
            for elite in json.loads((run / "archive.json").read_text())["elites"]:
                cell = tuple(elite["cell"])
                evolved[cell] = max(evolved.get(cell, -math.inf), elite["fitness"])
        shared = set(human) & set(evolved)
        assert row["env"] == "ground" and int(row["runs"]) == 2
        assert int(row["human_cells"]) == len(human) and int(row["evolution_cells"]) == len(evolved)
        assert int(row["only_humans"]) == len(set(human) - set(evolved))
        assert int(row["only_evolution"]) == len(set(evolved) - set(human))
        assert int(row["both"]) == len(shared)
        assert int(row["humans_better"]) == sum(human[c] > evolved[c] for c in shared)
        if shared:
            assert float(row["human_mean_best_shared"]) == pytest.approx(np.mean([human[c] for c in shared]))
            assert float(row["evolution_mean_best_shared"]) == pytest.approx(np.mean([evolved[c] for c in shared]))
    # H3's initial population holds 3 of the humans' designs, so it shares at least one cell with them.
    assert int(rows["H3"]["both"]) >= 1
    cells = _csv(out / "tables" / "design-space-cells.csv")
    assert {(r["condition"], r["kind"]) for r in cells} <= {(c, k) for c in ("H0", "H3")
                                                             for k in ("only humans", "only evolution", "both")}
    assert sum(r["condition"] == "H3" and r["kind"] == "both" for r in cells) == int(rows["H3"]["both"])
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "## Where humans and evolution go" in text and "figures/design-space.png" in text
    assert "without finished runs, left out: sine, valley." in text  # only Ground was run
    assert (out / "figures" / "design-space.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # analyze links to the same section when given the study folder.
    runs_report = tmp_path / "runs-report"
    assert main(["analyze", str(tiny_campaign), "--out", str(runs_report), "--no-gifs", "--data", str(study)]) == 0
    linked = (runs_report / "report.md").read_text(encoding="utf-8")
    assert "[design-space.md](design-space.md)" in linked
    assert (runs_report / "design-space.md").read_text(encoding="utf-8").startswith("# Where humans and evolution go")
    assert _csv(runs_report / "tables" / "design-space.csv") == _csv(out / "tables" / "design-space.csv")
    # ... or a design dataset, such as the export the campaign was seeded from: each design once, same cells.
    from_dataset = tmp_path / "dataset-report"
    assert main(["analyze", str(tiny_campaign), "--out", str(from_dataset), "--no-gifs",
                 "--data", str(tiny_campaign.parent / "designs.json")]) == 0
    assert _csv(from_dataset / "tables" / "design-space.csv") == _csv(out / "tables" / "design-space.csv")
    assert "an unrecorded time" in (from_dataset / "design-space.md").read_text(encoding="utf-8")
    assert main(["analyze", str(tiny_campaign), "--out", str(tmp_path / "r"), "--data", str(tmp_path / "no")]) == 2


# ---------------------------------------------------------------- a study in progress


def _prefix_points(lines: list[bytes]) -> list[int]:
    """Line counts at which the study moved on (a new kind of event, or a new environment): a study in progress."""
    points, last = [], None
    for number, raw in enumerate(lines, start=1):
        event = json.loads(raw)
        key = (event["event"], event.get("environment"))
        if key != last:
            points.append(number)
        last = key
    return points


@pytest.mark.slow
def test_every_prefix_of_a_study_gives_a_report_that_says_what_is_not_there_yet(study: Path,
                                                                                tmp_path: Path) -> None:
    """A participant still in the first environment used to fail with `max() arg is an empty sequence` and leave
    half a report; every prefix of a valid log (and one cut in mid-line) now gives a whole report."""
    log = events_path(study, "P01").read_bytes()
    lines = log.splitlines(keepends=True)
    points = _prefix_points(lines)
    assert len(points) >= 8  # consent, tutorial, practice, each environment, the end
    cuts = [sum(len(line) for line in lines[:n]) for n in points]
    cuts.append(cuts[len(cuts) // 2] + 40)  # a crash in the middle of a line
    for k, cut in enumerate(cuts):
        data = tmp_path / f"data-{k}"
        (data / "participants" / "P01").mkdir(parents=True)
        (data / "participants" / "P01" / "events.jsonl").write_bytes(log[:cut])
        out = tmp_path / f"report-{k}"
        assert main(["analyze-study", "--data", str(data), "--out", str(out)]) == 0, f"prefix of {cut} bytes"
        report = (out / "report.md").read_text(encoding="utf-8")
        finished = b'"event": "session_end"' in log[:cut]
        assert ("## Not there yet" in report) == (not finished), cut
        whole = [json.loads(line) for line in log[:cut].splitlines(keepends=True) if line.endswith(b"\n")]
        simulated = {e["environment"] for e in whole if e["event"] == "simulation"} - {"practice"}
        for env in ("ground", "sine", "valley"):
            assert (out / "figures" / f"{env}-progression.png").exists() == (env in simulated), (cut, env)
            if env not in simulated:
                assert f"no task simulation in {env} yet" in report or "no participant has made a task" in report
        assert (out / "figures" / "human-archives.png").exists() == bool(simulated)
        if simulated:  # a map per environment with designs, and the designs per cell (3.6 in each, 110 dpi)
            with Image.open(out / "figures" / "human-archives.png") as figure:
                assert figure.width == round((3.6 * (len(simulated) + 1) + 1) * 110), (cut, simulated)
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left


def test_a_failed_report_leaves_no_report_and_an_old_one_as_it_was(study: Path, tmp_path: Path) -> None:
    """Written whole or not at all: the analysis fails after its figures are drawn (--runs holds no run)."""
    empty_runs = tmp_path / "runs"
    empty_runs.mkdir()
    out = tmp_path / "report"
    assert main(["analyze-study", "--data", str(study), "--out", str(out), "--runs", str(empty_runs)]) == 2
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # no staging folder either
    out.mkdir()
    (out / "report.md").write_text("the report of yesterday\n")
    (out / "notes.txt").write_text("mine\n")
    assert main(["analyze-study", "--data", str(study), "--out", str(out), "--runs", str(empty_runs)]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "report.md"]
    assert (out / "report.md").read_text() == "the report of yesterday\n"
    assert main(["analyze-study", "--data", str(study), "--out", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine\n"  # a file the report does not make is kept
    assert "# EvoRobogami human-study report" in (out / "report.md").read_text()
    assert "no median under 5 participants (n=3" in (out / "report.md").read_text()  # the figure's caption says why
    assert (out / "tables" / "environments.csv").is_file()


def test_the_progression_figure_hides_no_participant_and_marks_n(study: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """3 participants: a line each and no median (it would be one of their lines and cover it); 6: a median, pale
    and under every participant's line, with n in its legend entry."""
    import dataclasses

    from evorobogami.evolution.analysis import study_plots
    from evorobogami.evolution.analysis.study_data import load_study

    figures: list = []
    monkeypatch.setattr(study_plots, "save_figure", lambda figure, path, **_: figures.append(figure))
    three = load_study(study)
    study_plots.plot_progression(three, "ground", tmp_path / "three.png")
    six = dataclasses.replace(three, synthetic={**three.synthetic, **{f"{p}-b": s for p, s in three.synthetic.items()}},
                              simulations=three.simulations + [
                                  dataclasses.replace(s, participant=f"{s.participant}-b",
                                                      fitness=None if s.fitness is None else s.fitness + 0.01)
                                  for s in three.simulations])
    study_plots.plot_progression(six, "ground", tmp_path / "six.png")
    few, many = (figure.axes[0] for figure in figures)

    lines = {line.get_label(): line for line in few.lines}
    assert set(lines) == {"synthetic-01*", "synthetic-02*", "P01"}  # every participant, nothing over them
    assert "n=3 participants, no median under 5" in few.get_title()
    logged = _logged(study)
    for participant, label in (("synthetic-01", "synthetic-01*"), ("P01", "P01")):
        fitness = [e["result"]["fitness"] for e in logged[(participant, "ground")]]
        assert list(lines[label].get_ydata()) == pytest.approx(fitness)

    (median,) = [line for line in many.lines if line.get_label().startswith("median")]
    participants = [line for line in many.lines if line is not median]
    assert len(participants) == 6 and "n=6 participants" in many.get_title()
    assert median.get_zorder() < min(line.get_zorder() for line in participants)
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in participants]
    longest = max(len(y) for y in ys)
    columns = [[y[i] for y in ys if i < len(y) and np.isfinite(y[i])] for i in range(longest)]
    counts = [len(c) for c in columns]
    assert min(counts) < 5  # P01 made fewer Ground designs: those last designs have 4 values
    shown = sorted({n for n in counts if n >= 5})
    assert median.get_label() == (f"median (n={shown[0]})" if len(shown) == 1 else
                                  f"median (n={shown[0]}-{shown[-1]} per design)")
    expected = [np.median(c) if len(c) >= 5 else np.nan for c in columns]  # no median point of under 5 either
    assert list(median.get_ydata()) == pytest.approx(expected, nan_ok=True)


def test_the_median_legend_gives_the_participants_behind_each_point(study: Path, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The legend's "median (n=...)" read from the drawn figure, against the designs each participant made (from the
    capture logs): one n when every design has the same participants, "n=a-b per design" when some made fewer
    designs, the median entry only from 5 participants on."""
    import dataclasses

    from evorobogami.evolution.analysis import study_plots
    from evorobogami.evolution.analysis.study_data import load_study

    figures: list = []
    monkeypatch.setattr(study_plots, "save_figure", lambda figure, path, **_: figures.append(figure))
    three = load_study(study)
    designs_made = {participant: len(events) for (participant, env), events in _logged(study).items()
                    if env == "ground"}
    full, fewer = "synthetic-01", "P01"
    made = designs_made[fewer]
    assert designs_made[full] == 11 and 0 < made < 11  # the stand-in for a person stopped early

    def copies(wanted: dict[str, int]):  # a study of `wanted[p]` participants who each made p's designs
        simulations, synthetic = [], {}
        for participant, count in wanted.items():
            for k in range(count):
                name = f"{participant}-{k}"
                synthetic[name] = three.synthetic[participant]
                simulations += [dataclasses.replace(s, participant=name) for s in three.simulations
                                if s.participant == participant]
        return dataclasses.replace(three, simulations=simulations, synthetic=synthetic)

    def median_legend(wanted: dict[str, int]) -> list[str]:
        study_plots.plot_progression(copies(wanted), "ground", tmp_path / "progression.png")
        legend = figures[-1].axes[0].get_legend()
        return [text.get_text() for text in legend.get_texts() if text.get_text().startswith("median")]

    assert median_legend({full: 4}) == []  # under 5: no median, so no legend entry for one
    assert median_legend({full: 5}) == ["median (n=5)"]

    def median_points() -> np.ndarray:
        line = next(line for line in figures[-1].axes[0].lines if line.get_label().startswith("median"))
        return np.isfinite(np.asarray(line.get_ydata(), dtype=float))

    # 4 made all 11 designs and 2 only the first `made`: 6 behind those, then 4, too few for a median point
    assert median_legend({full: 4, fewer: 2}) == ["median (n=6)"]
    assert list(median_points()) == [True] * made + [False] * (11 - made)
    # 5 made all 11 and 2 stopped early: 7 behind each early design, 5 behind each later one
    assert median_legend({full: 5, fewer: 2}) == ["median (n=5-7 per design)"]
    assert median_points().all()
