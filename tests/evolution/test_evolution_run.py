"""MAP-Elites runs: metrics, determinism across back-ends, checkpoints and resume, the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from evorobogami.cli import main as cli_main
from evorobogami.evolution.archive import elites_by_index
from evorobogami.evolution.evaluation import DaskEvaluator, ProcessPoolEvaluator, SerialEvaluator
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import (
    ARCHIVE_FILE,
    CHECKPOINT_FILE,
    METRIC_COLUMNS,
    METRICS_FILE,
    PICKLE_CHECKPOINT_FILE,
    PREVIOUS_CHECKPOINT_FILE,
    PREVIOUS_PICKLE_CHECKPOINT_FILE,
    RUN_FILE,
    RUN_LOCK,
    SEEDS_FILE,
    PickleCheckpointError,
    RunFolder,
)
from evorobogami.sim.design import design_from_dict, design_from_genome, design_to_dict, design_to_genome

TIMING_COLUMNS = ("eval_seconds", "wall_seconds")
SMALL = {"env": "ground", "seed": 11, "batch_size": 4, "initial_population": 6, "duration_s": 0.5}


def _config(**changes) -> RunConfig:
    return RunConfig(**{**SMALL, "iterations": 3, **changes})


def _assert_same_run(first: Path, second: Path) -> None:
    assert (first / ARCHIVE_FILE).read_bytes() == (second / ARCHIVE_FILE).read_bytes()
    a, b = RunFolder(first).read_metrics(), RunFolder(second).read_metrics()
    for column in METRIC_COLUMNS:
        if column not in TIMING_COLUMNS:
            assert np.array_equal(a[column], b[column], equal_nan=True), column


def _assert_same_archive(first, second) -> None:
    a, b = elites_by_index(first), elites_by_index(second)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name]), name


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of 6 iterations, in this process."""
    out = tmp_path_factory.mktemp("reference") / "run"
    run_map_elites(_config(iterations=6), out)
    return out


def test_metrics_file_and_final_archive(reference: Path):
    metrics = RunFolder(reference).read_metrics()
    assert list(metrics["iteration"]) == list(range(7))
    assert list(metrics["evaluations"]) == [6 + 4 * i for i in range(7)]
    assert np.all(np.diff(metrics["num_elites"]) >= 0)
    assert np.all(np.diff(metrics["best_fitness"]) >= 0)
    assert np.all(metrics["coverage"] == metrics["num_elites"] / 400)
    archive = json.loads((reference / ARCHIVE_FILE).read_text())
    assert archive["iteration"] == 6 and archive["env"] == "ground"
    assert len(archive["elites"]) == int(metrics["num_elites"][-1])
    assert archive["metrics"]["qd_score"] == metrics["qd_score"][-1]
    for elite in archive["elites"]:
        assert design_from_dict(elite["design"]) == design_from_genome(np.array(elite["genome"]))
    seeds = json.loads((reference / SEEDS_FILE).read_text())
    assert [p["origin"] for p in seeds["population"]] == ["random"] * 6


def test_an_elite_simulates_again_to_its_archived_fitness(reference: Path):
    from evorobogami.sim.simulation import simulate

    elite = max(json.loads((reference / ARCHIVE_FILE).read_text())["elites"], key=lambda e: e["fitness"])
    result = simulate(design_from_dict(elite["design"]), "ground", duration_s=0.5)
    assert result.fitness == elite["fitness"]


@pytest.mark.slow
def test_same_seed_same_archive_with_one_or_two_worker_processes(reference: Path, tmp_path: Path):
    with ProcessPoolEvaluator(2) as pool:
        run_map_elites(_config(iterations=6), tmp_path / "pool", evaluator=pool)
    _assert_same_run(reference, tmp_path / "pool")


def test_a_different_seed_gives_a_different_archive(reference: Path, tmp_path: Path):
    run_map_elites(_config(iterations=6, seed=12), tmp_path / "other")
    assert (reference / ARCHIVE_FILE).read_bytes() != (tmp_path / "other" / ARCHIVE_FILE).read_bytes()


