"""The designer screen (the paper's GUI in a terminal), used for the practice and for each task environment.

Left: the environment, the budget, Simulate, the last result, "load one of my
earlier designs in this environment", and moving on. Centre: the robot
preview (and, after a simulation, its walk). Right: a control for every
allele. The screen keeps the design being edited and reads the session for
what it shows; everything that changes the study goes up to the app as a
message (``DesignChanged``, ``SimulateRequested``, ``MoveOn``), and the app
calls back ``simulation_finished`` / ``simulation_failed``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar

from evorobogami.render.errors import RenderError
from evorobogami.sim.design import Design, DesignError, set_allele
from evorobogami.sim.simulate import Result
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.widgets.allele_controls import AlleleControls
from evorobogami.tui.widgets.environment_panel import EnvironmentPanel, fitness_text
from evorobogami.tui.widgets.robot_view import RobotView
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.message import Message
from textual.screen import Screen
from textual.timer import Timer
from textual.widgets import Button, Footer, Header, Select

if TYPE_CHECKING:
    from evorobogami.study.protocol import SimulationRecord, StudySession

# Edits are logged (for resume) once the participant pauses, not on every slider tick.
DESIGN_LOG_DEBOUNCE_S = 0.5
STATUS_TICK_S = 0.5

MODE_TUTORIAL = "tutorial"
MODE_PRACTICE = "practice"
MODE_TASK = "task"


def record_label(record: SimulationRecord) -> str:
    return f"v{record.version}: {fitness_text(record.result)}"


def clock_text(seconds: float) -> str:
    seconds = max(0, math.ceil(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class DesignerScreen(Screen[None]):
    """Edit a design, simulate it, see its walk; ``mode`` is practice or task (tutorial: see TutorialScreen)."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "simulate", "Simulate"),
        Binding("l", "load", "Load earlier"),
        Binding("n", "next_environment", "Next environment"),
        Binding("n", "finish_practice", "Start the task"),
        Binding("n", "finish_tutorial", "Start practice"),
    ]

    class DesignChanged(Message):
        """The participant changed the design (debounced); the app logs it so a resume restores it."""

        def __init__(self, design: Design) -> None:
            super().__init__()
            self.design = design

    class SimulateRequested(Message):
        def __init__(self, design: Design, env_name: str) -> None:
            super().__init__()
            self.design = design
            self.env_name = env_name

    class LoadRequested(Message):
        """Load one of my earlier designs in this environment (``version`` counts from 0)."""

        def __init__(self, version: int) -> None:
            super().__init__()
            self.version = version

    class MoveOn(Message):
        """Leave this screen's stage: end the tutorial or practice, or end this environment."""

    def __init__(
        self,
        *,
        mode: str,
        env_name: str,
        design: Design,
        session: StudySession | None,
        renderer: PreviewRenderer,
    ) -> None:
        super().__init__()
        self.mode = mode
        self.env_name = env_name
        self.design = design
        self.session = session
        self.renderer = renderer
        self.running = False
        self._log_timer: Timer | None = None
        self._status_timer: Timer | None = None
        self._last_result: str = ""
        self._moved_on = False

    # ------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Horizontal(id="designer-body"):
            yield EnvironmentPanel(self.env_name, next_label=self._next_label(), id="environment-panel")
            yield RobotView(self.renderer, self.env_name, id="robot-view")
            yield AlleleControls(self.design, id="allele-controls")
        yield Footer()

    def _next_label(self) -> str:
        if self.mode == MODE_TUTORIAL:
            return "Start practice"
        if self.mode == MODE_PRACTICE:
            return "Start the task"
        if self.session is not None and self.session.environment_index == len(self.session.environment_order) - 1:
            return "Finish the study"
        return "Next environment"

    def on_mount(self) -> None:
        self.title = "EvoRobogami"
        self.sub_title = self._subtitle()
        self.query_one(RobotView).show_design(self.design)
        self.refresh_history()
        self.refresh_status()
        if self._needs_clock():
            self._status_timer = self.set_interval(STATUS_TICK_S, self._tick)

    def _tick(self) -> None:
        self.refresh_status()
        left = self.practice_seconds_left()
        if left is not None and left <= 0 and not self.running:
            self._practice_time_over()

    def _subtitle(self) -> str:
        if self.mode == MODE_TUTORIAL:
            return "Tutorial"
        if self.mode == MODE_PRACTICE:
            return "Practice"
        assert self.session is not None
        index = self.session.environment_index + 1
        return f"Task: environment {index} of {len(self.session.environment_order)}"

    def _needs_clock(self) -> bool:
        if self.session is None or self.mode == MODE_TUTORIAL:
            return False
        config = self.session.config
        practice_clock = self.mode == MODE_PRACTICE and config.practice_time_limit_s > 0
        return practice_clock or config.min_seconds_between_simulations > 0

    # ------------------------------------------------------------ status

    def practice_seconds_left(self) -> float | None:
        if self.mode != MODE_PRACTICE or self.session is None:
            return None
        return self.session.practice_seconds_left()

    def refresh_status(self) -> None:
        panel = self.query_one(EnvironmentPanel)
        panel.set_running(self.running)
        panel.show_budget(self._budget_text())
        wait = self.session.seconds_until_next_simulation() if self.session is not None else 0.0
        panel.show_countdown(f"next simulation in {math.ceil(wait)} s" if wait > 0 and not self.running else "")
        panel.show_last_result(self._last_result)
        simulate = panel.query_one("#simulate", Button)
        simulate.disabled = not self._simulation_allowed() or wait > 0
        next_button = panel.query_one("#next", Button)
        next_button.disabled = self.running
        spent = self.mode == MODE_TASK and self.session is not None and not self.session.can_simulate
        next_button.variant = "success" if spent else "default"

    def _budget_text(self) -> str:
        if self.mode == MODE_TUTORIAL:
            return "Simulate opens in the practice."
        assert self.session is not None
        if self.mode == MODE_PRACTICE:
            left = self.practice_seconds_left()
            clock = "" if left is None else f"\ntime left {clock_text(left)}"
            return f"Unlimited simulations{clock}"
        total = self.session.config.simulations_per_environment
        remaining = self.session.remaining_simulations
        text = f"Simulations left: {remaining} of {total}"
        if remaining == 0:
            text += "\nBudget spent: move on"
        return text

    def _simulation_allowed(self) -> bool:
        if self.mode == MODE_TUTORIAL or self.session is None or self.running:
            return False
        return self.session.can_simulate

    def refresh_history(self) -> None:
        records = self.session.history(self.env_name) if self.session is not None else []
        self.query_one(EnvironmentPanel).set_history([(record_label(r), r.version) for r in records])

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        moves = {"next_environment": MODE_TASK, "finish_practice": MODE_PRACTICE, "finish_tutorial": MODE_TUTORIAL}
        if action in moves:
            return self.mode == moves[action]
        if action in ("simulate", "load") and self.mode == MODE_TUTORIAL:
            return None
        return True

    # ------------------------------------------------------------ editing

    @on(AlleleControls.Changed)
    async def _allele_changed(self, event: AlleleControls.Changed) -> None:
        event.stop()
        try:
            design = set_allele(self.design, event.path, event.value)
        except DesignError as exc:
            self.notify(str(exc), severity="error")
            await self.query_one(AlleleControls).show_design(self.design)
            return
        await self.apply_design(design)

    async def apply_design(self, design: Design, *, log: bool = True) -> None:
        """Make ``design`` the one being edited, on every control and the preview; ``log``: tell the app (debounced)."""
        self.design = design
        await self.query_one(AlleleControls).show_design(design)
        self.query_one(RobotView).show_design(design)
        if self.mode == MODE_TUTORIAL or not log:
            return
        self.cancel_design_log()
        self._log_timer = self.set_timer(DESIGN_LOG_DEBOUNCE_S, self.flush_design_log)

    def cancel_design_log(self) -> None:
        if self._log_timer is not None:
            self._log_timer.stop()
            self._log_timer = None

    def flush_design_log(self) -> None:
        """Post the pending design edit now (before a simulation, moving on or quitting)."""
        if self._log_timer is not None:
            self._log_timer.stop()
            self._log_timer = None
            self.post_message(self.DesignChanged(self.design))

    @property
    def design_log_pending(self) -> bool:
        return self._log_timer is not None

    def on_screen_resume(self) -> None:
        self.refresh_history()
        self.refresh_status()

    @on(Select.Changed, "#load")
    def _load_selected(self, event: Select.Changed) -> None:
        event.stop()
        if isinstance(event.value, int):
            event.select.clear()
            self.post_message(self.LoadRequested(event.value))

    async def show_loaded_design(self, design: Design, version: int) -> None:
        """Called by the app after the session made an earlier design current (and logged it)."""
        self.cancel_design_log()
        await self.apply_design(design, log=False)
        records = {r.version: r for r in self.session.history(self.env_name)} if self.session is not None else {}
        result = f" ({fitness_text(records[version].result)})" if version in records else ""
        self.notify(f"Loaded design v{version}{result}")

    def action_load(self) -> None:
        load = self.query_one("#load", Select)
        if load.disabled:
            self.notify("No earlier designs in this environment yet.")
            return
        load.focus()
        load.expanded = True

    # ------------------------------------------------------------ simulating

    @on(Button.Pressed, "#simulate")
    def _simulate_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_simulate()

    def action_simulate(self) -> None:
        if self.running:
            self.notify("A simulation is already running.")
            return
        if not self._simulation_allowed():
            self.notify("No simulations left in this environment: move on with n.", severity="warning")
            return
        wait = self.session.seconds_until_next_simulation() if self.session is not None else 0.0
        if wait > 0:
            self.notify(f"Please wait {math.ceil(wait)} s before the next simulation.")
            return
        self.flush_design_log()
        self.running = True
        self.query_one(RobotView).stop_animation()
        self.refresh_status()
        self.post_message(self.SimulateRequested(self.design, self.env_name))

    def simulation_finished(self, record: SimulationRecord, result: Result) -> None:
        """Called by the app once the record is on disk: show the fitness, then the walk."""
        self.running = False
        self._last_result = f"Last: {record_label(record)}"
        if record.result.dx is not None and record.result.dy is not None:
            self._last_result += f"\ndx {record.result.dx:+.3f} dy {record.result.dy:+.3f}"
        self.refresh_status()
        self.refresh_history()
        self.notify(f"{self.env_name.capitalize()} v{record.version}: {fitness_text(record.result)}")
        if self.renderer.enabled:
            self.run_worker(self._play_walk(result, record.design), group="animation", exclusive=True)

    async def _play_walk(self, result: Result, design: Design) -> None:
        view = self.query_one(RobotView)
        width, height = view.animation_size()
        view.show_render_problem("drawing the walk…")
        try:
            frames = await self.renderer.animation(result, design, self.env_name, width=width, height=height)
        except RenderError as exc:
            view.show_render_problem(f"(no animation: {exc})")
            return
        view.show_render_problem("")
        if design == self.design:  # not edited while the frames were drawn
            view.play(frames)

    def simulation_failed(self, message: str) -> None:
        self.running = False
        self.refresh_status()
        self.notify(message, severity="error", timeout=10)

    # ------------------------------------------------------------ moving on

    @on(Button.Pressed, "#next")
    def _next_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        actions = {MODE_TASK: self.action_next_environment, MODE_PRACTICE: self.action_finish_practice}
        actions.get(self.mode, self.action_finish_tutorial)()

    def _move_on(self, confirmed: bool | None = True) -> None:
        if confirmed and not self._moved_on:
            self._moved_on = True
            self.flush_design_log()
            self.post_message(self.MoveOn())

    def action_next_environment(self) -> None:
        if self.running:
            self.notify("Wait for the simulation to finish.")
            return
        assert self.session is not None
        remaining = self.session.remaining_simulations
        if remaining == 0:
            self._move_on()
            return
        where = "finish the study" if self._next_label() == "Finish the study" else "go to the next environment"
        self.app.push_screen(
            ConfirmScreen(
                f"You still have {remaining} simulation{'s' if remaining != 1 else ''} left here.\n"
                f"{where.capitalize()}? You cannot come back to this environment."
            ),
            self._move_on,
        )

    def action_finish_practice(self) -> None:
        if self.running:
            self.notify("Wait for the simulation to finish.")
            return
        self.app.push_screen(ConfirmScreen("End the practice and start the task?"), self._move_on)

    def action_finish_tutorial(self) -> None:
        self._move_on()

    def _practice_time_over(self) -> None:
        if self._status_timer is not None:
            self._status_timer.stop()
            self._status_timer = None
        self.notify("Practice time is over: the task starts now.", timeout=10)
        self._move_on()
