"""The tutorial: the designer on a sample design (data/designs/tutorial.json), with a guide below it.

The controls work (the participant may try them) but nothing is simulated
or logged here; Simulate opens in the practice.
"""

from __future__ import annotations

from typing import ClassVar

from evorobogami.sim.design import Design
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.designer import MODE_TUTORIAL, DesignerScreen
from evorobogami.tui.widgets.allele_controls import AlleleControls
from evorobogami.tui.widgets.environment_panel import EnvironmentPanel
from evorobogami.tui.widgets.robot_view import RobotView
from evorobogami.tui.widgets.tutorial_guide import GuidePage, TutorialGuide
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.widgets import Footer, Header

HIGHLIGHT_CLASS = "-tutorial-highlight"


class TutorialScreen(DesignerScreen):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("right_square_bracket,pagedown", "guide_next", "Next page"),
        Binding("left_square_bracket,pageup", "guide_back", "Previous page"),
    ]

    def __init__(
        self, *, design: Design, pages: tuple[GuidePage, ...], renderer: PreviewRenderer, env_name: str = "practice"
    ) -> None:
        super().__init__(mode=MODE_TUTORIAL, env_name=env_name, design=design, session=None, renderer=renderer)
        self.pages = pages

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Horizontal(id="designer-body"):
            yield EnvironmentPanel(self.env_name, next_label="Start practice", id="environment-panel")
            yield RobotView(self.renderer, self.env_name, id="robot-view")
            yield AlleleControls(self.design, id="allele-controls")
        yield TutorialGuide(self.pages, id="tutorial-guide")
        yield Footer()

    @on(TutorialGuide.PageShown)
    def _highlight(self, event: TutorialGuide.PageShown) -> None:
        event.stop()
        for widget in self.query(f".{HIGHLIGHT_CLASS}"):
            widget.remove_class(HIGHLIGHT_CLASS)
        for selector in event.page.highlight:
            for widget in self.query(selector):
                widget.add_class(HIGHLIGHT_CLASS)

    @on(TutorialGuide.Finished)
    def _guide_finished(self, event: TutorialGuide.Finished) -> None:
        event.stop()
        self.action_finish_tutorial()

    def action_guide_next(self) -> None:
        self.query_one(TutorialGuide).advance()

    def action_guide_back(self) -> None:
        guide = self.query_one(TutorialGuide)
        guide.page_index = max(0, guide.page_index - 1)
