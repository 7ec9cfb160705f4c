"""The study app: one participant's whole protocol, from welcome to finish.

The app owns the ``study.protocol.StudySession`` (opened here from the
welcome screen, or before the app starts when the ID comes from the command
line) and the simulation and render services; screens read the session to
show it and post messages upward for everything that changes it. A
simulation's record is saved (fsynced by ``record_simulation``) before the
screen is told its result, so whatever the participant has seen is on disk.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from evorobogami.sim.design import Design
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import StudyError
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import PRACTICE_ENVIRONMENT, Stage, StudySession
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.designer import MODE_PRACTICE, MODE_TASK, DesignerScreen
from evorobogami.tui.screens.finish import FinishScreen, saved_summary
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen
from evorobogami.tui.simulation import SimulationRunner
from evorobogami.tui.widgets.tutorial_guide import guide_pages
from textual import on
from textual.app import App
from textual.binding import Binding, BindingType
from textual.screen import Screen


class StudyApp(App[None]):
    """The participant-facing study app. ``session``: already opened (ID from the command line), or None to ask."""

    CSS_PATH = "study.tcss"
    TITLE = "EvoRobogami"
    # Participants should not wander into themes or commands.
    ENABLE_COMMAND_PALETTE = False
    # Screen classes for the stylesheet: more room for the panels and the environment's description.
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (100, "-wide")]
    VERTICAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-short"), (32, "-tall")]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+q", "save_and_quit", "Save & quit", priority=True),
    ]

    def __init__(
        self,
        config: StudyConfig,
        *,
        runner: SimulationRunner,
        renderer: PreviewRenderer,
        session: StudySession | None = None,
        synthetic: bool = False,
    ) -> None:
        super().__init__()
        self.config = config
        self.runner = runner
        self.renderer = renderer
        self.session = session
        self.synthetic = synthetic
        self.resumed = False
        self.simulations_recorded = 0
        self.simulation_failures = 0
        self.last_failure = ""

    # ------------------------------------------------------------ stages

    def on_mount(self) -> None:
        if self.session is not None and self.session.stage is not Stage.WELCOME:
            self._welcome_back()
            self.show_stage()
            return
        fixed = self.session.participant_id if self.session is not None else None
        self.push_screen(WelcomeScreen(consent_text=self.config.consent_text, participant_id=fixed))

    def _welcome_back(self) -> None:
        assert self.session is not None
        self.resumed = True
        self.notify(f"Welcome back, {self.session.participant_id}: continuing where you left off.", timeout=6)
        for warning in self.session.warnings:
            self.notify(warning, severity="warning", timeout=10)

    def stage_screen(self) -> Screen[None]:
        session = self.session
        assert session is not None
        stage = session.stage
        if stage is Stage.TUTORIAL:
            pages = guide_pages(
                simulations=self.config.simulations_per_environment,
                duration_s=self.config.simulation_duration_s,
                min_gap_s=self.config.min_seconds_between_simulations,
                practice_limit_s=self.config.practice_time_limit_s if self.config.practice_enabled else 0.0,
                environments=len(session.environment_order),
            )
            return TutorialScreen(design=session.current_design, pages=pages, renderer=self.renderer)
        if stage is Stage.PRACTICE:
            return DesignerScreen(
                mode=MODE_PRACTICE, env_name=PRACTICE_ENVIRONMENT, design=session.current_design,
                session=session, renderer=self.renderer,
            )
        if stage is Stage.TASK:
            assert session.current_environment is not None
            return DesignerScreen(
                mode=MODE_TASK, env_name=session.current_environment, design=session.current_design,
                session=session, renderer=self.renderer,
            )
        return FinishScreen(summary=saved_summary(session, str(session.log_path)))

    def show_stage(self) -> None:
        """Show the screen of the session's stage, replacing the previous stage's screen."""
        session = self.session
        if session is not None and session.stage is Stage.PRACTICE and session.practice_seconds_left() == 0:
            # Back after the practice time ran out (e.g. reconnected late): straight on to the task.
            self.notify("Practice time is over: the task starts now.", timeout=10)
            session.finish_practice()
        screen = self.stage_screen()
        if len(self.screen_stack) > 1:
            self.switch_screen(screen)
        else:
            self.push_screen(screen)

    # ------------------------------------------------------------ welcome

    @on(WelcomeScreen.Accepted)
    def _accepted(self, event: WelcomeScreen.Accepted) -> None:
        welcome = event.control if isinstance(event.control, WelcomeScreen) else self.screen
        if self.session is None:
            try:
                self.session = StudySession.open(self.config, event.participant_id, synthetic=self.synthetic)
            except StudyError as exc:
                if isinstance(welcome, WelcomeScreen):
                    welcome.show_error(str(exc))
                return
            if self.session.stage is not Stage.WELCOME:
                self._welcome_back()
                self.show_stage()
                return
        self._act(self.session.accept_consent)

    def _act(self, action: callable) -> None:  # type: ignore[valid-type]
        """Do one protocol step and show the stage it leads to; a refused step is shown, not fatal."""
        try:
            action()
        except StudyError as exc:
            self.notify(str(exc), severity="error", timeout=10)
            return
        self.show_stage()

    # ------------------------------------------------------------ designer

    @on(DesignerScreen.DesignChanged)
    def _design_changed(self, event: DesignerScreen.DesignChanged) -> None:
        self._save_design(event.design)

    def _save_design(self, design: Design) -> None:
        if self.session is None or self.session.stage not in (Stage.PRACTICE, Stage.TASK):
            return
        try:
            self.session.set_design(design)
        except StudyError as exc:
            self.notify(f"design edit not saved: {exc}", severity="error")

    @on(DesignerScreen.LoadRequested)
    async def _load_requested(self, event: DesignerScreen.LoadRequested) -> None:
        screen = self.screen
        if self.session is None or not isinstance(screen, DesignerScreen):
            return
        try:
            design = self.session.load_earlier_design(event.version)
        except StudyError as exc:
            self.notify(str(exc), severity="error")
            return
        await screen.show_loaded_design(design, event.version)

    @on(DesignerScreen.SimulateRequested)
    def _simulate_requested(self, event: DesignerScreen.SimulateRequested) -> None:
        screen = self.screen
        if isinstance(screen, DesignerScreen):
            self.run_worker(self._simulate(screen, event.design, event.env_name), group="simulation")

    async def _simulate(self, screen: DesignerScreen, design: Design, env_name: str) -> None:
        assert self.session is not None
        started_at = utc_now_iso()
        try:
            result = await self.runner.simulate(design, env_name, duration_s=self.config.simulation_duration_s)
        except StudyError as exc:
            self._simulation_failed(screen, str(exc))
            return
        finished_at = utc_now_iso()
        try:
            record = self.session.record_simulation(design, result.summary(), started_at, finished_at)
        except StudyError as exc:
            self._simulation_failed(screen, f"The simulation could not be saved: {exc}")
            return
        self.simulations_recorded += 1
        screen.simulation_finished(record, result)

    def _simulation_failed(self, screen: DesignerScreen, message: str) -> None:
        self.simulation_failures += 1
        self.last_failure = message
        screen.simulation_failed(message)

    @on(DesignerScreen.MoveOn)
    def _move_on(self, event: DesignerScreen.MoveOn) -> None:
        session = self.session
        if session is None:
            return
        steps = {
            Stage.TUTORIAL: session.finish_tutorial,
            Stage.PRACTICE: session.finish_practice,
            Stage.TASK: session.next_environment,
        }
        if session.stage in steps:
            self._act(steps[session.stage])

    # ------------------------------------------------------------ quitting

    def action_save_and_quit(self) -> None:
        screen = self.screen
        if isinstance(screen, DesignerScreen) and screen.design_log_pending:
            screen.cancel_design_log()
            self._save_design(screen.design)
        self.exit()

    def on_unmount(self) -> None:
        if self.session is not None:
            self.session.close()

    @property
    def log_path(self) -> Path | None:
        return None if self.session is None else self.session.log_path
