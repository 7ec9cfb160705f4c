"""The tutorial: the designer on a sample design (data/designs/tutorial.json), with a guide below it.

The controls work (the participant may try them) but nothing is simulated
or logged here; Simulate opens in the practice. Each guide page highlights
the parts of the designer it is about (a tint, never a frame drawn over
them, so a one-row slider stays readable).
"""

from __future__ import annotations

from typing import ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.widget import Widget
from textual.widgets import Button, Footer, Header, Select

from evorobogami.sim.design import Design
from evorobogami.tui.messages import StageFinished
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.designer import HIDDEN_TURN_BINDINGS, VIEW_BINDINGS, ViewKeys
from evorobogami.tui.widgets.designer import Designer
from evorobogami.tui.widgets.tutorial_guide import GuidePage, TutorialGuide

HIGHLIGHT_CLASS = "-tutorial-highlight"
TUTORIAL_ENVIRONMENT = "practice"


def highlight_target(widget: Widget) -> Widget:
    """A control in an allele row is highlighted with its row, so its label lights up with it."""
    parent = widget.parent
    return parent if isinstance(parent, Widget) and parent.has_class("allele-row") else widget


class TutorialScreen(ViewKeys):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("right_square_bracket,pagedown", "guide_next", "Next page"),
        Binding("left_square_bracket,pageup", "guide_back", "Back"),
        Binding("n", "finish", "Start practice"),
        VIEW_BINDINGS[0],
        *HIDDEN_TURN_BINDINGS,
    ]

    def __init__(self, *, design: Design, pages: tuple[GuidePage, ...], renderer: PreviewRenderer) -> None:
        super().__init__()
        self.design = design
        self.pages = pages
        self.renderer = renderer
        self.finished = False  # StageFinished posted (once)

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        yield Designer(
            design=self.design, env=TUTORIAL_ENVIRONMENT, renderer=self.renderer,
            next_label="Start practice", log_edits=False, id="designer-body",
        )
        yield TutorialGuide(self.pages, id="tutorial-guide")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = "Tutorial"
        panel = self.query_one(Designer).panel
        panel.show_budget("Simulate opens in the practice.")
        panel.query_one("#simulate", Button).disabled = True
        panel.query_one("#load", Select).disabled = True
        panel.add_class("-tutorial")
        # Simulate and Load are off here, so the first control that takes the focus would be "Start practice":
        # an Enter carried over from the consent would skip the tutorial. Enter pages through the guide instead.
        self.query_one("#guide-next", Button).focus()

    @on(TutorialGuide.PageShown)
    def _highlight(self, event: TutorialGuide.PageShown) -> None:
        event.stop()
        for widget in self.query(f".{HIGHLIGHT_CLASS}"):
            widget.remove_class(HIGHLIGHT_CLASS)
        for selector in event.page.highlight:
            for widget in self.query_one(Designer).query(selector):
                highlight_target(widget).add_class(HIGHLIGHT_CLASS)
        self.query_one(Designer).robot_view.show_leg_numbers(event.page.leg_numbers)

    @on(TutorialGuide.Finished)
    def _guide_finished(self, event: TutorialGuide.Finished) -> None:
        event.stop()
        self.action_finish()

    @on(Button.Pressed, "#next")
    def _next_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_finish()

    def action_finish(self) -> None:
        if not self.finished:
            self.finished = True
            self.post_message(StageFinished())

    def action_guide_next(self) -> None:
        self.query_one(TutorialGuide).advance()

    def action_guide_back(self) -> None:
        guide = self.query_one(TutorialGuide)
        guide.page_index = max(0, guide.page_index - 1)