def test_dask_local_cluster_gives_the_same_archive(reference: Path, tmp_path: Path):
    """A real scheduler on loopback TCP, reached by address as `--dask tcp://HOST:PORT` does."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        with DaskEvaluator(cluster.scheduler_address) as evaluator:
            result = run_map_elites(_config(iterations=6), tmp_path / "dask", evaluator=evaluator)
    assert result.evaluations == 6 + 6 * 4
    _assert_same_run(reference, tmp_path / "dask")


def test_run_three_then_resume_to_six_equals_six(reference: Path, tmp_path: Path):
    out = tmp_path / "resumed"
    first = run_map_elites(_config(iterations=3), out)
    assert first.iteration == 3
    resumed = run_map_elites(_config(iterations=6), out, resume=True)
    assert resumed.iteration == 6
    _assert_same_run(reference, out)


def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_damaged_last_checkpoint_falls_back_one_iteration_and_says_so(reference: Path, tmp_path: Path):
    out = tmp_path / "damaged"
    run_map_elites(_config(iterations=3), out)
    _flip_a_byte(out / CHECKPOINT_FILE)
    notes: list[str] = []
    resumed = run_map_elites(_config(iterations=6), out, resume=True, notify=notes.append)
    assert len(notes) == 1 and "sha256 does not match" in notes[0] and "iteration 2" in notes[0]
    assert resumed.notes == tuple(notes)
    _assert_same_run(reference, out)  # iteration 3 was redone with the same draws: bit for bit the same


def test_a_crash_between_the_checkpoint_renames_resumes_from_the_previous(reference: Path, tmp_path: Path):
    out = tmp_path / "renamed"
    run_map_elites(_config(iterations=3), out)
    os.replace(out / CHECKPOINT_FILE, out / PREVIOUS_CHECKPOINT_FILE)  # as save_checkpoint leaves it mid-way
    notes: list[str] = []
    run_map_elites(_config(iterations=6), out, resume=True, notify=notes.append)
    assert len(notes) == 1 and "is missing" in notes[0]
    _assert_same_run(reference, out)


def _as_pickle_checkpoints(out: Path, version: int) -> None:
    """Replace a run's checkpoints by the version 1 (bare pickle) or 2 (header + pickle) files they once were."""
    import hashlib
    import pickle

    from evorobogami.evolution.run_folder import _read_checkpoint

    folder = RunFolder(out)
    for name, old_name in ((CHECKPOINT_FILE, PICKLE_CHECKPOINT_FILE),
                           (PREVIOUS_CHECKPOINT_FILE, PREVIOUS_PICKLE_CHECKPOINT_FILE)):
        state, config = _read_checkpoint(folder, name, trust_pickle=False)
        payload = pickle.dumps({
            "format": "evorobogami-checkpoint", "format_version": version, "config": config,
            "iteration": state.iteration, "evaluations": state.evaluations,
            "failed_evaluations": state.failed_evaluations, "metrics_offset": state.metrics_offset,
            "wall_seconds": state.wall_seconds, "rng_state": state.rng.bit_generator.state,
            "archive": state.archive, "lineage": state.lineage,
        })
        header = f"evorobogami-checkpoint 2 {len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode()
        (out / old_name).write_bytes(payload if version == 1 else header + payload)
        (out / name).unlink()


@pytest.mark.parametrize("version", [1, 2])
def test_a_pickle_checkpoint_is_read_only_when_trusted_and_then_resumes_bit_for_bit(reference: Path, tmp_path: Path,
                                                                                     version: int):
    out = tmp_path / f"version-{version}"
    run_map_elites(_config(iterations=3), out)
    _as_pickle_checkpoints(out, version)
    assert sorted(p.name for p in out.glob("checkpoint*")) == [PICKLE_CHECKPOINT_FILE, PREVIOUS_PICKLE_CHECKPOINT_FILE]
    with pytest.raises(PickleCheckpointError, match="--trust-pickle"):
        run_map_elites(_config(iterations=6), out, resume=True)
    notes: list[str] = []
    run_map_elites(_config(iterations=6), out, resume=True, notify=notes.append, trust_pickle=True)
    assert notes == []
    _assert_same_run(reference, out)
    assert (out / CHECKPOINT_FILE).read_bytes().startswith(b"evorobogami-checkpoint 3 ")


