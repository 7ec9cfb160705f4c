"""The left-hand panel: the environment, the budget, Simulate, the last result, earlier designs, and moving on.

It only shows things and posts button presses; the designer screen decides
what they mean.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import Button, ProgressBar, Select, Static
from textual.widgets._select import SelectOverlay

from evorobogami.sim.environments import load_environment
from evorobogami.sim.summary import ResultSummary

LOAD_PROMPT = "Earlier designs…"
SIMULATE_LABEL = "Simulate"  # the button's label when it can be pressed
OVERLAY_MAX_ROWS = 8  # the earlier designs' list shows this many at once (study.tcss: max-height 10 with its border)
FOOTER_ROWS = 1


def fitness_text(result: ResultSummary) -> str:
    """One line for a result summary: fitness and displacement in metres (or why there is none)."""
    if result.failed:
        return f"failed run ({result.reason})"
    if result.fitness is None:
        return "no fitness"
    fell = " (fell off)" if result.fell_off else ""
    return f"f = {result.fitness:+.3f} m{fell}"


class EnvironmentPanel(Vertical):
    def __init__(self, env: str, *, next_label: str, id: str | None = None) -> None:
        super().__init__(id=id)
        self.env = env
        self.next_label = next_label
        self._shown: dict[str, str] = {}

    def compose(self) -> ComposeResult:
        environment = load_environment(self.env)
        yield Static("Environment", classes="panel-heading")
        yield Static(environment.title, id="env-name")
        yield Static(environment.description, id="env-description")
        yield Static("", id="budget")
        # The button's own label says why it waits ("Simulate in 12 s", "Simulating…"): a line of its own under it
        # came and went with every simulation, moving the list and the buttons below it by a row each time.
        yield Button(SIMULATE_LABEL, id="simulate", variant="primary", compact=True)
        yield ProgressBar(total=None, show_eta=False, show_percentage=False, id="sim-progress")
        yield Static("", id="last-result").set_styles("display: none;")
        yield Select[int]([], prompt=LOAD_PROMPT, allow_blank=True, compact=True, id="load")
        yield Button(self.next_label, id="next", compact=True)

    def _show(self, selector: str, text: str) -> None:
        # An empty line takes no room: the buttons below stay where a short terminal shows them.
        # The status clock calls this every tick: an unchanged line is not redrawn (an idle app stays idle).
        if self._shown.get(selector) == text:
            return
        self._shown[selector] = text
        static = self.query_one(selector, Static)
        static.update(text)
        static.display = bool(text)

    def show_budget(self, text: str) -> None:
        self._show("#budget", text)

    def show_simulate_label(self, text: str) -> None:
        if self._shown.get("#simulate") != text:  # the clock ticks twice a second: an unchanged label is not redrawn
            self._shown["#simulate"] = text
            self.query_one("#simulate", Button).label = text

    def show_last_result(self, text: str) -> None:
        self._show("#last-result", text)

    def on_mount(self) -> None:
        # However the list opens (l, Enter, or a click on its line), it opens the same way.
        self.watch(self.query_one("#load", Select), "expanded", self._place_load_list, init=False)

    def open_load_list(self) -> None:
        """Open the earlier designs with the first of them highlighted (not the prompt row above them)."""
        load = self.query_one("#load", Select)
        load.focus()
        load.expanded = True

    def _place_load_list(self, expanded: bool) -> None:
        if not expanded:
            return
        load = self.query_one("#load", Select)
        overlay = load.query_one(SelectOverlay)
        # Above the list's line where the rows below it, down to the footer, cannot hold it (at 80x24 it covered
        # the footer): the overlay is placed under the line, so it is moved up by its own height and the line's.
        height = min(overlay.option_count, OVERLAY_MAX_ROWS) + 2  # and its border
        below = self.screen.size.height - FOOTER_ROWS - load.region.bottom
        above = load.region.y - 1  # under the header
        overlay.styles.offset = (0, -(height + load.region.height)) if height > below and above >= height else (0, 0)
        if overlay.option_count > 1:
            overlay.highlighted = 1

    def set_running(self, running: bool) -> None:
        self.set_class(running, "-running")

    def set_history(self, options: list[tuple[str, int]]) -> None:
        load = self.query_one("#load", Select)
        load.set_options(options)
        load.disabled = not options
