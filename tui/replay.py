"""Replay a participant script through the real app, headless, with Textual's Pilot.

``study.replay.drive_replay`` walks the script (stages, the resume rule, the
report); ``PilotActions`` here is how it acts: it does what a participant
does, typing the ID and clicking "I agree", paging through the tutorial,
moving the allele controls, picking an earlier design from the load list,
clicking Simulate, clicking the button that moves on (and answering the
confirm dialog). Everything is saved by the app through study/, so the log is
what a live session writes (design edits are logged when the participant
pauses, so a fast script logs fewer of them than a slow human would). Scripts
run with ``min_seconds_between_simulations = 0``.

Every wait is for something the app does (a screen pushed, a simulation's
record saved, the screen showing its result, the app having handled every
pending message), checked as the app runs, not a fixed time per step: a busy
machine only makes a replay slower. (Pilot's own waits give up after 30 s;
the clicks and key presses here wait for the app to catch up first, under
the guard.) One generous
guard, ``step_timeout_s``, stops a replay that makes no progress at all (a
real hang); its message says what the app was doing and for how long.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

from textual.pilot import Pilot, WaitForScreenTimeout
from textual.widgets import Checkbox, Input, Select, Static

from evorobogami.sim.design import Design, allele_paths, get_allele
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ReplayScriptError, StudyError
from evorobogami.study.protocol import SimulationRecord, Stage, StudySession
from evorobogami.study.replay import ReplayReport, ReplayScript, drive_replay, replay_config
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.consent import ConsentScreen
from evorobogami.tui.screens.designer import DesignerScreen
from evorobogami.tui.screens.finish import FinishScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen
from evorobogami.tui.simulation import SimulationRunner
from evorobogami.tui.widgets.allele_controls import (
    SCALE_STEPS_PER_UNIT,
    AlleleSlider,
    allele_widget_id,
    scale_to_slider,
)
from evorobogami.tui.widgets.tutorial_guide import TutorialGuide

# Big enough that every button of the left panel is on screen (Pilot clicks where a widget is drawn).
REPLAY_TERMINAL_SIZE = (120, 40)
# How often a wait looks at the app again.
POLL_S = 0.02
# One try at "the app has handled every message pending now" (Pilot's wait): a widget removed before it ran the
# wait's callback (the footer recomposes its keys when the bindings change, a row is rebuilt) never answers, so
# the wait would last its whole timeout; after this long it is asked again of the widgets there now.
SETTLE_TRY_S = 3.0
# Below this a step cannot even see the app's first screen: every step would time out (and Textual's own waits,
# handed a timeout of 1e-300 s, warn and fail into errors.log). Refused before the app starts.
MIN_STEP_TIMEOUT_S = 1.0


def default_step_timeout_s(simulation_duration_s: float) -> float:
    """The guard against a hang: 5 minutes, plus 20 s per simulated second (a 30 s walk: 15 minutes)."""
    return 300.0 + 20.0 * simulation_duration_s


class ReplayStalledError(StudyError):
    """A replay step made no progress within the guard; the message says what the app was doing."""


class ReplayAppError(StudyError):
    """The app hit an unexpected error during a replay (its traceback is in errors.log)."""


class PilotActions:
    """``study.replay.ReplayActions`` through the real app's controls (Pilot clicks and keys)."""

    def __init__(self, app: StudyApp, pilot: Pilot[None], script: ReplayScript, *, step_timeout_s: float) -> None:
        self.app = app
        self.pilot = pilot
        self.script = script
        self.step_timeout_s = step_timeout_s
        self._simulation_since: float | None = None

    @property
    def session(self) -> StudySession:
        assert self.app.session is not None
        return self.app.session

    # ------------------------------------------------------------ waiting

    async def wait_until(self, condition: Callable[[], Any], what: str) -> None:
        """Let the app run until ``condition()`` holds; ReplayStalledError after ``step_timeout_s`` without it."""
        started = time.monotonic()
        while not condition():
            self._guard(started, what)
            await asyncio.sleep(POLL_S)  # the app runs meanwhile (same event loop)

    async def settled(self, what: str) -> None:
        """Wait until the app has handled every message pending now (within the guard, not Pilot's own 30 s)."""
        started = time.monotonic()
        while True:
            left = self.step_timeout_s - (time.monotonic() - started)
            try:  # private, no public wait with a timeout (pinned: tests/tui/test_textual_private.py)
                await self.pilot._wait_for_screen(timeout=max(min(SETTLE_TRY_S, left), POLL_S))
                return
            except WaitForScreenTimeout:
                self._guard(started, what)  # the app's failure, or the guard's time spent, ends the wait

    async def click(self, selector: str) -> None:
        """Click a widget as a participant would, once the app has caught up (Pilot's own waits stop at 30 s)."""
        await self.settled(f"the app before clicking {selector}")
        # Pilot's last wait timing out means the click was delivered and the app is still busy: wait on.
        with contextlib.suppress(WaitForScreenTimeout):
            await self.pilot.click(selector)
        await self.settled(f"the app to handle the click on {selector}")

    async def press(self, *keys: str) -> None:
        await self.settled(f"the app before pressing {keys[0]}")
        with contextlib.suppress(WaitForScreenTimeout):
            await self.pilot.press(*keys)
        await self.settled(f"the app to handle the key {keys[-1]}")

    def _guard(self, started: float, what: str) -> None:
        # An unexpected error shows the error screen, which never goes away: no step could make progress.
        if self.app.failed:
            raise ReplayAppError(f"replay {self.script.participant}: the app failed while waiting for {what} "
                                 f"({self.app.unexpected_error}; the traceback is in errors.log in the data folder)")
        waited = time.monotonic() - started
        if waited > self.step_timeout_s:
            raise ReplayStalledError(
                f"replay {self.script.participant}: no progress for {waited:.0f} s waiting for {what} "
                f"(--step-timeout {self.step_timeout_s:g} s); the app: {self.describe_app()}"
            )

    def describe_app(self) -> str:
        """What the app is doing now: its screen, the simulation in flight (and for how long), its workers."""
        screen = self.app.screen
        parts = [f"screen {type(screen).__name__}"]
        if isinstance(screen, DesignerScreen):
            if screen.running and self._simulation_since is not None:
                running = time.monotonic() - self._simulation_since
                parts.append(f"simulation in {screen.env} running for {running:.0f} s")
            else:
                parts.append("no simulation running")
        workers = [f"{worker.name or worker.group} {worker.state.name.lower()}" for worker in self.app.workers]
        parts.append(f"workers: {', '.join(workers) if workers else 'none'}")
        parts.append(f"{self.app.simulations_recorded} simulations saved by this app")
        if self.app.simulation_failures:
            parts.append(f"last failure: {self.app.last_failure}")
        return "; ".join(parts)

    # ------------------------------------------------------------ the protocol

    async def start(self) -> bool:
        first_screens = WelcomeScreen | ConsentScreen | TutorialScreen | DesignerScreen | FinishScreen
        await self.wait_until(lambda: isinstance(self.app.screen, first_screens), "the first screen")
        screen = self.app.screen
        if isinstance(screen, WelcomeScreen):
            id_field = screen.query_one("#participant-id", Input)
            await self.click_until("#participant-id", lambda: id_field.has_focus, "the ID field to take the focus")
            await self.press(*self.script.participant)
            await self.wait_until(
                lambda: screen.query_one("#participant-id", Input).value == self.script.participant,
                "the participant ID to be typed",
            )
            await self.press("enter")
            await self.wait_until(lambda: self.app.screen is not screen or self._welcome_error(screen),
                                  "the session to open")
            if self.app.screen is screen:
                raise StudyError(f"replay {self.script.participant}: {self._welcome_error(screen)}")
        screen = self.app.screen
        if isinstance(screen, ConsentScreen):
            await self.click_until("#accept", lambda: self.session.stage is not Stage.WELCOME,
                                   "the consent to be accepted")
            await self.wait_until(lambda: self.app.screen is not screen, "the tutorial")
        return self.app.resumed

    @staticmethod
    def _welcome_error(screen: Any) -> str:
        return str(screen.query_one("#participant-error", Static).render()).strip()

    def current_design(self) -> Design:
        screen = self.app.screen
        return screen.design if isinstance(screen, DesignerScreen) else self.session.current_design

    async def finish_tutorial(self) -> None:
        await self.wait_until(lambda: isinstance(self.app.screen, TutorialScreen) and self.app.screen.is_mounted,
                              "the tutorial")
        tutorial = self.app.screen
        assert isinstance(tutorial, TutorialScreen)
        guide = tutorial.query_one(TutorialGuide)

        def finished() -> bool:  # the last page's Next posted StageFinished (the practice comes next)
            return tutorial.finished

        while not finished() and self.app.screen is tutorial:  # a page a click
            page = guide.page_index
            await self.click_until("#guide-next", lambda: guide.page_index != page or finished(),  # noqa: B023
                                   f"tutorial page {page + 2}")
        await self.wait_until(lambda: self.app.screen is not tutorial, "the tutorial to end")

    async def click_until(self, selector: str, took_effect: Callable[[], Any], what: str) -> None:
        """Click ``selector`` on the screen shown now, and again, as a person would, while the click has come to
        nothing: the app has handled everything, the screen is the same and ``took_effect()`` does not hold.

        Clicks get lost (about one tutorial replay in five, three at a time on 2 cores, sat at a Next that had
        been clicked, the app idle): a button ignores a click within 0.2 s of its last press, and the task's Next
        has been found under the earlier-designs list, open and focused, which took the clicks. A person would
        close the list (Escape, choosing nothing) and click again.

        ``took_effect`` must hold as soon as the app has handled the click (a flag its handler sets, not a later
        screen), so that a slow app is never clicked twice; a new screen always counts as the click's effect.
        """
        screen = self.app.screen
        started = time.monotonic()
        while True:
            if any(select.expanded for select in screen.query(Select)):  # an open list covers what is under it
                await self.press("escape")
            await self.click(selector)
            if await self._within(SETTLE_TRY_S, lambda: self.app.screen is not screen or took_effect()):
                return
            await self.settled(f"the app to handle the click on {selector}")
            if self.app.screen is not screen or took_effect():
                return
            self._guard(started, what)

    async def _within(self, seconds: float, condition: Callable[[], Any]) -> bool:
        """Whether ``condition()`` holds within ``seconds`` (the app runs meanwhile)."""
        deadline = time.monotonic() + seconds
        while not condition():
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(POLL_S)
        return True

    async def move_on(self) -> None:
        screen = await self.designer()
        await self.wait_until(lambda: not screen.running, "the simulation to finish")
        where = (self.session.stage, self.session.environment_index)
        await self.click_until("#next", lambda: screen.moved_on, "the confirm dialog or the next screen")
        await self.wait_until(lambda: self.app.screen is not screen, "the confirm dialog or the next screen")
        if isinstance(self.app.screen, ConfirmScreen):
            await self.click_until("#confirm-yes", lambda: screen.moved_on, "the confirm dialog's answer")
        await self.wait_until(
            lambda: (self.session.stage, self.session.environment_index) != where and self.app.screen is not screen
            and not isinstance(self.app.screen, ConfirmScreen),
            "the next stage's screen",
        )

    async def finish(self) -> None:
        await self.wait_until(lambda: isinstance(self.app.screen, FinishScreen) and self.app.screen.is_mounted,
                              "the finish screen")
        await self.click("#finish-quit")

    async def designer(self) -> DesignerScreen:
        """The designer screen, once its controls are there."""
        await self.wait_until(lambda: isinstance(self.app.screen, DesignerScreen), "the designer screen")
        screen = self.app.screen
        assert isinstance(screen, DesignerScreen)
        await self.wait_until(lambda: screen.is_mounted and bool(screen.query(AlleleSlider)), "the designer's controls")
        return screen

    # ------------------------------------------------------------ one environment

    async def show_design(self, design: Design, version: int | None) -> None:
        if version is not None:
            await self.load(version)
            return
        # Every control to ``design``: the number of legs and links first, so that their controls exist.
        paths = allele_paths(design)
        structural = [p for p in paths if p.endswith("num_legs") or p.endswith("num_links")]
        await self.set_alleles(tuple((p, get_allele(design, p)) for p in structural + [
            p for p in paths if p not in structural]))

    async def set_alleles(self, assignments: tuple[tuple[str, Any], ...]) -> None:
        screen = await self.designer()
        for path, value in assignments:
            await self._set_control(screen, path, value)

    async def _set_control(self, screen: DesignerScreen, path: str, value: Any) -> None:
        if path not in allele_paths(screen.design):
            raise ReplayScriptError(f"replay {self.script.participant}: no control for '{path}' in this design")
        if get_allele(screen.design, path) == value:
            return
        control = screen.query_one(f"#{allele_widget_id(path)}")
        if isinstance(control, AlleleSlider):
            steps = value * SCALE_STEPS_PER_UNIT
            if not math.isclose(steps, round(steps), abs_tol=1e-9):
                raise ReplayScriptError(
                    f"replay {self.script.participant}: '{path}' = {value}: the sliders move in steps of "
                    f"{1 / SCALE_STEPS_PER_UNIT}"
                )
            control.value = scale_to_slider(value)
        elif isinstance(control, Checkbox):
            control.value = bool(value)
        elif isinstance(control, Select):
            control.value = value
        await self.wait_until(
            lambda: path in allele_paths(screen.design) and get_allele(screen.design, path) == value,
            f"'{path}' to become {value}",
        )
        await self.settled("the app to show the change")

    async def load(self, version: int) -> None:
        screen = await self.designer()
        records = self.session.history(screen.env)
        if version >= len(records):
            raise ReplayScriptError(f"replay {self.script.participant}: no earlier design v{version} to load")
        await self.wait_until(lambda: not screen.query_one("#load", Select).disabled, "the load list")
        screen.query_one("#load", Select).value = version
        target = records[version].design
        await self.wait_until(lambda: screen.design == target, f"design v{version} to load")
        await self.settled("the app to show the change")

    async def simulate(self) -> SimulationRecord:
        screen = await self.designer()
        before = self.app.simulations_recorded
        failures = self.app.simulation_failures
        await self.wait_until(lambda: not screen.running, "the previous simulation to finish")
        self._simulation_since = time.monotonic()
        # running is set by the click's own handler; a click refused (no simulation left) never sets it: the guard
        await self.click_until("#simulate", lambda: screen.running or self.app.simulations_recorded > before
                               or self.app.simulation_failures > failures, "the simulation to start")
        await self.wait_until(
            lambda: self.app.simulations_recorded > before or self.app.simulation_failures > failures,
            "the simulation's record to be saved",
        )
        if self.app.simulation_failures > failures:
            raise StudyError(f"replay {self.script.participant}: simulation failed: {self.app.last_failure}")
        await self.wait_until(lambda: not screen.running, "the screen to show the result")
        self._simulation_since = None
        return self.session.history(screen.env)[-1]


async def replay_in_app(
    script: ReplayScript,
    config: StudyConfig,
    *,
    runner: SimulationRunner,
    renderer: PreviewRenderer,
    size: tuple[int, int] = REPLAY_TERMINAL_SIZE,
    step_timeout_s: float | None = None,
) -> ReplayReport:
    """Run ``script`` through a headless StudyApp and return what it saved (study.replay.ReplayReport).

    ``step_timeout_s``: the guard against a hang (default ``default_step_timeout_s`` of the walk's duration).
    """
    if step_timeout_s is not None and not step_timeout_s >= MIN_STEP_TIMEOUT_S:
        raise StudyError(f"--step-timeout must be at least {MIN_STEP_TIMEOUT_S:g} s (the time a step may wait for "
                         f"the app), got {step_timeout_s:g}")
    config = replay_config(script, config)
    timeout = default_step_timeout_s(config.simulation_duration_s) if step_timeout_s is None else step_timeout_s
    app = StudyApp(config, runner=runner, renderer=renderer, synthetic=script.synthetic)
    async with app.run_test(size=size) as pilot:
        return await drive_replay(script, config, PilotActions(app, pilot, script, step_timeout_s=timeout))