@pytest.mark.slow
def test_resume_without_a_checkpoint_is_refused_and_restart_starts_again(reference: Path, tmp_path: Path):
    from evorobogami.evolution.errors import RunDirectoryError

    out = tmp_path / "no-checkpoint"
    run_map_elites(_config(iterations=6, seed=12), out)
    for name in (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE):
        (out / name).unlink()
    saved = {path.name: path.read_bytes() for path in out.iterdir()}
    with pytest.raises(RunDirectoryError, match="has a run but no checkpoint; move it away or pass --restart"):
        run_map_elites(_config(iterations=6, seed=12), out, resume=True)
    assert {path.name: path.read_bytes() for path in out.iterdir()} == saved  # nothing truncated
    run_map_elites(_config(iterations=6), out, restart=True)  # the explicit flag: another seed, from scratch
    _assert_same_run(reference, out)


def test_a_run_killed_during_its_initial_population_starts_again_on_resume(reference: Path, tmp_path: Path):
    out = tmp_path / "killed-at-zero"
    with pytest.raises(KeyboardInterrupt):
        run_map_elites(_config(iterations=6), out, evaluator=_Interrupting(0))
    assert sorted(p.name for p in out.iterdir()) == [METRICS_FILE, RUN_FILE, RUN_LOCK, SEEDS_FILE]
    run_map_elites(_config(iterations=6), out, resume=True)  # nothing was computed, so nothing is lost
    _assert_same_run(reference, out)


class _Interrupting(SerialEvaluator):
    """Stops the run (as Ctrl-C would) in the middle of the n-th batch, after part of it was simulated."""

    def __init__(self, calls_before: int) -> None:
        self.calls_left = calls_before

    def evaluate(self, genomes, env, duration_s):
        if self.calls_left == 0:
            super().evaluate(genomes[:2], env, duration_s)
            raise KeyboardInterrupt
        self.calls_left -= 1
        return super().evaluate(genomes, env, duration_s)


@pytest.mark.parametrize("calls_before", [0, 1, 4])
def test_interrupted_mid_iteration_then_resumed_equals_uninterrupted(reference: Path, tmp_path: Path, calls_before):
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        run_map_elites(_config(iterations=6), out, evaluator=_Interrupting(calls_before))
    assert not (out / ARCHIVE_FILE).exists()
    run_map_elites(_config(iterations=6), out, resume=True)
    _assert_same_run(reference, out)


