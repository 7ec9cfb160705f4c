"""Replay a participant script through the real app, headless, with Textual's Pilot.

The driver does what a participant does: types the ID and Enter, clicks "I agree",
pages through the tutorial, moves the allele controls, picks an earlier
design from the load list, clicks Simulate and waits for the result, clicks
the button that moves on (and answers the confirm dialog). Everything is
saved by the app through study/, so the log is exactly what a live session
writes (design edits are logged when the participant pauses, so a fast
script logs fewer of them than a slow human would). Scripts run with
``min_seconds_between_simulations = 0``.

A participant who was interrupted resumes like ``study.replay.run_replay_headless``:
the steps up to their last saved simulation in the current environment are
skipped, and the rest are replayed from that design.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from evorobogami.sim.design import Design, allele_paths, get_allele, neutral_design
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ReplayScriptError, StudyError
from evorobogami.study.protocol import Stage
from evorobogami.study.replay import (
    ReplayReport,
    ReplayScript,
    ReplayStep,
    check_expected,
    check_script_fits,
    steps_after_simulations,
)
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
from textual.pilot import Pilot
from textual.widgets import Checkbox, Input, Select, Static

# Big enough that every button of the left panel is on screen (Pilot clicks where a widget is drawn).
REPLAY_TERMINAL_SIZE = (120, 40)
# How long one UI step may take before the replay gives up (a simulation gets its duration on top).
STEP_TIMEOUT_S = 30.0


class ReplayDriver:
    def __init__(self, app: StudyApp, pilot: Pilot[None], script: ReplayScript) -> None:
        self.app = app
        self.pilot = pilot
        self.script = script

    @property
    def session(self) -> Any:
        assert self.app.session is not None
        return self.app.session

    async def wait_until(self, condition: Any, what: str, timeout_s: float = STEP_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise StudyError(f"replay {self.script.participant}: timed out waiting for {what}")
            await self.pilot.pause(0.02)

    # ------------------------------------------------------------ the protocol

    async def run(self) -> ReplayReport:
        first_screens = WelcomeScreen | ConsentScreen | TutorialScreen | DesignerScreen | FinishScreen
        await self.wait_until(lambda: isinstance(self.app.screen, first_screens), "the first screen")
        if isinstance(self.app.screen, WelcomeScreen):
            await self.welcome()
        if isinstance(self.app.screen, ConsentScreen):
            await self.consent()
        report = ReplayReport(participant=self.script.participant, resumed=self.app.resumed,
                              warnings=list(self.session.warnings))
        if isinstance(self.app.screen, TutorialScreen):
            await self.tutorial()
        if self.session.stage is Stage.PRACTICE:
            await self.phase(self.script.practice)
            await self.move_on()
        while self.session.stage is Stage.TASK:
            env = self.session.current_environment
            await self.phase(self.script.environments[env])
            report.fitness[env] = [record.fitness for record in self.session.history(env)]
            await self.move_on()
        report.simulations = self.app.simulations_recorded
        await self.wait_until(lambda: isinstance(self.app.screen, FinishScreen), "the finish screen")
        await self.pilot.click("#finish-quit")
        return report

    async def welcome(self) -> None:
        screen = self.app.screen
        await self.pilot.click("#participant-id")
        await self.pilot.press(*self.script.participant)
        await self.wait_until(lambda: screen.query_one("#participant-id", Input).value == self.script.participant,
                              "the participant ID to be typed")
        await self.pilot.press("enter")
        await self.wait_until(lambda: self.app.screen is not screen or self._welcome_error(screen), "the session")
        if self.app.screen is screen:
            raise StudyError(f"replay {self.script.participant}: {self._welcome_error(screen)}")

    async def consent(self) -> None:
        screen = self.app.screen
        await self.pilot.click("#accept")
        await self.wait_until(lambda: self.app.screen is not screen, "the tutorial")

    @staticmethod
    def _welcome_error(screen: Any) -> str:
        return str(screen.query_one("#participant-error", Static).render()).strip()

    async def tutorial(self) -> None:
        screen = self.app.screen
        while self.app.screen is screen:
            await self.pilot.click("#guide-next")
            await self.pilot.pause()

    async def move_on(self) -> None:
        screen = self.designer()
        await self.wait_until(lambda: not screen.running, "the simulation to finish")
        await self.pilot.click("#next")
        await self.wait_until(lambda: self.app.screen is not screen, "the next screen")
        if isinstance(self.app.screen, ConfirmScreen):
            await self.pilot.click("#confirm-yes")
            await self.wait_until(lambda: self.app.screen is not screen and not isinstance(
                self.app.screen, ConfirmScreen), "the next stage")

    def designer(self) -> DesignerScreen:
        screen = self.app.screen
        if not isinstance(screen, DesignerScreen):
            raise StudyError(f"replay {self.script.participant}: expected the designer, got {type(screen).__name__}")
        return screen

    # ------------------------------------------------------------ one environment

    async def phase(self, steps: tuple[ReplayStep, ...]) -> None:
        screen = self.designer()
        await self.wait_until(lambda: screen.is_mounted and screen.query(AlleleSlider), "the designer")
        env = screen.env_name
        history = self.session.history(env)
        done = len(history)
        # Resume from the design the headless driver would resume from.
        start = history[-1].design if history else neutral_design()
        if screen.design != start:
            if history:
                await self.load(screen, history[-1].version)
            else:
                await self.set_design(screen, start)
        for step in steps_after_simulations(steps, done):
            if step.kind == "set":
                for path, value in step.assignments:
                    await self.set_control(screen, path, value)
            elif step.kind == "load":
                assert step.version is not None
                await self.load(screen, step.version)
            else:
                await self.simulate(screen)

    async def set_control(self, screen: DesignerScreen, path: str, value: Any) -> None:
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
        await self.pilot.pause()

    async def set_design(self, screen: DesignerScreen, design: Design) -> None:
        """Move every control to ``design`` (the number of legs and links first, so the controls exist)."""
        paths = allele_paths(design)
        structural = [p for p in paths if p.endswith("num_legs") or p.endswith("num_links")]
        for path in structural + [p for p in paths if p not in structural]:
            await self.set_control(screen, path, get_allele(design, path))

    async def load(self, screen: DesignerScreen, version: int) -> None:
        records = self.session.history(screen.env_name)
        if version >= len(records):
            raise ReplayScriptError(f"replay {self.script.participant}: no earlier design v{version} to load")
        await self.wait_until(lambda: not screen.query_one("#load", Select).disabled, "the load list")
        screen.query_one("#load", Select).value = version
        target = records[version].design
        await self.wait_until(lambda: screen.design == target, f"design v{version} to load")
        await self.pilot.pause()

    async def simulate(self, screen: DesignerScreen) -> None:
        before = self.app.simulations_recorded
        failures = self.app.simulation_failures
        await self.pilot.click("#simulate")
        timeout = STEP_TIMEOUT_S + 20 * self.app.config.simulation_duration_s
        await self.wait_until(
            lambda: self.app.simulations_recorded > before or self.app.simulation_failures > failures,
            "the simulation", timeout_s=timeout,
        )
        if self.app.simulation_failures > failures:
            raise StudyError(f"replay {self.script.participant}: simulation failed: {self.app.last_failure}")
        await self.wait_until(lambda: not screen.running, "the result")


async def replay_in_app(
    script: ReplayScript,
    config: StudyConfig,
    *,
    runner: SimulationRunner,
    renderer: PreviewRenderer,
    size: tuple[int, int] = REPLAY_TERMINAL_SIZE,
) -> ReplayReport:
    """Run ``script`` through a headless StudyApp and return what it saved (study.replay.ReplayReport)."""
    config = dataclasses.replace(config, min_seconds_between_simulations=0.0)
    check_script_fits(script, config)
    app = StudyApp(config, runner=runner, renderer=renderer, synthetic=script.synthetic)
    async with app.run_test(size=size) as pilot:
        report = await ReplayDriver(app, pilot, script).run()
    check_expected(script, config, report)
    return report

