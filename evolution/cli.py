"""evolution's subcommands: `evolve`, `experiment` and `analyze`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from evorobogami.evolution.run import RunConfig

_RUN_OPTIONS = {
    # option dest -> RunConfig field
    "env": "env",
    "seed": "seed",
    "iterations": "iterations",
    "batch": "batch_size",
    "initial_population": "initial_population",
    "humans": "humans",
    "max_per_participant": "max_per_participant",
    "designs": "designs",
    "duration": "duration_s",
}
# RunConfig field -> the option a user typed, for messages about a setting
_OPTION_OF = {field: "--" + opt.replace("_", "-") for opt, field in _RUN_OPTIONS.items()}


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from evorobogami.sim.environments import ENVIRONMENT_NAMES

    evolve = subparsers.add_parser(
        "evolve",
        help="run MAP-Elites seeded with human designs",
        description="Run MAP-Elites (the paper's defaults: 30 initial designs, 2000 iterations of 30 children, "
        "a 20x20 archive). With --resume or --restart, settings not given are read from the run folder.",
    )
    evolve.add_argument("--env", choices=ENVIRONMENT_NAMES, help="environment")
    evolve.add_argument("--designs", help="design dataset: `evorobogami export` output, an original study bag or "
                        "processed user file, or a folder of them")
    evolve.add_argument("--humans", type=int, help="human designs in the initial population (default: 0)")
    evolve.add_argument("--max-per-participant", type=int, dest="max_per_participant",
                        help="at most K designs per participant (default: the paper's, H5 1, H15 2, H25/H30 3)")
    evolve.add_argument("--exclude-synthetic", action="store_true", help="skip designs marked synthetic")
    evolve.add_argument("--iterations", type=int, help="iterations after the initial population (default: 2000; "
                        "0 evaluates only the initial population)")
    evolve.add_argument("--batch", type=int, help="children per iteration (default: 30)")
    evolve.add_argument("--initial-population", type=int, dest="initial_population",
                        help="initial population size (default: 30)")
    evolve.add_argument("--seed", type=int, help="random seed of the run")
    evolve.add_argument("--duration", type=float, help="simulated seconds per evaluation (default: 30)")
    evolve.add_argument("--out", required=True, help="run folder")
    engine = evolve.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    engine.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://HOST:8786")
    again = evolve.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    again.add_argument("--restart", action="store_true",
                       help="delete the run in --out (its metrics, checkpoints and archive) and start it again")
    evolve.add_argument("--trust-pickle", action="store_true", dest="trust_pickle",
                        help="with --resume: read a checkpoint of version 1 or 2 (a pickle, which can run any code "
                        "when read; only for a run folder you trust)")
    evolve.add_argument("--no-progress", action="store_true", help="no progress bar")
    evolve.add_argument("--force", action="store_true",
                        help="make the run folder even inside a study's data folder or a participant's folder")
    evolve.set_defaults(handler=run_evolve)

    experiment = subparsers.add_parser("experiment", help="run a campaign: conditions x repeats x environments")
    experiment.add_argument("config", help="campaign TOML file (e.g. data/experiments/default.toml)")
    experiment.add_argument("--out", help="runs folder (default: the config's 'out', else runs/NAME)")
    engine = experiment.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, help="local worker processes (overrides the config)")
    engine.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler address (overrides the config)")
    experiment.add_argument("--trust-pickle", action="store_true", dest="trust_pickle",
                            help="resume interrupted runs from checkpoints of version 1 or 2 (pickles, which can "
                            "run any code when read; only for run folders you trust)")
    experiment.add_argument("--no-progress", action="store_true", help="no progress bars")
    experiment.add_argument("--force", action="store_true",
                            help="make the runs folder even inside a study's data folder or a participant's folder")
    experiment.set_defaults(handler=run_experiment)

    analyze = subparsers.add_parser("analyze", help="report on a folder of runs: curves, box plots, tests, maps")
    analyze.add_argument("runs", help="folder of runs (searched recursively for finished runs)")
    analyze.add_argument("--out", required=True, help="report folder (report.md, figures/, tables/)")
    analyze.add_argument("--skip-iterations", type=int, dest="skip_iterations",
                         help="iterations ignored by the fitness milestones (the initial dip; default: 25 per 2000)")
    analyze.add_argument("--no-gifs", action="store_true", help="do not re-simulate and animate the best elites")
    analyze.add_argument("--data", metavar="STUDY", help="a study's data folder (or a design dataset, such as the "
                         "campaign's): adds design-space.md, where the participants' designs and the final archives "
                         "go on the feature map")
    analyze.add_argument("--force", action="store_true",
                         help="write the report even inside a data, run or campaign folder")
    analyze.set_defaults(handler=run_analyze)

    study = subparsers.add_parser("analyze-study", help="report on a study's data folder: the paper's human-data "
                                  "figures and tables (fitness per update, design change, maps, Table 3 with --runs)")
    study.add_argument("--data", required=True, help="the study's data folder")
    study.add_argument("--out", required=True, help="report folder (report.md, figures/, tables/)")
    study.add_argument("--runs", help="folder of runs: adds the human / initial / final fitness table and where "
                       "humans and evolution go on the feature map")
    study.add_argument("--exclude-synthetic", action="store_true", help="leave out synthetic participants")
    study.add_argument("--force", action="store_true",
                       help="write the report even inside a data, run or campaign folder")
    study.set_defaults(handler=run_analyze_study)


def _run_config(args: argparse.Namespace) -> RunConfig:
    from evorobogami.evolution.errors import EvolutionError, RunConfigError
    from evorobogami.evolution.run import RunConfig, read_run_config
    from evorobogami.evolution.run_folder import RunFolder

    given = {field: getattr(args, opt) for opt, field in _RUN_OPTIONS.items() if getattr(args, opt) is not None}
    if args.exclude_synthetic:
        given["exclude_synthetic"] = True
    if "designs" in given:
        given["designs"] = str(Path(given["designs"]).resolve())
    folder = RunFolder(args.out)
    if (args.resume or args.restart) and folder.has_run():
        values = read_run_config(folder.path).to_dict()
    else:
        for option, field in (("--env", "env"), ("--seed", "seed")):
            if field not in given and args.resume:
                raise EvolutionError(f"no run to resume in {folder} (it has no run file); give {option} to start one")
            if field not in given:
                raise EvolutionError(f"{option} is required (unless --resume continues a run)")
        values = {}  # RunConfig supplies the paper's defaults
    values.update(given)
    try:
        return RunConfig.from_dict(values)
    except RunConfigError as exc:
        if exc.key == "designs":
            raise EvolutionError(f"--humans {values.get('humans')} needs --designs (a design dataset)") from exc
        raise EvolutionError(f"{_OPTION_OF.get(exc.key, exc.key)} {exc.problem}") from exc


def _note(command: str) -> Callable[[str], None]:
    def note(message: str) -> None:
        print(f"evorobogami {command}: note: {message}", file=sys.stderr, flush=True)

    return note


def _check_workers(args: argparse.Namespace) -> None:
    from evorobogami.evolution.errors import EvolutionError
    from evorobogami.evolution.evaluation import MAX_WORKERS

    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise EvolutionError(f"--workers must be in [1, {MAX_WORKERS}], got {args.workers}")


def _check_run_options(args: argparse.Namespace) -> None:
    """The numeric options' ranges, before pyribs and the simulator are imported (seconds): one line at once.

    The same limits and words as ``RunConfig`` (``evolution.run_folder`` holds the limits), which checks again.
    """
    from evorobogami.evolution.errors import EvolutionError
    from evorobogami.evolution.run_folder import MAX_BATCH, MAX_DURATION_S, MAX_ITERATIONS

    duration = args.duration
    if duration is not None and not 0 < duration <= MAX_DURATION_S:
        raise EvolutionError(f"--duration must be in (0, {MAX_DURATION_S:g}] seconds, got {duration!r}")
    for option, value, low, high in (("--seed", args.seed, 0, None), ("--iterations", args.iterations, 0,
                                     MAX_ITERATIONS), ("--batch", args.batch, 1, MAX_BATCH),
                                     ("--initial-population", args.initial_population, 1, MAX_BATCH),
                                     ("--humans", args.humans, 0, None),
                                     ("--max-per-participant", args.max_per_participant, 1, None)):
        if value is None:
            continue
        if value < low:
            raise EvolutionError(f"{option} must be a whole number of at least {low}, got {value!r}")
        if high is not None and value > high:
            raise EvolutionError(f"{option} must be a whole number of at most {high}, got {value!r}")


def run_evolve(args: argparse.Namespace) -> int:
    from evorobogami.evolution.errors import RunDirectoryError
    from evorobogami.evolution.run_folder import RunFolder
    from evorobogami.files import refuse_special_output

    _check_workers(args)
    _check_run_options(args)
    refuse_special_output(args.out, option="--out", error=RunDirectoryError, folder=True)
    folder = RunFolder(args.out)
    folder.check_can_hold_a_run()  # before the seconds it takes to import pyribs and the simulator
    _refuse_run_over_records(args)
    with ExitStack() as held:
        if folder.path.is_dir():  # a second writer is refused before pyribs loads and workers start
            held.enter_context(folder.lock())
        return _evolve(args)


def _refuse_run_over_records(args: argparse.Namespace) -> None:
    """A run folder inside a study's data folder (or a participant's) would be data of record written there."""
    from evorobogami.evolution.errors import RunDirectoryError
    from evorobogami.records import refuse_run_inside_study

    refuse_run_inside_study(args.out, force=getattr(args, "force", False), error=RunDirectoryError)


def _evolve(args: argparse.Namespace) -> int:
    from evorobogami.evolution.evaluation import make_evaluator
    from evorobogami.evolution.run import check_run_folder, run_map_elites
    from evorobogami.evolution.run_folder import ARCHIVE_FILE

    config = _run_config(args)
    check_run_folder(config, args.out, resume=args.resume, restart=args.restart)  # before any worker starts
    with make_evaluator(workers=args.workers, dask_address=args.dask) as evaluator:
        print(f"evolve: {config.env} {config.label} seed {config.seed}, {config.iterations} iterations of "
              f"{config.batch_size}, evaluations on {evaluator.description}, into {args.out}")
        result = run_map_elites(config, args.out, evaluator=evaluator, resume=args.resume, restart=args.restart,
                                progress=not args.no_progress, notify=_note("evolve"),
                                trust_pickle=args.trust_pickle)
    metrics = result.metrics
    print(
        f"{config.env} {config.label}: {result.iteration} iterations, {result.evaluations} evaluations "
        f"({result.failed_evaluations} failed, discarded); coverage {metrics.coverage:.1%}, "
        f"QD-score {metrics.qd_score:.3f}, mean fitness {metrics.mean_fitness:.4f} m, "
        f"best {metrics.best_fitness:.4f} m; archive in {Path(args.out) / ARCHIVE_FILE}"
    )
    return 0


def run_experiment(args: argparse.Namespace) -> int:
    from evorobogami.evolution.errors import CampaignConfigError, RunDirectoryError
    from evorobogami.evolution.run_folder import campaign_folder_lock
    from evorobogami.files import MIB, read_user_toml, refuse_special_output

    _check_workers(args)
    # The file's kind, encoding and syntax (UTF-16, not TOML, a FIFO) before pyribs loads; load_campaign reads
    # it again for its keys.
    read_user_toml(args.config, what="campaign config", max_bytes=MIB, error=CampaignConfigError)
    if args.out is not None:
        refuse_special_output(args.out, option="--out", error=RunDirectoryError, folder=True)
        _refuse_run_over_records(args)
    from evorobogami.evolution.campaign import load_campaign, run_campaign
    from evorobogami.evolution.evaluation import make_evaluator

    config = load_campaign(args.config)
    out = Path(args.out or config.out or Path("runs") / config.name)
    if args.out is None:
        refuse_special_output(out, option="the config's out", error=RunDirectoryError, folder=True)
        from evorobogami.records import refuse_run_inside_study

        refuse_run_inside_study(out, force=args.force, error=RunDirectoryError, option="the config's out")
    if args.workers is not None or args.dask:
        workers, dask = args.workers, args.dask
    else:
        workers, dask = config.workers, config.dask
    runs = len(config.environments) * len(config.conditions) * config.repeats
    # Held before workers start (run_campaign holds it too, nested): a second writer of the folder is refused.
    with campaign_folder_lock(out), make_evaluator(workers=workers, dask_address=dask) as evaluator:
        print(f"experiment {config.name}: {runs} runs ({len(config.environments)} environments x "
              f"{len(config.conditions)} conditions x {config.repeats} repeats) into {out}, "
              f"evaluations on {evaluator.description}")
        summary = run_campaign(config, out, evaluator=evaluator, progress=not args.no_progress,
                               notify=_note("experiment"), trust_pickle=args.trust_pickle)
    print(f"experiment {config.name}: {summary.started} runs started, {summary.resumed} resumed, "
          f"{summary.skipped} already finished; analyse with: evorobogami analyze {out} --out REPORT_DIR")
    return 0


def _report_folder(args: argparse.Namespace) -> None:
    """Refuse a report folder aimed at saved data, before anything is read or drawn."""
    from evorobogami.evolution.errors import AnalysisError
    from evorobogami.records import refuse_output_over_records

    refuse_output_over_records(args.out, force=args.force, error=AnalysisError, folder=True)


@contextmanager
def _writing_report(out: str) -> Iterator[Path]:
    """The folder to build the report in (a staging folder that becomes ``out`` once the report is whole,
    ``evorobogami.files.staged_folder``); a failed write (a full disk, a read-only folder) is one line naming
    the file, and leaves ``out`` as it was."""
    from evorobogami.evolution.errors import AnalysisError
    from evorobogami.files import staged_folder

    try:
        with staged_folder(out, what="report folder", error=AnalysisError) as staging:
            yield staging
    except OSError as exc:
        raise AnalysisError(f"cannot write the report in {out}: {exc.filename or ''}{': ' if exc.filename else ''}"
                            f"{exc.strerror or exc}") from exc


def _moved(path: Path, staging: Path, out: str) -> Path:
    """Where a file built in the staging folder is once the report is in place."""
    return Path(out) / path.relative_to(staging)


def run_analyze(args: argparse.Namespace) -> int:
    from evorobogami.evolution.errors import AnalysisError
    from evorobogami.evolution.run_folder import MAX_ITERATIONS

    if args.skip_iterations is not None and not 0 <= args.skip_iterations <= MAX_ITERATIONS:
        raise AnalysisError(f"--skip-iterations must be in [0, {MAX_ITERATIONS}], got {args.skip_iterations}")
    _report_folder(args)
    from evorobogami.evolution.analysis.report import build_report

    with _writing_report(args.out) as staging:
        report = build_report(args.runs, staging, skip_iterations=args.skip_iterations, gifs=not args.no_gifs,
                              study_dir=args.data)
    files = [_moved(path, staging, args.out) for path in report.files]
    print(f"analyze: {report.runs} runs, {len(files)} files; report in {_moved(report.report_path, staging, args.out)}")
    for note in report.notes:
        print(f"note: {note}")
    return 0


def run_analyze_study(args: argparse.Namespace) -> int:
    _report_folder(args)
    from evorobogami.evolution.analysis.study_report import build_study_report

    with _writing_report(args.out) as staging:
        report = build_study_report(args.data, staging, runs_dir=args.runs,
                                    exclude_synthetic=args.exclude_synthetic)
    print(f"analyze-study: {report.participants} participants, {len(report.files)} files; report in "
          f"{_moved(report.report_path, staging, args.out)}")
    for note in report.notes:
        print(f"note: {note}")
    return 0
