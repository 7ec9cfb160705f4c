"""The robot at the whole terminal's size: the same preview or walk as the designer's view, larger.

Pushed by ``RobotView.toggle_full_view``; ``f`` or Esc goes back, ``w`` replays
the walk. The picture is drawn afresh at this size (a walk's frames too), so
it is as sharp as the terminal allows.
"""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.widgets import Footer

from evorobogami.sim.design import Design
from evorobogami.tui.rendering import PreviewRenderer, Walk
from evorobogami.tui.widgets.robot_view import RobotView


class RobotFullView(Screen[None]):
    """``design`` (or its ``walk``) on ``env_name`` filling the terminal."""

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
    ]

    def __init__(self, renderer: PreviewRenderer, env_name: str, *, design: Design, walk: Walk | None) -> None:
        super().__init__()
        self.renderer = renderer
        self.env_name = env_name
        self.design = design
        self.walk = walk

    def compose(self) -> ComposeResult:
        yield RobotView(self.renderer, self.env_name, id="robot-full-view")
        yield Footer()

    def on_mount(self) -> None:
        # After the first layout: the view's own parts exist then, and the pictures are drawn at this screen's size.
        self.call_after_refresh(self._show)

    def _show(self) -> None:
        view = self.query_one(RobotView)
        view.show_design(self.design)
        if self.walk is not None:
            view.show_walk(self.walk.result, self.walk.design)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "watch_again":
            return self.walk is not None
        return True

    def action_close(self) -> None:
        self.dismiss()

    def action_watch_again(self) -> None:
        self.query_one(RobotView).watch_again()
