"""The robot at the whole terminal's size: the same preview or walk as the designer's view, larger.

Pushed by ``RobotView.toggle_full_view``; ``f`` or Esc goes back, ``w`` replays
the walk, the turn keys turn the robot (``TURN_BINDINGS``). The picture is
drawn afresh at this size (a walk's frames too), so it is as sharp as the
terminal allows. The screen is dismissed with the view as it was left, so
the designer's view is turned the same way.
"""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.widgets import Footer

from evorobogami.sim.design import Design
from evorobogami.tui.rendering import PreviewRenderer, TerminalWalk, View
from evorobogami.tui.widgets.robot_view import TURN_BINDINGS, RobotView


class RobotFullView(Screen[View]):
    """``design`` (or its ``walk``) on ``env`` filling the terminal."""

    DEFAULT_CSS = """
    RobotFullView RobotView {
        width: 1fr;
        height: 1fr;
    }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("f", "close", "Back"),
        Binding("escape", "close", "Back", show=False),
        Binding("w", "watch_again", "Watch the walk again"),
        *TURN_BINDINGS,
    ]

    def __init__(
        self,
        renderer: PreviewRenderer,
        env: str,
        *,
        design: Design,
        walk: TerminalWalk | None,
        view: View | None = None,
        walk_label: str = "",
    ) -> None:
        super().__init__()
        self.renderer = renderer
        self.env = env
        self.design = design
        self.walk = walk
        self.view = view or View()
        self.walk_label = walk_label

    def compose(self) -> ComposeResult:
        yield RobotView(self.renderer, self.env, view=self.view, id="robot-full-view")
        yield Footer()

    def on_mount(self) -> None:
        # After the first layout: the view's own parts exist then, and the pictures are drawn at this screen's size.
        self.call_after_refresh(self._show)

    def _show(self) -> None:
        view = self.query_one(RobotView)
        view.show_design(self.design)
        if self.walk is not None:
            view.show_walk(self.walk.result, self.walk.design, label=self.walk_label)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "watch_again":
            return self.walk is not None
        return True

    def action_close(self) -> None:
        self.dismiss(self.query_one(RobotView).view)

    def action_watch_again(self) -> None:
        self.query_one(RobotView).watch_again()

    def action_turn(self, steps: int) -> None:
        self.query_one(RobotView).turn(steps)

    def action_from_above(self) -> None:
        self.query_one(RobotView).toggle_from_above()
