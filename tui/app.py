"""The study app: one participant's whole protocol, from welcome to finish.

The app owns the ``study.protocol.StudySession`` (opened as soon as the
participant ID is entered, or before the app starts when the ID comes from
the command line; for a new participant nothing is written until they
consent) and the simulation and render services. Each stage has
its own screen (``stage_screen``); screens read the session to show it and
post typed messages (``tui.messages``) for everything that changes it. A
simulation's record is saved (fsynced by ``record_simulation``) before the
screen is told its result, so whatever the participant has seen is on disk.

A participant never sees a traceback: an unexpected error is written to
``errors.log`` in the data folder and the screen says only that something
went wrong and the designs are saved. A window smaller than 80x24 is asked
to be enlarged, and the study waits. SIGTERM and SIGHUP (the connection
closed, or another connection took over) save and quit as ctrl+q does.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import os
import signal
import traceback
from collections.abc import Callable
from typing import ClassVar

from textual import events, on, work
from textual.app import App
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.worker import Worker, WorkerFailed, WorkerState

from evorobogami.files import open_in_folder
from evorobogami.sim.design import Design
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import SessionLockedError, StorageError, StudyError
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import Stage, StudySession, take_over_session
from evorobogami.study.registry import ERRORS_LOG
from evorobogami.tui.messages import (
    ConsentGiven,
    LoadRequested,
    ParticipantEntered,
    SimulateRequested,
    StageFinished,
)
from evorobogami.tui.rendering import PreviewRenderer, View
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.consent import ConsentScreen
from evorobogami.tui.screens.designer import DesignerScreen
from evorobogami.tui.screens.finish import FinishScreen, saved_summary
from evorobogami.tui.screens.notices import MIN_COLUMNS, MIN_ROWS, EnlargeScreen, ErrorScreen, ReplacingNotice
from evorobogami.tui.screens.practice import PracticeScreen
from evorobogami.tui.screens.task import TaskScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen, participant_message
from evorobogami.tui.simulation import SimulationRunner
from evorobogami.tui.widgets.designer import Designer
from evorobogami.tui.widgets.tutorial_guide import guide_pages

# How long a take-over waits for the other connection's process to save and end.
TAKE_OVER_TIMEOUT_S = 15.0
STUDY_TITLE = "EvoRobogami robot design study"
QUIT_HINT = "To quit, press ctrl+q: your designs are saved, and the same ID continues where you left off."
# Before the participant agreed nothing is stored: quitting then must not say that designs were saved.
QUIT_HINT_BEFORE_CONSENT = "To quit, press ctrl+q: nothing about you is stored until you agree."


def take_over_question(error: SessionLockedError, participant_id: str) -> str:
    since = "" if error.since is None else f" since {error.since.astimezone():%H:%M}"
    return f"{participant_id} is open in another connection{since}. Take over? The other connection will be closed."


class StudyApp(App[None]):
    """The participant-facing study app for ``session`` (already opened), ``participant_id`` (to open), or asking.

    ``handle_signals``: save and quit on SIGTERM / SIGHUP (the real app; not in tests that share the process).
    """

    CSS_PATH = "study.tcss"
    TITLE = STUDY_TITLE
    # Participants should not wander into themes or commands.
    ENABLE_COMMAND_PALETTE = False
    # Screen classes for the stylesheet: more room for the panels and the environment's description.
    # Textual declares these as App's instance variables, so they are annotated as it does, not as ClassVars.
    HORIZONTAL_BREAKPOINTS: list[tuple[int, str]] | None = [(0, "-narrow"), (100, "-wide")]  # noqa: RUF012
    VERTICAL_BREAKPOINTS: list[tuple[int, str]] | None = [(0, "-short"), (30, "-tall")]  # noqa: RUF012
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+q", "save_and_quit", "Save & quit", priority=True),
        # Before the participant agreed nothing is stored, so the same key is offered as "Leave" there, not as a
        # promise to save (check_action shows one of the two).
        Binding("ctrl+q", "leave", "Leave", priority=True),
        # The keys that quit or stop other programs (the terminal is in raw mode: no signal is sent) say how
        # to quit here instead of doing nothing.
        Binding("ctrl+c,ctrl+z,ctrl+backslash", "help_quit", show=False, priority=True),
    ]

    def __init__(
        self,
        config: StudyConfig,
        *,
        runner: SimulationRunner,
        renderer: PreviewRenderer,
        session: StudySession | None = None,
        participant_id: str | None = None,
        synthetic: bool = False,
        handle_signals: bool = False,
    ) -> None:
        super().__init__()
        self.config = config
        self.runner = runner
        self.renderer = renderer
        self.session = session
        self.participant_id = participant_id
        self.synthetic = synthetic
        self.handle_signals = handle_signals
        self.resumed = False
        self.simulations_recorded = 0
        self.simulation_failures = 0
        self.last_failure = ""
        self.failed = False  # an unexpected error was logged to errors.log
        self.unexpected_error = ""  # the first such error in one line (a replay stops on it, naming it)
        self._size_checked = False
        self._quit_notice = ReplacingNotice()
        # How the participant last turned the robot: every robot view starts from it (RobotView.REMEMBERED_VIEW).
        self.remembered_view = View()

    # ------------------------------------------------------------ stages

    def on_mount(self) -> None:
        # Textual's, DART's and the libraries' objects live as long as the app: leave them out of
        # the collector's full scans (see tui.memory.long_lived_objects).
        self.call_after_refresh(gc.freeze)
        # A terminal of 16 colours (Rich's "standard"): the stylesheet's rules for it (App.-colours16) replace the
        # colours that come out wrong there (the accent turned the front-left leg's red, dimmed labels vanished).
        # (Not headless: a test's console says "standard" too, and the snapshots show the app as most terminals do.)
        self.set_class(self.console.color_system == "standard" and not self.is_headless, "-colours16")
        if self.handle_signals:
            loop = asyncio.get_running_loop()
            for signum in (signal.SIGTERM, signal.SIGHUP):
                loop.add_signal_handler(signum, self.action_save_and_quit)
        if self.session is not None:
            self._session_opened()
        else:
            self.push_screen(WelcomeScreen())
            if self.participant_id is not None:  # given on the command line: opened as if typed
                self.post_message(ParticipantEntered(self.participant_id))
        # After the first screen is up, so the notice stands in front of it.
        self.call_after_refresh(self._start_size_checks)
        # The renderer's import and context, once the first screen is drawn (they would hold the GIL before it).
        self.call_after_refresh(self.renderer.start_warm_up)

    def _start_size_checks(self) -> None:
        self._size_checked = True
        self._check_size(self.size.width, self.size.height)

    def _session_opened(self) -> None:
        session = self.session
        assert session is not None
        if session.stage is not Stage.WELCOME:
            self._welcome_back()
        self.show_stage()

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
        if stage is Stage.WELCOME:
            return ConsentScreen(consent_text=self.config.consent_text, participant_id=session.participant_id)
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
            return PracticeScreen(session=session, renderer=self.renderer)
        if stage is Stage.TASK:
            return TaskScreen(session=session, renderer=self.renderer)
        return FinishScreen(summary=saved_summary(session))

    def show_stage(self) -> None:
        """Show the screen of the session's stage, replacing the previous stage's screen."""
        session = self.session
        if session is not None and session.stage is Stage.PRACTICE and session.practice_seconds_left() == 0:
            # Back after the practice time ran out (e.g. reconnected late): straight on to the task.
            self.notify("Practice time is over: the task starts now.", timeout=10)
            session.finish_practice()
        self._show_screen_keeping_notice(self.stage_screen())

    def _show_screen_keeping_notice(self, screen: Screen[None]) -> None:
        # A notice in front (the window is too small) stays in front of the new screen.
        notice = self.screen if isinstance(self.screen, EnlargeScreen) else None
        if notice is not None:
            self.pop_screen()
        if len(self.screen_stack) > 1:
            self.switch_screen(screen)
        else:
            self.push_screen(screen)
        if notice is not None:
            self.push_screen(notice)

    # ------------------------------------------------------------ welcome and consent

    @on(ParticipantEntered)
    def _participant_entered(self, event: ParticipantEntered) -> None:
        if self.session is not None:
            return
        try:
            self.session = StudySession.open(self.config, event.participant_id, synthetic=self.synthetic)
        except SessionLockedError as exc:
            self._ask_to_take_over(exc, event.participant_id)
            return
        except StudyError as exc:
            self._welcome_error(participant_message(exc, event.participant_id))
            return
        self._session_opened()

    def _ask_to_take_over(self, error: SessionLockedError, participant_id: str) -> None:
        self.push_screen(
            ConfirmScreen(take_over_question(error, participant_id), yes="Take over", no="Cancel"),
            lambda yes: self._take_over_answered(participant_id, bool(yes)),
        )

    def _welcome_error(self, message: str) -> None:
        """Say what stopped the ID (or the consent) from going on: under the ID field, or as a notice on consent."""
        if isinstance(self.screen, WelcomeScreen):
            self.screen.show_error(message)
        else:
            self.notify(message, severity="warning", timeout=10)

    def _take_over_answered(self, participant_id: str, yes: bool) -> None:
        if not yes:
            self._welcome_error(f"{participant_id} is open in another connection; close it there first.")
            return
        self._welcome_error(f"Taking over {participant_id}: waiting for the other connection to close…")
        self._take_over(participant_id)

    @work(group="take-over", exclusive=True, exit_on_error=False, description="take over a participant's session")
    async def _take_over(self, participant_id: str) -> None:
        try:
            session = await asyncio.to_thread(
                take_over_session, self.config, participant_id, timeout_s=TAKE_OVER_TIMEOUT_S,
                synthetic=self.synthetic,
            )
        except StudyError as exc:
            self._welcome_error(str(exc))
            return
        if self.session is not None:
            self.session.close()  # the one asked at consent, which held nothing
        self.session = session
        self._session_opened()

    @on(ConsentGiven)
    def _consent_given(self, _event: ConsentGiven) -> None:
        session = self.session
        if session is None or session.stage is not Stage.WELCOME:  # e.g. Enter pressed twice
            return
        try:
            self._act(session.accept_consent)
        except SessionLockedError as exc:
            # The same new ID consented first in another connection: as at the ID, offer to take it over.
            # This session holds nothing yet, so after a No the participant can agree again later.
            self._ask_to_take_over(exc, session.participant_id)

    def _act(self, action: Callable[[], None]) -> None:
        """Do one protocol step and show the stage it leads to; a refused step is shown, not fatal.

        SessionLockedError is the caller's to answer (a take-over question).
        """
        try:
            action()
        except SessionLockedError:
            raise
        except StudyError as exc:
            self.notify(self._participant_text(exc), severity="error", timeout=10)
            return
        self.show_stage()

    def _participant_text(self, error: StudyError) -> str:
        """What the participant reads about ``error``: a storage problem without paths (its details go to
        errors.log, which the monitor shows the experimenter), anything else as it is."""
        if isinstance(error, StorageError):
            write_error_log(self.config, error, self.session.participant_id if self.session else None)
            return error.participant_message
        return str(error)

    # ------------------------------------------------------------ designer

    @on(Designer.EditSettled)
    def _edit_settled(self, event: Designer.EditSettled) -> None:
        self._save_design(event.design)

    def _save_design(self, design: Design) -> None:
        if self.session is None or self.session.stage not in (Stage.PRACTICE, Stage.TASK):
            return
        try:
            self.session.set_design(design)
        except StudyError as exc:
            self.notify(f"design edit not saved: {self._participant_text(exc)}", severity="error")

    @on(LoadRequested)
    async def _load_requested(self, event: LoadRequested) -> None:
        screen = self.screen
        if self.session is None or not isinstance(screen, DesignerScreen):
            return
        try:
            design = self.session.load_earlier_design(event.version)
        except StudyError as exc:
            self.notify(str(exc), severity="error")
            return
        await screen.show_loaded_design(design, event.version)

    @on(SimulateRequested)
    def _simulate_requested(self, event: SimulateRequested) -> None:
        screen = self.screen
        if isinstance(screen, DesignerScreen):
            self._simulate(screen, event.design, event.env)

    @work(group="simulation", exit_on_error=False, description="simulate the design and save it")
    async def _simulate(self, screen: DesignerScreen, design: Design, env: str) -> None:
        assert self.session is not None
        started_at = utc_now_iso()
        try:
            result = await self.runner.simulate(design, env, duration_s=self.config.simulation_duration_s)
        except StudyError as exc:
            self._simulation_failed(screen, str(exc))
            return
        finished_at = utc_now_iso()
        try:
            record = self.session.record_simulation(design, result.summary(), started_at, finished_at)
        except StudyError as exc:
            self._simulation_failed(screen, f"The simulation could not be saved: {self._participant_text(exc)}")
            return
        self.simulations_recorded += 1
        screen.simulation_finished(record, result)

    def _simulation_failed(self, screen: DesignerScreen, message: str) -> None:
        self.simulation_failures += 1
        self.last_failure = message
        screen.simulation_failed(message)

    @on(StageFinished)
    def _stage_finished(self, _event: StageFinished) -> None:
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

    # ------------------------------------------------------------ the window's size

    def on_resize(self, event: events.Resize) -> None:
        if self._size_checked:  # a resize before the first screen is up is checked by _start_size_checks
            self._check_size(event.size.width, event.size.height)

    def _check_size(self, columns: int, rows: int) -> None:
        notice = next((s for s in self.screen_stack if isinstance(s, EnlargeScreen)), None)
        too_small = columns < MIN_COLUMNS or rows < MIN_ROWS
        if too_small and notice is None:
            self.push_screen(EnlargeScreen(columns, rows))
        elif too_small and notice is not None:
            notice.show_size(columns, rows)
        elif notice is not None and self.screen is notice:
            self.pop_screen()

    # ------------------------------------------------------------ quitting and failing

    @property
    def anything_stored(self) -> bool:
        """Whether the participant agreed, so that their designs are kept (before that nothing is written)."""
        return self.session is not None and self.session.stage is not Stage.WELCOME

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "save_and_quit":
            return self.anything_stored
        if action == "leave":
            return not self.anything_stored
        return True

    def action_leave(self) -> None:
        """ctrl+q before consent: nothing is stored yet, so there is nothing to save."""
        self.exit()

    def action_help_quit(self) -> None:
        self._quit_notice.show(self, QUIT_HINT if self.anything_stored else QUIT_HINT_BEFORE_CONSENT, timeout_s=6)

    def action_save_and_quit(self) -> None:
        self._save_pending_edit()
        self.exit()

    def _save_pending_edit(self) -> None:
        for screen in self.screen_stack:
            for designer in screen.query(Designer):
                pending = designer.take_pending_edit()
                if pending is not None:
                    self._save_design(pending)

    def on_unmount(self) -> None:
        if self.session is not None:
            self.session.close()

    def _handle_exception(self, error: Exception) -> None:
        """Any unexpected error (Textual calls this private method; tests/test_textual_private.py pins it)."""
        if isinstance(error, WorkerFailed):  # a worker's error: its own traceback says where
            error = error.error  # type: ignore[assignment]
        self._unexpected_error(error)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        """A worker of the app's own (started with ``exit_on_error=False``) failed: as any unexpected error."""
        error = event.worker.error
        if event.state is WorkerState.ERROR and not event.worker.exit_on_error and isinstance(error, Exception):
            self._unexpected_error(error)

    def _unexpected_error(self, error: Exception) -> None:
        """The traceback to errors.log, a short message on screen (Textual would print it) and exit status 1."""
        first = not self.failed
        self.failed = True
        if first:
            self.unexpected_error = f"{type(error).__name__}: {error}".splitlines()[0][:200]
        self._return_code = 1  # what return_code reads; exit() would end the app before the message is read
        write_error_log(self.config, error, self.session.participant_id if self.session is not None else None)
        if first:
            with contextlib.suppress(Exception):
                self._save_pending_edit()
                self.push_screen(ErrorScreen())
                return
        self.exit(return_code=1)  # the error screen itself failed: end (the CLI prints the message)


def write_error_log(config: StudyConfig, error: BaseException, participant_id: str | None) -> None:
    """Append ``error``'s traceback to errors.log in the data folder (never shown to the participant)."""
    text = "".join(traceback.format_exception(error))
    entry = f"--- {utc_now_iso()} participant {participant_id or '(none yet)'}\n{text}\n".encode()
    with contextlib.suppress(OSError, StudyError):  # a full disk or a link in its place: the error stays unlogged
        config.data_dir.mkdir(parents=True, exist_ok=True)
        fd = open_in_folder(config.data_dir / ERRORS_LOG, os.O_WRONLY | os.O_APPEND | os.O_CREAT,
                            root=config.data_dir, what="the errors log", error=StudyError)
        try:
            os.write(fd, entry)
        finally:
            os.close(fd)
