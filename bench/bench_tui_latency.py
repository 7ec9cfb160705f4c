"""Study-app responsiveness: the longest event-loop pause while a 30 s simulation runs and its walk is drawn.

`python bench/bench_tui_latency.py`: the real app headless (Pilot) at 80x24, the
real simulator in the app's worker process, real previews; a timer ticks every
10 ms and the longest gap between ticks is printed for each phase, with the
time from the fitness in the panel to the walk's first frame in the picture
(the target is 0.3 s) and until its last frame is drawn (it plays meanwhile).
Then the highlight: a mouse click on each leg's row, and the time until the
picture on screen is the one drawn with that leg lit (the old leg stays lit
until then). `--busy N` runs N busy-looping processes beside it (a loaded
server).
"""

import argparse
import asyncio
import statistics
import subprocess
import sys
import tempfile
import time

from evorobogami.study.config import load_config
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.simulation import SimulationRunner

FIRST_FRAME_TARGET_S = 0.3


async def measure(runner: SimulationRunner) -> None:
    config = load_config(overrides={"data_dir": tempfile.mkdtemp(), "min_seconds_between_simulations": 0})
    session = StudySession.open(config, "latency")
    session.accept_consent()
    session.finish_tutorial()
    app = StudyApp(config, runner=runner, renderer=PreviewRenderer(), session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(1.5)
        gaps: list[float] = []
        last = [time.perf_counter()]

        def tick() -> None:
            now = time.perf_counter()
            gaps.append(now - last[0])
            last[0] = now

        app.set_interval(0.01, tick)
        started = time.perf_counter()
        await pilot.press("s")
        while app.simulations_recorded == 0:
            await asyncio.sleep(0.005)
        print(f"simulation (30 s simulated): {time.perf_counter() - started:.2f} s, "
              f"longest event-loop pause {max(gaps) * 1000:.0f} ms")
        gaps.clear()
        started = time.perf_counter()
        view = app.screen.query_one("RobotView")
        picture = view.query_one("#robot-image")
        while view.walk is None or picture.picture is not view.walk.frames[0]:
            await asyncio.sleep(0.002)
        first = time.perf_counter() - started
        while not view.walk.complete:
            await asyncio.sleep(0.005)
        print(f"the walk's first frame on screen {first:.3f} s after the fitness "
              f"[{'ok' if first <= FIRST_FRAME_TARGET_S else 'OVER'} the {FIRST_FRAME_TARGET_S:g} s target]; "
              f"all {len(view.walk)} frames drawn after {time.perf_counter() - started:.2f} s, "
              f"longest event-loop pause {max(gaps) * 1000:.0f} ms")
        await measure_highlight(pilot, view, picture)
        await pilot.press("ctrl+q")


async def measure_highlight(pilot, view, picture) -> None:  # type: ignore[no-untyped-def]
    """A click on each leg's row (its title), then wait for a picture drawn with that leg lit."""
    waits: list[float] = []
    for _round in range(3):
        for leg in range(len(view._design.legs)):
            before = picture.picture

            async def lit(part: str = f"legs[{leg}]", before: object = before) -> float:
                # A picture is shown only if it was drawn for the view still asked for: the first new one is lit.
                while not (view.view.highlight == part and picture.picture is not before):
                    await asyncio.sleep(0.002)
                return time.perf_counter()

            started = time.perf_counter()
            watch = asyncio.create_task(lit())  # watched while Pilot's click waits for the app to settle
            await pilot.click(f"#leg-{leg} CollapsibleTitle")
            waits.append(await watch - started)
    print(f"highlight after a click on a leg's row: median {statistics.median(waits):.2f} s, "
          f"longest {max(waits):.2f} s over {len(waits)} clicks")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy", type=int, default=0, help="busy-looping processes to run beside it")
    args = parser.parse_args()
    burners = [subprocess.Popen([sys.executable, "-c", "import time\nend = time.monotonic() + 600\n"
                                 "while time.monotonic() < end:\n    pass\n"]) for _ in range(args.busy)]
    try:
        print(f"{args.busy} busy processes beside the app")
        with SimulationRunner() as simulation_runner:
            asyncio.run(measure(simulation_runner))
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
