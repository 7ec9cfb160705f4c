"""Many participants on one server: `python bench/bench_study_load.py --participants N [N ...]`.

Each participant is its own process, as over SSH (one process per
connection): the real study app headless through Pilot at 80x24, previews and
walks drawn (OSMesa), the study's default config (30 s simulations, the 20 s
minimum gap, the practice clock), its own simulation worker process. Starts
are staggered by ``--stagger`` seconds. Each participant, in the practice:
waits for its preview, simulates, watches the walk play (twice, then it
rests), stays idle ``--idle`` seconds, then simulates again after the minimum
gap and quits.

Printed per N: p50/p95 time from pressing Simulate to the fitness in the panel
(over every simulation of every participant; Textual paints it on its next
refresh, within the longest pause), the longest event-loop pause
(a 10 ms timer in each app), CPU per participant (app + its worker, in % of
one core) while idle and while a walk plays, and memory per participant
(resident, and unique to it: shared library pages counted once), with the
load average before and after: the machine may be shared.

Headless, the app draws into Textual's virtual screen and writes nothing to a
terminal, so a real SSH session costs a little more (the bytes written).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import psutil

TICK_S = 0.01


def tree_cpu_seconds(process: psutil.Process) -> float:
    """CPU seconds used so far by ``process`` and every live descendant (its simulation worker)."""
    total = 0.0
    for member in [process, *process.children(recursive=True)]:
        try:
            times = member.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += times.user + times.system
    return total


def tree_memory_mb(process: psutil.Process) -> tuple[float, float]:
    """(resident, unique) MB of ``process`` and its descendants."""
    rss = uss = 0.0
    for member in [process, *process.children(recursive=True)]:
        try:
            info = member.memory_full_info()
        except psutil.NoSuchProcess:
            continue
        rss += info.rss
        uss += info.uss
    return rss / 1e6, uss / 1e6


async def one_participant(index: int, data_dir: str, idle_s: float) -> dict[str, object]:
    from textual.widgets import Static

    from evorobogami.study.config import load_config
    from evorobogami.study.protocol import StudySession
    from evorobogami.tui.app import StudyApp
    from evorobogami.tui.rendering import PreviewRenderer
    from evorobogami.tui.simulation import SimulationRunner
    from evorobogami.tui.widgets.robot_view import RobotView

    me = psutil.Process()
    config = load_config(overrides={"data_dir": data_dir})
    session = StudySession.open(config, f"load-{index:02d}")
    session.accept_consent()
    session.finish_tutorial()
    renderer = PreviewRenderer()
    report: dict[str, object] = {"simulate_to_fitness_s": []}
    with SimulationRunner() as runner:
        app = StudyApp(config, runner=runner, renderer=renderer, session=session)
        try:
            async with app.run_test(size=(80, 24)) as pilot:
                gaps: list[float] = []
                last = [time.perf_counter()]

                def tick() -> None:
                    now = time.perf_counter()
                    gaps.append(now - last[0])
                    last[0] = now

                view = app.screen.query_one(RobotView)
                while view.query_one("#robot-image").picture is None:
                    await asyncio.sleep(0.02)
                last[0] = time.perf_counter()  # pauses count from here, not from the app's start
                probe = app.set_interval(TICK_S, tick)

                async def simulate_once() -> None:
                    result_line = app.screen.query_one("#last-result", Static)
                    before, recorded = str(result_line.render()), app.simulations_recorded
                    started = time.perf_counter()
                    await pilot.press("s")
                    while app.simulations_recorded == recorded or str(result_line.render()) == before:
                        await asyncio.sleep(0.005)
                    # The fitness is in the panel: Textual paints it on its next refresh (within the longest
                    # pause below). Not `pilot.pause()`: that waits for the app to go idle, which includes the
                    # walk's frames being drawn, about a second after the fitness is there.
                    report["simulate_to_fitness_s"].append(time.perf_counter() - started)

                await simulate_once()
                while not view.playing:
                    await asyncio.sleep(0.02)
                cpu, started = tree_cpu_seconds(me), time.perf_counter()
                while view.playing:
                    await asyncio.sleep(0.05)
                report["walk_cpu_percent"] = 100 * (tree_cpu_seconds(me) - cpu) / (time.perf_counter() - started)
                report["walk_s"] = time.perf_counter() - started
                # Idle is the app alone: the probe's own 100 wake-ups a second would be most of it.
                probe.pause()
                cpu, started = tree_cpu_seconds(me), time.perf_counter()
                await asyncio.sleep(idle_s)
                report["idle_cpu_percent"] = 100 * (tree_cpu_seconds(me) - cpu) / (time.perf_counter() - started)
                last[0] = time.perf_counter()
                probe.resume()
                report["rss_mb"], report["uss_mb"] = tree_memory_mb(me)
                while session.seconds_until_next_simulation() > 0:
                    await asyncio.sleep(0.1)
                await simulate_once()
                report["longest_pause_ms"] = 1000 * max(gaps)
                await pilot.press("ctrl+q")
        finally:
            renderer.close()
    return report


def run_load(participants: int, stagger_s: float, idle_s: float) -> dict[str, float]:
    data_dir = tempfile.mkdtemp(prefix="evorobogami-load-")
    children = []
    for index in range(participants):
        command = [sys.executable, __file__, "--one", str(index), "--data", data_dir, "--idle", str(idle_s)]
        children.append(subprocess.Popen(command, stdout=subprocess.PIPE, text=True))
        time.sleep(stagger_s)
    reports = []
    for child in children:
        out, _ = child.communicate()
        if child.returncode != 0:
            raise SystemExit(f"a participant process failed (exit {child.returncode})")
        reports.append(json.loads(out.strip().splitlines()[-1]))
    waits = sorted(t for r in reports for t in r["simulate_to_fitness_s"])
    quantiles = statistics.quantiles(waits, n=20, method="inclusive") if len(waits) > 1 else waits * 19
    return {
        "p50": statistics.median(waits),
        "p95": quantiles[18],
        "pause_ms": max(r["longest_pause_ms"] for r in reports),
        "idle_cpu": statistics.mean(r["idle_cpu_percent"] for r in reports),
        "walk_cpu": statistics.mean(r["walk_cpu_percent"] for r in reports),
        "rss_mb": statistics.mean(r["rss_mb"] for r in reports),
        "uss_mb": statistics.mean(r["uss_mb"] for r in reports),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, nargs="+", default=[1, 2], help="N to run, each in turn")
    parser.add_argument("--stagger", type=float, default=2.0, help="seconds between two participants' starts")
    parser.add_argument("--idle", type=float, default=10.0, help="seconds idle measured after the walk rests")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--data", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(asyncio.run(one_participant(args.one, args.data, args.idle))))
        return
    print(f"{os.cpu_count()} cores; load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print("| N | Simulate to fitness p50 / p95 (s) | longest pause (ms) | CPU idle / walk (% core per participant) "
          "| memory per participant RSS / unique (MB) |")
    print("|---|---|---|---|---|")
    for participants in args.participants:
        row = run_load(participants, args.stagger, args.idle)
        print(f"| {participants} | {row['p50']:.2f} / {row['p95']:.2f} | {row['pause_ms']:.0f} | "
              f"{row['idle_cpu']:.2f} / {row['walk_cpu']:.1f} | {row['rss_mb']:.0f} / {row['uss_mb']:.0f} |",
              flush=True)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