@pytest.mark.slow
def test_killed_process_resumes_to_the_same_archive(tmp_path: Path):
    """SIGKILL a real `evorobogami evolve` process mid-run, resume it with the CLI, compare."""
    out, straight = tmp_path / "killed", tmp_path / "straight"
    args = ["evolve", "--env", "sine", "--seed", "5", "--iterations", "40", "--batch", "4",
            "--initial-population", "6", "--duration", "0.5", "--workers", "1", "--no-progress"]
    process = subprocess.Popen([sys.executable, "-m", "evorobogami.cli", *args, "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = out / METRICS_FILE
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if metrics.exists() and metrics.read_text().count("\n") >= 4:  # header and iterations 0..2
            break
        time.sleep(0.005)
    assert process.poll() is None, "the run ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (out / ARCHIVE_FILE).exists()
    assert cli_main([*args, "--out", str(out), "--resume"]) == 0
    assert cli_main([*args, "--out", str(straight)]) == 0
    _assert_same_run(straight, out)


def test_resume_with_only_the_folder_reads_the_settings_from_it(tmp_path: Path, capsys):
    out = tmp_path / "run"
    base = ["evolve", "--env", "valley", "--seed", "3", "--iterations", "1", "--batch", "4",
            "--initial-population", "4", "--duration", "0.5", "--workers", "1", "--no-progress", "--out", str(out)]
    assert cli_main(base) == 0
    assert cli_main(["evolve", "--out", str(out), "--resume", "--iterations", "2", "--no-progress",
                     "--workers", "1"]) == 0
    assert json.loads((out / ARCHIVE_FILE).read_text())["iteration"] == 2
    assert "valley H0: 2 iterations, 12 evaluations" in capsys.readouterr().out


@pytest.fixture()
def dataset(tmp_path: Path) -> Path:
    """An export-format dataset of 4 participants x 3 versions with assigned fitness (test input)."""
    rng = np.random.default_rng(0)
    records = []
    for p in range(4):
        for v in range(3):
            genome = rng.random(53)
            records.append({"participant": f"P{p:02d}", "version": v, "fitness": float(p + v / 10), "synthetic": False,
                            "design": design_to_dict(design_from_genome(genome)), "genome": genome.tolist()})
    path = tmp_path / "designs.json"
    path.write_text(json.dumps({"format": "evorobogami-designs", "format_version": 1,
                                "environments": {"ground": records}}))
    return path


def test_human_designs_seed_the_run_and_random_ones_change_with_the_seed(dataset: Path, tmp_path: Path):
    chosen = {}
    for seed in (1, 2):
        out = tmp_path / f"h3-{seed}"
        run_map_elites(_config(iterations=1, seed=seed, humans=3, designs=str(dataset)), out)
        population = json.loads((out / SEEDS_FILE).read_text())["population"]
        assert [p["origin"] for p in population] == ["human"] * 3 + ["random"] * 3
        # H3 takes the paper's cap for 3..5 humans, one per participant: the best version of the 3 best people.
        assert [(p["participant"], p["version"]) for p in population[:3]] == [("P03", "2"), ("P02", "2"), ("P01", "2")]
        chosen[seed] = population
    assert [p["genome"] for p in chosen[1][:3]] == [p["genome"] for p in chosen[2][:3]]
    assert chosen[1][3]["genome"] != chosen[2][3]["genome"]
    design = json.loads(dataset.read_text())["environments"]["ground"][11]["design"]
    assert chosen[1][0]["genome"] == design_to_genome(design_from_dict(design)).tolist()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--humans", "5"], "--humans 5 needs --designs"),
        (["--iterations", "-2"], "--iterations must be a whole number of at least 0, got -2"),
        (["--initial-population", "1000000000"], "--initial-population must be a whole number of at most 100000"),
        (["--duration", "-1"], "--duration must be in"),
        (["--workers", "0"], "--workers must be in [1, 4096], got 0"),
        (["--humans", "3", "--designs", "/nonexistent/designs.json"], "does not exist"),
        (["--batch", "0"], "batch must be a whole number"),
        (["--humans", "40"], "more than the initial population"),
    ],
)
def test_cli_errors_are_one_line_and_exit_2(tmp_path: Path, capsys, extra, message):
    args = ["evolve", "--env", "ground", "--seed", "1", "--iterations", "1", "--out", str(tmp_path / "r"),
            "--no-progress", *extra]
    assert cli_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("evorobogami evolve: error:") and message in err and "\n" not in err
    assert not (tmp_path / "r").exists()  # nothing half-made to trip over on the next try


def test_cli_refuses_to_overwrite_or_change_a_run(tmp_path: Path, capsys):
    out = tmp_path / "run"
    base = ["evolve", "--env", "ground", "--iterations", "1", "--batch", "4", "--initial-population", "4",
            "--duration", "0.5", "--workers", "1", "--no-progress", "--out", str(out)]
    assert cli_main([*base, "--seed", "1"]) == 0
    capsys.readouterr()
    assert cli_main([*base, "--seed", "1"]) == 2
    assert "already holds a run; pass --resume" in capsys.readouterr().err
    assert cli_main([*base, "--seed", "2", "--resume"]) == 2
    assert "seed=1, not 2" in capsys.readouterr().err
    assert cli_main(["evolve", "--out", str(tmp_path / "fresh"), "--no-progress"]) == 2
    assert "--env is required" in capsys.readouterr().err


def test_a_dead_worker_process_is_one_clear_error():
    import threading

    from evorobogami.evolution.errors import EvolutionError
    from evorobogami.evolution.operators import random_genomes

    genomes = random_genomes(10, np.random.default_rng(0))
    with ProcessPoolEvaluator(1) as pool:
        pool.evaluate(genomes[:1], "ground", 0.5)
        worker = next(iter(pool._executor._processes))
        killer = threading.Timer(0.2, os.kill, (worker, signal.SIGKILL))
        killer.start()
        with pytest.raises(EvolutionError, match="worker process died"):
            pool.evaluate(genomes, "ground", 5.0)
        killer.join()
