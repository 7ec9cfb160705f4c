"""What the practice and task screens share: the designer with Simulate, the budget, earlier designs.

Left: the environment, the budget, Simulate, the last result, "load one of
my earlier designs in this environment", and moving on. Centre: the robot
preview (and, after a simulation, its walk). Right: a control for every
allele. The screen reads the session for what it shows; everything that
changes the study goes up to the app as a message (``tui.messages``), and
the app calls back ``simulation_finished`` / ``simulation_failed`` /
``show_loaded_design``. Subclasses say what the budget is and how to move on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.timer import Timer
from textual.widgets import Button, Footer, Header, Select

from evorobogami.sim.design import Design
from evorobogami.tui.messages import LoadRequested, SimulateRequested, StageFinished
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.notices import ReplacingNotice
from evorobogami.tui.widgets.designer import Designer
from evorobogami.tui.widgets.environment_panel import SIMULATE_LABEL, fitness_text
from evorobogami.tui.widgets.robot_view import TURN_BINDINGS, RobotView

if TYPE_CHECKING:
    from evorobogami.sim.simulation import Result
    from evorobogami.study.protocol import SimulationRecord, StudySession

STATUS_TICK_S = 0.5


def simulation_name(version: int) -> str:
    """What the participant calls a simulation: counted from 1 in its environment (the log's version is from 0)."""
    return f"Simulation {version + 1}"


def short_simulation_name(version: int) -> str:
    """The same, where a line is narrow (the list of earlier designs, the status under the picture)."""
    return f"Sim {version + 1}"


def record_label(record: SimulationRecord) -> str:
    return f"{short_simulation_name(record.version)}: {fitness_text(record.result)}"


def last_result_text(record: SimulationRecord) -> str:
    """The panel's last-result lines, each short enough for the 80-column panel."""
    lines = [simulation_name(record.version), fitness_text(record.result)]
    if record.result.dx is not None and record.result.dy is not None:
        lines.append(f"dx {record.result.dx:+.2f} dy {record.result.dy:+.2f}")
    return "\n".join(lines)


# The panel while a walk plays: its final fitness would stand beside the running one under the walk.
WALK_PLAYING_TEXT = "its walk is playing"
# The panel beside a design that no simulation here has had (edited since, or never simulated).
NOT_SIMULATED_TEXT = "This design:\nnot simulated yet"
SIMULATING_TEXT = "Simulating…"


def shown_result_text(records: list[SimulationRecord], design: Design, *, walk_playing: bool) -> str:
    """What the panel says about the design on screen: the fitness of the latest simulation of exactly this
    design, never one of another design (after an edit the fitness shown before belongs to a design that is
    no longer on screen). While its walk plays, the running fitness under the walk is the only one shown."""
    record = next((r for r in reversed(records) if r.design == design), None)
    if record is None:
        return NOT_SIMULATED_TEXT if records else ""
    if walk_playing:
        return f"{simulation_name(record.version)}\n{WALK_PLAYING_TEXT}"
    return last_result_text(record)


def clock_text(seconds: float) -> str:
    """Minutes while more than one is left ("10 min"), then the last minute's seconds ("0:42").

    The text then changes once a minute, not every second: an idle participant's
    app redraws nothing for a minute at a time (a second-by-second clock cost
    about 0.9% of a core, most of an idle app's CPU).
    """
    seconds = max(0, math.ceil(seconds))
    if seconds > 60:
        return f"{math.ceil(seconds / 60)} min"
    return f"{seconds // 60}:{seconds % 60:02d}"


class ViewKeys(Screen[None]):
    """The robot view's keys, for every screen with a designer: f full view, w watch the walk again.

    w is in the footer only while there is a walk to watch (none before the first simulation, after an
    edit, or after a reconnect, which keeps the results but not the walks' frames): the view's
    ``can_watch_again`` refreshes the footer as it changes.
    """

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "watch_again":
            return self.query_one(RobotView).can_watch_again
        return True

    def on_designer_design_shown(self, _event: Designer.DesignShown) -> None:
        self.refresh_result()

    def on_robot_view_walk_playing(self, _event: RobotView.WalkPlaying) -> None:
        self.refresh_result()

    def refresh_result(self) -> None:
        """Say again what the design on screen scored (a screen without a result panel has nothing to do)."""

    def action_full_view(self) -> None:
        self.query_one(RobotView).toggle_full_view()

    def action_turn(self, steps: int) -> None:
        self.query_one(RobotView).turn(steps)

    def action_from_above(self) -> None:
        self.query_one(RobotView).toggle_from_above()

    def action_watch_again(self) -> None:
        self.query_one(RobotView).watch_again()


VIEW_BINDINGS: list[BindingType] = [
    Binding("f", "full_view", "Full view"),
    Binding("w", "watch_again", "Walk again"),
]
# The turn keys, on every screen with a robot view (the tutorial's first page teaches them with the focus on its
# guide). Out of the footer, which is full at 80 columns: the picture's frame names them (RobotView.TURN_HINT).
HIDDEN_TURN_BINDINGS: list[BindingType] = [dataclasses.replace(binding, show=False) for binding in TURN_BINDINGS]


class DesignerScreen(ViewKeys):
    """Edit a design in ``session``'s current environment, simulate it, see its walk."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "simulate", "Simulate"),
        Binding("l", "load", "Load"),
        *VIEW_BINDINGS,
        *HIDDEN_TURN_BINDINGS,
    ]
    NEXT_LABEL = "Move on"

    def __init__(self, *, session: StudySession, renderer: PreviewRenderer) -> None:
        super().__init__()
        assert session.current_environment is not None
        self.session = session
        self.env = session.current_environment
        self.renderer = renderer
        self.running = False
        self._status_timer: Timer | None = None
        self.moved_on = False  # this screen has posted StageFinished (once; a second Next does nothing)
        self._shown_status: tuple[object, ...] | None = None  # what refresh_status last put on the panel
        self.key_notice = ReplacingNotice()  # why a key did nothing: one toast, however often it is pressed

    # ------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        yield Designer(
            design=self.session.current_design, env=self.env, renderer=self.renderer,
            next_label=self.next_label(), id="designer-body",
        )
        yield Footer(compact=True)

    def next_label(self) -> str:
        return self.NEXT_LABEL

    @property
    def designer(self) -> Designer:
        return self.query_one(Designer)

    @property
    def design(self) -> Design:
        return self.designer.design

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = self.subtitle()
        self.refresh_history()
        self.refresh_status()
        if self.needs_clock():
            self._status_timer = self.set_interval(STATUS_TICK_S, self.tick)

    def subtitle(self) -> str:
        raise NotImplementedError

    def needs_clock(self) -> bool:
        return self.session.config.min_seconds_between_simulations > 0

    def clock_pending(self) -> bool:
        """Whether the status shows something that counts down (so the clock must keep ticking)."""
        return self.session.can_simulate and self.session.seconds_until_next_simulation() > 0

    def tick(self) -> None:
        self.refresh_status()
        # Nothing left to count: the clock rests until the next simulation starts a new wait.
        if self._status_timer is not None and not self.running and not self.clock_pending():
            self._status_timer.pause()

    # ------------------------------------------------------------ status

    def budget_text(self) -> str:
        raise NotImplementedError

    def refresh_status(self) -> None:
        can_simulate = self.session.can_simulate
        wait = self.session.seconds_until_next_simulation() if can_simulate else 0.0
        waiting = f"{SIMULATE_LABEL} in {math.ceil(wait)} s" if wait > 0 else SIMULATE_LABEL
        simulate_label = SIMULATING_TEXT if self.running else waiting
        # Back after a reconnect the last result is still shown (the design on screen is the one simulated).
        last_result = shown_result_text(
            self.session.history(self.env), self.design, walk_playing=self.designer.robot_view.playing
        )
        status = (
            self.running, self.budget_text(), simulate_label,
            last_result, self.running or not can_simulate or wait > 0, can_simulate,
        )
        if status == self._shown_status:  # the clock ticks twice a second; most ticks change nothing
            return
        self._shown_status = status
        running, budget, simulate_label, last_result, simulate_disabled, _ = status
        panel = self.designer.panel
        panel.set_running(running)
        panel.show_budget(budget)
        panel.show_simulate_label(simulate_label)
        panel.show_last_result(last_result)
        panel.query_one("#simulate", Button).disabled = simulate_disabled
        next_button = panel.query_one("#next", Button)
        next_button.disabled = running
        next_button.variant = "success" if not can_simulate else "default"

    def refresh_history(self) -> None:
        records = self.session.history(self.env)
        self.designer.panel.set_history([(record_label(r), r.version) for r in records])

    def on_screen_resume(self) -> None:
        self.refresh_history()
        self._shown_status = None  # back from another screen: put everything on the panel again
        self.refresh_status()

    # ------------------------------------------------------------ earlier designs

    @on(Select.Changed, "#load")
    def _load_selected(self, event: Select.Changed) -> None:
        event.stop()
        if isinstance(event.value, int):
            event.select.clear()
            self.post_message(LoadRequested(event.value))

    async def show_loaded_design(self, design: Design, version: int) -> None:
        """Called by the app after the session made an earlier design current (and logged it)."""
        await self.designer.show_loaded_design(design)
        records = {r.version: r for r in self.session.history(self.env)}
        result = f" ({fitness_text(records[version].result)})" if version in records else ""
        self.notify(f"Loaded the design of {simulation_name(version).lower()}{result}")

    def action_load(self) -> None:
        panel = self.designer.panel
        if panel.query_one("#load", Select).disabled:
            self.key_notice.show(self.app, "No earlier designs in this environment yet.")
            return
        panel.open_load_list()

    # ------------------------------------------------------------ simulating

    @on(Button.Pressed, "#simulate")
    def _simulate_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_simulate()

    def action_simulate(self) -> None:
        if self.running:
            self.key_notice.show(self.app, "A simulation is already running.")
            return
        if not self.session.can_simulate:
            self.key_notice.show(self.app, "No simulations left in this environment: move on with n.",
                                 severity="warning")
            return
        wait = self.session.seconds_until_next_simulation()
        if wait > 0:
            self.key_notice.show(self.app, f"Please wait {math.ceil(wait)} s before the next simulation.")
            return
        self.post_pending_edit()
        self.running = True
        self.designer.robot_view.stop_walk()
        self.refresh_status()
        self.post_message(SimulateRequested(self.design, self.env))

    def simulation_finished(self, record: SimulationRecord, result: Result) -> None:
        """Called by the app once the record is on disk: show the fitness, then the walk."""
        self.running = False
        if self._status_timer is not None:
            self._status_timer.resume()  # the wait until the next simulation starts now
        self.refresh_status()
        self.refresh_history()
        self.designer.show_walk(result, record.design, label=short_simulation_name(record.version))

    def refresh_result(self) -> None:
        self.refresh_status()

    def simulation_failed(self, message: str) -> None:
        self.running = False
        self.refresh_status()
        self.notify(message, severity="error", timeout=10)

    # ------------------------------------------------------------ moving on

    @on(Button.Pressed, "#next")
    def _next_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_move_on()

    def action_move_on(self) -> None:
        raise NotImplementedError

    def move_on(self, confirmed: bool | None = True) -> None:
        """Post ``StageFinished`` once (a confirm dialog's answer comes here)."""
        if confirmed and not self.moved_on:
            self.moved_on = True
            self.post_pending_edit()
            self.post_message(StageFinished())

    def post_pending_edit(self) -> None:
        """Log an edit still in its debounce now, ahead of what follows (a simulation, moving on)."""
        pending = self.designer.take_pending_edit()
        if pending is not None:
            self.post_message(Designer.EditSettled(pending))
